//! Helpers of the fault-injection tests (`faults_*.rs`): a `hil run` in the background, the
//! run's processes found by a /proc scan of their command lines, an observer that watches the
//! run's topics from the test (its own iceoryx2 node), `.hlog` reading, and a lock that keeps
//! the real-time runs of one test binary from sharing the machine's two cores.
//!
//! Synchronisation is by polling observable state (samples on the topics, files, /proc) under
//! generous watchdogs; nothing asserts a latency.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use protocol::samples::{StateSample, TorqueSample};
use runtime::clock::monotonic_ns;
use runtime::ports::{Ports, RunId, Subscriber};
use serde_json::Value;

use crate::common::TempDir;

pub const PROCESSES: [&str; 3] = ["plant-emulator", "controller-bank", "supervisor"];

/// One real-time run at a time per test binary: two would share 2 cores and miss deadlines.
pub fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

pub fn shipped(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(rel)
}

pub fn run_id(tag: &str) -> RunId {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static N: AtomicUsize = AtomicUsize::new(0);
    let id = format!(
        "f-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    );
    id.parse()
        .unwrap_or_else(|e| panic!("test run id `{id}`: {e}"))
}

pub fn json(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{}: not JSON ({e}):\n{text}", p.display()))
}

pub fn counter(report: &Value, key: &str) -> u64 {
    report["counters"][key]
        .as_u64()
        .unwrap_or_else(|| panic!("counter {key} in {}", report["counters"]))
}

pub fn binary(name: &str) -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_hil"))
        .parent()
        .expect("target dir")
        .join(name)
}

/// A `hil run` in the background, its stdout and stderr in a file of `tmp`.
pub struct Launch {
    pub child: Child,
    pub dir: PathBuf,
    pub log: PathBuf,
    pub id: RunId,
    /// Drop removes what the run left (processes, shared memory); `leave_remains` turns it off.
    clean_on_drop: bool,
}

impl Launch {
    /// Leave a dead run's shared memory for the next `hil run` with the same id to clean.
    pub fn leave_remains(&mut self) {
        self.clean_on_drop = false;
    }

