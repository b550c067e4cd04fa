//! `run.mcap`: the run as an MCAP recording that Foxglove and PlotJuggler open with no
//! configuration (docs/recording.md).
//!
//! Every channel carries JSON messages described by a JSON Schema (`jsonschema` schema
//! encoding, `json` message encoding), one message per tick and channel, stamped with the
//! tick's time `t_k = k / rate` (log time and publish time alike, in ns): the tick index, not a
//! wall clock, so a simulated or lockstep run records the same file every time. Each message
//! also carries `t` [s] and `tick`, the values trajectory.csv's `time_s` column and row index
//! read back. Floats are written in shortest round-trip form (serde_json's ryu); a NaN (a tick
//! without a value) is written as `null`.
//!
//! [`Topic`] lists the channels and their fields. [`McapWriter`] writes a file (one writer
//! per process part, or the whole run for the in-process executor); [`merge`] joins the
//! parts the processes wrote into one file ordered by log time; [`info`] summarises a file
//! (what `mcap info` prints) and [`read`] reads every message back as JSON (tests, tools).
//!
//! Not for: deciding what is recorded (the executors in `hil` do) or the cyclic path (the
//! writers run on non-real-time threads; the loops hand them fixed-size records).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use serde::ser::{SerializeMap, Serializer};
use serde::Serialize;
use serde_json::{json, Value};

use crate::pagewrites::PageWrites;
use crate::RecordError;

/// The channels of a run recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Topic {
    /// `/state`: the measured state x_k, one field per state name of the plant model.
    State,
    /// `/torque/applied`: the torque the actuator applied over `[t_k, t_k+1)`.
    TorqueApplied,
    /// `/torque/candidates`: every candidate `u_i(x̂_k)`, one field per controller name.
    TorqueCandidates,
    /// `/lyapunov`: every `V_i(x̂_k)` (`V_<name>`), the active one and the detector's threshold.
    Lyapunov,
    /// `/supervisor`: the active controller, the fault episode, the algorithm's state.
    Supervisor,
    /// `/events`: detections, switches with their reason, prunes, accepts, rejections, premise
    /// changes, exhaustion, late ticks by kind (the `foxglove.Log` schema plus fields).
    Events,
    /// `/latency`: per-tick latencies the plant measured (real-time and lockstep runs).
    Latency,
    /// `/latency/supervisor`: the supervisor's compute time per tick.
    SupervisorLatency,
}

