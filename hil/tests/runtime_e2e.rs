//! `hil run` end to end: the three processes over iceoryx2 against `hil sim` (lockstep must be
//! byte-identical), the accounting of a realtime run, and bad input refused before anything
//! starts. Accounting only: no latency bound is asserted (this machine has ms outliers).

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

use common::{hil, ok, read, replace_once, stderr, workspace, TempDir};
use runtime::ports::{Ports, RunId};
use serde_json::Value;

const PAPER: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../config/scenarios/paper-case1.toml"
);
const DEMO: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../config/scenarios/demo-case2-switching.toml"
);
const PROCESSES: [&str; 3] = ["plant-emulator", "controller-bank", "supervisor"];

/// A run id unique to this test and this test process.
fn run_id(tag: &str) -> RunId {
    let id = format!("t-{tag}-{}", std::process::id());
    id.parse()
        .unwrap_or_else(|e| panic!("test run id `{id}`: {e}"))
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn json(p: &Path) -> Value {
    let text = read(p);
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{}: not JSON ({e}):\n{text}", p.display()))
}

/// The lead of a process report's polling window (`window:<ns>`), ns.
fn lead(report: &Value) -> Option<u64> {
    report["wait"]
        .as_str()?
        .strip_prefix("window:")?
        .parse()
        .ok()
}

/// The CPUs this test may use (the launcher inherits them), as JSON numbers.
fn allowed_cpus() -> Vec<u64> {
    runtime::rt::current_affinity()
        .into_iter()
        .map(|c| c as u64)
        .collect()
}

fn counter(report: &Value, key: &str) -> u64 {
    report["counters"][key]
        .as_u64()
        .unwrap_or_else(|| panic!("counter `{key}` missing in {}", report["counters"]))
}

/// The three process reports, each checked for `ok = true` and a non-empty `.hlog` beside it.
fn reports(dir: &Path) -> [Value; 3] {
    PROCESSES.map(|p| {
        let r = json(&dir.join(format!("{p}.json")));
        assert_eq!(r["ok"], Value::Bool(true), "{p} not ok: {r}");
        assert_eq!(r["process"], p, "{r}");
        let hlog = dir.join(format!("{p}.hlog"));
        let len = std::fs::metadata(&hlog)
            .unwrap_or_else(|e| panic!("{}: {e}", hlog.display()))
            .len();
        assert!(len > 0, "{} is empty", hlog.display());
        r
    })
}

fn assert_no_run_files(id: &RunId) {
    let left = Ports::run_files(id);
    assert!(left.is_empty(), "files of run {id} left behind: {left:#?}");
}

/// A JSON value with numbers parsed by `str::parse::<f64>` (correctly rounded) and strings kept
/// as written: serde_json without `float_roundtrip` may read a float one ULP off, which would
/// hide exactly the difference this comparison is for.
#[derive(Debug, PartialEq)]
enum Exact {
    Null,
    Bool(bool),
    Num(u64),
    Str(String),
    Arr(Vec<Exact>),
    Obj(BTreeMap<String, Exact>),
}

fn exact(text: &str) -> Exact {
    fn ws(b: &[u8], i: &mut usize) {
        while *i < b.len() && b[*i].is_ascii_whitespace() {
            *i += 1;
        }
    }
    fn string(b: &[u8], i: &mut usize) -> String {
        assert_eq!(b[*i], b'"');
        let start = *i + 1;
        *i += 1;
        while b[*i] != b'"' {
            *i += if b[*i] == b'\\' { 2 } else { 1 };
        }
        *i += 1;
        String::from_utf8(b[start..*i - 1].to_vec()).expect("utf-8")
    }
    fn value(b: &[u8], i: &mut usize) -> Exact {
        ws(b, i);
        match b[*i] {
            b'{' => {
                *i += 1;
                let mut m = BTreeMap::new();
                loop {
                    ws(b, i);
                    if b[*i] == b'}' {
                        *i += 1;
                        return Exact::Obj(m);
                    }
                    if b[*i] == b',' {
                        *i += 1;
                        ws(b, i);
                    }
                    let k = string(b, i);
                    ws(b, i);
                    assert_eq!(b[*i], b':');
                    *i += 1;
                    let v = value(b, i);
                    assert!(m.insert(k.clone(), v).is_none(), "duplicate key `{k}`");
                }
            }
            b'[' => {
                *i += 1;
                let mut a = Vec::new();
                loop {
                    ws(b, i);
                    match b[*i] {
                        b']' => {
                            *i += 1;
                            return Exact::Arr(a);
                        }
                        b',' => *i += 1,
                        _ => a.push(value(b, i)),
                    }
                }
            }
            b'"' => Exact::Str(string(b, i)),
            b't' | b'f' | b'n' => {
                let word = b[*i..]
                    .iter()
                    .take_while(|c| c.is_ascii_alphabetic())
                    .count();
                let w = &b[*i..*i + word];
                *i += word;
                match w {
                    b"true" => Exact::Bool(true),
                    b"false" => Exact::Bool(false),
                    b"null" => Exact::Null,
                    _ => panic!("bad JSON word {:?}", String::from_utf8_lossy(w)),
                }
            }
            _ => {
                let n = b[*i..]
                    .iter()
                    .take_while(|c| c.is_ascii_digit() || b"+-.eE".contains(c))
                    .count();
                let s = std::str::from_utf8(&b[*i..*i + n]).expect("ascii");
                *i += n;
                let x: f64 = s.parse().unwrap_or_else(|e| panic!("number `{s}`: {e}"));
                Exact::Num(x.to_bits())
            }
        }
    }
    let b = text.as_bytes();
    let mut i = 0;
    let v = value(b, &mut i);
    ws(b, &mut i);
    assert_eq!(i, b.len(), "trailing text after the JSON value");
    v
}

/// `hil run --mode lockstep` against `hil sim` on the same scenario: the trajectory byte for
/// byte, the summary on every key `hil sim` writes, every sample accounted for.
fn lockstep_equals_sim(tag: &str, run_scenario: &str, extra: &[&str], sim_scenario: &Path) {
    let tmp = TempDir::new(tag);
    let (d_run, d_sim) = (tmp.join("run"), tmp.join("sim"));
    let id = run_id(tag);
    let mut args = vec![
        "run",
        run_scenario,
        "--mode",
        "lockstep",
        "--out",
        path(&d_run),
        "--run-id",
        id.as_str(),
    ];
    args.extend_from_slice(extra);
    ok(&hil(args));
    ok(&hil(["sim", path(sim_scenario), "--out", path(&d_sim)]));

    let (t_run, t_sim) = (
        read(&d_run.join("trajectory.csv")),
        read(&d_sim.join("trajectory.csv")),
    );
    if t_run != t_sim {
        let (i, (a, b)) = t_run
            .lines()
            .zip(t_sim.lines())
            .enumerate()
            .find(|(_, (a, b))| a != b)
            .unwrap_or((0, ("(length differs)", "")));
        panic!(
            "trajectory.csv differs ({} vs {} lines), first at line {}:\nrun: {a}\nsim: {b}",
            t_run.lines().count(),
            t_sim.lines().count(),
            i + 1
        );
    }

    let sim_text = read(&d_sim.join("summary.json"));
    let run_text = read(&d_run.join("summary.json"));
    let (Exact::Obj(sim), Exact::Obj(mut run)) = (exact(&sim_text), exact(&run_text)) else {
        panic!("summary.json is not an object");
    };
    assert!(
        run.remove("runtime").is_some(),
        "no `runtime` key in the run's summary"
    );
    for (k, v) in &sim {
        assert_eq!(run.get(k), Some(v), "summary key `{k}` differs");
    }
    assert_eq!(
        run.keys().collect::<Vec<_>>(),
        sim.keys().collect::<Vec<_>>(),
        "the run's summary has other keys than hil sim's (besides `runtime`)"
    );

    let ticks = json(&d_sim.join("summary.json"))["ticks"]
        .as_u64()
        .expect("ticks");
    assert_eq!(t_sim.lines().count() as u64, ticks + 1, "rows + header");
    let [plant, bank, sup] = reports(&d_run);
    for (r, key, want) in [
        (&plant, "states_published", ticks),
        (&plant, "torques_applied", ticks),
        (&plant, "deadline_misses", 0),
        (&plant, "torques_stale", 0),
        (&plant, "torques_rejected", 0),
        (&plant, "clock_skipped", 0),
        (&bank, "torques_published", ticks),
        (&bank, "commands_received", ticks),
        (&bank, "commands_late", 0),
        (&bank, "states_skipped", 0),
        (&sup, "commands_published", ticks),
        (&sup, "rows_dropped", 0),
        (&sup, "ticks_filled", 0),
    ] {
        assert_eq!(counter(r, key), want, "{}.{key}", r["process"]);
    }
    assert_eq!(plant["counters"]["stopped_at"], Value::Null);
    assert_eq!(bank["counters"]["saw_last"], Value::Bool(true));
    assert_eq!(sup["counters"]["saw_last"], Value::Bool(true));
    let summary = json(&d_run.join("summary.json"));
    assert_eq!(summary["runtime"]["verdict"]["verdict"], "n/a (lockstep)");
    // Lockstep's latencies are not judged: no budget reason under "n/a".
    assert_eq!(
        summary["runtime"]["verdict"]["reasons"],
        Value::Array(vec![]),
        "{}",
        summary["runtime"]["verdict"]
    );
    assert_eq!(summary["runtime"]["run_id"], id.as_str());
    assert_no_run_files(&id);
}

#[test]
fn lockstep_paper_case1_equals_sim() {
    lockstep_equals_sim("ls-paper", PAPER, &[], Path::new(PAPER));
}

/// One tick contract: every shipped scenario (the observer variant included) gives the same
/// bytes through the three processes as through the in-process executor. Scenarios on a
/// drive over UDP are covered by tests/drive_udp.rs (they need the drive emulator's port).
#[test]
fn lockstep_equals_sim_for_every_shipped_scenario() {
    let dir = workspace().join("config/scenarios");
    let mut names: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("config/scenarios")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    names.sort();
    let (mut checked, mut two_mass) = (0, 0);
    for p in &names {
        let text = read(p);
        // The drive-link scenarios need their link (a veth pair, namespaces): their own
        // lockstep-equals-sim tests are in drive_udp.rs and drive_ethercat.rs.
        if text.contains("backend = \"udp\"") || text.contains("backend = \"ethercat\"") {
            continue;
        }
        let stem = p.file_stem().unwrap().to_string_lossy().to_string();
        lockstep_equals_sim(&format!("ls-all-{stem}"), path(p), &[], p);
        checked += 1;
        two_mass += usize::from(text.contains("two-mass/plant.toml"));
    }
    assert!(checked >= 6, "only {checked} scenarios checked");
    // The second plant (N = 3) is in the loop: its processes equal its simulation too.
    assert!(two_mass >= 2, "only {two_mass} two-mass scenarios checked");
}

#[test]
fn lockstep_demo_switching_equals_sim() {
    // 3 s covers detection, switching, pruning and acceptance; `hil sim` has no --duration,
    // so it gets a copy of the scenario with the duration changed (and absolute file paths).
    let tmp = TempDir::new("ls-demo-scenario");
    let cfg = workspace().join("config");
    let text = read(Path::new(DEMO));
    let text = replace_once(&text, "duration_s = 10.0", "duration_s = 3.0");
    let text = replace_once(
        &text,
        "plant = \"../plant.toml\"",
        &format!("plant = {:?}", path(&cfg.join("plant.toml"))),
    );
    let text = replace_once(
        &text,
        "bank = \"../bank.toml\"",
        &format!("bank = {:?}", path(&cfg.join("bank.toml"))),
    );
    let copy = tmp.join("demo-3s.toml");
    std::fs::write(&copy, text).expect("write the scenario copy");

    lockstep_equals_sim("ls-demo", DEMO, &["--duration", "3"], &copy);

    // The scenario did exercise the whole switching path within 3 s.
    let out = TempDir::new("ls-demo-check");
    ok(&hil(["sim", path(&copy), "--out", path(out.path())]));
    let s = json(&out.join("summary.json"));
    let whys: Vec<&str> = s["switches"]
        .as_array()
        .expect("switches")
        .iter()
        .filter_map(|w| w["why"].as_str())
        .collect();
    // Issue 12: with the regional bank and the fault-episode rule the demo prunes nothing
    // (Algorithm 2 equals Algorithm 1 on it; pruning is tested in supervisor/tests); it ends
    // on the last candidate, applied with no dwell limit.
    for why in ["detected", "dwell-expired", "accepted", "last-candidate"] {
        assert!(whys.contains(&why), "no `{why}` switch in 3 s: {whys:?}");
    }
}

#[test]
fn realtime_accounting_at_1khz() {
    let tmp = TempDir::new("rt-acct");
    let dir = tmp.join("run");
    let id = run_id("rt-acct");
    let out = hil([
        "run",
        PAPER,
        "--duration",
        "3",
        "--out",
        path(&dir),
        "--run-id",
        id.as_str(),
        "--allow-fail",
    ]);
    ok(&out);
    let ticks = 3000u64;
    let [plant, bank, sup] = reports(&dir);
    let c = |r: &Value, k: &str| counter(r, k);

    // Plant: every grid point either published or skipped by the clock; every published state
    // got its torque or a counted miss; nothing non-finite.
    let published = c(&plant, "states_published");
    assert_eq!(
        published + c(&plant, "clock_skipped"),
        ticks,
        "plant {}",
        plant["counters"]
    );
    assert_eq!(
        c(&plant, "torques_applied") + c(&plant, "deadline_misses"),
        published,
        "plant {}",
        plant["counters"]
    );
    assert_eq!(c(&plant, "torques_rejected"), 0);
    assert_eq!(plant["counters"]["stopped_at"], Value::Null);

    // Bank: at most one torque per state received (the final sample gets none); each torque was
    // served with this tick's command or a counted late one.
    assert!(
        c(&bank, "torques_published") <= c(&bank, "states_received"),
        "bank {}",
        bank["counters"]
    );
    assert!(c(&bank, "states_received") <= published + 1);
    assert_eq!(
        c(&bank, "commands_received") + c(&bank, "commands_late") + c(&bank, "commands_rejected"),
        c(&bank, "torques_published"),
        "bank {}",
        bank["counters"]
    );
    assert_eq!(c(&bank, "commands_rejected"), 0);
    assert_eq!(bank["counters"]["saw_last"], Value::Bool(true));

    // Supervisor: one row per tick it covered, stepped on a sample or filled; rows contiguous.
    let traj = read(&dir.join("trajectory.csv"));
    let rows: Vec<&str> = traj.lines().skip(1).collect();
    assert_eq!(
        c(&sup, "commands_published") + c(&sup, "ticks_filled"),
        rows.len() as u64,
        "supervisor {}",
        sup["counters"]
    );
    assert!(rows.len() as u64 <= ticks && !rows.is_empty());
    for (i, row) in rows.iter().enumerate() {
        let t: f64 = row
            .split(',')
            .next()
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("row {i}: {row}"));
        assert!(
            (t - i as f64 / 1000.0).abs() < 1e-9,
            "row {i} has time {t}: rows are not one per tick"
        );
    }
    assert!(c(&sup, "commands_published") <= c(&sup, "states_received"));
    assert_eq!(c(&sup, "states_rejected"), 0);
    assert_eq!(sup["counters"]["saw_last"], Value::Bool(true));

    // The verdict: PASS or FAIL (this machine decides), every check present and consistent.
    let summary = json(&dir.join("summary.json"));
    let v = &summary["runtime"]["verdict"];
    let verdict = v["verdict"].as_str().expect("verdict string");
    assert!(["PASS", "FAIL"].contains(&verdict), "verdict {verdict}");
    assert_eq!(v["mode"], "realtime");
    assert_eq!(v["ticks"].as_u64(), Some(ticks));
    assert_eq!(
        v["deadline_misses"].as_u64(),
        Some(c(&plant, "deadline_misses"))
    );
    let checks = v["checks"].as_array().expect("checks");
    let mut names: Vec<&str> = checks.iter().filter_map(|c| c["name"].as_str()).collect();
    names.sort_unstable();
    let mut want = vec![
        "drive_faults",
        "late_ticks",
        "round_trip_p999_us",
        "safe_state_latched",
        "supervisor_p99_us",
    ];
    for optional in ["round_trip_p99_us", "round_trip_max_us"] {
        if !v["limits"][optional].is_null() {
            want.push(optional);
        }
    }
    want.sort_unstable();
    assert_eq!(names, want, "checks: {checks:?}");
    // The safety checks say what the plant's counters say.
    let check = |name: &str| {
        checks
            .iter()
            .find(|c| c["name"] == name)
            .and_then(|c| c["value"].as_f64())
            .unwrap_or_else(|| panic!("check {name}"))
    };
    let latched = !plant["counters"]["safe_state_at"].is_null();
    assert_eq!(check("safe_state_latched"), f64::from(u8::from(latched)));
    assert_eq!(
        v["safety"]["safe_state_at"],
        plant["counters"]["safe_state_at"]
    );
    assert_eq!(
        check("drive_faults"),
        0.0,
        "the in-process drive never faults"
    );
    let all_pass = checks.iter().all(|c| c["pass"] == Value::Bool(true));
    assert_eq!(verdict == "PASS", all_pass, "verdict vs checks: {v}");
    assert_eq!(v["reasons"].as_array().map(Vec::is_empty), Some(all_pass));

    // Every late tick counted by the process that saw it, by kind.
    let late = &v["late_ticks"];
    let kind = |k: &str| late[k].as_u64().unwrap_or_else(|| panic!("late_ticks.{k}"));
    assert_eq!(kind("grid_skipped"), c(&plant, "clock_skipped"), "{late}");
    assert_eq!(
        kind("torque_deadline"),
        c(&plant, "deadline_misses"),
        "{late}"
    );
    assert_eq!(kind("command_stale"), c(&bank, "commands_late"), "{late}");
    assert_eq!(
        kind("state_missed"),
        c(&sup, "ticks_filled") + c(&sup, "states_rejected"),
        "{late}"
    );
    let total = kind("total");
    assert!(total <= ticks);
    assert!(total >= kind("grid_skipped").max(kind("torque_deadline")));
    assert_eq!(
        kind("steal") + kind("throttling") + kind("preempted") + kind("unexplained"),
        total
    );
    // late.csv names every late tick once, with the cause the verdict counted.
    let named = read(&dir.join("late.csv"));
    let mut lines = named.lines();
    assert_eq!(lines.next(), Some("tick,time_s,kinds,cause"));
    let mut by_cause = std::collections::BTreeMap::<String, u64>::new();
    let mut seen = std::collections::BTreeSet::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 4, "{line}");
        assert!(
            seen.insert(f[0].parse::<u64>().unwrap()),
            "tick twice: {line}"
        );
        *by_cause.entry(f[3].to_string()).or_default() += 1;
    }
    assert_eq!(
        seen.len() as u64,
        total,
        "late.csv rows vs late_ticks.total"
    );
    for cause in ["steal", "throttling", "preempted", "unexplained"] {
        assert_eq!(
            by_cause.get(cause).copied().unwrap_or(0),
            kind(cause),
            "{cause}"
        );
    }
    // The stall probe ran beside the loop and stalls.csv lists what it counted.
    let stalls = &summary["runtime"]["host"]["stalls"];
    assert!(stalls["wakeups"].as_u64().unwrap() > 0, "{stalls}");
    let csv = read(&dir.join("stalls.csv"));
    let listed = |kind: &str| csv.lines().filter(|l| l.starts_with(kind)).count() as u64;
    assert_eq!(
        listed("stall,"),
        stalls["stalls"].as_u64().unwrap(),
        "{stalls}"
    );
    assert_eq!(
        listed("delay,"),
        stalls["delays"].as_u64().unwrap(),
        "{stalls}"
    );
    assert_eq!(
        csv.lines().count() as u64 - 1,
        listed("stall,") + listed("delay,")
    );
    // The plant's grid is aligned (every tick 0.75 ms past a multiple of the 1 ms period on
    // CLOCK_MONOTONIC) and the probe woke in its quiet phase, 212.5 us after each half period.
    let t0 = plant["counters"]["grid_t0_ns"].as_u64().unwrap();
    // At 1 kHz the grid sits 0.75 T past multiples of the period (`runtime.grid_phase`).
    assert_eq!(summary["runtime"]["grid_phase"], 0.75);
    assert_eq!(t0 % 1_000_000, 750_000, "grid_t0_ns {t0}");
    assert_eq!(stalls["offset_us"].as_f64(), Some(212.5), "{stalls}");
    assert_eq!(stalls["interval_us"].as_f64(), Some(500.0), "{stalls}");
    // The default placement: plant and bank on the first CPU this test may use, the
    // supervisor on the second (on one CPU, nothing pinned); each loop thread ran there.
    let allowed = allowed_cpus();
    let cpus = |r: &Value| -> Vec<u64> {
        r["cpus"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_u64)
            .collect()
    };
    assert_eq!(summary["runtime"]["placement"], "auto");
    for r in [&plant, &bank, &sup] {
        let process = r["process"].as_str().unwrap();
        assert_eq!(r["wait"], summary["runtime"]["waits"][process], "{process}");
    }
    if let [first, second, ..] = allowed[..] {
        assert_eq!(
            summary["runtime"]["cores"],
            serde_json::json!([first, first, second])
        );
        assert_eq!(cpus(&plant), vec![first]);
        assert_eq!(cpus(&bank), vec![first]);
        assert_eq!(cpus(&sup), vec![second]);
        // On its own CPU the supervisor's window opens 0.6 T before the command deadline
        // (0.15 T): 0.45 T before the tick, where the others keep the timing's.
        let period_ns = (1e9 / plant["rate_hz"].as_f64().unwrap()).round() as u64;
        assert_eq!(lead(&sup), Some(period_ns * 45 / 100), "{}", sup["wait"]);
        assert_eq!(lead(&bank), lead(&plant));
        assert!(lead(&bank) < lead(&sup), "{} {}", bank["wait"], sup["wait"]);
    } else {
        assert_eq!(
            summary["runtime"]["cores"],
            serde_json::json!([null, null, null])
        );
    }
    // Every role metered its loop thread's off-CPU time once per tick it ran (the last tick's
    // span is open when the loop ends, tick 0 is the handshake), and off_cpu.csv lists the
    // ticks it kept, each over its threshold, in tick order per process.
    // The machine is named: the kernel release beside the preemption model.
    let facts = &summary["runtime"]["host"]["facts"];
    assert!(
        facts["kernel"].as_str().is_some_and(|k| !k.is_empty()),
        "{facts}"
    );
    let off = &summary["runtime"]["host"]["off_cpu"];
    let mut kept = std::collections::BTreeMap::<String, u64>::new();
    for (process, report) in [
        ("plant-emulator", &plant),
        ("controller-bank", &bank),
        ("supervisor", &sup),
    ] {
        let log = &report["counters"]["off_cpu"];
        let spans = log["spans"]
            .as_u64()
            .unwrap_or_else(|| panic!("{process}: {log}"));
        assert!(
            spans > 0 && spans < ticks,
            "{process}: {spans} spans of {ticks} ticks"
        );
        assert!(
            spans + 3 + report["counters"]["states_skipped"].as_u64().unwrap_or(0) + kind("total")
                >= ticks,
            "{process}: {spans} spans of {ticks} ticks"
        );
        assert_eq!(off[process]["spans"], spans, "{off}");
        // The policy as the kernel had it, which the attribution trusts over the config.
        assert!(log["fifo"].is_boolean(), "{process}: {log}");
        assert_eq!(off[process]["fifo"], log["fifo"], "{off}");
        let over = log["ticks"].as_array().unwrap().len() as u64 + log["dropped"].as_u64().unwrap();
        assert_eq!(off[process]["ticks_over_threshold"], over, "{off}");
        assert!(log["max_ns"].as_u64().unwrap() <= log["total_ns"].as_u64().unwrap());
        kept.insert(
            process.to_string(),
            log["ticks"].as_array().unwrap().len() as u64,
        );
    }
    let csv = read(&dir.join("off_cpu.csv"));
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("process,tick,time_s,off_cpu_us"));
    let mut listed = std::collections::BTreeMap::<String, u64>::new();
    let mut last = std::collections::BTreeMap::<String, u64>::new();
    let threshold_us = 1e6 / 1000.0 / 10.0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let tick: u64 = f[1].parse().unwrap();
        assert!(
            last.insert(f[0].to_string(), tick).is_none_or(|t| t < tick),
            "{line}"
        );
        assert!(f[3].parse::<f64>().unwrap() >= threshold_us, "{line}");
        *listed.entry(f[0].to_string()).or_default() += 1;
    }
    kept.retain(|_, n| *n > 0);
    assert_eq!(listed, kept, "off_cpu.csv rows vs the reports");
    // Every role logged its loop thread's timed sleeps (the plant's clock, the bank's and
    // the supervisor's windows: at most one a tick) and kept the late ones, each over its
    // threshold, which late_wakes.csv lists in order per process.
    let wakes = &summary["runtime"]["host"]["late_wakes"];
    let mut kept = std::collections::BTreeMap::<String, u64>::new();
    for (process, report) in [
        ("plant-emulator", &plant),
        ("controller-bank", &bank),
        ("supervisor", &sup),
    ] {
        let log = &report["counters"]["late_wakes"];
        let sleeps = log["sleeps"]
            .as_u64()
            .unwrap_or_else(|| panic!("{process}: {log}"));
        assert!(
            sleeps > ticks / 2 && sleeps < ticks,
            "{process}: {sleeps} sleeps in {ticks} ticks"
        );
        assert_eq!(wakes[process]["sleeps"], sleeps, "{wakes}");
        assert_eq!(log["fifo"], report["counters"]["off_cpu"]["fifo"], "{log}");
        let n = log["wakes"].as_array().unwrap().len() as u64;
        assert_eq!(
            wakes[process]["late"],
            n + log["dropped"].as_u64().unwrap(),
            "{wakes}"
        );
        assert_eq!(wakes[process]["threshold_us"], 200.0, "{wakes}");
        assert_eq!(
            wakes[process]["not_only_sleep"], log["not_only_sleep"],
            "{wakes}"
        );
        kept.insert(process.to_string(), n);
    }
    let csv = read(&dir.join("late_wakes.csv"));
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("process,tick,due_s,late_us"));
    let mut listed = std::collections::BTreeMap::<String, u64>::new();
    let mut last = std::collections::BTreeMap::<String, u64>::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let tick: u64 = f[1].parse().unwrap();
        assert!(
            last.insert(f[0].to_string(), tick)
                .is_none_or(|t| t <= tick),
            "{line}"
        );
        let due_s: f64 = f[2].parse().unwrap();
        assert!((0.0..3.5).contains(&due_s), "{line}");
        // Kept from 200 us late, whatever the rate.
        assert!(f[3].parse::<f64>().unwrap() >= 200.0, "{line}");
        *listed.entry(f[0].to_string()).or_default() += 1;
    }
    kept.retain(|_, n| *n > 0);
    assert_eq!(listed, kept, "late_wakes.csv rows vs the reports");
    // The supervisor alone on its CPU measured every state pickup for an unseen wait (its poll
    // loop off the CPU) and kept the ones over the threshold, which unseen.csv lists in order;
    // on a shared CPU it measures nothing.
    let unseen = &summary["runtime"]["host"]["unseen"];
    let unseen_rows: Vec<String> = read(&dir.join("unseen.csv"))
        .lines()
        .map(str::to_string)
        .collect();
    assert_eq!(
        unseen_rows.first().map(String::as_str),
        Some("tick,time_s,unseen_us,off_after_us,command_late_us")
    );
    if allowed.len() >= 2 {
        let log = &sup["counters"]["unseen"];
        assert_eq!(log["alone"], true, "{log}");
        assert_eq!(unseen["alone"], true, "{unseen}");
        // Every command but the handshake's (tick 0).
        assert_eq!(
            unseen["pickups"].as_u64().unwrap() + 1,
            sup["counters"]["commands_published"].as_u64().unwrap(),
            "{unseen}"
        );
        let n = log["held"].as_array().unwrap().len();
        assert_eq!(unseen_rows.len() - 1, n, "unseen.csv rows vs the report");
        let mut last = None;
        for line in &unseen_rows[1..] {
            let f: Vec<&str> = line.split(',').collect();
            let tick: u64 = f[0].parse().unwrap();
            assert!(last.is_none_or(|t| t < tick), "{line}");
            last = Some(tick);
            let (unseen, off_after): (f64, f64) = (f[2].parse().unwrap(), f[3].parse().unwrap());
            let late: f64 = f[4].parse().unwrap();
            assert!(unseen.max(off_after) >= 20.0 || late > 0.0, "{line}");
        }
    } else {
        assert!(unseen.is_null(), "{unseen}");
        assert_eq!(unseen_rows.len(), 1);
    }
    // Every role's spans of at least a period are listed in long_spans.csv, none blocked
    // for longer than it lasted.
    let spans = &summary["runtime"]["host"]["long_spans"];
    let mut kept = 0u64;
    for process in ["plant-emulator", "controller-bank", "supervisor"] {
        let n = spans[process]["spans"].as_u64().unwrap_or(0);
        assert!(n > 0, "{process}: {spans}");
        kept +=
            spans[process]["long"].as_u64().unwrap() - spans[process]["dropped"].as_u64().unwrap();
    }
    let csv = read(&dir.join("long_spans.csv"));
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("process,tick,time_s,wall_us,ran_us,blocked_us")
    );
    let mut listed = 0u64;
    for line in lines {
        let f: Vec<f64> = line
            .split(',')
            .skip(2)
            .map(|v| v.parse().unwrap())
            .collect();
        assert!(f[1] >= 1000.0 && f[3] <= f[1] + 1e-3, "{line}");
        listed += 1;
    }
    assert_eq!(listed, kept, "{spans}");
    // host.csv: the host sampler's series, in time order, each loop thread's run-queue wait
    // cumulative and ending at the summary's total for it.
    let csv = read(&dir.join("host.csv"));
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some(
            "time_s,read_us,steal_ms,plant_emulator_wait_us,controller_bank_wait_us,\
             supervisor_wait_us"
        )
    );
    let mut last_t = f64::NEG_INFINITY;
    let mut last_wait = [None::<f64>; 3];
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 6, "{line}");
        let t: f64 = f[0].parse().unwrap();
        assert!(t > last_t, "{line}");
        last_t = t;
        for (w, v) in last_wait.iter_mut().zip(&f[3..]) {
            if !v.is_empty() {
                let v: f64 = v.parse().unwrap();
                assert!(w.is_none_or(|w| v >= w), "{line}");
                *w = Some(v);
            }
        }
    }
    let totals = &summary["runtime"]["host"]["sampled"]["runqueue_wait_ns"];
    for (i, w) in last_wait.iter().enumerate() {
        let total_ns = totals[i][1].as_u64().unwrap();
        assert_eq!(
            w.map(|w| (w * 1e3).round() as u64),
            Some(total_ns),
            "{totals}"
        );
    }
    // The bank's stale commands are also in the trajectory: its rows never record NaN
    // torque for a tick the supervisor judged.
    for row in &rows {
        let torque = row.rsplit(',').next().unwrap();
        let v1 = row.split(',').nth(6).unwrap();
        if v1 != "NaN" {
            assert_ne!(torque, "NaN", "{row}");
        }
    }
    // Off by default: nothing kept the CPUs awake.
    assert_eq!(summary["runtime"]["host"]["keep_awake"], Value::Null);
    // On by default: the launcher held the run's CPU latency request where it may (root's
    // device), and the children none of their own.
    let q = &summary["runtime"]["host"]["cpu_latency"];
    assert_eq!(q["requested"], Value::Bool(true), "{q}");
    assert_eq!(q["held"], Value::Bool(may_request_cpu_latency()), "{q}");
    assert_eq!(q["error"].is_null(), may_request_cpu_latency(), "{q}");
    for r in [&plant, &bank, &sup] {
        assert_eq!(
            r["cpu_latency_held"],
            Value::Bool(false),
            "{}",
            r["process"]
        );
    }
    // The idle loop's counters, one entry per CPU with the driver's states, in its order.
    let driver = std::fs::read_to_string("/sys/devices/system/cpu/cpuidle/current_driver")
        .map(|d| d.trim().to_string())
        .unwrap_or_default();
    assert_eq!(q["cpuidle"]["driver"], Value::from(driver.clone()), "{q}");
    let names = q["cpuidle"]["states"].clone();
    for cpu in q["idle"].as_array().unwrap() {
        let states: Vec<Value> = cpu["states"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["name"].clone())
            .collect();
        assert_eq!(Value::from(states), names, "{q}");
    }
    if names.as_array().is_some_and(|n| !n.is_empty()) {
        assert_eq!(
            q["idle"].as_array().unwrap().len(),
            cpus_with_idle_states(),
            "{q}"
        );
    }
    assert_no_run_files(&id);
}

