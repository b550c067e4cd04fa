//! Every figure from small synthetic run directories (the format of the `record` crate).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plot::{PlotError, Run};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("plot-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A run of `n` samples at 1 kHz with 3 controllers: u3 active, a fault at 0.1 s, a detection
/// at 0.2 s (threshold inf there), then u1; one NaN torque.
fn write_run(dir: &Path, algorithm: u8, scale: f64) {
    std::fs::create_dir_all(dir).unwrap();
    let n = 500;
    let mut csv =
        String::from("time_s,theta_m,omega_m,theta_l,omega_l,active,V1,V2,V3,threshold,torque\n");
    for k in 0..n {
        let t = k as f64 * 0.001;
        let e = (-3.0 * t).exp() * scale;
        let active = if k < 200 { 3 } else { 1 };
        let thr = if k == 0 || k == 200 {
            "inf".to_string()
        } else {
            format!("{}", 2.0 * e)
        };
        let torque = if k == 7 {
            "NaN".to_string()
        } else {
            format!("{}", -e)
        };
        writeln!(
            csv,
            "{t},{},{},{},{},{active},{},{},{},{thr},{torque}",
            e * (20.0 * t).cos(),
            -e,
            0.5 * e,
            0.1 * e * (10.0 * t).sin(),
            e,
            2.0 * e,
            1.5 * e
        )
        .unwrap();
    }
    std::fs::write(dir.join("trajectory.csv"), csv).unwrap();
    let summary = format!(
        r#"{{
  "scenario": "synthetic",
  "algorithm": {algorithm},
  "strategy": "algorithm-{algorithm}",
  "policy": "pessimistic",
  "detector_reference": "activation",
  "rate_hz": 1000.0,
  "duration_s": 0.5,
  "ticks": {n},
  "fault": {{ "mode": 1, "name": "friction", "value": {{ "b": 11.69 }}, "onset_s": 0.1 }},
  "detection_time_s": 0.2,
  "detections": 1,
  "switches": [
    {{ "time_s": 0.2, "tick": 200, "controller": "u1", "dwell_s": 0.05, "dwell_ticks": 50, "why": "detected" }},
    {{ "time_s": 0.25, "tick": 250, "controller": "u1", "dwell_s": 0.05, "dwell_ticks": 50, "why": "accepted" }},
    {{ "time_s": 0.25, "tick": 250, "controller": "u2", "dwell_s": null, "dwell_ticks": null, "why": "pruned" }}
  ],
  "final_controller": "u1",
  "final_controller_matches_fault": true,
  "max_abs_state": [1.0, 1.0, 0.5, 0.1],
  "settle_time_s": null
}}
"#
    );
    std::fs::write(dir.join("summary.json"), summary).unwrap();
}

fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert!(b.len() > 100, "{} is too small", path.display());
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR");
    let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
    (w, h)
}

fn svg_text(path: &Path) -> String {
    let s = std::fs::read_to_string(path).unwrap();
    assert!(s.contains("<svg"), "{} is not an SVG", path.display());
    s
}

/// The `width`/`height` attributes of the root <svg> element.
fn svg_size(s: &str) -> (u32, u32) {
    let attr = |name: &str| -> u32 {
        let key = format!("{name}=\"");
        let i = s.find(&key).unwrap() + key.len();
        s[i..].split('"').next().unwrap().parse().unwrap()
    };
    (attr("width"), attr("height"))
}

fn check_pair(files: &[PathBuf], stem: &Path) -> String {
    let svg = plot::with_ext(stem, "svg");
    let png = plot::with_ext(stem, "png");
    assert!(files.contains(&svg) && files.contains(&png), "{files:?}");
    let text = svg_text(&svg);
    assert_eq!(png_size(&png), svg_size(&text), "{}", png.display());
    text
}

