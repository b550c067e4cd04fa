//! Isolation and permissions of runs on one machine.
//!
//! * Two lockstep runs at the same time, different run ids and scenarios: each reproduces its
//!   own `hil sim` trajectory bit for bit (any cross-talk, a sample of the other run, would
//!   change it or fail the one-publisher-per-topic rule), and each run's files carry only its
//!   own prefix.
//! * Every shared-memory segment and iceoryx2 file of a live run is owned by the user running
//!   it and has no group or other write bit (see docs/security.md).

mod common;
mod faults_util;

use std::os::unix::fs::MetadataExt;
use std::time::Duration;

use common::{hil, ok, read, TempDir};
use faults_util::*;
use runtime::ports::Ports;

#[test]
fn two_concurrent_runs_do_not_see_each_other() {
    let _serial = serial();
    let tmp = TempDir::new("fault-isolation");
    let scenarios = [
        shipped("scenarios/paper-case1.toml"),
        shipped("scenarios/case4-actuator-gain.toml"),
    ];
    let ids = [run_id("iso-a"), run_id("iso-b")];
    let mut runs: Vec<Launch> = scenarios
        .iter()
        .zip(&ids)
        .enumerate()
        .map(|(i, (sc, id))| {
            Launch::start(&tmp, &format!("run{i}"), id, sc, &["--mode", "lockstep"])
        })
        .collect();
    for r in &mut runs {
        let status = r.wait(Duration::from_secs(120));
        assert!(status.success(), "{status:?}:\n{}", r.log());
    }
    for (i, (r, sc)) in runs.iter().zip(&scenarios).enumerate() {
        let sim_dir = tmp.join(&format!("sim{i}"));
        ok(&hil([
            "sim".as_ref(),
            sc.as_os_str(),
            "--out".as_ref(),
            sim_dir.as_os_str(),
        ]));
        let want = read(&sim_dir.join("trajectory.csv"));
        let got = read(&r.dir.join("trajectory.csv"));
        assert!(
            want == got,
            "run {i} ({}) differs from its own simulation",
            sc.display()
        );
        let plant = json(&r.dir.join("plant-emulator.json"));
        assert_eq!(counter(&plant, "torques_stale"), 0);
        assert!(Ports::run_files(&r.id).is_empty());
    }
}

#[test]
fn shared_memory_of_a_live_run_is_private_to_its_user() {
    let _serial = serial();
    let tmp = TempDir::new("fault-perms");
    let id = run_id("perms");
    let mut run = Launch::start(
        &tmp,
        "run",
        &id,
        &shipped("scenarios/paper-case1.toml"),
        &["--duration", "30"],
    );
    run.wait_running();
    let files = Ports::run_files(&id);
    assert!(
        files.iter().any(|f| f.starts_with("/dev/shm")),
        "a live run has segments in /dev/shm: {files:?}"
    );
    let uid = unsafe { libc::geteuid() };
    let mut checked = 0;
    let mut world_writable = Vec::new();
    let mut walk = files.clone();
    while let Some(f) = walk.pop() {
        let Ok(m) = std::fs::symlink_metadata(&f) else {
            continue; // gone meanwhile
        };
        assert_eq!(m.uid(), uid, "{}: owned by uid {}", f.display(), m.uid());
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        if name.ends_with(".global_mgmt") {
            // iceoryx2 0.10 opens its global management segment (one AtomicU32, the node
            // counter) with `enable_global_access(true)`: mode 0666 by design upstream. It
            // carries no sample; see docs/security.md for what another user can do with it.
            assert!(m.len() <= 64, "{}: {} bytes", f.display(), m.len());
            world_writable.push(name);
            checked += 1;
            continue;
        }
        assert_eq!(
            m.mode() & 0o022,
            0,
            "{}: mode {:o} is writable by group or others",
            f.display(),
            m.mode() & 0o7777
        );
        if m.is_dir() {
            walk.extend(
                std::fs::read_dir(&f)
                    .into_iter()
                    .flatten()
                    .flatten()
                    .map(|e| e.path()),
            );
        }
        checked += 1;
    }
    eprintln!(
        "{checked} files of a live run checked: owner uid {uid}, no group/other write bit \
         except iceoryx2's node counter {world_writable:?}"
    );
    assert!(world_writable.len() <= 1, "{world_writable:?}");
    assert_eq!(
        unsafe { libc::kill(run.child.id() as i32, libc::SIGINT) },
        0
    );
    let status = run.wait(Duration::from_secs(20));
    assert_eq!(status.code(), Some(130), "{}", run.log());
    assert!(Ports::run_files(&id).is_empty());
}
