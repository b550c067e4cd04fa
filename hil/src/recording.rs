//! `run.mcap`, the run as an MCAP recording (channels and fields: `record::mcap`,
//! docs/recording.md), from both executors.
//!
//! - `hil sim` / `hil compare`: one file from the in-process executor ([`McapSink`]), every
//!   channel but the latencies (a simulated clock has none).
//! - `hil run`: each process writes its part off its loop, from a writer thread fed through
//!   the bounded queue the loop already hands its telemetry rows to: the plant `plant.mcap`
//!   (`/state`, `/torque/*`, `/latency`), the supervisor `supervisor.mcap` (`/lyapunov`,
//!   `/supervisor`, `/events`, `/latency/supervisor`; the reported events of rows it dropped
//!   in `supervisor-events.mcap`, [`SupervisorPart::finish`]). After the run the launcher
//!   writes the late ticks it joined as `/events` and merges the parts into `run.mcap`
//!   ([`finish_run`]).
//!
//! The supervisor's channels are written by one function for both executors
//! ([`write_supervisor_tick`]), so a lockstep run's `/lyapunov`, `/supervisor` and `/events`
//! equal `hil sim`'s message for message.

use std::path::{Path, PathBuf};

use plant_emulator::PlantFile;
use protocol::late::{LateKind, LateLog};
use record::mcap::{EventRecord, Layout, McapWriter, SupervisorRecord, Topic};
use record::RecordError;
use supervisor::node::SupervisorTick;
use supervisor::Event;

use crate::scenario::Scenario;
use crate::sim::{SimTick, TrajectorySink};

/// The recording's file name in a run directory.
pub const RUN_FILE: &str = "run.mcap";
/// The plant process's part.
pub const PLANT_PART: &str = "plant.mcap";
/// The supervisor process's part.
pub const SUPERVISOR_PART: &str = "supervisor.mcap";
/// The launcher's part (the joined late ticks), merged and removed like the others.
const LAUNCHER_PART: &str = "late.mcap";
/// The supervisor's reported events whose rows its writer never got (dropped in real time),
/// from the loop's own log after the run ([`SupervisorPart::finish`]); merged like the others.
pub const SUPERVISOR_EVENTS_PART: &str = "supervisor-events.mcap";

/// The channels `hil sim` records.
pub const SIM_TOPICS: [Topic; 6] = [
    Topic::State,
    Topic::TorqueApplied,
    Topic::TorqueCandidates,
    Topic::Lyapunov,
    Topic::Supervisor,
    Topic::Events,
];
/// The plant process's channels.
pub const PLANT_TOPICS: [Topic; 4] = [
    Topic::State,
    Topic::TorqueApplied,
    Topic::TorqueCandidates,
    Topic::Latency,
];
/// The supervisor process's channels.
pub const SUPERVISOR_TOPICS: [Topic; 4] = [
    Topic::Lyapunov,
    Topic::Supervisor,
    Topic::Events,
    Topic::SupervisorLatency,
];

/// The channels' names: the plant's states and units, the bank's controllers, the rate.
pub fn layout<const N: usize, M: PlantFile<N>>(
    scenario: &Scenario<N, M>,
) -> Result<Layout, String> {
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let names: Vec<String> = scenario
        .bank
        .controllers
        .iter()
        .map(|c| c.name.clone())
        .collect();
    Layout::new(
        &s(&scenario.plant.state_names()),
        &s(&scenario.plant.state_units()),
        &names,
        scenario.rate_hz,
    )
    .map_err(|e| format!("recording: {e}"))
}

/// The algorithm's state as the events tell it: the fault episodes so far and where the
/// current one is (Algorithms 1 and 2; the FI baseline only detects and switches).
#[derive(Debug, Clone, Copy)]
pub struct SupervisorTrack {
    episode: u32,
    state: &'static str,
}

impl Default for SupervisorTrack {
    fn default() -> Self {
        SupervisorTrack {
            episode: 0,
            state: "monitoring",
        }
    }
}

