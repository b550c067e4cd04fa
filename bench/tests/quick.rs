//! CI smoke test of `bench loop --quick`: the report is produced and complete (every cell of
//! the quick matrix, every figure the report promises). No latency is asserted.

use std::path::PathBuf;
use std::process::Command;

#[test]
fn quick_loop_report_is_produced_and_complete() {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_bench"));
    let bin_dir = exe.parent().unwrap().to_path_buf();
    for peer in ["hil", "plant-emulator", "controller-bank", "supervisor"] {
        assert!(
            bin_dir.join(peer).is_file(),
            "{} missing: the closed loop needs the hil binaries (cargo test --workspace builds them)",
            bin_dir.join(peer).display()
        );
    }
    let out = std::env::temp_dir().join(format!("bench-quick-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let o = Command::new(&exe)
        .current_dir(&root)
        .args(["loop", "--quick", "--out"])
        .arg(&out)
        .output()
        .expect("bench runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "bench loop --quick failed:\n{stderr}");
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let cells = json["cells"].as_array().expect("cells");
    // The quick matrix: 1 rate x 2 placements x 2 waits.
    assert_eq!(cells.len(), 4, "{json}");
    for c in cells {
        for key in [
            "round_trip",
            "supervisor_compute",
            "clock_lateness",
            "switch_latency",
            "hops",
        ] {
            assert!(c.get(key).is_some(), "cell lacks {key}: {c}");
        }
        assert!(c["ticks"].as_u64().unwrap() > 0, "{c}");
        assert!(
            c["round_trip"]["count"].as_u64().unwrap() > 0,
            "no round trip measured: {c}"
        );
        for r in ["floor", "udp", "threads"] {
            assert!(c.get(r).is_some(), "cell lacks the {r} reference: {c}");
        }
        let dir = PathBuf::from(c["run_dir"].as_str().unwrap());
        // The floor ran at the phase the real cell's grid ran at (0.75 T at 1 kHz by default).
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["runtime"]["grid_phase"], 0.75, "{summary}");
        let t0 = summary["runtime"]["plant"]["counters"]["grid_t0_ns"]
            .as_u64()
            .expect("grid_t0_ns");
        assert_eq!(t0 % 1_000_000, 750_000);
        assert_eq!(c["floor_grid_phase_us"].as_f64(), Some(750.0), "{c}");
        for f in [
            "plant-emulator.hlog",
            "controller-bank.hlog",
            "supervisor.hlog",
            "summary.json",
        ] {
            assert!(dir.join(f).is_file(), "{} missing", dir.join(f).display());
        }
    }
    assert!(
        md.contains("## 1000 Hz") && md.contains("Machine:") && md.contains("**"),
        "{md}"
    );
    // The bare-loop scheduling matrix: quiet x {other+yield, fifo+window} x {3, 2 hops}.
    let bare = json["sched_cells"].as_array().expect("sched_cells");
    assert_eq!(bare.len(), 4, "{json}");
    for c in bare {
        assert!(c["error"].is_null(), "{c}");
        for key in [
            "missed",
            "skipped",
            "late_ticks",
            "round_trip",
            "attribution",
        ] {
            assert!(c.get(key).is_some(), "bare cell lacks {key}: {c}");
        }
        assert!(c["round_trip"]["count"].as_u64().unwrap() > 0, "{c}");
        // At the phase `hil run` takes by default at this rate.
        assert_eq!(c["grid_phase_us"].as_f64(), Some(750.0), "{c}");
        let a = &c["attribution"];
        let attributed: u64 = ["steal", "throttling", "preempted", "unexplained"]
            .iter()
            .map(|k| a[k].as_u64().unwrap())
            .sum();
        assert_eq!(attributed, c["late_ticks"].as_u64().unwrap(), "{c}");
    }
    let hops: Vec<u64> = bare.iter().map(|c| c["hops"].as_u64().unwrap()).collect();
    assert_eq!(hops, [3, 2, 3, 2]);
    assert!(json["host"]["preempt"]["model"].is_string(), "{json}");
    assert!(md.contains("## Scheduling under load"), "{md}");
    let plots: Vec<_> = std::fs::read_dir(out.join("plots"))
        .unwrap()
        .flatten()
        .collect();
    assert_eq!(plots.len(), 8, "one SVG and one PNG per cell");
    let _ = std::fs::remove_dir_all(&out);
}

/// `--rounds 2`: each real cell and its references twice, in distinct directories, and the
/// report's rounds table with the medians.
#[test]
fn rounds_repeat_each_cell_and_report_the_medians() {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_bench"));
    let out = std::env::temp_dir().join(format!("bench-rounds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let o = Command::new(&exe)
        .current_dir(&root)
        .args([
            "loop",
            "--quick",
            "--placements",
            "0,0,0",
            "--waits",
            "yield",
            "--rounds",
            "2",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("bench runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "bench loop --rounds 2 failed:\n{stderr}"
    );
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let cells = json["cells"].as_array().expect("cells");
    let rounds: Vec<u64> = cells.iter().map(|c| c["round"].as_u64().unwrap()).collect();
    assert_eq!(rounds, [1, 2], "{json}");
    let dirs: Vec<&str> = cells
        .iter()
        .map(|c| c["run_dir"].as_str().unwrap())
        .collect();
    assert_ne!(dirs[0], dirs[1]);
    for c in cells {
        assert!(c["round_trip"]["count"].as_u64().unwrap() > 0, "{c}");
        assert!(c.get("floor").is_some() && c.get("udp").is_some(), "{c}");
    }
    assert!(md.contains("## Rounds") && md.contains("0,0,0 r2"), "{md}");
    let _ = std::fs::remove_dir_all(&out);
}