impl Topic {
    pub const ALL: [Topic; 8] = [
        Topic::State,
        Topic::TorqueApplied,
        Topic::TorqueCandidates,
        Topic::Lyapunov,
        Topic::Supervisor,
        Topic::Events,
        Topic::Latency,
        Topic::SupervisorLatency,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Topic::State => "/state",
            Topic::TorqueApplied => "/torque/applied",
            Topic::TorqueCandidates => "/torque/candidates",
            Topic::Lyapunov => "/lyapunov",
            Topic::Supervisor => "/supervisor",
            Topic::Events => "/events",
            Topic::Latency => "/latency",
            Topic::SupervisorLatency => "/latency/supervisor",
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    fn of_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The schema's name and its JSON Schema.
    fn schema(self, layout: &Layout) -> (&'static str, Value) {
        let number = |d: &str| json!({"type": ["number", "null"], "description": d});
        let mut props = serde_json::Map::new();
        props.insert(
            "t".into(),
            json!({"type": "number", "description": "t_k [s]"}),
        );
        props.insert(
            "tick".into(),
            json!({"type": "integer", "description": "tick index k"}),
        );
        let name = match self {
            Topic::State => {
                for (s, unit) in layout.state_names.iter().zip(&layout.state_units) {
                    props.insert(s.clone(), number(unit));
                }
                "hil.State"
            }
            Topic::TorqueApplied => {
                props.insert("u".into(), number("applied torque [N·m]"));
                props.insert(
                    "controller".into(),
                    json!({"type": ["integer", "null"], "description": "controller whose torque arrived (1-based)"}),
                );
                props.insert("held".into(), json!({"type": "boolean", "description": "the last torque was held (this tick's was late or rejected)"}));
                props.insert(
                    "safe_state".into(),
                    json!({"type": "boolean", "description": "the safe state is latched (zero torque)"}),
                );
                "hil.AppliedTorque"
            }
            Topic::TorqueCandidates => {
                for c in &layout.controllers {
                    props.insert(c.clone(), number("candidate torque u_i [N·m]"));
                }
                "hil.CandidateTorques"
            }
            Topic::Lyapunov => {
                props.insert("threshold".into(), number("detector threshold of law (6)"));
                props.insert("V_active".into(), number("V of the active controller"));
                for c in &layout.controllers {
                    props.insert(format!("V_{c}"), number("V_i(x) = x' H_i x"));
                }
                "hil.Lyapunov"
            }
            Topic::Supervisor => {
                props.insert(
                    "active".into(),
                    json!({"type": "integer", "description": "active controller (1-based)"}),
                );
                props.insert("controller".into(), json!({"type": "string"}));
                props.insert(
                    "episode".into(),
                    json!({"type": "integer", "description": "fault episodes so far (detections)"}),
                );
                props.insert(
                    "state".into(),
                    json!({"type": "string", "enum": SUPERVISOR_STATES}),
                );
                props.insert(
                    "judged".into(),
                    json!({"type": "boolean", "description": "false: no sample this tick (nothing judged)"}),
                );
                props.insert(
                    "window_ticks".into(),
                    json!({"type": "integer", "description": "ticks since the active controller's activation"}),
                );
                "hil.Supervisor"
            }
            Topic::Events => {
                // foxglove.Log's fields (Foxglove's Log panel shows them), then the event's own.
                props.insert(
                    "timestamp".into(),
                    json!({"type": "object", "properties": {
                        "sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0}}}),
                );
                props.insert(
                    "level".into(),
                    json!({"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"}),
                );
                props.insert("message".into(), json!({"type": "string"}));
                props.insert(
                    "name".into(),
                    json!({"type": "string", "description": "the process that saw it"}),
                );
                props.insert("file".into(), json!({"type": "string"}));
                props.insert("line".into(), json!({"type": "integer", "minimum": 0}));
                props.insert(
                    "kind".into(),
                    json!({"type": "string", "enum": EVENT_KINDS, "description": "late ticks: late_<kind>"}),
                );
                props.insert(
                    "controller".into(),
                    json!({"type": ["integer", "null"], "description": "the controller concerned (1-based)"}),
                );
                props.insert("reason".into(), json!({"type": ["string", "null"]}));
                "foxglove.Log"
            }
            Topic::Latency => {
                for (f, d) in LATENCY_FIELDS {
                    props.insert(f.into(), number(d));
                }
                "hil.Latency"
            }
            Topic::SupervisorLatency => {
                props.insert("compute_us".into(), number("supervisor node step [us]"));
                "hil.SupervisorLatency"
            }
        };
        let schema = json!({
            "title": name,
            "description": self.name(),
            "type": "object",
            "properties": Value::Object(props),
        });
        (name, schema)
    }
}

/// The algorithm states `/supervisor.state` takes.
pub const SUPERVISOR_STATES: [&str; 4] = ["monitoring", "dwelling", "exhausted", "accepted"];

/// The event kinds `/events.kind` takes.
pub const EVENT_KINDS: [&str; 11] = [
    "detected",
    "switched",
    "rejected",
    "pruned",
    "accepted",
    "premise",
    "exhausted",
    "late_torque_deadline",
    "late_grid_skipped",
    "late_command_stale",
    "late_state_missed",
];

/// `/latency`'s fields [us], from the plant's clock and the torque sample's stamps.
const LATENCY_FIELDS: [(&str, &str); 4] = [
    (
        "round_trip_us",
        "state published to torque received by the plant [us]",
    ),
    (
        "state_to_command_us",
        "state published to the supervisor's command published [us]",
    ),
    (
        "bank_compute_us",
        "command received to torque published by the bank [us]",
    ),
    (
        "torque_hop_us",
        "torque published by the bank to received by the plant [us]",
    ),
];

/// What a run's channels are named after: the plant's state names and units, the bank's
/// controller names, and the tick rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub state_names: Vec<String>,
    pub state_units: Vec<String>,
    pub controllers: Vec<String>,
    pub rate_hz: f64,
}

impl Layout {
    /// Fails when a name would be a field twice (a duplicate, or `t`/`tick`).
    pub fn new(
        state_names: &[String],
        state_units: &[String],
        controllers: &[String],
        rate_hz: f64,
    ) -> Result<Layout, String> {
        for names in [state_names, controllers] {
            let mut seen = std::collections::BTreeSet::from(["t", "tick"]);
            for n in names {
                if !seen.insert(n.as_str()) {
                    return Err(format!(
                        "name {n:?} is used twice in the recording's fields"
                    ));
                }
            }
        }
        if state_units.len() != state_names.len() {
            return Err("one unit per state name".into());
        }
        Ok(Layout {
            state_names: state_names.to_vec(),
            state_units: state_units.to_vec(),
            controllers: controllers.to_vec(),
            rate_hz,
        })
    }

    /// `t_k` [s] at nanosecond resolution: the value trajectory.csv's `time_s` reads back.
    pub fn time_s(&self, tick: u64) -> f64 {
        self.log_time(tick) as f64 / 1e9
    }

    /// The log time of tick k [ns]: `k / rate`, to the nearest ns.
    pub fn log_time(&self, tick: u64) -> u64 {
        (tick as f64 * (1e9 / self.rate_hz)).round() as u64
    }
}

/// An event of the run, for `/events`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventRecord<'a> {
    pub tick: u64,
    /// One of [`EVENT_KINDS`].
    pub kind: &'a str,
    /// foxglove.Log's level: 2 info, 3 warning.
    pub level: u8,
    /// The process that saw it (`supervisor`, `plant`, `launcher`).
    pub source: &'a str,
    /// What happened, in words.
    pub message: &'a str,
    /// The controller concerned, 0-based (written 1-based).
    pub controller: Option<usize>,
    pub reason: Option<&'a str>,
}

/// One tick of `/supervisor`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorRecord<'a> {
    pub tick: u64,
    /// 0-based (written 1-based).
    pub active: usize,
    pub episode: u32,
    /// One of [`SUPERVISOR_STATES`].
    pub state: &'a str,
    pub judged: bool,
    pub window_ticks: u64,
}

/// One tick of `/torque/applied`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppliedRecord {
    pub tick: u64,
    pub torque: f64,
    /// 0-based (written 1-based); `None`: no torque arrived.
    pub controller: Option<usize>,
    pub held: bool,
    pub safe_state: bool,
}