impl SupervisorTrack {
    fn observe(&mut self, e: &Event) {
        self.state = match *e {
            Event::Detected { .. } => {
                self.episode += 1;
                "dwelling"
            }
            Event::Switched { dwell_ticks, .. } => {
                if dwell_ticks.is_some() {
                    "dwelling"
                } else {
                    "monitoring"
                }
            }
            Event::Accepted { .. } => "accepted",
            Event::Exhausted { .. } => "exhausted",
            Event::Rejected { .. } | Event::Pruned { .. } | Event::Premise { .. } => self.state,
        };
    }
}

/// One supervisor event as `/events` writes it: kind, level, message, controller, reason.
fn describe(
    e: &Event,
    names: &[String],
) -> (
    &'static str,
    u8,
    String,
    Option<usize>,
    Option<&'static str>,
) {
    let name = |i: usize| names.get(i).map_or("?", String::as_str);
    match *e {
        Event::Detected {
            controller,
            v,
            threshold,
        } => (
            "detected",
            3,
            format!(
                "detection: V of {} = {v:e} above the threshold {threshold:e}",
                name(controller)
            ),
            Some(controller),
            None,
        ),
        Event::Switched {
            to,
            why,
            dwell_ticks,
            ..
        } => (
            "switched",
            2,
            match dwell_ticks {
                Some(d) => format!("switch to {} ({}), dwell {d} ticks", name(to), why.as_str()),
                None => format!("switch to {} ({})", name(to), why.as_str()),
            },
            Some(to),
            Some(why.as_str()),
        ),
        Event::Rejected {
            controller,
            v,
            bound,
        } => (
            "rejected",
            3,
            format!(
                "{} rejected: V = {v:e} above its bound {bound:e}",
                name(controller)
            ),
            Some(controller),
            None,
        ),
        Event::Pruned {
            controller,
            v,
            bound,
        } => (
            "pruned",
            2,
            format!(
                "{} pruned by (16): V = {v:e} above {bound:e}",
                name(controller)
            ),
            Some(controller),
            None,
        ),
        Event::Accepted {
            controller,
            held_ticks,
            ..
        } => (
            "accepted",
            2,
            format!("{} accepted after {held_ticks} ticks", name(controller)),
            Some(controller),
            None,
        ),
        Event::Premise {
            inside,
            theta_l,
            limit,
        } => (
            "premise",
            if inside { 2 } else { 3 },
            if inside {
                format!(
                    "premise holds again: |theta_l| = {:e} <= {limit:e}",
                    theta_l.abs()
                )
            } else {
                format!(
                    "premise violated: |theta_l| = {:e} > {limit:e}, global certificates in force",
                    theta_l.abs()
                )
            },
            None,
            None,
        ),
        Event::Exhausted { held, cost, .. } => (
            "exhausted",
            4,
            format!("no candidate left: {} held (J = {cost:e})", name(held)),
            Some(held),
            None,
        ),
    }
}

/// `/lyapunov`, `/supervisor` and `/events` of one supervisor tick (both executors).
pub fn write_supervisor_tick<const N: usize>(
    w: &mut McapWriter,
    track: &mut SupervisorTrack,
    t: &SupervisorTick<N>,
) -> Result<(), RecordError> {
    let m = w.layout().controllers.len();
    w.lyapunov(t.tick, &t.v[..m], t.threshold, t.active)?;
    for e in &t.events[..t.n_events] {
        track.observe(e);
        write_event(w, t.tick, e)?;
    }
    w.supervisor(&SupervisorRecord {
        tick: t.tick,
        active: t.active,
        episode: track.episode,
        state: track.state,
        judged: t.judged,
        window_ticks: t.window_ticks,
    })
}

/// One supervisor event on `/events`.
fn write_event(w: &mut McapWriter, tick: u64, e: &Event) -> Result<(), RecordError> {
    let (kind, level, message, controller, reason) = describe(e, &w.layout().controllers);
    w.event(&EventRecord {
        tick,
        kind,
        level,
        source: "supervisor",
        message: &message,
        controller,
        reason,
    })
}

