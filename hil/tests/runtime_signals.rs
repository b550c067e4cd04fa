//! `hil run` under signals: Ctrl-C stops the loop cleanly (reports, histograms, trajectory, no
//! shared memory left), and a run id whose processes were SIGKILLed can be reused at once (the
//! launcher cleans the dead run first; it refuses while the run is alive).
//!
//! Synchronisation is by polling observable state (the trajectory growing, /proc) under a
//! generous watchdog; nothing here asserts a latency.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use common::{read, TempDir};
use runtime::ports::{Ports, RunId};
use serde_json::Value;

const PAPER: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../config/scenarios/paper-case1.toml"
);
const PROCESSES: [&str; 3] = ["plant-emulator", "controller-bank", "supervisor"];
/// The latency streams every process records on every tick, in `PROCESSES` order.
const STREAMS: [[&str; 3]; 3] = [
    ["round_trip", "hop_bank_to_plant", "clock_lateness"],
    [
        "bank_compute",
        "hop_plant_to_bank",
        "hop_supervisor_to_bank",
    ],
    [
        "supervisor_compute",
        "hop_plant_to_supervisor",
        "hop_bank_to_supervisor",
    ],
];

fn run_id(tag: &str) -> RunId {
    let id = format!("t-{tag}-{}", std::process::id());
    id.parse()
        .unwrap_or_else(|e| panic!("test run id `{id}`: {e}"))
}

fn json(p: &Path) -> Value {
    let text = read(p);
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{}: not JSON ({e}):\n{text}", p.display()))
}

/// A `hil run` in the background, its stdout and stderr in files of `tmp`.
struct Launch {
    child: Child,
    dir: PathBuf,
    log: PathBuf,
}

impl Launch {
    fn start(tmp: &TempDir, name: &str, id: &RunId, duration: &str) -> Launch {
        Launch::start_with(tmp, name, id, duration, &["--allow-fail"])
    }

    fn start_with(tmp: &TempDir, name: &str, id: &RunId, duration: &str, extra: &[&str]) -> Launch {
        let dir = tmp.join(name);
        let log = tmp.join(&format!("{name}.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let child = Command::new(env!("CARGO_BIN_EXE_hil"))
            .args([
                "run",
                PAPER,
                "--duration",
                duration,
                "--run-id",
                id.as_str(),
            ])
            .args(extra)
            .arg("--out")
            .arg(&dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdin(Stdio::null())
            .stdout(file.try_clone().expect("dup"))
            .stderr(file)
            .spawn()
            .expect("hil run starts");
        Launch { child, dir, log }
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log)
            .unwrap_or_default()
            .replace('\r', "\n")
    }

    /// Waits until the loop is running: trajectory rows reach the disk (the supervisor's writer
    /// flushes every few kB, i.e. after some tens of ticks).
    fn wait_running(&mut self) {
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
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The exit status, or a panic (after killing the launcher) past the watchdog.
    fn wait(&mut self, watchdog: Duration) -> ExitStatus {
        wait_timeout(&mut self.child, watchdog).unwrap_or_else(|| {
            let _ = self.child.kill();
            let _ = self.child.wait();
            panic!("hil run did not exit within {watchdog:?}:\n{}", self.log())
        })
    }
}

impl Drop for Launch {
    fn drop(&mut self) {
        // A failed test must not leave a 30 s run behind.
        if let Ok(None) = self.child.try_wait() {
            unsafe { libc::kill(self.child.id() as i32, libc::SIGINT) };
            if wait_timeout(&mut self.child, Duration::from_secs(10)).is_none() {
                let _ = self.child.kill();
                let _ = self.child.wait();
            }
        }
    }
}

fn wait_timeout(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let until = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return Some(s);
        }
        if Instant::now() >= until {
            return None;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Processes (other than this one) with `id` as one of their command-line arguments.
fn processes_of_run(id: &RunId) -> Vec<i32> {
    let me = std::process::id() as i32;
    let mut pids = Vec::new();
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
        if cmdline
            .split(|b| *b == 0)
            .any(|a| a == id.as_str().as_bytes())
        {
            pids.push(pid);
        }
    }
    pids
}

/// Running: some thread of the process is neither gone nor a zombie. A killed process's
/// main thread shows `Z` while its other threads still exit, and the files they share (the
/// iceoryx2 node's lock among them) close only with the last one: a CI run once found the
/// four killed nodes still alive right after every main thread had turned zombie (this, most
/// likely: their other threads were still exiting).
fn alive(pid: i32) -> bool {
    let running = |stat: &str| {
        // `pid (comm) S ...`: the state follows the last `)`.
        stat.rsplit_once(')')
            .is_some_and(|(_, rest)| !rest.trim_start().starts_with(['Z', 'X']))
    };
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return false;
    };
    tasks
        .flatten()
        .any(|t| std::fs::read_to_string(t.path().join("stat")).is_ok_and(|stat| running(&stat)))
}

fn assert_no_run_files(id: &RunId) {
    let left = Ports::run_files(id);
    assert!(left.is_empty(), "files of run {id} left behind: {left:#?}");
}

#[test]
fn ctrl_c_stops_cleanly() {
    let tmp = TempDir::new("sigint");
    let id = run_id("sigint");
    let mut run = Launch::start(&tmp, "run", &id, "30");
    run.wait_running();

    // While the run is alive its id cannot be reused: refused before anything starts.
    let second = tmp.join("second");
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["run", PAPER, "--duration", "1", "--run-id", id.as_str()])
        .arg("--allow-fail")
        .arg("--out")
        .arg(&second)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("hil runs");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "reused live run id:\n{err}");
    assert!(err.contains("live node"), "{err}");
    assert!(!second.exists(), "the refused run created its directory");