/// One tick of `/latency` [ns] (`None`: not measured on that tick).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LatencyRecord {
    pub tick: u64,
    pub round_trip_ns: Option<u64>,
    pub state_to_command_ns: Option<u64>,
    pub bank_compute_ns: Option<u64>,
    pub torque_hop_ns: Option<u64>,
}

/// Writes one MCAP file: a part of a run (one process's channels) or a whole run.
pub struct McapWriter {
    inner: ::mcap::Writer<BufWriter<PageWrites<File>>>,
    layout: Layout,
    channels: [Option<u16>; Topic::ALL.len()],
    sequence: [u32; Topic::ALL.len()],
    buf: Vec<u8>,
    /// `/lyapunov`'s field names, `V_<controller>`.
    v_names: Vec<String>,
    path: std::path::PathBuf,
}

fn mcap_error(path: &Path, e: ::mcap::McapError) -> RecordError {
    RecordError::parse(path, None, format!("mcap: {e}"))
}

impl McapWriter {
    /// Creates `path` with the channels of `topics` (every one present in the file, with its
    /// schema, even if no message follows).
    pub fn create(
        path: &Path,
        layout: &Layout,
        topics: &[Topic],
    ) -> Result<McapWriter, RecordError> {
        McapWriter::create_at_level(path, layout, topics, 0)
    }