/// `hil sim`'s sink: the rows for trajectory.csv, and every tick into `run.mcap`.
pub struct McapSink<'a, const N: usize = 4> {
    pub rows: &'a mut Vec<crate::sim::Row<N>>,
    writer: McapWriter,
    track: SupervisorTrack,
    error: Option<RecordError>,
}

impl<'a, const N: usize> McapSink<'a, N> {
    pub fn create<M: PlantFile<N>>(
        path: &Path,
        scenario: &Scenario<N, M>,
        rows: &'a mut Vec<crate::sim::Row<N>>,
    ) -> Result<McapSink<'a, N>, String> {
        let writer =
            McapWriter::create(path, &layout(scenario)?, &SIM_TOPICS).map_err(|e| e.to_string())?;
        Ok(McapSink {
            rows,
            writer,
            track: SupervisorTrack::default(),
            error: None,
        })
    }

    /// Closes the file; the first write error, if any.
    pub fn finish(self) -> Result<(), String> {
        if let Some(e) = self.error {
            return Err(e.to_string());
        }
        self.writer.finish().map_err(|e| e.to_string())
    }

    fn record(&mut self, t: &SimTick<N>) -> Result<(), RecordError> {
        let w = &mut self.writer;
        let n = w.layout().state_names.len();
        let m = w.layout().controllers.len();
        w.state(t.row.tick, &t.row.x[..n])?;
        w.applied(&record::mcap::AppliedRecord {
            tick: t.row.tick,
            torque: t.applied,
            controller: t.controller,
            held: t.held,
            safe_state: t.safe_state,
        })?;
        w.candidates(t.row.tick, &t.candidates[..m])?;
        write_supervisor_tick(w, &mut self.track, t.node)
    }
}

impl<const N: usize> TrajectorySink<N> for McapSink<'_, N> {
    fn row(&mut self, row: &crate::sim::Row<N>) {
        self.rows.push(*row);
    }

    fn tick(&mut self, t: &SimTick<N>) {
        self.rows.push(t.row);
        if self.error.is_none() {
            if let Err(e) = self.record(t) {
                self.error = Some(e);
            }
        }
    }
}

/// After `hil run`: writes the joined late ticks as `/events`, merges the processes' parts
/// into `run.mcap` and removes them. Returns the message count of the joined file.
pub fn finish_run<const N: usize, M: PlantFile<N>>(
    dir: &Path,
    scenario: &Scenario<N, M>,
    late: &LateLog,
) -> Result<u64, String> {
    let layout = layout(scenario)?;
    let launcher = dir.join(LAUNCHER_PART);
    let mut w =
        McapWriter::create(&launcher, &layout, &[Topic::Events]).map_err(|e| e.to_string())?;
    let mut events: Vec<(u64, LateKind)> = LateKind::ALL
        .iter()
        .flat_map(|&k| late.kind(k).ticks.iter().map(move |&t| (t, k)))
        .collect();
    events.sort_unstable_by_key(|&(t, k)| (t, k as u8));
    for (tick, kind) in events {
        let what = match kind {
            LateKind::TorqueDeadline => "no torque by the deadline: the held torque went out",
            LateKind::GridSkipped => {
                "the clock skipped this grid point (integrated on the held torque)"
            }
            LateKind::CommandStale => {
                "the bank had no command by its deadline: it served the last one"
            }
            LateKind::StateMissed => {
                "the supervisor never saw (or rejected) this state: nothing judged"
            }
        };
        let kind_name = format!("late_{}", kind.as_str());
        w.event(&EventRecord {
            tick,
            kind: &kind_name,
            level: 3,
            source: match kind {
                LateKind::TorqueDeadline | LateKind::GridSkipped => "plant",
                LateKind::CommandStale => "bank",
                LateKind::StateMissed => "supervisor",
            },
            message: &format!("late tick ({}): {what}", kind.as_str()),
            controller: None,
            reason: Some(kind.as_str()),
        })
        .map_err(|e| e.to_string())?;
    }
    w.finish().map_err(|e| e.to_string())?;
    let parts: Vec<PathBuf> = [
        PLANT_PART,
        SUPERVISOR_PART,
        SUPERVISOR_EVENTS_PART,
        LAUNCHER_PART,
    ]
    .iter()
    .map(|p| dir.join(p))
    .filter(|p| p.exists())
    .collect();
    let refs: Vec<&Path> = parts.iter().map(PathBuf::as_path).collect();
    let report = record::mcap::merge(&refs, &dir.join(RUN_FILE), &layout, &Topic::ALL)
        .map_err(|e| e.to_string())?;
    for p in &parts {
        let _ = std::fs::remove_file(p);
    }
    Ok(report.messages)
}