/// `/dev/cpu_dma_latency` is root's: a request is held exactly when this process may write it.
fn may_request_cpu_latency() -> bool {
    std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .is_ok()
}

/// The CPUs sysfs lists with idle states (what the idle counters are read for).
fn cpus_with_idle_states() -> usize {
    (0..)
        .take_while(|c| Path::new(&format!("/sys/devices/system/cpu/cpu{c}")).is_dir())
        .filter(|c| Path::new(&format!("/sys/devices/system/cpu/cpu{c}/cpuidle/state0")).is_dir())
        .count()
}

/// `--no-pm-qos`: no request, said so in summary.json, and no warning about it.
#[test]
fn no_pm_qos_makes_no_cpu_latency_request() {
    let tmp = TempDir::new("rt-noqos");
    let dir = tmp.join("run");
    let id = run_id("rt-noqos");
    let out = hil([
        "run",
        PAPER,
        "--duration",
        "0.3",
        "--no-pm-qos",
        "--no-shadow",
        "--out",
        path(&dir),
        "--run-id",
        id.as_str(),
        "--allow-fail",
    ]);
    ok(&out);
    let summary = json(&dir.join("summary.json"));
    let q = &summary["runtime"]["host"]["cpu_latency"];
    assert_eq!(q["requested"], Value::Bool(false), "{q}");
    assert_eq!(q["held"], Value::Bool(false), "{q}");
    assert!(!stderr(&out).contains("CPU latency"), "{}", stderr(&out));
    assert_no_run_files(&id);
}