    /// [`create`](Self::create) for a part written beside a running loop: zstd at level 1,
    /// which [`merge`] recompresses at the default level. Beside a 10 kHz loop the default
    /// level's compressor took a third of the supervisor's writer thread (`perf record`,
    /// 2026-12-24), and a writer that falls behind drops rows.
    pub fn create_part(
        path: &Path,
        layout: &Layout,
        topics: &[Topic],
    ) -> Result<McapWriter, RecordError> {
        McapWriter::create_at_level(path, layout, topics, 1)
    }

    /// zstd `level` (0: the library's default).
    fn create_at_level(
        path: &Path,
        layout: &Layout,
        topics: &[Topic],
        level: u32,
    ) -> Result<McapWriter, RecordError> {
        let file = File::create(path).map_err(|e| RecordError::io(path, e))?;
        // Compression on this (the writer's) thread: zstd worker threads would compete with
        // the loop for the cores.
        let options = ::mcap::WriteOptions::new()
            .profile("")
            .compression_level(level)
            .compression_threads(0);
        // A page per system call: a compressed chunk in one call would hold a loop CPU
        // (`crate::pagewrites`).
        let mut inner = options
            .create(BufWriter::new(PageWrites(file)))
            .map_err(|e| mcap_error(path, e))?;
        let mut channels = [None; Topic::ALL.len()];
        for &topic in topics {
            let (name, schema) = topic.schema(layout);
            let data = serde_json::to_vec(&schema).expect("a JSON value serializes");
            let schema_id = inner
                .add_schema(name, "jsonschema", &data)
                .map_err(|e| mcap_error(path, e))?;
            let id = inner
                .add_channel(schema_id, topic.name(), "json", &BTreeMap::new())
                .map_err(|e| mcap_error(path, e))?;
            channels[topic.index()] = Some(id);
        }
        Ok(McapWriter {
            inner,
            layout: layout.clone(),
            channels,
            sequence: [0; Topic::ALL.len()],
            buf: Vec::with_capacity(1024),
            v_names: layout
                .controllers
                .iter()
                .map(|c| format!("V_{c}"))
                .collect(),
            path: path.to_path_buf(),
        })
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Writes `data` (one JSON message) on `topic` at `log_time`.
    fn write_raw(&mut self, topic: Topic, log_time: u64, data: &[u8]) -> Result<(), RecordError> {
        let channel_id = self.channels[topic.index()].ok_or_else(|| {
            RecordError::parse(
                &self.path,
                None,
                format!("no channel {} in this file", topic.name()),
            )
        })?;
        let sequence = &mut self.sequence[topic.index()];
        let header = ::mcap::records::MessageHeader {
            channel_id,
            sequence: *sequence,
            log_time,
            publish_time: log_time,
        };
        *sequence = sequence.wrapping_add(1);
        self.inner
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_error(&self.path, e))
    }