/// `hil sim`'s and `hil compare`'s run: the rows for trajectory.csv, and `dir/run.mcap`
/// unless `mcap` is false.
pub fn simulate<const N: usize, M: PlantFile<N>>(
    scenario: &Scenario<N, M>,
    choice: Option<supervisor::Choice>,
    dir: &Path,
    mcap: bool,
) -> Result<(record::Summary, Vec<crate::sim::Row<N>>), String> {
    let mut rows = Vec::with_capacity(scenario.ticks() as usize);
    let summary = if mcap {
        let mut sink = McapSink::create(&dir.join(RUN_FILE), scenario, &mut rows)?;
        let summary = crate::sim::run(scenario, choice, &mut sink);
        sink.finish()?;
        summary
    } else {
        crate::sim::run(scenario, choice, &mut rows)
    };
    Ok((summary, rows))
}

/// Ticks the processes' recording queues hold (preallocated): 4 s at 1 kHz, more than the
/// writers' 10 ms between drains by far.
pub const QUEUE: usize = 4096;

/// How long a part writer sleeps between drains: a blocked receiver would be woken by every
/// send, a context switch per tick on the loop's core.
const DRAIN_EVERY: std::time::Duration = std::time::Duration::from_millis(10);

/// Drains `rx` every [`DRAIN_EVERY`] into `write` until the loop drops its sender.
fn drain<T>(
    rx: &runtime::spsc::Consumer<T>,
    mut write: impl FnMut(T) -> Result<(), String>,
) -> Result<(), String> {
    loop {
        loop {
            match rx.try_pop() {
                Ok(r) => write(r)?,
                Err(runtime::spsc::TryPop::Empty) => break,
                Err(runtime::spsc::TryPop::Disconnected) => return Ok(()),
            }
        }
        std::thread::sleep(DRAIN_EVERY);
    }
}

/// The plant process's writer thread: `plant.mcap` from the loop's [`PlantTick`]s.
///
/// [`PlantTick`]: executor::plant::PlantTick
pub fn write_plant_part(
    path: &Path,
    layout: &Layout,
    rx: &runtime::spsc::Consumer<executor::plant::PlantTick>,
) -> Result<(), String> {
    let mut w = McapWriter::create_part(path, layout, &PLANT_TOPICS).map_err(|e| e.to_string())?;
    let n = layout.state_names.len();
    let m = layout.controllers.len();
    let result = drain(rx, |t| {
        plant_tick(&mut w, &t, n, m).map_err(|e| e.to_string())
    });
    // Closed even after an error, so what was written stays readable.
    let closed = w.finish().map_err(|e| e.to_string());
    result.and(closed)
}

fn plant_tick(
    w: &mut McapWriter,
    t: &executor::plant::PlantTick,
    n: usize,
    m: usize,
) -> Result<(), RecordError> {
    use protocol::samples::{FLAG_HELD_TORQUE, FLAG_SAFE_STATE, MAX_CANDIDATES};
    use record::mcap::{AppliedRecord, LatencyRecord};
    let measured = |ns: u64| (ns > 0).then_some(ns);
    w.state(t.tick, &t.x[..n])?;
    w.applied(&AppliedRecord {
        tick: t.tick,
        torque: t.torque,
        controller: t.controller.map(|c| c as usize),
        held: t.flags & FLAG_HELD_TORQUE != 0,
        safe_state: t.flags & FLAG_SAFE_STATE != 0,
    })?;
    // No torque sample this tick: every candidate unknown (null).
    let nan = [f64::NAN; MAX_CANDIDATES];
    let u = if t.n_candidates as usize >= m {
        &t.candidates[..m]
    } else {
        &nan[..m]
    };
    w.candidates(t.tick, u)?;
    w.latency(&LatencyRecord {
        tick: t.tick,
        round_trip_ns: measured(t.round_trip_ns),
        state_to_command_ns: measured(t.state_to_command_ns),
        bank_compute_ns: measured(t.bank_compute_ns),
        torque_hop_ns: measured(t.torque_hop_ns),
    })
}

