//! run.mcap read back with the mcap reader (`record::mcap::read` is the `mcap` crate's
//! `MessageStream` over the file): channels with their schemas, one message per tick and
//! channel, values equal to trajectory.csv's, events equal to the summary's; a lockstep
//! `hil run` records what `hil sim` records message for message plus the latencies; a
//! realtime run accounts for every tick (recorded, dropped, late). The Foxglove layout shipped
//! in docs/foxglove plots fields the recording has.

mod common;

use std::path::Path;

use common::{hil, ok, stdout, TempDir};
use record::mcap::{read, Recording};
use record::trajectory::Trajectory;
use record::Summary;
use serde_json::Value;

const PAPER: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../config/scenarios/paper-case1.toml"
);
const LAYOUT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../docs/foxglove/hil-layout.json"
);
const SIM_TOPICS: [&str; 6] = [
    "/state",
    "/torque/applied",
    "/torque/candidates",
    "/lyapunov",
    "/supervisor",
    "/events",
];
const STATES: [&str; 4] = ["theta_m", "omega_m", "theta_l", "omega_l"];

/// The run left nothing in /dev/shm.
fn assert_no_run_files(id: &str) {
    let id: runtime::ports::RunId = id.parse().expect("run id");
    let left = runtime::ports::Ports::run_files(&id);
    assert!(left.is_empty(), "files of run {id} left behind: {left:#?}");
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&common::read(p)).expect("JSON")
}

/// A JSON number, or NaN for `null` (how the recording writes a non-finite value).
fn num(v: &Value) -> f64 {
    match v {
        Value::Null => f64::NAN,
        v => v.as_f64().unwrap_or_else(|| panic!("not a number: {v}")),
    }
}

/// Equal as recorded: the same float, or both non-finite (CSV `NaN`/`inf`, JSON `null`).
fn same(csv: f64, rec: f64) -> bool {
    csv == rec || (!csv.is_finite() && rec.is_nan())
}

/// The checks every run.mcap passes: each channel of `topics` present with its JSON schema;
/// every per-tick channel with one message per tick of `ticks`, in order, stamped t_k.
fn check_channels(rec: &Recording, topics: &[&str], per_tick: &[&str], ticks: &[u64]) {
    let names: Vec<&str> = rec.channels.keys().map(String::as_str).collect();
    let mut want: Vec<&str> = topics.to_vec();
    want.sort_unstable();
    assert_eq!(names, want, "channels");
    for (topic, c) in &rec.channels {
        let (name, encoding, schema) = c.schema.as_ref().expect("a schema on every channel");
        assert_eq!(encoding, "jsonschema", "{topic}");
        assert_eq!(c.message_encoding, "json", "{topic}");
        assert_eq!(schema["type"], "object", "{topic}: {schema}");
        assert!(!name.is_empty());
        for m in &c.messages {
            for key in m.value.as_object().expect("an object").keys() {
                assert!(
                    schema["properties"].get(key).is_some(),
                    "{topic}: field {key} not in the schema"
                );
            }
        }
    }
    for topic in per_tick {
        let msgs = &rec.channels[*topic].messages;
        assert_eq!(msgs.len(), ticks.len(), "{topic}: one message per tick");
        for (m, &k) in msgs.iter().zip(ticks) {
            assert_eq!(m.value["tick"], k, "{topic}");
            assert_eq!(m.log_time, k * 1_000_000, "{topic}: log time t_k at 1 kHz");
        }
    }
}

/// Every value of trajectory.csv's rows equals the recording's at that tick.
fn check_against_trajectory(rec: &Recording, csv: &Trajectory) {
    let at = |topic: &str, k: u64| &rec.channels[topic].messages[k as usize].value;
    let names = ["u1", "u2", "u3", "u4", "u5"];
    assert!(csv.t.len() > 100, "{} rows", csv.t.len());
    for (r, &t) in csv.t.iter().enumerate() {
        let k = (t * 1000.0).round() as u64;
        let state = at("/state", k);
        assert_eq!(state["t"].as_f64(), Some(t), "time of tick {k}");
        for (i, s) in STATES.iter().enumerate() {
            assert_eq!(num(&state[s]), csv.x[r][i], "{s} at tick {k}");
        }
        let sup = at("/supervisor", k);
        assert_eq!(sup["active"], csv.active[r], "active at tick {k}");
        let active = csv.active[r] as usize - 1;
        assert_eq!(sup["controller"], names[active]);
        let lyap = at("/lyapunov", k);
        for (i, n) in names.iter().enumerate() {
            assert!(
                same(csv.v[i][r], num(&lyap[format!("V_{n}")])),
                "V_{n} at {k}"
            );
        }
        assert!(same(csv.v[active][r], num(&lyap["V_active"])));
        assert!(
            same(csv.threshold[r], num(&lyap["threshold"])),
            "threshold at {k}"
        );
        // trajectory.csv's torque is the active controller's u; the bank's candidate is the
        // same number, and (no actuator limit in this scenario) the applied torque too.
        let cand = at("/torque/candidates", k);
        assert_eq!(num(&cand[names[active]]), csv.torque[r], "u_active at {k}");
        assert_eq!(num(&at("/torque/applied", k)["u"]), csv.torque[r]);
    }
}