    /// Encodes one message (given the layout) into the reused buffer and writes it.
    fn put(
        &mut self,
        topic: Topic,
        tick: u64,
        encode: impl FnOnce(&Layout, &mut Vec<u8>) -> serde_json::Result<()>,
    ) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        encode(&self.layout, &mut buf).expect("records serialize");
        let r = self.write_raw(topic, self.layout.log_time(tick), &buf);
        self.buf = buf;
        r
    }

    fn write(&mut self, topic: Topic, tick: u64, msg: &impl Serialize) -> Result<(), RecordError> {
        self.put(topic, tick, |_, buf| serde_json::to_writer(buf, msg))
    }

    /// `/state`: `x` in the layout's state order.
    pub fn state(&mut self, tick: u64, x: &[f64]) -> Result<(), RecordError> {
        self.put(Topic::State, tick, |l, buf| {
            serde_json::to_writer(
                buf,
                &Fields {
                    t: l.time_s(tick),
                    tick,
                    names: &l.state_names,
                    values: x,
                    extra: &[],
                },
            )
        })
    }

    /// `/torque/candidates`: every `u_i`, in the bank's order.
    pub fn candidates(&mut self, tick: u64, u: &[f64]) -> Result<(), RecordError> {
        self.put(Topic::TorqueCandidates, tick, |l, buf| {
            serde_json::to_writer(
                buf,
                &Fields {
                    t: l.time_s(tick),
                    tick,
                    names: &l.controllers,
                    values: u,
                    extra: &[],
                },
            )
        })
    }

    /// `/lyapunov`: every `V_i`, the threshold and the active controller's V (0-based).
    pub fn lyapunov(
        &mut self,
        tick: u64,
        v: &[f64],
        threshold: f64,
        active: usize,
    ) -> Result<(), RecordError> {
        let v_active = v.get(active).copied().unwrap_or(f64::NAN);
        let names = std::mem::take(&mut self.v_names);
        let r = self.put(Topic::Lyapunov, tick, |l, buf| {
            serde_json::to_writer(
                buf,
                &Fields {
                    t: l.time_s(tick),
                    tick,
                    names: &names,
                    values: v,
                    extra: &[("threshold", threshold), ("V_active", v_active)],
                },
            )
        });
        self.v_names = names;
        r
    }

    /// `/torque/applied`.
    pub fn applied(&mut self, r: &AppliedRecord) -> Result<(), RecordError> {
        let msg = json!({
            "t": self.layout.time_s(r.tick),
            "tick": r.tick,
            "u": finite(r.torque),
            "controller": r.controller.map(|c| c + 1),
            "held": r.held,
            "safe_state": r.safe_state,
        });
        self.write(Topic::TorqueApplied, r.tick, &msg)
    }

    /// `/supervisor`.
    pub fn supervisor(&mut self, r: &SupervisorRecord) -> Result<(), RecordError> {
        let controller = self
            .layout
            .controllers
            .get(r.active)
            .cloned()
            .unwrap_or_default();
        let msg = json!({
            "t": self.layout.time_s(r.tick),
            "tick": r.tick,
            "active": r.active + 1,
            "controller": controller,
            "episode": r.episode,
            "state": r.state,
            "judged": r.judged,
            "window_ticks": r.window_ticks,
        });
        self.write(Topic::Supervisor, r.tick, &msg)
    }

    /// `/events`.
    pub fn event(&mut self, e: &EventRecord) -> Result<(), RecordError> {
        let ns = self.layout.log_time(e.tick);
        let msg = json!({
            "timestamp": {"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000},
            "level": e.level,
            "message": e.message,
            "name": e.source,
            "file": "",
            "line": 0,
            "t": self.layout.time_s(e.tick),
            "tick": e.tick,
            "kind": e.kind,
            "controller": e.controller.map(|c| c + 1),
            "reason": e.reason,
        });
        self.write(Topic::Events, e.tick, &msg)
    }

    /// `/latency`.
    pub fn latency(&mut self, r: &LatencyRecord) -> Result<(), RecordError> {
        let us = |ns: Option<u64>| ns.map(|n| n as f64 / 1e3);
        let msg = json!({
            "t": self.layout.time_s(r.tick),
            "tick": r.tick,
            "round_trip_us": us(r.round_trip_ns),
            "state_to_command_us": us(r.state_to_command_ns),
            "bank_compute_us": us(r.bank_compute_ns),
            "torque_hop_us": us(r.torque_hop_ns),
        });
        self.write(Topic::Latency, r.tick, &msg)
    }

    /// `/latency/supervisor`.
    pub fn supervisor_latency(&mut self, tick: u64, compute_ns: u64) -> Result<(), RecordError> {
        let msg = json!({
            "t": self.layout.time_s(tick),
            "tick": tick,
            "compute_us": compute_ns as f64 / 1e3,
        });
        self.write(Topic::SupervisorLatency, tick, &msg)
    }

    /// Writes the summary and index records and closes the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.inner.finish().map_err(|e| mcap_error(&self.path, e))?;
        Ok(())
    }
}