/// The supervisor process's part: `supervisor.mcap`, written by its trajectory writer thread
/// from the rows the loop hands it. A row the loop dropped (the writer fell behind) takes its
/// events with it; the reported ones come back at [`finish`](Self::finish) from the loop's
/// own log, in a part of their own so that every part stays in log-time order for [`merge`].
///
/// [`merge`]: record::mcap::merge
pub struct SupervisorPart {
    writer: McapWriter,
    track: SupervisorTrack,
    /// The reported events written from rows (`executor::supervise::reported`), in order.
    written: Vec<(u64, std::mem::Discriminant<Event>)>,
    dir: PathBuf,
}

impl SupervisorPart {
    pub fn create<const N: usize, M: PlantFile<N>>(
        path: &Path,
        scenario: &Scenario<N, M>,
    ) -> Result<SupervisorPart, String> {
        let writer = McapWriter::create_part(path, &layout(scenario)?, &SUPERVISOR_TOPICS)
            .map_err(|e| e.to_string())?;
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        // An earlier run's, in a directory used again: never this run's events.
        let _ = std::fs::remove_file(dir.join(SUPERVISOR_EVENTS_PART));
        Ok(SupervisorPart {
            writer,
            track: SupervisorTrack::default(),
            written: Vec::new(),
            dir,
        })
    }

    pub fn row<const N: usize>(&mut self, r: &executor::supervise::Row<N>) -> Result<(), String> {
        let t = &r.node;
        write_supervisor_tick(&mut self.writer, &mut self.track, t)
            .and_then(|()| {
                if t.judged {
                    self.writer.supervisor_latency(t.tick, r.compute_ns)
                } else {
                    Ok(())
                }
            })
            .map_err(|e| e.to_string())?;
        self.written.extend(
            t.events[..t.n_events]
                .iter()
                .filter(|e| executor::supervise::reported(e))
                .map(|e| (t.tick, std::mem::discriminant(e))),
        );
        Ok(())
    }

    /// Closes the part; with the loop's log, writes the reported events no row brought
    /// ([`SUPERVISOR_EVENTS_PART`]) and returns how many.
    pub fn finish(self, log: Option<&executor::supervise::EventLog>) -> Result<usize, String> {
        let layout = self.writer.layout().clone();
        self.writer.finish().map_err(|e| e.to_string())?;
        let missing = log.map_or_else(Vec::new, |l| missing_events(&l.events, &self.written));
        if missing.is_empty() {
            return Ok(0);
        }
        // Under a temporary name until whole: an unfinished part would stop the merge.
        let tmp = self.dir.join(format!("{SUPERVISOR_EVENTS_PART}.part"));
        let written = McapWriter::create_part(&tmp, &layout, &[Topic::Events]).and_then(|mut w| {
            for (tick, e) in &missing {
                write_event(&mut w, *tick, e)?;
            }
            w.finish()
        });
        let done = written.map_err(|e| e.to_string()).and_then(|()| {
            std::fs::rename(&tmp, self.dir.join(SUPERVISOR_EVENTS_PART))
                .map_err(|e| format!("{}: {e}", tmp.display()))
        });
        if done.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        done.map(|()| missing.len())
    }
}

