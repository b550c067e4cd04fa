//! A run's processes die with their launcher (PR_SET_PDEATHSIG), and the next `hil run`
//! sweeps what a dead run left in /dev/shm. Counts and presence only, no timing asserted (the
//! waits below are watchdogs).

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::{replace_once, TempDir};

/// The children of `pid` (from /proc).
fn children(pid: u32) -> Vec<u32> {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

fn alive(pid: u32) -> bool {
    // A zombie still has /proc/<pid>; its state is Z.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            let state = s.rsplit(')').next().unwrap_or("").split_whitespace().next();
            state != Some("Z") && state != Some("X")
        })
        .unwrap_or(false)
}

fn shm_files_of(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

fn scenario(tmp: &TempDir, duration: &str) -> std::path::PathBuf {
    let text = common::shipped_scenario_text("scenarios/demo-case2-switching.toml");
    let text = replace_once(
        &text,
        "duration_s = 10.0",
        &format!("duration_s = {duration}"),
    );
    let p = tmp.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn killing_the_launcher_ends_its_children_and_the_next_run_sweeps_its_files() {
    let tmp = TempDir::new("lifeline");
    let scn = scenario(&tmp, "600.0");
    // A generated run id (`hil-<launcher pid>-...`): what the sweep recognizes.
    let mut launcher = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["run", scn.to_str().unwrap(), "--mode", "lockstep"])
        .args(["--out", tmp.join("run").to_str().unwrap()])
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("hil runs");
    let pid = launcher.id();
    let prefix = format!("hil-{pid}-");
    let t0 = Instant::now();
    let traj = tmp.join("run").join("trajectory.csv");
    while std::fs::metadata(&traj).map(|m| m.len()).unwrap_or(0) < 64 * 1024 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the run never started"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let kids = children(pid);
    assert_eq!(kids.len(), 3, "three processes: {kids:?}");
    assert!(
        !shm_files_of(&prefix).is_empty(),
        "the run has shared memory"
    );
    launcher.kill().expect("SIGKILL the launcher");
    let _ = launcher.wait();
    // Watchdog, not a bound: the children stop on their parent-death signal.
    let t0 = Instant::now();
    while kids.iter().any(|k| alive(*k)) {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "children outlived their launcher: {kids:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // They stopped like on Ctrl-C: their reports are written.
    for p in ["plant-emulator", "controller-bank", "supervisor"] {
        assert!(
            Path::new(&tmp.join("run").join(format!("{p}.json"))).exists(),
            "{p} wrote no report"
        );
    }
    // What is left of the dead run goes with the next run.
    let report = runtime::lifeline::sweep_dead_runs();
    assert!(
        report.runs.iter().any(|r| r.starts_with(&prefix)),
        "{report:?}"
    );
    assert!(
        shm_files_of(&prefix).is_empty(),
        "left: {:?}",
        shm_files_of(&prefix)
    );
}