/// `/events` against summary.json: the detections and the switch records (switches, prunes,
/// acceptances), tick by tick, in order.
fn check_events(rec: &Recording, s: &Summary) {
    let events = &rec.channels["/events"].messages;
    let of = |kind: &str| -> Vec<&Value> {
        events
            .iter()
            .map(|m| &m.value)
            .filter(|v| v["kind"] == kind)
            .collect()
    };
    let detected: Vec<u64> = of("detected")
        .iter()
        .map(|v| v["tick"].as_u64().unwrap())
        .collect();
    assert_eq!(detected, s.detection_ticks, "detections");
    assert!(!detected.is_empty(), "the scenario detects its fault");
    let switches: Vec<(u64, String, String)> = events
        .iter()
        .map(|m| &m.value)
        .filter(|v| matches!(v["kind"].as_str(), Some("switched" | "pruned" | "accepted")))
        .map(|v| {
            let c = v["controller"].as_u64().unwrap() as usize;
            let why = match v["kind"].as_str().unwrap() {
                "switched" => v["reason"].as_str().unwrap().to_string(),
                k => k.to_string(),
            };
            (v["tick"].as_u64().unwrap(), format!("u{c}"), why)
        })
        .collect();
    let want: Vec<(u64, String, String)> = s
        .switches
        .iter()
        .map(|w| (w.tick, w.controller.clone(), w.why.clone()))
        .collect();
    assert_eq!(switches, want, "switch records");
    for m in events {
        let v = &m.value;
        // foxglove.Log's timestamp is the log time.
        let ns = v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
            + v["timestamp"]["nsec"].as_u64().unwrap();
        assert_eq!(ns, m.log_time);
        assert!(!v["message"].as_str().unwrap().is_empty());
    }
}

/// Every plot path of the shipped Foxglove layout names a channel and a field of `rec`.
fn check_layout(rec: &Recording) {
    let layout = json(Path::new(LAYOUT));
    let mut paths = Vec::new();
    for panel in layout["configById"].as_object().unwrap().values() {
        for p in panel["paths"].as_array().into_iter().flatten() {
            paths.push(p["value"].as_str().unwrap().to_string());
        }
        if let Some(t) = panel["topicToRender"].as_str() {
            assert!(rec.channels.contains_key(t), "layout's log topic {t}");
        }
    }
    assert!(paths.len() >= 15, "{paths:?}");
    for p in paths {
        let (topic, field) = p.rsplit_once('.').unwrap();
        let c = rec
            .channels
            .get(topic)
            .unwrap_or_else(|| panic!("layout path {p}: no channel {topic}"));
        let schema = &c.schema.as_ref().unwrap().2;
        assert!(
            schema["properties"].get(field).is_some(),
            "layout path {p}: no field {field}"
        );
    }
}