/// `--keep-awake`: the launcher spins on the pinned loop core for the run (nice 19, pinned),
/// records it, the run's CPU latency request stays the launcher's own (held where it may be),
/// and the loop's accounting is as without it.
#[test]
fn keep_awake_spins_on_the_loop_core_and_is_recorded() {
    let tmp = TempDir::new("rt-awake");
    let dir = tmp.join("run");
    let id = run_id("rt-awake");
    let out = hil([
        "run",
        PAPER,
        "--duration",
        "1",
        "--cores",
        "0,0,0",
        "--keep-awake",
        "--no-shadow",
        "--out",
        path(&dir),
        "--run-id",
        id.as_str(),
        "--allow-fail",
    ]);
    ok(&out);
    let summary = json(&dir.join("summary.json"));
    let k = &summary["runtime"]["host"]["keep_awake"];
    let spinners = k["spinners"].as_array().unwrap();
    assert_eq!(spinners.len(), 1, "{k}");
    assert_eq!(spinners[0]["cpu"], 0, "{k}");
    assert_eq!(spinners[0]["pinned"], Value::Bool(true), "{k}");
    assert_eq!(spinners[0]["nice_19"], Value::Bool(true), "{k}");
    assert!(spinners[0]["cpu_time_ms"].as_f64().unwrap() >= 0.0, "{k}");
    // The request is the run's, held or not whatever the spinners do.
    let q = &summary["runtime"]["host"]["cpu_latency"];
    assert_eq!(q["held"], Value::Bool(may_request_cpu_latency()), "{q}");
    assert!(k.get("pm_qos").is_none(), "{k}");
    let err = stderr(&out);
    assert!(err.contains("keeping CPUs [0] awake"), "{err}");
    assert!(!err.contains("no spinner ran"), "{err}");
    let [plant, _, _] = reports(&dir);
    assert_eq!(
        counter(&plant, "states_published") + counter(&plant, "clock_skipped"),
        1000,
        "{}",
        plant["counters"]
    );
    assert_no_run_files(&id);
}