    assert_eq!(
        unsafe { libc::kill(run.child.id() as i32, libc::SIGINT) },
        0
    );
    let status = run.wait(Duration::from_secs(15));
    assert_eq!(
        status.code(),
        Some(130),
        "{status:?} after SIGINT:\n{}",
        run.log()
    );

    let ticks = 30_000u64;
    for (p, streams) in PROCESSES.iter().zip(STREAMS) {
        let r = json(&run.dir.join(format!("{p}.json")));
        assert_eq!(r["ok"], Value::Bool(true), "{p}: {r}");
        for stream in streams {
            let n = r["latency"][stream]["count"].as_u64().unwrap_or(0);
            assert!(n > 0, "{p}.{stream}: no samples in {}", r["latency"]);
        }
        let hlog = run.dir.join(format!("{p}.hlog"));
        assert!(
            std::fs::metadata(&hlog).is_ok_and(|m| m.len() > 0),
            "{p}.hlog"
        );
    }
    let plant = json(&run.dir.join("plant-emulator.json"));
    let c = &plant["counters"];
    let stopped = c["stopped_at"]
        .as_u64()
        .unwrap_or_else(|| panic!("plant did not record the stop: {c}"));
    assert!(stopped > 0 && stopped < ticks, "stopped_at {stopped}");
    let published = c["states_published"].as_u64().expect("states_published");
    let skipped = c["clock_skipped"].as_u64().expect("clock_skipped");
    assert_eq!(published + skipped, stopped, "{c}");
    let rows = read(&run.dir.join("trajectory.csv")).lines().count() - 1;
    assert!(rows > 0 && (rows as u64) <= stopped, "{rows} rows");
    let summary = json(&run.dir.join("summary.json"));
    assert_eq!(
        summary["runtime"]["verdict"]["ticks"].as_u64(),
        Some(stopped)
    );
    assert_no_run_files(&id);
}

#[test]
fn run_id_reusable_after_sigkill() {
    let tmp = TempDir::new("sigkill");
    let id = run_id("sigkill");
    let mut first = Launch::start(&tmp, "first", &id, "30");
    first.wait_running();

    // The launcher and its three processes, all SIGKILLed: nobody cleans up.
    let launcher = first.child.id() as i32;
    let watchdog = Instant::now() + Duration::from_secs(10);
    let pids = loop {
        let pids = processes_of_run(&id);
        if pids.len() >= 4 {
            break pids;
        }
        assert!(Instant::now() < watchdog, "processes of the run: {pids:?}");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(pids.len(), 4, "launcher + 3 processes: {pids:?}");
    assert!(
        pids.contains(&launcher),
        "{pids:?} lacks the launcher {launcher}"
    );
    for &pid in pids.iter().filter(|&&p| p != launcher) {
        assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0, "kill {pid}");
    }
    assert_eq!(unsafe { libc::kill(launcher, libc::SIGKILL) }, 0);
    let status = first.wait(Duration::from_secs(10));
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(libc::SIGKILL)
    );
    let watchdog = Instant::now() + Duration::from_secs(10);
    while pids.iter().any(|&p| alive(p)) {
        assert!(Instant::now() < watchdog, "killed processes still alive");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        !Ports::run_files(&id).is_empty(),
        "a SIGKILLed run should leave shared memory behind (test precondition)"
    );

    // The same id again: the launcher cleans the dead run and the new one completes.
    let mut second = Launch::start(&tmp, "second", &id, "1");
    let status = second.wait(Duration::from_secs(30));
    assert!(status.success(), "{status:?}:\n{}", second.log());
    for p in PROCESSES {
        let r = json(&second.dir.join(format!("{p}.json")));
        assert_eq!(r["ok"], Value::Bool(true), "{p}: {r}");
    }
    let plant = json(&second.dir.join("plant-emulator.json"));
    let c = &plant["counters"];
    assert_eq!(
        c["states_published"].as_u64().unwrap_or(0) + c["clock_skipped"].as_u64().unwrap_or(0),
        1000,
        "{c}"
    );
    assert_no_run_files(&id);
}

/// The pid of `binary` among the run's processes.
fn pid_of(id: &RunId, binary: &str) -> Option<i32> {
    processes_of_run(id).into_iter().find(|pid| {
        std::fs::read(format!("/proc/{pid}/cmdline"))
            .ok()
            .and_then(|c| {
                c.split(|b| *b == 0)
                    .next()
                    .map(|a| a.ends_with(binary.as_bytes()))
            })
            .unwrap_or(false)
    })
}

