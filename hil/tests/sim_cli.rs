//! `hil sim`: the records it writes (summary.json, trajectory.csv), the switching demo and
//! determinism.

mod common;

use std::path::Path;

use common::{config, hil, hil_in, ok, read, TempDir};
use serde_json::Value;

const PAPER: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../config/scenarios/paper-case1.toml"
);
const DEMO: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../config/scenarios/demo-case2-switching.toml"
);

fn sim(scenario: &str, out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "sim",
        scenario,
        "--out",
        out.to_str().expect("utf-8 temp path"),
    ];
    args.extend_from_slice(extra);
    ok(&hil(args))
}

fn summary(dir: &Path) -> Value {
    let text = read(&dir.join("summary.json"));
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("summary.json is not JSON ({e}):\n{text}"))
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("`{key}` should be a number in {v}"))
}

/// Checks the summary's switch records against its rate: ticks and times agree, in order.
fn check_switch_records(s: &Value) {
    let rate = num(s, "rate_hz");
    let mut last = -1.0;
    for w in s["switches"].as_array().expect("switches array") {
        let t = num(w, "time_s");
        let tick = w["tick"].as_u64().expect("tick");
        assert!((t - tick as f64 / rate).abs() < 1e-9, "{w}");
        assert!(t >= last, "switch records out of order: {w}");
        last = t;
        assert!(
            w["controller"].as_str().is_some_and(|c| c.starts_with('u')),
            "{w}"
        );
        match (w["dwell_s"].as_f64(), w["dwell_ticks"].as_u64()) {
            (Some(d), Some(n)) => assert!((d - n as f64 / rate).abs() < 1e-9 && n >= 1, "{w}"),
            (None, None) => {}
            _ => panic!("dwell_s and dwell_ticks should both be set or both null: {w}"),
        }
        let why = w["why"].as_str().expect("why");
        assert!(
            [
                "detected",
                "dwell-expired",
                "pruned",
                "accepted",
                "last-candidate",
                "exhausted"
            ]
            .contains(&why),
            "unknown why `{why}`"
        );
    }
}