/// `--cores none`: the roles are left to the scheduler (placement `free`), each loop thread
/// may run on every CPU the launcher could, and the run is recorded as such; also when the
/// scenario names the roles' cores, which the children read too.
#[test]
fn cores_none_leaves_the_roles_to_the_scheduler() {
    let tmp = TempDir::new("rt-free");
    let pinned = tmp.join("pinned.toml");
    let text = common::shipped_scenario_text("scenarios/paper-case1.toml");
    let cores =
        "[runtime.plant]\ncore = 0\n[runtime.bank]\ncore = 0\n[runtime.supervisor]\ncore = 0\n";
    std::fs::write(&pinned, format!("{text}\n{cores}")).unwrap();
    let allowed = allowed_cpus();
    for (tag, scenario) in [("rt-free", PAPER), ("rt-free-pinned", path(&pinned))] {
        let dir = tmp.join(tag);
        let id = run_id(tag);
        let out = hil([
            "run",
            scenario,
            "--duration",
            "0.5",
            "--cores",
            "none",
            "--no-shadow",
            "--out",
            path(&dir),
            "--run-id",
            id.as_str(),
            "--allow-fail",
        ]);
        ok(&out);
        let summary = json(&dir.join("summary.json"));
        assert_eq!(summary["runtime"]["placement"], "free");
        assert_eq!(
            summary["runtime"]["cores"],
            serde_json::json!([null, null, null])
        );
        for r in reports(&dir) {
            let cpus: Vec<u64> = r["cpus"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(Value::as_u64)
                .collect();
            assert_eq!(cpus, allowed, "{tag}: {}", r["process"]);
            // Unpinned, the supervisor may share a CPU: every window opens as the timing says.
            assert_eq!(r["wait"], summary["runtime"]["wait"], "{}", r["process"]);
        }
        assert_no_run_files(&id);
    }
}

/// Bad input: exit code 2, `error: ` naming the problem, no run directory, nothing in /dev/shm.
fn refused(tag: &str, hil_bin: &Path, args: &[&str], expect: &[&str]) {
    let tmp = TempDir::new(tag);
    let dir = tmp.join("run");
    let id = run_id(tag);
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", path(&dir)]);
    if !args.contains(&"--run-id") {
        all.extend_from_slice(&["--run-id", id.as_str()]);
    }
    let o: Output = std::process::Command::new(hil_bin)
        .args(&all)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("hil runs");
    assert_eq!(
        o.status.code(),
        Some(2),
        "{all:?}: expected exit code 2\nstderr:\n{}",
        stderr(&o)
    );
    let err = stderr(&o);
    assert!(err.starts_with("error: "), "{all:?}: stderr:\n{err}");
    for e in expect {
        assert!(err.contains(e), "{all:?}: stderr should name `{e}`:\n{err}");
    }
    assert!(!dir.exists(), "{all:?}: the run directory was created");
    assert_no_run_files(&id);
}

fn hil_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_hil"))
}

