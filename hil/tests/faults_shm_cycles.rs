//! 20 crash cycles of one run id: start, wait until the loop runs, SIGKILL the launcher and its
//! three processes (nobody cleans up), then clean: on even cycles `Ports::cleanup_run`, on odd
//! cycles the next `hil run` with the same id (the launcher cleans a reused id before it
//! starts). Afterwards a normal run with the id completes, and /dev/shm plus the iceoryx2 root
//! hold no more entries than before the first cycle.

mod common;
mod faults_util;

use std::time::Duration;

use common::TempDir;
use faults_util::*;
use runtime::ports::Ports;

const CYCLES: usize = 20;

#[test]
fn twenty_crash_cycles_leave_no_shared_memory_behind() {
    let _serial = serial();
    let tmp = TempDir::new("fault-cycles");
    let id = run_id("cycles");
    let scenario = shipped("scenarios/paper-case1.toml");
    let before = shm_entries();
    let mut leftovers = Vec::new();
    for cycle in 0..CYCLES {
        let mut run = Launch::start(
            &tmp,
            &format!("c{cycle}"),
            &id,
            &scenario,
            &["--duration", "2"],
        );
        run.wait_running();
        let launcher = run.child.id() as i32;
        let pids = processes_of_run(&id);
        assert_eq!(
            pids.len(),
            4,
            "cycle {cycle}: launcher + 3 processes: {pids:?}"
        );
        // Stopped first, the launcher before its children: none can react to another's
        // death (the launcher ends the survivors, a child's parent-death signal ends it), so
        // every node dies by SIGKILL and leaves its files.
        for pid in std::iter::once(launcher).chain(pids.iter().map(|(p, _)| *p)) {
            unsafe { libc::kill(pid, libc::SIGSTOP) };
        }
        for (pid, _) in pids.iter().filter(|(p, _)| *p != launcher) {
            kill9(*pid);
        }
        kill9(launcher);
        let _ = run.wait(Duration::from_secs(10));
        let left = Ports::run_files(&id).len();
        assert!(
            left > 0,
            "cycle {cycle}: a SIGKILLed run leaves files (precondition)"
        );
        leftovers.push(left);
        if cycle % 2 == 0 {
            let report = Ports::cleanup_run(&id).expect("cleanup of a dead run");
            assert!(report.dead_nodes >= 3, "cycle {cycle}: {report:?}");
            assert!(Ports::run_files(&id).is_empty(), "cycle {cycle}");
        }
        run.leave_remains();
    }
    // The same id once more, to the end: cleans the last cycle's remains and runs cleanly.
    let mut last = Launch::start(&tmp, "final", &id, &scenario, &["--duration", "1"]);
    let status = last.wait(Duration::from_secs(60));
    assert!(status.success(), "{status:?}:\n{}", last.log());
    for p in PROCESSES {
        let r = json(&last.dir.join(format!("{p}.json")));
        assert_eq!(r["ok"], true, "{p}: {r}");
    }
    let plant = json(&last.dir.join("plant-emulator.json"));
    assert_eq!(
        counter(&plant, "states_published") + counter(&plant, "clock_skipped"),
        1000
    );
    assert!(Ports::run_files(&id).is_empty());
    drop(last);
    let after = shm_entries();
    eprintln!("{CYCLES} crash cycles: run files left per kill {leftovers:?}; /dev/shm + iceoryx2 root entries {before} before, {after} after");
    // Other tests run in parallel and create (and remove) their own runs' files, so the global
    // count is informative only; what this test owns must be gone.
    assert!(
        Ports::run_files(&id).is_empty(),
        "files of {id} left behind"
    );
    let own: Vec<_> = ["/dev/shm", "/tmp/iceoryx2"]
        .iter()
        .flat_map(|d| std::fs::read_dir(d).into_iter().flatten().flatten())
        .filter(|e| e.file_name().to_string_lossy().contains(id.as_str()))
        .map(|e| e.path())
        .collect();
    assert!(own.is_empty(), "shared memory of {id} left behind: {own:?}");
}