/// A non-finite value as `null` (serde_json writes NaN as `null` anyway; said here).
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// `{"t", "tick", extra..., <name>: value...}` without building a map per message.
struct Fields<'a> {
    t: f64,
    tick: u64,
    names: &'a [String],
    values: &'a [f64],
    extra: &'a [(&'a str, f64)],
}

impl Serialize for Fields<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("t", &self.t)?;
        m.serialize_entry("tick", &self.tick)?;
        for (k, v) in self.extra {
            m.serialize_entry(k, &finite(*v))?;
        }
        for (n, v) in self.names.iter().zip(self.values) {
            m.serialize_entry(n, &finite(*v))?;
        }
        m.end()
    }
}

/// Joins part files into `out`, every message in log-time order (ties: the parts' order, then
/// each part's own order). Every part must have been written with `layout`; `topics` are the
/// channels of the joined file (a part's message on another topic is an error). Sequence
/// numbers are renumbered per channel of the joined file.
pub fn merge(
    parts: &[&Path],
    out: &Path,
    layout: &Layout,
    topics: &[Topic],
) -> Result<MergeReport, RecordError> {
    let mut readers = Vec::with_capacity(parts.len());
    for &p in parts {
        let f = File::open(p).map_err(|e| RecordError::io(p, e))?;
        readers.push((
            p,
            ::mcap::io::MessageReader::new(BufReader::new(f)).peekable(),
        ));
    }
    let mut w = McapWriter::create(out, layout, topics)?;
    let mut report = MergeReport::default();
    loop {
        // The part whose next message is earliest (a handful of parts: a linear scan).
        let mut best: Option<(usize, u64)> = None;
        for (i, (p, r)) in readers.iter_mut().enumerate() {
            match r.peek() {
                None => {}
                Some(Err(_)) => {
                    let e = r.next().expect("peeked").expect_err("peeked an error");
                    return Err(mcap_error(p, e));
                }
                Some(Ok(m)) if best.is_none_or(|(_, t)| m.log_time < t) => {
                    best = Some((i, m.log_time));
                }
                Some(Ok(_)) => {}
            }
        }
        let Some((i, _)) = best else { break };
        let (p, r) = &mut readers[i];
        let m = r.next().expect("peeked").expect("peeked ok");
        let topic = Topic::of_name(&m.channel.topic).ok_or_else(|| {
            RecordError::parse(p, None, format!("unknown topic {}", m.channel.topic))
        })?;
        w.write_raw(topic, m.log_time, &m.data)?;
        report.messages += 1;
    }
    w.finish()?;
    Ok(report)
}

/// What [`merge`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MergeReport {
    pub messages: u64,
}

/// One channel of a file, as [`info`] reports it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub schema: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: u64,
}

/// A file's summary (what `mcap info` prints).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Info {
    pub bytes: u64,
    pub messages: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub chunks: u32,
    /// Chunk compressions and how many chunks use each.
    pub compression: BTreeMap<String, u32>,
    pub channels: Vec<ChannelInfo>,
}

