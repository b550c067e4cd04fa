//! The three process binaries started by hand (no launcher): each says its role, its run id
//! and whom it waits for, and ends with its own counters and verdict line; with mismatched run
//! ids each one names the run id it looked for and the runs it can see in /dev/shm, and leaves
//! no run directory behind. The waits below are watchdogs, nothing asserts a time.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{read, replace_once, shipped_scenario_text, TempDir};
use runtime::ports::{Ports, RunId};

const ROLES: [&str; 3] = ["controller-bank", "supervisor", "plant-emulator"];

fn binary(name: &str) -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_hil"))
        .parent()
        .expect("target dir")
        .join(name)
}

fn run_id(tag: &str) -> RunId {
    format!("h-{tag}-{}", std::process::id())
        .parse()
        .expect("a valid run id")
}

/// The paper's scenario in `tmp`, lockstep, `duration` s, with `connect_timeout_ms`.
fn scenario(tmp: &TempDir, name: &str, duration: &str, connect_timeout_ms: u32) -> PathBuf {
    scenario_in(tmp, name, duration, connect_timeout_ms, "lockstep")
}

/// [`scenario`] in `mode` (`lockstep`, `realtime`).
fn scenario_in(
    tmp: &TempDir,
    name: &str,
    duration: &str,
    connect_timeout_ms: u32,
    mode: &str,
) -> PathBuf {
    let text = shipped_scenario_text("scenarios/paper-case1.toml");
    let text = replace_once(
        &text,
        "duration_s = 6.0",
        &format!("duration_s = {duration}"),
    );
    let text = replace_once(&text, "onset_s = 1.5", "onset_s = 0.2");
    let p = tmp.join(name);
    std::fs::write(
        &p,
        format!(
            "{text}\n[runtime]\nmode = \"{mode}\"\nconnect_timeout_ms = {connect_timeout_ms}\n"
        ),
    )
    .unwrap();
    p
}

/// `role` started in `cwd` (its default output is `cwd/runs/<run id>`), stderr to a file.
fn start(cwd: &Path, role: &str, id: &RunId, scenario: &Path) -> (Child, PathBuf) {
    let log = cwd.join(format!("{role}-{id}.log"));
    let file = std::fs::File::create(&log).unwrap();
    let child = Command::new(binary(role))
        .args(["--run-id", id.as_str()])
        .arg("--scenario")
        .arg(scenario)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .stdout(file.try_clone().unwrap())
        .stderr(file)
        .spawn()
        .unwrap_or_else(|e| panic!("{role}: {e}"));
    (child, log)
}

fn wait(child: &mut Child, role: &str, log: &Path) -> i32 {
    let until = Instant::now() + Duration::from_secs(120);
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s.code().unwrap_or(-1);
        }
        if Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{role} did not exit:\n{}", read(log));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The three roles started in `tmp`, waited for, and the run's shared memory cleaned: each
