//! The hogs of `bench loop --load hogs` never outlive the bench: killed at the end of a run,
//! and killed by the kernel when the bench itself is SIGKILLed mid-run (PR_SET_PDEATHSIG).
//! Counts processes only; no latency is asserted.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Processes whose command line carries `bench hog bench-hog-<parent>`.
fn hogs_of(parent: u32) -> usize {
    let marker = format!("bench-hog-{parent}");
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .bytes()
                .all(|b| b.is_ascii_digit())
        })
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .filter(|c| c.split(|&b| b == 0).any(|a| a == marker.as_bytes()))
        .count()
}

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn bench(out: &std::path::Path, duration: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_bench"));
    c.current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args([
            "loop",
            "--no-real",
            "--load",
            "hogs",
            "--variants",
            "other+yield",
            "--hops",
            "2",
            "--rates",
            "1000",
            "--placements",
            "0,0,0",
            "--duration",
            duration,
            "--out",
        ])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

#[test]
fn hogs_are_killed_at_the_end_of_a_run() {
    let out = std::env::temp_dir().join(format!("bench-hogs-end-{}", std::process::id()));
    let child = bench(&out, "0.3").spawn().unwrap();
    let pid = child.id();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(hogs_of(pid), 0, "hogs outlived the bench");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(json["sched_cells"][0]["load"], "hogs");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn hogs_die_with_a_killed_bench() {
    let out = std::env::temp_dir().join(format!("bench-hogs-kill-{}", std::process::id()));
    let mut child = bench(&out, "20").spawn().unwrap();
    let pid = child.id();
    wait_for("two hogs", Duration::from_secs(10), || hogs_of(pid) == 2);
    child.kill().unwrap();
    child.wait().unwrap();
    wait_for("the hogs to die", Duration::from_secs(5), || {
        hogs_of(pid) == 0
    });
    // The killed bench's role processes end on their own (10 s give-up); leave them.
    let _ = std::fs::remove_dir_all(&out);
}