/// Reads the summary section of `path` (statistics, channels, schemas, chunk indexes).
pub fn info(path: &Path) -> Result<Info, RecordError> {
    let bytes = std::fs::read(path).map_err(|e| RecordError::io(path, e))?;
    let summary = ::mcap::read::Summary::read(&bytes)
        .map_err(|e| mcap_error(path, e))?
        .ok_or_else(|| RecordError::parse(path, None, "no summary section (unfinished file)"))?;
    let stats = summary
        .stats
        .ok_or_else(|| RecordError::parse(path, None, "no statistics record"))?;
    let mut channels: Vec<ChannelInfo> = summary
        .channels
        .values()
        .map(|c| ChannelInfo {
            id: c.id,
            topic: c.topic.clone(),
            schema: c
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            schema_encoding: c
                .schema
                .as_ref()
                .map(|s| s.encoding.clone())
                .unwrap_or_default(),
            message_encoding: c.message_encoding.clone(),
            messages: stats
                .channel_message_counts
                .get(&c.id)
                .copied()
                .unwrap_or(0),
        })
        .collect();
    channels.sort_by_key(|c| c.id);
    let mut compression = BTreeMap::new();
    for c in &summary.chunk_indexes {
        let name = if c.compression.is_empty() {
            "none".to_string()
        } else {
            c.compression.clone()
        };
        *compression.entry(name).or_insert(0) += 1;
    }
    Ok(Info {
        bytes: bytes.len() as u64,
        messages: stats.message_count,
        start_ns: stats.message_start_time,
        end_ns: stats.message_end_time,
        chunks: stats.chunk_count,
        compression,
        channels,
    })
}

impl std::fmt::Display for Info {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = |ns: u64| ns as f64 / 1e9;
        writeln!(f, "bytes:     {}", self.bytes)?;
        writeln!(f, "messages:  {}", self.messages)?;
        writeln!(
            f,
            "log time:  {} s .. {} s ({} s)",
            s(self.start_ns),
            s(self.end_ns),
            s(self.end_ns.saturating_sub(self.start_ns))
        )?;
        let comp: Vec<String> = self
            .compression
            .iter()
            .map(|(k, n)| format!("{k}: {n}"))
            .collect();
        writeln!(f, "chunks:    {} ({})", self.chunks, comp.join(", "))?;
        writeln!(f, "channels:")?;
        let width = self
            .channels
            .iter()
            .map(|c| c.topic.len())
            .max()
            .unwrap_or(0);
        for c in &self.channels {
            writeln!(
                f,
                "  ({}) {:width$}  {:>8} msgs  [{}; {} schema {}]",
                c.id, c.topic, c.messages, c.message_encoding, c.schema_encoding, c.schema
            )?;
        }
        Ok(())
    }
}

/// One message read back: its log time and its JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    pub log_time: u64,
    pub sequence: u32,
    pub value: Value,
}

/// Every message of `path` by topic, in file order, parsed as JSON; and each channel's schema
/// (name, JSON Schema).
pub fn read(path: &Path) -> Result<Recording, RecordError> {
    let bytes = std::fs::read(path).map_err(|e| RecordError::io(path, e))?;
    let summary = ::mcap::read::Summary::read(&bytes)
        .map_err(|e| mcap_error(path, e))?
        .ok_or_else(|| RecordError::parse(path, None, "no summary section (unfinished file)"))?;
    let mut rec = Recording::default();
    for c in summary.channels.values() {
        let schema = c
            .schema
            .as_ref()
            .map(|s| -> Result<_, RecordError> {
                let v: Value = serde_json::from_slice(&s.data).map_err(|e| {
                    RecordError::parse(path, None, format!("schema {}: {e}", s.name))
                })?;
                Ok((s.name.clone(), s.encoding.clone(), v))
            })
            .transpose()?;
        rec.channels.insert(
            c.topic.clone(),
            ChannelRead {
                message_encoding: c.message_encoding.clone(),
                schema,
                messages: Vec::new(),
            },
        );
    }
    for m in ::mcap::MessageStream::new(&bytes).map_err(|e| mcap_error(path, e))? {
        let m = m.map_err(|e| mcap_error(path, e))?;
        let value: Value = serde_json::from_slice(&m.data).map_err(|e| {
            RecordError::parse(path, None, format!("{} message: {e}", m.channel.topic))
        })?;
        rec.channels
            .entry(m.channel.topic.clone())
            .or_default()
            .messages
            .push(Message {
                log_time: m.log_time,
                sequence: m.sequence,
                value,
            });
    }
    Ok(rec)
}