/// The events of `all` (the loop's log, in order) that `written` (a subsequence of it: the
/// rows' reported events) lacks. Greedy in order, so repeated kinds on one tick count right.
fn missing_events(
    all: &[(u64, Event)],
    written: &[(u64, std::mem::Discriminant<Event>)],
) -> Vec<(u64, Event)> {
    let mut next = written.iter().peekable();
    all.iter()
        .filter(|(tick, e)| {
            if next.peek() == Some(&&(*tick, std::mem::discriminant(e))) {
                next.next();
                false
            } else {
                true
            }
        })
        .copied()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use executor::supervise::{EventLog, Row};
    use supervisor::algorithm::{Why, MAX_EVENTS};
    use supervisor::bank::MAX_CONTROLLERS;

    fn row(tick: u64, events: &[Event]) -> Row {
        let mut node = SupervisorTick {
            tick,
            seen: [0.0; 4],
            active: 4,
            v: [0.5; MAX_CONTROLLERS],
            threshold: 1.0,
            torque: 0.0,
            events: [Event::Detected {
                controller: 0,
                v: 0.0,
                threshold: 0.0,
            }; MAX_EVENTS],
            n_events: events.len(),
            window_ticks: 0,
            judged: true,
        };
        node.events[..events.len()].copy_from_slice(events);
        Row {
            x: [0.0; 4],
            node,
            compute_ns: 100,
        }
    }

    /// A row the loop dropped loses none of the events the summary reports: the part writes
    /// the ones no row brought from the loop's log, and `run.mcap` has each once, in order.
    #[test]
    fn events_of_dropped_rows_come_back_from_the_loops_log() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let sc: Scenario =
            Scenario::load(&root.join("config/scenarios/paper-case1.toml")).expect("scenario");
        let dir = std::env::temp_dir().join(format!("hil-events-part-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let detected = Event::Detected {
            controller: 4,
            v: 2.0,
            threshold: 1.0,
        };
        let switched = |to| Event::Switched {
            to,
            why: Why::Detected,
            step: 0,
            dwell_ticks: Some(10),
        };
        let rows = [
            row(1, &[]),
            row(2, &[detected, switched(1)]),
            row(3, &[]),
            row(4, &[switched(2)]),
            row(5, &[switched(3)]),
        ];
        let mut log = EventLog::with_capacity(16);
        for r in &rows {
            log.record(&r.node);
        }
        let mut part = SupervisorPart::create(&dir.join(SUPERVISOR_PART), &sc).unwrap();
        // Rows 2 and 5 were dropped.
        for r in [&rows[0], &rows[2], &rows[3]] {
            part.row(r).unwrap();
        }
        assert_eq!(part.finish(Some(&log)).unwrap(), 3);
        let restored = record::mcap::read(&dir.join(SUPERVISOR_EVENTS_PART)).unwrap();
        let kinds: Vec<(u64, String)> = restored.channels["/events"]
            .messages
            .iter()
            .map(|m| {
                (
                    m.value["tick"].as_u64().unwrap(),
                    m.value["kind"].as_str().unwrap().to_string(),
                )
            })
            .collect();
        assert_eq!(kinds.len(), 3, "{kinds:?}");
        assert_eq!(
            kinds.iter().map(|k| k.0).collect::<Vec<_>>(),
            [2, 2, 5],
            "{kinds:?}"
        );
        assert_ne!(kinds[0].1, kinds[1].1, "a detection and a switch");

        finish_run(&dir, &sc, &LateLog::default()).unwrap();
        let run = record::mcap::read(&dir.join(RUN_FILE)).unwrap();
        let ticks: Vec<u64> = run.channels["/events"]
            .messages
            .iter()
            .map(|m| m.value["tick"].as_u64().unwrap())
            .collect();
        assert_eq!(ticks, [2, 2, 4, 5], "every reported event once, in order");
        assert!(
            !dir.join(SUPERVISOR_EVENTS_PART).exists(),
            "merged and removed"
        );

        // Nothing dropped: no extra part, and an earlier run's is not left to be merged.
        std::fs::write(dir.join(SUPERVISOR_EVENTS_PART), b"an earlier run's").unwrap();
        let mut part = SupervisorPart::create(&dir.join(SUPERVISOR_PART), &sc).unwrap();
        for r in &rows {
            part.row(r).unwrap();
        }
        assert_eq!(part.finish(Some(&log)).unwrap(), 0);
        assert!(!dir.join(SUPERVISOR_EVENTS_PART).exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