/// Issue 12: with the regional certificates (|theta_l| <= 1) the paper's case 1 is detected
/// by law (6) with the reference at the activation, no later than 2.0 s (the paper: 2.343 s),
/// under both algorithms, and the supervisor switches away from u5.
#[test]
fn paper_case1_is_detected_by_2_s_and_switches() {
    for alg in ["1", "2"] {
        let tmp = TempDir::new("sim-paper-detect");
        let out = tmp.join("run");
        sim(PAPER, &out, &["--algorithm", alg]);
        let s = summary(&out);
        assert_eq!(s["detector_reference"], "activation", "{s}");
        let t = s["detection_time_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("algorithm {alg}: case 1 not detected: {s}"));
        assert!(
            (1.5..=2.0).contains(&t),
            "algorithm {alg}: detected at {t} s"
        );
        let first = &s["switches"][0];
        assert_eq!(first["why"], "detected", "{s}");
        assert_ne!(first["controller"], "u5", "{s}");
        assert!((num(first, "time_s") - t).abs() < 1e-12, "{s}");
    }
}

#[test]
fn paper_case1_writes_summary_and_trajectory() {
    let tmp = TempDir::new("sim-paper");
    let out = tmp.join("run");
    let stdout = sim(PAPER, &out, &[]);
    assert!(stdout.contains("scenario paper-case1"), "{stdout}");
    // Values, not Rust's debug forms (`{"b": Number(11.69)}`, `[0.1, ..]`, `Some(..)`).
    let fault = stdout
        .lines()
        .find(|l| l.starts_with("fault: "))
        .unwrap_or_else(|| panic!("no fault line: {stdout}"));
    assert!(
        fault.starts_with("fault: mode 1 (friction) b = ") && fault.ends_with(" at 1.5 s"),
        "{fault}"
    );
    for debug in ["Number(", "{", "[", "Some(", "None", "\""] {
        assert!(!stdout.contains(debug), "`{debug}` in:\n{stdout}");
    }
    // The paper's result: u2, designed for mode 2, holds mode 1; said as such, not as `false`.
    assert!(
        stdout.contains(
            "final u2 (not mode 1's own controller: accepted at the end of its dwell, its \
             certificate unbroken)"
        ),
        "{stdout}"
    );

    let s = summary(&out);
    assert_eq!(s["scenario"], "paper-case1");
    assert_eq!(s["algorithm"], 1);
    assert_eq!(num(&s, "rate_hz"), 1000.0);
    assert_eq!(s["policy"], "pessimistic");
    let fault = &s["fault"];
    assert_eq!(fault["mode"], 1, "{s}");
    assert_eq!(fault["name"], "friction", "{s}");
    assert_eq!(fault["value"]["b"].as_f64(), Some(11.69), "{s}");
    assert_eq!(
        fault["value"].as_object().map(|o| o.len()),
        Some(1),
        "only b differs from nominal: {s}"
    );
    assert_eq!(num(fault, "onset_s"), 1.5);
    let det = &s["detection_time_s"];
    assert!(det.is_null() || det.is_f64(), "{s}");
    if let Some(t) = det.as_f64() {
        assert!(
            t >= 1.5,
            "detection at {t} s precedes the fault onset (false alarm)"
        );
    }
    assert!(s["switches"].is_array(), "{s}");
    check_switch_records(&s);
    assert!(
        s["final_controller"]
            .as_str()
            .is_some_and(|c| c.starts_with('u')),
        "{s}"
    );
    let max = s["max_abs_state"].as_array().expect("max_abs_state array");
    assert_eq!(max.len(), 4);
    assert!(
        max.iter()
            .all(|v| v.as_f64().is_some_and(|x| x.is_finite() && x >= 0.0)),
        "{s}"
    );
    let settle = &s["settle_time_s"];
    assert!(
        settle.is_null() || settle.as_f64().is_some_and(|t| (0.0..=6.0).contains(&t)),
        "{s}"
    );

    // trajectory.csv
    let csv = read(&out.join("trajectory.csv"));
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("time_s,theta_m,omega_m,theta_l,omega_l,active,V1,V2,V3,V4,V5,threshold,torque")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|f| {
                    f.parse::<f64>()
                        .unwrap_or_else(|e| panic!("field `{f}` of `{l}`: {e}"))
                })
                .collect()
        })
        .collect();
    let ticks = (6.0_f64 * 1000.0) as usize;
    assert_eq!(rows.len(), ticks, "one row per tick (duration * rate)");
    assert_eq!(s["ticks"].as_u64(), Some(ticks as u64));
    assert!(rows.iter().all(|r| r.len() == 13), "13 columns per row");
    assert_eq!(&rows[0][1..5], &[1.0, 0.4, 0.5, 0.1], "first row is x0");
    for (k, r) in rows.iter().enumerate() {
        assert!(
            (r[0] - k as f64 / 1000.0).abs() < 1e-9,
            "row {k}: time {}",
            r[0]
        );
        if k > 0 {
            let dt = r[0] - rows[k - 1][0];
            assert!(
                dt > 0.0 && (dt - 1e-3).abs() < 1e-9,
                "row {k}: time step {dt}"
            );
        }
        assert!(
            (1.0..=5.0).contains(&r[5]) && r[5].fract() == 0.0,
            "row {k}: active {}",
            r[5]
        );
    }

    // The first row's V_i and torque follow from the committed bank: V_i = x0' H_i x0,
    // torque = -K_active x0.
    let bank = supervisor::Bank::<4>::load(&config("bank.toml")).expect("committed bank loads");
    let x0 = nalgebra::Vector4::new(1.0, 0.4, 0.5, 0.1);
    for (i, c) in bank.controllers.iter().enumerate() {
        let v = c.lyapunov(&x0);
        assert!(
            (rows[0][6 + i] - v).abs() <= 1e-9 * v.abs(),
            "V{} = {} != {v}",
            i + 1,
            rows[0][6 + i]
        );
    }
    let active = rows[0][5] as usize - 1;
    assert_eq!(active, bank.healthy, "starts on the healthy controller");
    let u = bank.controllers[active].torque(&x0);
    assert!(
        (rows[0][12] - u).abs() <= 1e-9 * u.abs().max(1.0),
        "torque {} != {u}",
        rows[0][12]
    );
    // Before the onset (tick 1500) the plant is healthy and nothing switches.
    assert!(rows[..1500]
        .iter()
        .all(|r| r[5] as usize - 1 == bank.healthy));
}