/// A plant stopped for 50 ms mid-run: at least 45 ticks are counted late (skipped grid
/// points at 1 kHz), the verdict FAILs with exit code 3, and the shadow simulation puts the
/// divergence on a late tick.
#[test]
fn sigstop_of_the_plant_is_counted_late_and_fails() {
    let tmp = TempDir::new("sigstop");
    let id = run_id("sigstop");
    let mut run = Launch::start_with(&tmp, "run", &id, "3", &[]);
    run.wait_running();
    let pid = pid_of(&id, "plant-emulator").expect("the plant's pid");
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(50));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let status = run.wait(Duration::from_secs(60));
    assert_eq!(status.code(), Some(3), "exit code:\n{}", run.log());
    let s = json(&run.dir.join("summary.json"));
    let v = &s["runtime"]["verdict"];
    assert_eq!(v["verdict"], "FAIL", "{v:#}");
    let late = v["late_ticks"]["total"].as_u64().expect("late_ticks.total");
    assert!(late >= 45, "only {late} late ticks: {:#}", v["late_ticks"]);
    let skipped = v["late_ticks"]["grid_skipped"].as_u64().unwrap();
    assert!(skipped >= 45, "{:#}", v["late_ticks"]);
    // The plant reports the same skipped ticks it integrated.
    let plant = &s["runtime"]["plant"]["counters"];
    assert_eq!(plant["clock_skipped"].as_u64(), Some(skipped));
    assert_eq!(
        plant["late"]["grid_skipped"]["count"].as_u64(),
        Some(skipped)
    );
    let shadow = &s["runtime"]["shadow"];
    assert_eq!(shadow["equivalent"], false, "{shadow:#}");
    assert_eq!(shadow["equivalent_before_first_late"], true, "{shadow:#}");
    let cause = shadow["cause"].as_str().expect("a cause");
    assert!(cause.starts_with("late tick"), "{cause}");
    let first_late = v["late_ticks"]["first"].as_u64().unwrap();
    let divergence = shadow["first_divergence_tick"].as_u64().unwrap();
    assert!(divergence >= first_late, "{divergence} < {first_late}");
    // The stop is nobody's but the signal's: its burst (the longest run of late ticks) is
    // not named the machine's, though the plant slept through it without waiting to run.
    let late_csv = std::fs::read_to_string(run.dir.join("late.csv")).unwrap();
    let rows: Vec<(u64, String)> = late_csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[3].to_string())
        })
        .collect();
    let (mut best, mut start) = ((0, 0), 0);
    for i in 0..rows.len() {
        if i == 0 || rows[i].0 != rows[i - 1].0 + 1 {
            start = i;
        }
        if i + 1 - start > best.1 - best.0 {
            best = (start, i + 1);
        }
    }
    assert!(best.1 - best.0 >= 45, "{late_csv}");
    assert!(
        rows[best.0..best.1].iter().all(|(_, c)| c != "steal"),
        "the stop named steal: {late_csv}"
    );
    let wakes = &s["runtime"]["host"]["late_wakes"]["plant-emulator"];
    assert!(
        wakes["not_only_sleep"].as_u64().unwrap() + wakes["late"].as_u64().unwrap() >= 1,
        "{wakes}"
    );
    assert!(run.log().contains("verdict: FAIL"), "{}", run.log());
    assert_no_run_files(&id);
}

/// A short real-time run: its shadow simulation is equivalent up to the first late tick
/// (and wholly equivalent when no tick was late), and every late tick is counted by kind.
#[test]
fn realtime_shadow_is_equivalent_up_to_the_first_late_tick() {
    let tmp = TempDir::new("shadow");
    let id = run_id("shadow");
    let mut run = Launch::start_with(&tmp, "run", &id, "1", &[]);
    let status = run.wait(Duration::from_secs(60));
    let s = json(&run.dir.join("summary.json"));
    let v = &s["runtime"]["verdict"];
    let late = &v["late_ticks"];
    let total = late["total"].as_u64().expect("late_ticks.total");
    let by_kind: u64 = [
        "torque_deadline",
        "grid_skipped",
        "command_stale",
        "state_missed",
    ]
    .iter()
    .map(|k| late[*k].as_u64().expect(k))
    .sum();
    assert!(by_kind >= total, "{late:#}");
    assert_eq!(
        late["steal"].as_u64().unwrap()
            + late["throttling"].as_u64().unwrap()
            + late["preempted"].as_u64().unwrap()
            + late["unexplained"].as_u64().unwrap(),
        total,
        "{late:#}"
    );
    // Exit 0 only with PASS, 3 with FAIL.
    let want = if v["verdict"] == "PASS" { 0 } else { 3 };
    assert_eq!(status.code(), Some(want), "{}", run.log());
    let shadow = &s["runtime"]["shadow"];
    assert_eq!(shadow["equivalent_before_first_late"], true, "{shadow:#}");
    if total == 0 {
        assert_eq!(shadow["equivalent"], true, "{shadow:#}");
        assert_eq!(shadow["rows_compared"].as_u64(), Some(1000));
    }
    assert_no_run_files(&id);
}