#[test]
fn sim_records_every_tick_as_the_trajectory_and_the_summary_say() {
    let tmp = TempDir::new("mcap-sim");
    let dir = tmp.join("sim");
    let out = ok(&hil(["sim", PAPER, "--out", path(&dir)]));
    assert!(out.contains("run.mcap"), "{out}");
    let s = Summary::read(&dir.join("summary.json")).unwrap();
    let rec = read(&dir.join("run.mcap")).unwrap();
    let ticks: Vec<u64> = (0..s.ticks).collect();
    check_channels(&rec, &SIM_TOPICS, &SIM_TOPICS[..5], &ticks);
    check_against_trajectory(
        &rec,
        &Trajectory::read(&dir.join("trajectory.csv")).unwrap(),
    );
    check_events(&rec, &s);
    // The algorithm's state follows the events: an episode opens at the detection.
    let sup = &rec.channels["/supervisor"].messages;
    let k = s.detection_ticks[0] as usize;
    assert_eq!(
        (
            sup[k - 1].value["episode"].as_u64(),
            sup[k].value["episode"].as_u64()
        ),
        (Some(0), Some(1))
    );

    // --no-mcap: no recording, the rest unchanged.
    let bare = tmp.join("bare");
    ok(&hil(["sim", PAPER, "--out", path(&bare), "--no-mcap"]));
    assert!(!bare.join("run.mcap").exists());
    assert_eq!(
        common::read(&bare.join("trajectory.csv")),
        common::read(&dir.join("trajectory.csv"))
    );
}

#[test]
fn two_mass_sim_records_the_models_three_states() {
    let tmp = TempDir::new("mcap-2m");
    let dir = tmp.join("sim");
    let scenario = common::config("scenarios/two-mass-shaft-stiffness.toml");
    ok(&hil(["sim", path(&scenario), "--out", path(&dir)]));
    let s = Summary::read(&dir.join("summary.json")).unwrap();
    let rec = read(&dir.join("run.mcap")).unwrap();
    let ticks: Vec<u64> = (0..s.ticks).collect();
    check_channels(&rec, &SIM_TOPICS, &SIM_TOPICS[..5], &ticks);
    // /state: t, tick and the two-mass model's own state names, nothing of the joint's.
    let state = &rec.channels["/state"];
    let schema = &state.schema.as_ref().unwrap().2;
    let mut fields: Vec<&str> = schema["properties"]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .filter(|k| !matches!(*k, "t" | "tick"))
        .collect();
    fields.sort_unstable();
    assert_eq!(fields, ["omega_l", "omega_m", "phi"]);
    // Each message carries the three states as trajectory.csv has them.
    let csv = Trajectory::read(&dir.join("trajectory.csv")).unwrap();
    assert_eq!(csv.layout.states, ["phi", "omega_m", "omega_l"]);
    for (r, &t) in csv.t.iter().enumerate() {
        let k = (t * 1000.0).round() as usize;
        let m = &state.messages[k].value;
        assert_eq!(m.as_object().unwrap().len(), 5, "t, tick and 3 states: {m}");
        for (i, name) in csv.layout.states.iter().enumerate() {
            assert_eq!(num(&m[name.as_str()]), csv.x[r][i], "{name} at tick {k}");
        }
    }
    // The two-mass bank's four controllers on /lyapunov.
    let lyap = &rec.channels["/lyapunov"].schema.as_ref().unwrap().2["properties"];
    for n in ["u1", "u2", "u3", "u4"] {
        assert!(lyap.get(format!("V_{n}")).is_some(), "V_{n}: {lyap}");
    }
    assert!(lyap.get("V_u5").is_none(), "{lyap}");
}