#[test]
fn bad_input_refused_before_start() {
    let missing = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/scenarios/nope.toml");
    refused(
        "bad-file",
        hil_bin(),
        &[missing],
        &["nope.toml", "no such scenario file"],
    );
    refused(
        "bad-cores",
        hil_bin(),
        &[PAPER, "--cores", "0,0,99"],
        &["--cores", "core 99", "does not exist"],
    );
    refused(
        "bad-cores3",
        hil_bin(),
        &[PAPER, "--cores", "0,x,1"],
        &["--cores", "`x` is not a core number"],
    );
    refused(
        "bad-cores2",
        hil_bin(),
        &[PAPER, "--cores", "0,0"],
        &["--cores", "three cores"],
    );
    refused(
        "bad-rate",
        hil_bin(),
        &[PAPER, "--rate", "100"],
        &["--rate 100", "shortest dwell", "at least 543 Hz"],
    );
    refused(
        "bad-mode",
        hil_bin(),
        &[PAPER, "--mode", "sometimes"],
        &["--mode", "sometimes", "lockstep or realtime"],
    );
    refused(
        "bad-duration",
        hil_bin(),
        &[PAPER, "--duration", "0"],
        &["--duration must be positive"],
    );
    refused(
        "bad-id",
        hil_bin(),
        &[PAPER, "--run-id", "no/slashes"],
        &["--run-id", "invalid run id"],
    );
}

#[test]
fn missing_peer_binary_refused() {
    // A lone copy of `hil`: the launcher looks for its peers next to itself.
    let tmp = TempDir::new("lone-hil");
    let lone = tmp.join("hil");
    std::fs::copy(hil_bin(), &lone).expect("copy the hil binary");
    refused(
        "bad-peer",
        &lone,
        &[PAPER],
        &["peer binary missing", "plant-emulator"],
    );
}