fn two_runs(root: &Path) -> Vec<Run> {
    write_run(&root.join("a1"), 1, 1.0);
    write_run(&root.join("a2"), 2, 0.8);
    vec![
        Run::load(root.join("a1")).unwrap(),
        Run::load(root.join("a2"))
            .unwrap()
            .with_label("standard FI"),
    ]
}

#[test]
fn load_reads_the_record() {
    let d = tmp("load");
    write_run(&d.join("r"), 2, 1.0);
    let r = Run::load(d.join("r")).unwrap();
    assert_eq!(r.label, "Algorithm 2");
    assert_eq!(r.scenario, "synthetic");
    assert_eq!(r.algorithm, Some(2));
    assert_eq!(r.t.len(), 500);
    assert_eq!(r.x.len(), 500);
    assert_eq!(r.controllers(), 3);
    assert!(r.v.iter().all(|v| v.len() == 500));
    assert_eq!(r.active[0], 3);
    assert_eq!(r.active[499], 1);
    assert_eq!(r.v_active(0), r.v[2][0]);
    assert!(r.threshold[0].is_infinite() && r.threshold[200].is_infinite());
    assert!(r.torque[7].is_nan());
    assert_eq!(r.onset_s, Some(0.1));
    assert_eq!(r.detection_time_s, Some(0.2));
    assert_eq!(r.switches.len(), 3);
    assert_eq!(
        r.switches[2],
        (0.25, "u2".to_string(), "pruned".to_string())
    );
    assert_eq!(r.dir, d.join("r"));
}

#[test]
fn fig2_writes_svg_and_png() {
    let d = tmp("fig2");
    let runs = two_runs(&d);
    let stem = d.join("out").join("fig2");
    let files = plot::fig2(&runs[0], &stem).unwrap();
    assert_eq!(files.len(), 2);
    let svg = check_pair(&files, &stem);
    for label in [
        "Fault detection",
        "V of the active controller",
        "threshold",
        "fault onset",
        "detection",
        "time t [s]",
    ] {
        assert!(svg.contains(label), "fig2 SVG lacks {label:?}");
    }
}

#[test]
fn fig3_has_every_state_and_run_label() {
    let d = tmp("fig3");
    let runs = two_runs(&d);
    let stem = d.join("fig3");
    let files = plot::fig3(&runs, &stem).unwrap();
    let svg = check_pair(&files, &stem);
    for label in [
        "theta_m",
        "omega_m",
        "theta_l",
        "omega_l",
        "Algorithm 1",
        "standard FI",
    ] {
        assert!(svg.contains(label), "fig3 SVG lacks {label:?}");
    }
}

#[test]
fn active_controller_plot() {
    let d = tmp("active");
    let runs = two_runs(&d);
    let stem = d.join("active");
    let files = plot::active_controller(&runs, &stem).unwrap();
    let svg = check_pair(&files, &stem);
    for label in [
        "u1",
        "u3",
        "Algorithm 1",
        "standard FI",
        "detected",
        "pruned",
    ] {
        assert!(svg.contains(label), "active SVG lacks {label:?}");
    }
}

#[test]
fn all_writes_every_figure() {
    let d = tmp("all");
    let runs = two_runs(&d);
    let out = d.join("figs");
    let files = plot::all(&runs, &out).unwrap();
    for stem in [
        "fig2",
        "fig2-algorithm-1",
        "fig2-standard-fi",
        "fig3",
        "active",
    ] {
        check_pair(&files, &out.join(stem));
    }
    assert_eq!(files.len(), 10);
    assert!(files.iter().all(|f| f.exists()));
}

