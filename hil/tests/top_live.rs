//! `hil top` in a pseudo-terminal against a live lockstep run: the screen (rendered by the
//! `vt100` terminal emulator from what `hil top` wrote) first shows u5 active, then another
//! controller; `hil top` says the run ended and exits. And a stuck `hil top` (SIGSTOPped
//! while attached) does not hold the run back: every tick runs, and once it resumes it sees
//! the end and leaves nothing in shared memory.
//!
//! The pseudo-terminal is the kernel's (`openpty`), so the test needs no package beyond libc.
//! Accounting only (ticks, controllers, files): no latency is asserted.

mod common;

use std::io::Read;
use std::os::fd::{FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::{config, read, replace_once, TempDir};
use runtime::ports::{Ports, RunId};

const ROWS: u16 = 45;
const COLS: u16 = 160;

/// The demo scenario (case 2 at 0.5 s, Algorithm 2, probability policy: u5 active, then a
/// switch after the detection at 0.586 s), paced to `pace` times real time
/// (`[runtime] lockstep_pace`): lockstep computes the same ticks, but u5 stays active for
/// 0.586 s / pace of wall time, whatever the machine's speed.
fn slow_demo(dir: &TempDir, pace: f64, duration_s: f64) -> std::path::PathBuf {
    let text = read(&config("scenarios/demo-case2-switching.toml"));
    let text = format!("{text}\n[runtime]\nlockstep_pace = {pace:?}\n");
    let text = replace_once(
        &text,
        "duration_s = 10.0",
        &format!("duration_s = {duration_s:?}"),
    );
    let text = replace_once(
        &text,
        "plant = \"../plant.toml\"",
        &format!("plant = {:?}", config("plant.toml").display().to_string()),
    );
    let text = replace_once(
        &text,
        "bank = \"../bank.toml\"",
        &format!("bank = {:?}", config("bank.toml").display().to_string()),
    );
    let path = dir.join("slow-demo.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// `hil run --mode lockstep` of `scenario` under `run`, in the background.
fn start_run(scenario: &Path, run: &RunId, out: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "run",
            "--mode",
            "lockstep",
            "--run-id",
            run.as_str(),
            "--out",
        ])
        .arg(out)
        .arg(scenario)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("hil run starts")
}

/// Waits until the run has a live process (`hil top` attaches to a running run only): the bank
/// and the supervisor start first and wait for the plant, so `hil top` starts before the loop.
fn wait_for_run(run: &RunId, hil_run: &mut Child) {
    let until = Instant::now() + Duration::from_secs(60);
    while Ports::alive_nodes(run).map_or(true, |n| n.is_empty()) {
        if let Some(status) = hil_run.try_wait().unwrap() {
            panic!("hil run ended before it was watched: {status:?}");
        }
        assert!(Instant::now() < until, "run {run} never started");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A child on a fresh pseudo-terminal of ROWS x COLS, and the master side to read.
fn spawn_in_pty(args: &[&str]) -> (Child, std::fs::File) {
    let (mut master, mut slave) = (0, 0);
    let size = libc::winsize {
        ws_row: ROWS,
        ws_col: COLS,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: openpty writes two fds; the name and termios pointers may be null.
    let r = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            &size,
        )
    };
    assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both fds are fresh and owned here.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_hil"));
    cmd.args(args)
        .env("TERM", "xterm-256color")
        .stdin(slave.try_clone().unwrap())
        .stdout(slave.try_clone().unwrap())
        .stderr(slave.try_clone().unwrap());
    // SAFETY: setsid and ioctl are async-signal-safe; the child makes the pty its
    // controlling terminal (stdin is the slave).
    unsafe {
        cmd.pre_exec(|| {
            if libc::setsid() < 0 || libc::ioctl(0, libc::TIOCSCTTY, 0) < 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let child = cmd.spawn().expect("hil top starts");
    drop(slave);
    (child, std::fs::File::from(master))
}

/// Everything the child writes, chunk by chunk, until it closes the terminal.
fn reader(mut master: std::fs::File) -> mpsc::Receiver<Vec<u8>> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut buf = [0u8; 8192];
        // EIO once the child is gone and the slave closed.
        while let Ok(n) = master.read(&mut buf) {
            if n == 0 || tx.send(buf[..n].to_vec()).is_err() {
                break;
            }
        }
    });
    rx
}

/// A terminal emulator of the pseudo-terminal's size.
fn vt100_parser() -> vt100::Parser {
    let nz = |n: u16| std::num::NonZeroU16::new(n).expect("non-zero size");
    vt100::Parser::new(nz(ROWS), nz(COLS), 0)
}

/// The controller named on the screen's "active controller" line.
fn active_on(screen: &vt100::Screen) -> Option<String> {
    let text = screen.contents();
    let line = text.lines().find(|l| l.contains("active controller "))?;
    let rest = line.split("active controller ").nth(1)?;
    // `-` before the supervisor's first tick.
    rest.split_whitespace()
        .next()
        .filter(|c| c.starts_with('u'))
        .map(str::to_string)
}

fn wait_ok(mut child: Child, what: &str, timeout: Duration) -> std::process::Output {
    let until = Instant::now() + timeout;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > until {
            let _ = child.kill();
            panic!("{what} did not end within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{what}: {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn assert_no_run_files(run: &RunId) {
    let left = Ports::run_files(run);
    assert!(left.is_empty(), "files of run {run} left behind: {left:#?}");
}

#[test]
fn top_shows_the_active_controller_change_of_a_live_run() {
    let dir = TempDir::new("top-live");
    let run: RunId = format!("t-top-{}", std::process::id()).parse().unwrap();
    let scenario = slow_demo(&dir, 0.25, 1.0);
    let mut hil_run = start_run(&scenario, &run, &dir.join("run"));
    wait_for_run(&run, &mut hil_run);
    let (mut top, master) = spawn_in_pty(&["top", run.as_str()]);
    let chunks = reader(master);
    let mut parser = vt100_parser();
    let mut raw = Vec::new();
    // Each change of the active controller as the screen showed it.
    let mut shown: Vec<String> = Vec::new();
    let until = Instant::now() + Duration::from_secs(300);
    loop {
        match chunks.recv_timeout(Duration::from_millis(200)) {
            Ok(c) => {
                parser.process(&c);
                raw.extend_from_slice(&c);
                if let Some(a) = active_on(parser.screen()) {
                    if shown.last() != Some(&a) {
                        shown.push(a);
                    }
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if Instant::now() > until {
            let _ = top.kill();
            panic!("hil top did not end with the run; shown {shown:?}");
        }
    }
    let status = top.wait().unwrap();
    let text = String::from_utf8_lossy(&raw);
    assert!(status.success(), "hil top: {status:?}\n{text}");
    assert_eq!(
        shown.first().map(String::as_str),
        Some("u5"),
        "first active controller on screen: {shown:?}"
    );
    assert!(
        shown
            .iter()
            .skip(1)
            .any(|c| c != "u5" && c.starts_with('u')),
        "the screen never showed another controller: {shown:?}"
    );
    assert!(
        text.contains(&format!("hil top: run {run} ended")),
        "hil top did not say the run ended:\n{text}"
    );
    let out = wait_ok(hil_run, "hil run", Duration::from_secs(300));
    let stdout = String::from_utf8_lossy(&out.stdout);
    // The switches `hil run` reports are the ones the screen saw (in order, each once).
    for c in shown.iter().skip(1) {
        assert!(stdout.contains(&format!(" {c} ")), "{c} not in\n{stdout}");
    }
    assert_no_run_files(&run);
}

#[test]
fn a_stuck_top_does_not_hold_the_run_back() {
    let dir = TempDir::new("top-stuck");
    let run: RunId = format!("t-top-stuck-{}", std::process::id())
        .parse()
        .unwrap();
    let scenario = slow_demo(&dir, 1.0, 2.0);
    let out_dir = dir.join("run");
    let mut hil_run = start_run(&scenario, &run, &out_dir);
    wait_for_run(&run, &mut hil_run);
    let (top, master) = spawn_in_pty(&["top", run.as_str()]);
    let chunks = reader(master);
    let mut parser = vt100_parser();
    // Attached and showing the supervisor's status: its observers are open and read.
    let until = Instant::now() + Duration::from_secs(60);
    while active_on(parser.screen()).is_none() {
        if let Ok(c) = chunks.recv_timeout(Duration::from_millis(200)) {
            parser.process(&c);
        }
        assert!(Instant::now() < until, "hil top never drew a frame");
    }
    let pid = top.id() as i32;
    // A failing assertion must not leave a stopped hil top behind.
    struct KillOnPanic(i32);
    impl Drop for KillOnPanic {
        fn drop(&mut self) {
            if std::thread::panicking() {
                // SAFETY: our own child.
                unsafe { libc::kill(self.0, libc::SIGKILL) };
            }
        }
    }
    let _guard = KillOnPanic(pid);
    // SAFETY: signals to our own child.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    let out = wait_ok(
        hil_run,
        "hil run beside a stopped hil top",
        Duration::from_secs(300),
    );
    let plant: serde_json::Value =
        serde_json::from_str(&read(&out_dir.join("plant-emulator.json"))).unwrap();
    assert_eq!(
        plant["counters"]["states_published"], 2_000,
        "every tick ran: {plant}"
    );
    // The run's processes are gone; only the stopped observer is left.
    assert_eq!(
        Ports::alive_nodes(&run).unwrap(),
        [format!("hil-top-{pid}")],
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    unsafe { libc::kill(pid, libc::SIGCONT) };
    // Drain the terminal so the resumed hil top never blocks on a full pty.
    let drain = std::thread::spawn(move || while chunks.recv().is_ok() {});
    let top_out = wait_ok(top, "the resumed hil top", Duration::from_secs(60));
    drop(top_out);
    drain.join().unwrap();
    assert_no_run_files(&run);
}
