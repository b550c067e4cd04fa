//! A run's processes die with their launcher, and what dead runs left in shared memory is
//! swept by the next one.
//!
//! - [`die_with_parent`]: the kernel sends SIGTERM to this process when its parent dies
//!   (`prctl(PR_SET_PDEATHSIG)`); the process then stops like on Ctrl-C (its stop flag), and
//!   writes its telemetry. Called first thing in every process main.
//! - [`sweep_dead_runs`]: removes the iceoryx2 files of runs whose launcher is dead (run ids
//!   `hil-<pid>-<stamp>` as [`crate::ports::RunId::generate`] makes them), each through
//!   [`crate::ports::Ports::cleanup_run`], which refuses a run with a live node.

use std::path::Path;

use crate::ports::{Ports, RunId};

/// Asks the kernel for SIGTERM when the parent dies. If the parent is already gone (re-parented
/// to init or a subreaper before the call), raises SIGTERM at once.
pub fn die_with_parent() {
    // SAFETY: plain prctl/getppid/raise calls with valid arguments.
    unsafe {
        let parent = libc::getppid();
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGTERM as libc::c_ulong,
            0,
            0,
            0,
        );
        if parent == 1 {
            // Started by init: nothing to follow (e.g. a drive emulator started by hand).
            return;
        }
        if libc::getppid() != parent {
            libc::raise(libc::SIGTERM);
        }
    }
}

/// What [`sweep_dead_runs`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SweepReport {
    /// Runs whose files were removed.
    pub runs: Vec<String>,
    /// Runs that could not be cleaned (the reason).
    pub failed: Vec<(String, String)>,
}

/// The launcher pid of a generated run id (`hil-<pid>-<stamp>`).
fn launcher_pid(run: &str) -> Option<i32> {
    let rest = run.strip_prefix("hil-")?;
    let (pid, stamp) = rest.split_once('-')?;
    if stamp.is_empty() || !stamp.bytes().all(|c| c.is_ascii_alphanumeric()) {
        return None;
    }
    pid.parse().ok()
}

fn alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence and permission.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

/// Run ids (`hil-<pid>-<stamp>`) with a file of this user in `dir` whose launcher is dead.
pub fn dead_runs_in(dir: &Path) -> Vec<String> {
    use std::os::unix::fs::MetadataExt;
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    let mut out: Vec<String> = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some((run, _)) = name.split_once('_') else {
            continue;
        };
        if out.iter().any(|r| r == run) {
            continue;
        }
        let mine = e.metadata().map(|m| m.uid() == uid).unwrap_or(false);
        match launcher_pid(run) {
            Some(pid) if mine && !alive(pid) => out.push(run.to_string()),
            _ => {}
        }
    }
    out
}

/// Removes what runs with a dead launcher left in /dev/shm (and iceoryx2's node files).
pub fn sweep_dead_runs() -> SweepReport {
    let mut report = SweepReport::default();
    for run in dead_runs_in(Path::new("/dev/shm")) {
        let Ok(id) = run.parse::<RunId>() else {
            continue;
        };
        match Ports::cleanup_run(&id) {
            Ok(_) => report.runs.push(run),
            Err(e) => report.failed.push((run, e.to_string())),
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn launcher_pid_of_generated_ids_only() {
        assert_eq!(launcher_pid("hil-1234-k3x9"), Some(1234));
        assert_eq!(launcher_pid("t-drive-1234"), None);
        assert_eq!(launcher_pid("hil-abc-k3x9"), None);
        assert_eq!(launcher_pid("hil-12-"), None);
    }
}