    pub fn start(tmp: &TempDir, name: &str, id: &RunId, scenario: &Path, extra: &[&str]) -> Launch {
        let dir = tmp.join(name);
        let log = tmp.join(&format!("{name}.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let child = Command::new(env!("CARGO_BIN_EXE_hil"))
            .arg("run")
            .arg(scenario)
            .args(["--run-id", id.as_str()])
            // Crash drills are judged on their counters, not on the budget verdict.
            .arg("--allow-fail")
            .args(extra)
            .arg("--out")
            .arg(&dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdin(Stdio::null())
            .stdout(file.try_clone().expect("dup"))
            .stderr(file)
            .spawn()
            .expect("hil run starts");
        Launch {
            child,
            dir,
            log,
            id: id.clone(),
            clean_on_drop: true,
        }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log)
            .unwrap_or_default()
            .replace('\r', "\n")
    }

    /// Waits until the loop runs: trajectory rows reach the disk.
    pub fn wait_running(&mut self) {
        let traj = self.dir.join("trajectory.csv");
        let watchdog = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                panic!("hil run ended early with {s:?}:\n{}", self.log());
            }
            let rows = std::fs::read_to_string(&traj)
                .map(|t| t.lines().count())
                .unwrap_or(0);
            if rows > 10 {
                return;
            }
            assert!(
                Instant::now() < watchdog,
                "the run shows no progress:\n{}",
                self.log()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    pub fn wait(&mut self, watchdog: Duration) -> ExitStatus {
        wait_timeout(&mut self.child, watchdog).unwrap_or_else(|| {
            let _ = self.child.kill();
            let _ = self.child.wait();
            panic!("hil run did not exit within {watchdog:?}:\n{}", self.log())
        })
    }

    /// The pid of one of the run's processes (by binary name), waiting for it to appear.
    pub fn pid_of(&self, binary: &str) -> i32 {
        let watchdog = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(p) = processes_of_run(&self.id)
                .into_iter()
                .find(|(_, name)| name == binary)
            {
                return p.0;
            }
            assert!(Instant::now() < watchdog, "no {binary} in run {}", self.id);
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Launch {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            unsafe { libc::kill(self.child.id() as i32, libc::SIGINT) };
            if wait_timeout(&mut self.child, Duration::from_secs(10)).is_none() {
                let _ = self.child.kill();
                let _ = self.child.wait();
            }
        }
        // Whatever the test left of this run: processes started by hand, shared memory.
        if self.clean_on_drop {
            for (pid, _) in processes_of_run(&self.id) {
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
            let _ = Ports::cleanup_run(&self.id);
        }
    }
}

/// A process started by hand into a running loop (`supervisor` or `controller-bank`).
pub struct Restarted {
    pub child: Child,
    pub dir: PathBuf,
    pub log: PathBuf,
}

impl Restarted {
    pub fn start(
        tmp: &TempDir,
        binary_name: &str,
        id: &RunId,
        scenario: &Path,
        duration: &str,
    ) -> Restarted {
        let dir = tmp.join(&format!("{binary_name}-restarted"));
        let log = tmp.join(&format!("{binary_name}-restarted.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let child = Command::new(binary(binary_name))
            .args(["--run-id", id.as_str()])
            .arg("--scenario")
            .arg(scenario)
            .args(["--duration", duration])
            .arg("--out")
            .arg(&dir)
            .stdin(Stdio::null())
            .stdout(file.try_clone().expect("dup"))
            .stderr(file)
            .spawn()
            .expect("restart");
        Restarted { child, dir, log }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub fn wait(&mut self, watchdog: Duration) -> ExitStatus {
        wait_timeout(&mut self.child, watchdog).unwrap_or_else(|| {
            let _ = self.child.kill();
            let _ = self.child.wait();
            panic!("restarted process did not exit:\n{}", self.log())
        })
    }
}

impl Drop for Restarted {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

pub fn wait_timeout(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let until = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return Some(s);
        }
        if Instant::now() >= until {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Live processes (other than this one) with `id` as one of their arguments, with the file
/// name of their executable.
pub fn processes_of_run(id: &RunId) -> Vec<(i32, String)> {
    let me = std::process::id() as i32;
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        if pid == me || !alive(pid) {
            continue;
        }
        let Ok(cmdline) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
        if args.iter().any(|a| *a == id.as_str().as_bytes()) {
            let exe = String::from_utf8_lossy(args[0]);
            let name = Path::new(exe.as_ref())
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            out.push((pid, name));
        }
    }
    out
}

/// Not fully dead yet. A SIGKILLed multi-threaded process shows its leader as a zombie while
/// its other threads still exit, and those still hold the files (and iceoryx2's node lock):
/// dead means gone, or a zombie with no open file left.
pub fn alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => {
            let zombie = stat
                .rsplit_once(')')
                .is_some_and(|(_, rest)| rest.trim_start().starts_with(['Z', 'X']));
            let open_files = std::fs::read_dir(format!("/proc/{pid}/fd"))
                .map(|d| d.count())
                .unwrap_or(0);
            let threads = std::fs::read_dir(format!("/proc/{pid}/task"))
                .map(|d| d.count())
                .unwrap_or(0);
            !zombie || open_files > 0 || threads > 1
        }
        Err(_) => false,
    }
}

/// SIGKILLs `pid` and waits until it is dead (gone or a zombie).
pub fn kill9(pid: i32) {
    assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0, "kill {pid}");
    let watchdog = Instant::now() + Duration::from_secs(10);
    while alive(pid) {
        assert!(Instant::now() < watchdog, "{pid} survives SIGKILL");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Watches a run's state and torque topics from the test: its own node and subscribers.
/// Attach only once the loop runs (an extra subscriber must not complete a handshake).
pub struct Observer {
    pub states: Vec<StateSample>,
    pub torques: Vec<TorqueSample>,
    state_sub: Subscriber<StateSample>,
    torque_sub: Subscriber<TorqueSample>,
    _ports: Ports,
}

impl Observer {
    pub fn attach(id: &RunId) -> Observer {
        let ports = Ports::open(id, "test-observer").expect("observer node");
        let state_sub = ports.subscriber().expect("state subscriber");
        let torque_sub = ports.subscriber().expect("torque subscriber");
        Observer {
            states: Vec::new(),
            torques: Vec::new(),
            state_sub,
            torque_sub,
            _ports: ports,
        }
    }

    /// Takes in everything delivered so far.
    pub fn poll(&mut self) {
        while let Some(s) = self.state_sub.try_recv().expect("state") {
            self.states.push(s);
        }
        while let Some(t) = self.torque_sub.try_recv().expect("torque") {
            self.torques.push(t);
        }
    }

    pub fn last_state_seq(&self) -> Option<u64> {
        self.states.last().map(|s| s.seq)
    }

    pub fn last_torque(&self) -> Option<TorqueSample> {
        self.torques.last().copied()
    }

    /// Polls until `cond` holds (panics with `what` past the watchdog).
    pub fn until(
        &mut self,
        what: &str,
        watchdog: Duration,
        mut cond: impl FnMut(&Observer) -> bool,
    ) {
        let end = Instant::now() + watchdog;
        loop {
            self.poll();
            if cond(self) {
                return;
            }
            assert!(Instant::now() < end, "watchdog ({watchdog:?}): {what}");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Waits until the stream has at least `n` samples past seq `after`.
    pub fn states_after(&mut self, after: u64, n: usize) {
        self.until(
            &format!("{n} states after {after}"),
            Duration::from_secs(20),
            |o| o.states.iter().filter(|s| s.seq > after).count() >= n,
        );
    }
}

/// Flags that mean the loop is not healthy: a held torque or the safe state (states), a stale
/// command or degraded mode (torques).
pub fn unhealthy_state(s: &StateSample) -> bool {
    use protocol::samples::{FLAG_HELD_TORQUE, FLAG_SAFE_STATE};
    s.flags & (FLAG_HELD_TORQUE | FLAG_SAFE_STATE) != 0
}

pub fn unhealthy_torque(t: &TorqueSample) -> bool {
    use protocol::samples::{FLAG_DEGRADED, FLAG_STALE_COMMAND};
    t.flags & (FLAG_DEGRADED | FLAG_STALE_COMMAND) != 0
}

impl Observer {
    /// What the observer saw, for a test that gives up on a busy machine.
    fn health_report(&self, reenables: u32) -> String {
        let gaps = self
            .states
            .windows(2)
            .filter(|w| w[1].seq != w[0].seq + 1)
            .count();
        format!(
            "{} states up to seq {:?}, {} seq gaps, {} unhealthy states, {} unhealthy torques, \
             {reenables} re-enables",
            self.states.len(),
            self.last_state_seq(),
            gaps,
            self.states.iter().filter(|s| unhealthy_state(s)).count(),
            self.torques.iter().filter(|t| unhealthy_torque(t)).count(),
        )
    }

    /// Waits until the run is past `tick` and its last `window` observed ticks were healthy,
    /// so that what follows a fault can be told from a machine too busy for the loop (a
    /// shared 2-core machine can starve it). A plant that latched its safe state meanwhile is
    /// re-enabled by SIGUSR1 (counted in the returned number of re-enables).
    pub fn healthy_window(&mut self, tick: u64, window: usize, plant_pid: i32) -> u32 {
        let mut reenables = 0;
        let end = Instant::now() + Duration::from_secs(60);
        let (mut seen, mut last_new) = (0usize, Instant::now());
        loop {
            self.poll();
            if self.states.len() > seen {
                (seen, last_new) = (self.states.len(), Instant::now());
            }
            assert!(
                last_new.elapsed() < Duration::from_secs(3),
                "the run ended (no state for 3 s) before a healthy window of {window} ticks \
                 (the machine is too busy): {}",
                self.health_report(reenables)
            );
            let n = self.states.len();
            if n >= window && self.last_state_seq() >= Some(tick) {
                let recent = &self.states[n - window..];
                let from = recent[0].seq;
                let contiguous = recent.windows(2).all(|w| w[1].seq == w[0].seq + 1);
                let states_ok = !recent.iter().any(unhealthy_state);
                let torques_ok = !self
                    .torques
                    .iter()
                    .filter(|t| t.seq >= from)
                    .any(unhealthy_torque);
                if contiguous && states_ok && torques_ok {
                    return reenables;
                }
                let safe = recent
                    .last()
                    .is_some_and(|s| s.flags & protocol::samples::FLAG_SAFE_STATE != 0);
                if safe && reenables < 10 {
                    eprintln!("the plant latched its safe state before the fault (machine busy): re-enabling");
                    unsafe { libc::kill(plant_pid, libc::SIGUSR1) };
                    reenables += 1;
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
            assert!(
                Instant::now() < end,
                "no healthy window of {window} ticks before the fault (the machine is too busy): {}",
                self.health_report(reenables)
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Intervals and total count per tag of an `.hlog` (base64 + V2 deflate histograms).
pub fn hlog_counts(path: &Path) -> std::collections::BTreeMap<String, (usize, u64)> {
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = std::collections::BTreeMap::new();
    let mut de = Deserializer::new();
    for entry in IntervalLogIterator::new(&bytes) {
        let Ok(LogEntry::Interval(h)) = entry else {
            continue;
        };
        let tag = h.tag().map(|t| t.as_str().to_string()).unwrap_or_default();
        let raw = base64_decode(h.encoded_histogram());
        let hist: hdrhistogram::Histogram<u64> = de
            .deserialize(&mut std::io::Cursor::new(raw))
            .expect("a histogram");
        let e = out.entry(tag).or_insert((0usize, 0u64));
        e.0 += 1;
        e.1 += hist.len();
    }
    out
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0u32);
    for c in s.bytes().filter_map(val) {
        acc = (acc << 6) | c;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    out
}

/// The ticks of trajectory.csv's complete rows (its first column is `time_s` = tick / rate; a
/// row cut by a SIGKILL is ignored).
pub fn trajectory_ticks(path: &Path, rate_hz: f64) -> Vec<u64> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    complete
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next()?.parse::<f64>().ok())
        .map(|t| (t * rate_hz).round() as u64)
        .collect()
}

/// Entries of /dev/shm and the iceoryx2 root (recursively).
pub fn shm_entries() -> usize {
    fn count(dir: &Path) -> usize {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return 0;
        };
        rd.flatten()
            .map(|e| {
                1 + if e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
                    count(&e.path())
                } else {
                    0
                }
            })
            .sum()
    }
    count(Path::new("/dev/shm")) + count(Path::new("/tmp/iceoryx2"))
}

pub fn now_ns() -> u64 {
    monotonic_ns()
}