/// role with its log, and the exit codes.
fn run_three(
    tmp: &TempDir,
    id: &RunId,
    sc: &Path,
) -> (Vec<(&'static str, Child, PathBuf)>, Vec<i32>) {
    let mut procs: Vec<_> = ROLES
        .iter()
        .map(|r| {
            let (c, l) = start(tmp.path(), r, id, sc);
            (*r, c, l)
        })
        .collect();
    let codes = procs.iter_mut().map(|(r, c, l)| wait(c, r, l)).collect();
    let _ = Ports::cleanup_run(id);
    (procs, codes)
}

#[test]
fn three_processes_by_hand_say_who_they_are_and_end_with_a_verdict() {
    let tmp = TempDir::new("hand-started");
    let id = run_id("ok");
    let sc = scenario(&tmp, "hand.toml", "0.5", 60_000);
    let (procs, codes) = run_three(&tmp, &id, &sc);
    for ((role, _, log), code) in procs.iter().zip(codes) {
        let text = read(log);
        assert_eq!(code, 0, "{role}:\n{text}");
        let first = text.lines().next().unwrap_or_default();
        assert!(
            first.starts_with(&format!("{role}: run {id} (lockstep, 1000 Hz, 500 ticks"))
                && first.contains("waiting up to 60 s for"),
            "{role}: the first line says who it is and what it waits for:\n{text}"
        );
        let end = text
            .lines()
            .find(|l| l.starts_with(&format!("{role}: run {id}: ")))
            .unwrap_or_else(|| panic!("{role}: no end line:\n{text}"));
        assert!(end.contains("verdict n/a (lockstep)"), "{role}: {end}");
        // Its own counters, the numbers of this run.
        let counted = match *role {
            "plant-emulator" => "500 ticks (500 published)",
            "controller-bank" => "500 torques published",
            _ => "500 commands published",
        };
        assert!(end.contains(counted), "{role}: {end}");
    }
    let dir = tmp.join(&format!("runs/{id}"));
    for f in ["plant-emulator.json", "supervisor.json", "trajectory.csv"] {
        assert!(dir.join(f).exists(), "{f} in {}", dir.display());
    }
    let plant: serde_json::Value =
        serde_json::from_str(&read(&dir.join("plant-emulator.json"))).unwrap();
    assert_eq!(plant["cpu_latency_held"], serde_json::Value::Bool(false));
    assert!(Ports::run_files(&id).is_empty());
}

/// Real time by hand: each process names the CPU it was placed on and holds a CPU latency
/// request of its own where it may (no launcher holds one for it); lockstep holds none.
#[test]
fn real_time_processes_by_hand_hold_their_own_cpu_latency_request() {
    let tmp = TempDir::new("hand-rt");
    let id = run_id("rt");
    let sc = scenario_in(&tmp, "hand-rt.toml", "0.3", 60_000, "realtime");
    let (procs, codes) = run_three(&tmp, &id, &sc);
    let may = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .is_ok();
    let dir = tmp.join(&format!("runs/{id}"));
    for ((role, _, log), code) in procs.iter().zip(codes) {
        let text = read(log);
        // A late tick fails a real-time verdict (exit 3); the run itself completed.
        assert!(code == 0 || code == 3, "{role} exited {code}:\n{text}");
        // Its announcement (warnings, e.g. a refused request without root, come before it).
        let first = text
            .lines()
            .find(|l| l.starts_with(&format!("{role}: run {id} (")))
            .unwrap_or_default();
        assert!(
            first.contains(", on CPU ") || first.contains(", unpinned on CPUs "),
            "{role}: the announcement names its CPUs:\n{text}"
        );
        let report: serde_json::Value =
            serde_json::from_str(&read(&dir.join(format!("{role}.json")))).unwrap();
        assert_eq!(
            report["cpu_latency_held"],
            serde_json::Value::Bool(may),
            "{role}:\n{text}"
        );
        assert_eq!(
            text.contains("no CPU latency request"),
            !may,
            "{role} warns exactly when refused:\n{text}"
        );
    }
    assert!(Ports::run_files(&id).is_empty());
}

#[test]
fn mismatched_run_ids_are_named_and_leave_no_run_directory() {
    let tmp = TempDir::new("hand-mismatch");
    let (a, b) = (run_id("plant-alone"), run_id("the-others"));
    // The plant gives up first, while the other two (run b) are still waiting and visible.
    let sc_a = scenario(&tmp, "a.toml", "0.5", 1_500);
    let sc_b = scenario(&tmp, "b.toml", "0.5", 4_000);
    let (mut bank, bank_log) = start(tmp.path(), "controller-bank", &b, &sc_b);
    let (mut sup, sup_log) = start(tmp.path(), "supervisor", &b, &sc_b);
    let (mut plant, plant_log) = start(tmp.path(), "plant-emulator", &a, &sc_a);
    let codes = [
        wait(&mut plant, "plant-emulator", &plant_log),
        wait(&mut bank, "controller-bank", &bank_log),
        wait(&mut sup, "supervisor", &sup_log),
    ];
    let _ = Ports::cleanup_run(&a);
    let _ = Ports::cleanup_run(&b);
    let logs = [read(&plant_log), read(&bank_log), read(&sup_log)];
    for (code, log) in codes.iter().zip(&logs) {
        assert_eq!(*code, 1, "{log}");
    }
    let plant = &logs[0];
    assert!(
        plant.contains(&format!(
            "no controller-bank and supervisor with run id `{a}` within 1.5 s"
        )),
        "{plant}"
    );
    assert!(
        plant.contains(&format!("`{b}`")) && plant.contains("same --run-id"),
        "the plant lists the run it can see: {plant}"
    );
    assert!(!plant.contains(&format!("`{a}`,")), "not itself: {plant}");
    assert!(
        logs[1].contains(&format!("with run id `{b}` within 4 s")),
        "{}",
        logs[1]
    );
    assert!(
        logs[2].contains(&format!("with run id `{b}` within 4 s")),
        "{}",
        logs[2]
    );
    for id in [&a, &b] {
        let dir = tmp.join(&format!("runs/{id}"));
        assert!(
            !dir.exists(),
            "{} left behind: {:?}",
            dir.display(),
            std::fs::read_dir(&dir).map(|d| d.flatten().map(|e| e.file_name()).collect::<Vec<_>>())
        );
    }
    assert!(Ports::run_files(&a).is_empty() && Ports::run_files(&b).is_empty());
}