/// A file read back by [`read`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    pub channels: BTreeMap<String, ChannelRead>,
}

/// One channel read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChannelRead {
    pub message_encoding: String,
    /// Name, encoding and the JSON Schema.
    pub schema: Option<(String, String, Value)>,
    pub messages: Vec<Message>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        Layout::new(
            &s(&["theta_m", "omega_m"]),
            &s(&["rad", "rad/s"]),
            &s(&["u1", "u2"]),
            1000.0,
        )
        .unwrap()
    }

    #[test]
    fn a_written_file_reads_back_with_its_schemas_and_values() {
        let dir = std::env::temp_dir().join(format!("record-mcap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.mcap");
        let mut w = McapWriter::create(&path, &layout(), &[Topic::State, Topic::Lyapunov]).unwrap();
        for k in 0..3 {
            w.state(k, &[0.1 * k as f64, f64::NAN]).unwrap();
        }
        w.lyapunov(2, &[1.5, 4e-103], 2.0, 1).unwrap();
        w.finish().unwrap();
        let rec = read(&path).unwrap();
        let state = &rec.channels["/state"];
        assert_eq!(state.schema.as_ref().unwrap().0, "hil.State");
        assert_eq!(state.schema.as_ref().unwrap().1, "jsonschema");
        assert_eq!(state.message_encoding, "json");
        assert_eq!(state.messages.len(), 3);
        assert_eq!(state.messages[2].log_time, 2_000_000);
        assert_eq!(state.messages[2].value["theta_m"], json!(0.1 * 2.0));
        assert_eq!(state.messages[2].value["omega_m"], Value::Null);
        let v = &rec.channels["/lyapunov"].messages[0].value;
        assert_eq!(v["V_u2"].as_f64(), Some(4e-103));
        assert_eq!(v["V_active"].as_f64(), Some(4e-103));
        let i = info(&path).unwrap();
        assert_eq!(i.messages, 4);
        assert_eq!(
            i.channels.iter().map(|c| c.messages).collect::<Vec<_>>(),
            [3, 1]
        );
        // Merging two parts interleaves them by log time and keeps every channel (one part as
        // the running processes write theirs, at zstd level 1).
        let other = dir.join("b.mcap");
        let mut w = McapWriter::create_part(&other, &layout(), &[Topic::Events]).unwrap();
        w.event(&EventRecord {
            tick: 1,
            kind: "detected",
            level: 3,
            source: "supervisor",
            message: "detected",
            controller: Some(0),
            reason: None,
        })
        .unwrap();
        w.finish().unwrap();
        let joined = dir.join("run.mcap");
        let topics = [Topic::State, Topic::Lyapunov, Topic::Events, Topic::Latency];
        // Still zstd chunks (the level is not in the file: `perf record` showed zstd's fast
        // strategy in the writer instead of doubleFast, 2026-12-24).
        assert_eq!(info(&other).unwrap().compression.get("zstd"), Some(&1));
        let r = merge(&[&path, &other], &joined, &layout(), &topics).unwrap();
        assert_eq!(r.messages, 5);
        let rec = read(&joined).unwrap();
        assert_eq!(rec.channels.len(), 4);
        assert!(rec.channels["/latency"].messages.is_empty());
        let e = &rec.channels["/events"].messages[0];
        assert_eq!(e.log_time, 1_000_000);
        assert_eq!(e.value["controller"], json!(1));
        assert_eq!(e.value["timestamp"]["nsec"], json!(1_000_000));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_name_used_twice_is_refused() {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        assert!(Layout::new(&s(&["t"]), &s(&["s"]), &s(&["u1"]), 1e3).is_err());
        assert!(Layout::new(&s(&["a"]), &s(&["s"]), &s(&["u1", "u1"]), 1e3).is_err());
    }
}