#[test]
fn lockstep_run_records_what_sim_records_plus_latencies() {
    let tmp = TempDir::new("mcap-ls");
    let (d_run, d_sim) = (tmp.join("run"), tmp.join("sim"));
    let id = format!("t-mcap-ls-{}", std::process::id());
    ok(&hil([
        "run",
        PAPER,
        "--mode",
        "lockstep",
        "--out",
        path(&d_run),
        "--run-id",
        &id,
    ]));
    ok(&hil(["sim", PAPER, "--out", path(&d_sim)]));
    let run = read(&d_run.join("run.mcap")).unwrap();
    let sim = read(&d_sim.join("run.mcap")).unwrap();
    let s = Summary::read(&d_run.join("summary.json")).unwrap();
    let ticks: Vec<u64> = (0..s.ticks).collect();
    let mut topics = SIM_TOPICS.to_vec();
    topics.extend(["/latency", "/latency/supervisor"]);
    let mut per_tick = SIM_TOPICS[..5].to_vec();
    per_tick.extend(["/latency", "/latency/supervisor"]);
    check_channels(&run, &topics, &per_tick, &ticks);
    // Deterministic: the simulator's channels, message for message (log time and JSON).
    for t in SIM_TOPICS {
        let (a, b) = (&run.channels[t], &sim.channels[t]);
        assert_eq!(a.schema, b.schema, "{t}: schema");
        assert_eq!(a.messages.len(), b.messages.len(), "{t}");
        for (x, y) in a.messages.iter().zip(&b.messages) {
            assert_eq!((x.log_time, &x.value), (y.log_time, &y.value), "{t}");
        }
    }
    check_events(&run, &s);
    check_layout(&run);
    // Latencies: measured on every tick but the handshake (tick 0).
    let lat = &run.channels["/latency"].messages;
    assert_eq!(lat[0].value["round_trip_us"], Value::Null);
    for m in &lat[1..] {
        for f in [
            "round_trip_us",
            "state_to_command_us",
            "bank_compute_us",
            "torque_hop_us",
        ] {
            assert!(num(&m.value[f]) >= 0.0, "{f}: {}", m.value);
        }
    }
    // The parts were merged and removed; nothing dropped.
    for part in [
        "plant.mcap",
        "supervisor.mcap",
        "supervisor-events.mcap",
        "late.mcap",
    ] {
        assert!(!d_run.join(part).exists(), "{part} left behind");
    }
    let plant = json(&d_run.join("plant-emulator.json"));
    assert_eq!(plant["counters"]["ticks_recorded"], s.ticks);
    assert_eq!(plant["counters"]["ticks_dropped"], 0);
    // `hil mcap-info`: the summary section as `mcap info` prints it.
    let info = stdout(&hil(["mcap-info", path(&d_run.join("run.mcap"))]));
    for t in &topics {
        let line = info
            .lines()
            .find(|l| l.split_whitespace().nth(1) == Some(t))
            .unwrap_or_else(|| panic!("{t} not in:\n{info}"));
        let count = run.channels[*t].messages.len().to_string();
        assert!(line.contains(&format!("{count} msgs")), "{line}");
        assert!(line.contains("json; jsonschema schema"), "{line}");
    }
    assert!(info.contains("zstd"), "{info}");
    assert_no_run_files(&id);
}

#[test]
fn realtime_run_accounts_for_every_tick_in_the_recording() {
    let tmp = TempDir::new("mcap-rt");
    let dir = tmp.join("rt");
    let id = format!("t-mcap-rt-{}", std::process::id());
    let o = hil([
        "run",
        PAPER,
        "--duration",
        "2",
        "--out",
        path(&dir),
        "--run-id",
        &id,
        "--allow-fail",
        "--no-shadow",
    ]);
    ok(&o);
    let rec = read(&dir.join("run.mcap")).unwrap();
    let plant = json(&dir.join("plant-emulator.json"))["counters"].clone();
    let sup = json(&dir.join("supervisor.json"))["counters"].clone();
    let bank = json(&dir.join("controller-bank.json"))["counters"].clone();
    let n = |v: &Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k}: {v}"));
    // The plant's channels: one message per tick it handed over; none lost besides the
    // counted drops.
    let recorded = n(&plant, "ticks_recorded");
    assert_eq!(
        recorded + n(&plant, "ticks_dropped"),
        n(&plant, "states_published")
    );
    for t in [
        "/state",
        "/torque/applied",
        "/torque/candidates",
        "/latency",
    ] {
        assert_eq!(rec.channels[t].messages.len() as u64, recorded, "{t}");
    }
    // The supervisor's: one per tick it stepped (judged or filled), minus its counted drops.
    let stepped = n(&sup, "commands_published") + n(&sup, "ticks_filled");
    for t in ["/lyapunov", "/supervisor"] {
        assert_eq!(
            rec.channels[t].messages.len() as u64 + n(&sup, "rows_dropped"),
            stepped,
            "{t}"
        );
    }
    // Late ticks: one event per late tick and kind, as the processes logged them.
    for (report, kind) in [
        (&plant, "torque_deadline"),
        (&plant, "grid_skipped"),
        (&bank, "command_stale"),
        (&sup, "state_missed"),
    ] {
        let logged: Vec<u64> = report["late"][kind]["ticks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_u64().unwrap())
            .collect();
        let events: Vec<u64> = rec.channels["/events"]
            .messages
            .iter()
            .filter(|m| m.value["kind"] == format!("late_{kind}"))
            .map(|m| m.value["tick"].as_u64().unwrap())
            .collect();
        assert_eq!(events, logged, "late {kind}");
    }
    let times: Vec<u64> = rec.channels["/events"]
        .messages
        .iter()
        .map(|m| m.log_time)
        .collect();
    assert!(
        times.windows(2).all(|w| w[0] <= w[1]),
        "events in log-time order"
    );
}