#[test]
fn demo_scenario_detects_switches_and_accepts_u2() {
    let tmp = TempDir::new("sim-demo");
    let out = tmp.join("run");
    let stdout = sim(DEMO, &out, &[]);
    assert!(
        stdout.contains("final u2 (mode 2's own controller)"),
        "{stdout}"
    );
    let s = summary(&out);
    assert_eq!(s["algorithm"], 2, "the demo scenario runs Algorithm 2");
    let det = s["detection_time_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("the demo must detect the fault: {s}"));
    assert!(
        det >= 0.5,
        "detection at {det} s precedes the onset at 0.5 s"
    );
    assert!(s["detections"].as_u64().is_some_and(|n| n >= 1), "{s}");
    check_switch_records(&s);
    let switches = s["switches"].as_array().unwrap();
    let why = |w: &Value| w["why"].as_str().unwrap().to_string();
    let switched = switches
        .iter()
        .filter(|w| ["detected", "dwell-expired"].contains(&why(w).as_str()))
        .count();
    assert!(
        switched >= 2,
        "at least two switches (detected / dwell-expired): {s}"
    );
    assert!(
        switches.iter().any(|w| why(w) == "accepted"),
        "at least one acceptance: {s}"
    );
    assert!(
        switches.first().is_some_and(|w| why(w) == "detected"),
        "the first record is a detection: {s}"
    );
    assert!(num(&switches[0], "time_s") >= det - 1e-12, "{s}");
    assert_eq!(s["final_controller"], "u2", "{s}");
    assert_eq!(s["final_controller_matches_fault"], true, "{s}");

    // The trajectory's active column agrees with the final controller.
    let csv = read(&out.join("trajectory.csv"));
    let last = csv.lines().last().unwrap();
    assert_eq!(
        last.split(',').nth(5),
        Some("2"),
        "last row runs u2: {last}"
    );
    assert_eq!(csv.lines().count(), 10_001, "header + 10 s at 1 kHz");
}

#[test]
fn algorithm_override_is_recorded() {
    let tmp = TempDir::new("sim-alg");
    for alg in ["1", "2"] {
        let out = tmp.join(&format!("alg{alg}"));
        let stdout = sim(DEMO, &out, &["--algorithm", alg]);
        assert!(stdout.contains(&format!("| algorithm-{alg} |")), "{stdout}");
        let s = summary(&out);
        assert_eq!(s["algorithm"].as_u64(), alg.parse().ok(), "{s}");
        assert_eq!(s["strategy"], format!("algorithm-{alg}"), "{s}");
        check_switch_records(&s);
        // Algorithm 1 never prunes.
        if alg == "1" {
            assert!(
                s["switches"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .all(|w| w["why"] != "pruned"),
                "{s}"
            );
        }
    }
    let o = hil([
        "sim",
        DEMO,
        "--algorithm",
        "3",
        "--out",
        tmp.join("alg3").to_str().unwrap(),
    ]);
    common::bad_input(&o);
    assert!(!tmp.join("alg3").exists(), "nothing written on bad input");
}

#[test]
fn default_output_directory_is_runs_scenario_alg() {
    let tmp = TempDir::new("sim-default-out");
    ok(&hil_in(tmp.path(), ["sim", PAPER]));
    assert!(tmp
        .join("runs/paper-case1-algorithm-1/summary.json")
        .is_file());
    assert!(tmp
        .join("runs/paper-case1-algorithm-1/trajectory.csv")
        .is_file());
    ok(&hil_in(tmp.path(), ["sim", PAPER, "--algorithm", "2"]));
    assert_eq!(
        summary(&tmp.join("runs/paper-case1-algorithm-2"))["algorithm"],
        2
    );
}

#[test]
fn simulation_is_deterministic() {
    let tmp = TempDir::new("sim-determinism");
    for scenario in [DEMO, PAPER] {
        let a = tmp.join("a");
        let b = tmp.join("b");
        sim(scenario, &a, &[]);
        sim(scenario, &b, &[]);
        for file in ["summary.json", "trajectory.csv"] {
            let x = std::fs::read(a.join(file)).unwrap();
            let y = std::fs::read(b.join(file)).unwrap();
            assert!(
                x == y,
                "{file} of {scenario} differs between two identical runs"
            );
        }
        std::fs::remove_dir_all(&a).unwrap();
        std::fs::remove_dir_all(&b).unwrap();
    }
}

#[test]
fn every_shipped_scenario_runs() {
    let tmp = TempDir::new("sim-all");
    let dir = config("scenarios");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.retain(|p| p.extension().is_some_and(|e| e == "toml"));
    names.sort();
    assert!(names.len() >= 2, "scenarios in {}", dir.display());
    for path in names {
        let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
        let out = tmp.join(&stem);
        sim(path.to_str().unwrap(), &out, &[]);
        let s = summary(&out);
        assert!(
            s["scenario"].as_str().is_some_and(|n| !n.is_empty()),
            "{stem}: {s}"
        );
        if let (Some(t), Some(onset)) = (
            s["detection_time_s"].as_f64(),
            s["fault"]["onset_s"].as_f64(),
        ) {
            assert!(
                t >= onset,
                "{stem}: detection at {t} s before the onset at {onset} s"
            );
        }
    }
}

/// The final line says why the final controller is not the fault's own: a run that ends in
/// its dwell, a fault never detected.
#[test]
fn the_final_line_says_why_the_controller_is_not_the_faults_own() {
    let tmp = TempDir::new("sim-final");
    for (rel, from, to, says) in [
        (
            "scenarios/paper-case1.toml",
            "duration_s = 6.0",
            // Switched to u2 at 1.929 s for a 7 ms dwell.
            "duration_s = 1.932",
            "final u2 (not mode 1's own controller: still in its dwell at the end of the run)",
        ),
        (
            "scenarios/case4-actuator-gain.toml",
            "c = 35.0",
            "c = 30.0",
            "final u5 (not mode 4's own controller: the fault was never detected)",
        ),
    ] {
        let text = common::shipped_scenario_text(rel);
        let scenario = tmp.join("s.toml");
        std::fs::write(&scenario, common::replace_once(&text, from, to)).unwrap();
        let out = tmp.join("run");
        let stdout = sim(scenario.to_str().unwrap(), &out, &[]);
        assert!(stdout.contains(says), "{stdout}");
        assert_eq!(summary(&out)["final_controller_matches_fault"], false);
    }
}
