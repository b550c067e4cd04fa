//! The load dimension of `bench loop`: a quiet machine, or CPU hogs the bench starts and stops
//! itself (the everyday case of a build running beside the loop).
//!
//! A hog is this binary re-executed as `bench hog <tag>`: a busy loop at SCHED_OTHER, nice 0,
//! not pinned. It dies with the bench whatever happens: [`Hogs`] kills its hogs on drop
//! (normal end, error, panic unwinding), and each hog asks the kernel for SIGKILL when its
//! parent dies (`PR_SET_PDEATHSIG`: Ctrl-C, `kill -9` of the bench).

use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// How loaded the machine is during a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Load {
    /// Nothing started by the bench (other users' work still runs: say so in the report).
    Quiet,
    /// `n` CPU-bound processes at nice 0.
    Hogs(usize),
}

/// How many hogs `hogs` means: two, one per vCPU of this project's VM.
pub const DEFAULT_HOGS: usize = 2;

impl Load {
    /// `quiet`, `hogs` (two) or `hogs:<n>`.
    pub fn parse(s: &str) -> Result<Load, String> {
        match s {
            "quiet" => Ok(Load::Quiet),
            "hogs" => Ok(Load::Hogs(DEFAULT_HOGS)),
            _ => s
                .strip_prefix("hogs:")
                .and_then(|n| n.parse().ok())
                .filter(|&n| n > 0 && n <= 64)
                .map(Load::Hogs)
                .ok_or_else(|| format!("unknown load `{s}` (quiet, hogs or hogs:<1..64>)")),
        }
    }

    /// The inverse of [`parse`](Self::parse).
    pub fn name(&self) -> String {
        match self {
            Load::Quiet => "quiet".into(),
            Load::Hogs(n) if *n == DEFAULT_HOGS => "hogs".into(),
            Load::Hogs(n) => format!("hogs:{n}"),
        }
    }

    /// Starts the load; it runs until the returned guard is dropped.
    pub fn start(&self) -> Result<Hogs, String> {
        match self {
            Load::Quiet => Ok(Hogs {
                children: Vec::new(),
            }),
            Load::Hogs(n) => Hogs::start(*n),
        }
    }
}

/// Running hogs; dropping the guard kills and reaps them.
#[derive(Debug)]
pub struct Hogs {
    children: Vec<Child>,
}

/// The marker a hog carries on its command line (`bench hog <marker>-<pid>`), so tests can
/// find stragglers.
pub const HOG_MARKER: &str = "bench-hog";

impl Hogs {
    /// Starts `n` hogs and gives them a moment to reach the CPU.
    pub fn start(n: usize) -> Result<Hogs, String> {
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let mut hogs = Hogs {
            children: Vec::with_capacity(n),
        };
        for _ in 0..n {
            let child = Command::new(&exe)
                .arg("hog")
                .arg(format!("{HOG_MARKER}-{}", std::process::id()))
                .env(PARENT_ENV, std::process::id().to_string())
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .map_err(|e| format!("cannot start a hog: {e}"))?;
            // On error the guard drops and kills the ones already started.
            hogs.children.push(child);
        }
        std::thread::sleep(Duration::from_millis(200));
        Ok(hogs)
    }

    /// Process ids of the hogs.
    pub fn pids(&self) -> Vec<u32> {
        self.children.iter().map(Child::id).collect()
    }

    /// Whether every hog is still running.
    pub fn all_running(&mut self) -> bool {
        self.children
            .iter_mut()
            .all(|c| matches!(c.try_wait(), Ok(None)))
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
        }
        for c in &mut self.children {
            let _ = c.wait();
        }
    }
}

/// The environment variable carrying the bench's pid to the processes it starts.
pub const PARENT_ENV: &str = "BENCH_PARENT_PID";

/// Asks for SIGKILL when the parent (the bench) dies, and exits at once if it already has
/// (died before the request: this process was re-parented). Returns the parent's pid.
pub fn die_with_parent() -> u32 {
    // SAFETY: plain prctl; SIGKILL when the parent thread exits.
    unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGKILL as libc::c_ulong,
            0,
            0,
            0,
        );
    }
    let parent = std::os::unix::process::parent_id();
    let expected = std::env::var(PARENT_ENV)
        .ok()
        .and_then(|p| p.parse::<u32>().ok());
    if expected.is_some_and(|p| p != parent) {
        std::process::exit(0);
    }
    parent
}

/// The body of `bench hog`: burn a CPU until killed; die with the parent.
pub fn hog_main() -> ! {
    let parent = die_with_parent();
    let mut x = 0u64;
    loop {
        for _ in 0..10_000_000u64 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        if std::os::unix::process::parent_id() != parent {
            std::process::exit(0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_parse_and_print() {
        assert_eq!(Load::parse("quiet").unwrap(), Load::Quiet);
        assert_eq!(Load::parse("hogs").unwrap(), Load::Hogs(2));
        assert_eq!(Load::parse("hogs:3").unwrap(), Load::Hogs(3));
        for l in [Load::Quiet, Load::Hogs(2), Load::Hogs(5)] {
            assert_eq!(Load::parse(&l.name()).unwrap(), l);
        }
        for bad in ["", "hog", "hogs:0", "hogs:x", "busy"] {
            assert!(Load::parse(bad).is_err(), "{bad}");
        }
        assert!(Load::Quiet.start().unwrap().pids().is_empty());
    }
}