#[test]
fn percentile_spectrum_plot() {
    let d = tmp("spectrum");
    let qs: [f64; 7] = [0.0, 0.5, 0.9, 0.99, 0.999, 0.9999, 1.0];
    let series: Vec<(String, Vec<(f64, f64)>)> = vec![
        (
            "spin".into(),
            qs.iter().map(|&q| (q, 2.0 + 50.0 * q.powi(8))).collect(),
        ),
        (
            "event".into(),
            qs.iter().map(|&q| (q, 8.0 + 400.0 * q.powi(8))).collect(),
        ),
    ];
    let stem = d.join("lat");
    let files = plot::percentile_spectrum(&series, "tick latency", &stem).unwrap();
    let svg = check_pair(&files, &stem);
    for label in [
        "tick latency",
        "spin",
        "event",
        "50%",
        "90%",
        "99%",
        "99.9%",
        "99.99%",
        "latency",
    ] {
        assert!(svg.contains(label), "spectrum SVG lacks {label:?}");
    }
    let err = plot::percentile_spectrum(&[("x".into(), vec![(1.0, 3.0)])], "t", &stem).unwrap_err();
    assert!(matches!(err, PlotError::NoData { .. }), "{err}");
}

#[test]
fn missing_files_are_named() {
    let d = tmp("missing");
    write_run(&d.join("r"), 1, 1.0);
    std::fs::remove_file(d.join("r").join("summary.json")).unwrap();
    let err = Run::load(d.join("r")).unwrap_err();
    assert!(matches!(err, PlotError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("summary.json"), "{err}");

    let err = Run::load(d.join("nowhere")).unwrap_err();
    assert!(err.to_string().contains("trajectory.csv"), "{err}");
}

#[test]
fn malformed_csv_names_file_and_line() {
    let d = tmp("bad");
    write_run(&d.join("r"), 1, 1.0);
    let p = d.join("r").join("trajectory.csv");
    let mut text = std::fs::read_to_string(&p).unwrap();
    text = text.replacen("\n0.001,", "\n0.001x,", 1);
    std::fs::write(&p, text).unwrap();
    let err = Run::load(d.join("r")).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("trajectory.csv:3:"), "{msg}");
    assert!(msg.contains("time_s"), "{msg}");
}

#[test]
fn empty_input_is_an_error_not_a_panic() {
    let d = tmp("empty");
    assert!(matches!(
        plot::fig3(&[], &d.join("f")),
        Err(PlotError::NoData { .. })
    ));
    assert!(matches!(
        plot::all(&[], &d.join("f")),
        Err(PlotError::NoData { .. })
    ));
}

/// A run of a plant with other states (three, named as the two-mass drive train's record
/// names them): Fig. 3 has one panel per state with the record's names, none of the flexible
/// joint's, and refuses to draw it on one set of axes with a four-state run.
#[test]
fn fig3_names_the_states_of_the_runs_plant() {
    let d = tmp("fig3-three");
    write_run(&d.join("four"), 1, 1.0);
    let three = d.join("three");
    write_run(&three, 1, 1.0);
    // Drop theta_m and rename theta_l: time_s, omega_m, phi, omega_l.
    let csv = std::fs::read_to_string(three.join("trajectory.csv")).unwrap();
    let csv: String = csv
        .lines()
        .map(|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            c.remove(1);
            format!("{}\n", c.join(",").replace("theta_l", "phi"))
        })
        .collect();
    std::fs::write(three.join("trajectory.csv"), csv).unwrap();
    let run = Run::load(&three).unwrap();
    assert_eq!(run.states, ["omega_m", "phi", "omega_l"]);
    let stem = d.join("fig3");
    let files = plot::fig3(std::slice::from_ref(&run), &stem).unwrap();
    let svg = check_pair(&files, &stem);
    for label in ["shaft twist phi", "φ [rad]", "omega_m", "omega_l"] {
        assert!(svg.contains(label), "fig3 SVG lacks {label:?}");
    }
    for label in ["theta_m", "theta_l"] {
        assert!(!svg.contains(label), "fig3 SVG names {label:?}");
    }
    let four = Run::load(d.join("four")).unwrap();
    match plot::fig3(&[four, run], &d.join("mixed")) {
        Err(e) => assert!(e.to_string().contains("different plants"), "{e}"),
        Ok(f) => panic!("drew runs of different plants together: {f:?}"),
    }
}
