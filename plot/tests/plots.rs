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

/// The plotting area of a one-chart SVG: the extent of its light grid lines (vertical ones
/// span the area's height, horizontal ones its width), as (x0, y0, x1, y1) in pixels.
fn plot_area(svg: &str) -> (f64, f64, f64, f64) {
    let attr = |line: &str, name: &str| -> f64 {
        let key = format!(" {name}=\"");
        let i = line.find(&key).unwrap() + key.len();
        line[i..].split('"').next().unwrap().parse().unwrap()
    };
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for l in svg
        .lines()
        .filter(|l| l.starts_with("<line opacity=\"0.1\""))
    {
        for (x, y) in [("x1", "y1"), ("x2", "y2")] {
            x0 = x0.min(attr(l, x));
            x1 = x1.max(attr(l, x));
            y0 = y0.min(attr(l, y));
            y1 = y1.max(attr(l, y));
        }
    }
    assert!(x0 < x1 && y0 < y1, "no grid lines in the SVG");
    (x0, y0, x1, y1)
}

/// Every polyline of `stroke` (e.g. "#0072B2"), as its points.
fn polylines(svg: &str, stroke: &str) -> Vec<Vec<(f64, f64)>> {
    svg.lines()
        .filter(|l| l.starts_with("<polyline") && l.contains(&format!("stroke=\"{stroke}\"")))
        .map(|l| {
            let i = l.find("points=\"").unwrap() + 8;
            l[i..]
                .split('"')
                .next()
                .unwrap()
                .split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect()
        })
        .collect()
}

/// A run with bursts of late ticks as a real-time run records them (the row repeats the
/// state; V, threshold and torque NaN), the plant's `.hlog` of round trips written by the
/// runtime's own writer, and the verdict's limits in summary.json.
fn write_realtime_run(dir: &Path) {
    write_run(dir, 1, 1.0);
    let path = dir.join("trajectory.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let k = i as i64 - 1;
        if (100..110).contains(&k) || k == 300 || k == 301 || k == 450 {
            let f: Vec<&str> = line.split(',').collect();
            // time, 4 states, active, then V1..V3, threshold, torque.
            let kept = f[..6].join(",");
            writeln!(out, "{kept},NaN,NaN,NaN,NaN,NaN").unwrap();
        } else {
            writeln!(out, "{line}").unwrap();
        }
    }
    std::fs::write(&path, out).unwrap();
    let summary = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    let summary = summary.trim_end().trim_end_matches('}').to_string()
        + r#",
  "runtime": { "verdict": { "limits": {
    "round_trip_p999_us": 250.0, "round_trip_p99_us": 100.0, "round_trip_max_us": null,
    "supervisor_p99_us": 10.0, "max_late_ticks": 0 } } }
}
"#;
    std::fs::write(dir.join("summary.json"), summary).unwrap();
    let (writer, mut recorders) = runtime::telemetry::HlogWriter::start(
        &dir.join("plant-emulator.hlog"),
        &["round_trip", "clock_lateness"],
        0,
    )
    .unwrap();
    // 20 000 round trips of 10..30 µs in two intervals, and one of 900 µs.
    for k in 0..20_000u64 {
        recorders[0].record(10_000 + (k * 7919) % 20_000);
        recorders[1].record(50_000);
        if k == 10_000 {
            recorders[0].rotate(1_000_000_000);
        }
    }
    recorders[0].record(900_000);
    for r in recorders {
        r.finish(2_000_000_000);
    }
    writer.finish().unwrap();
}

#[test]
fn late_ticks_are_marked_gaps_inside_the_axes_and_the_latency_has_its_budget() {
    let d = tmp("late");
    let dir = d.join("rt");
    write_realtime_run(&dir);
    let run = Run::load(&dir).unwrap();
    // write_run has one NaN torque already (tick 7).
    assert_eq!(
        run.late_bursts(),
        [(0.007, 1), (0.1, 10), (0.3, 2), (0.45, 1)]
    );
    let out = d.join("figs");
    let files = plot::all(&[run], &out).unwrap();
    let svg = check_pair(&files, &out.join("fig2"));
    let (x0, y0, x1, y1) = plot_area(&svg);
    let inside =
        |&(x, y): &(f64, f64)| x >= x0 - 1.0 && x <= x1 + 1.0 && y >= y0 - 1.0 && y <= y1 + 1.0;
    // V (blue) and the threshold (vermillion): every polyline inside the axes, except the
    // legend's samples, which are horizontal and above them.
    let mut data = 0;
    for stroke in ["#0072B2", "#D55E00"] {
        for line in polylines(&svg, stroke) {
            let legend = line.iter().all(|p| p.1 == line[0].1 && p.1 < y0);
            if !legend {
                assert!(
                    line.iter().all(inside),
                    "{stroke}: {line:?} leaves the axes {:?}",
                    (x0, y0, x1, y1)
                );
                data += 1;
            }
        }
    }
    // V is cut at each burst of V-less late ticks: at least four pieces (three bursts), the threshold
    // as well (plus its inf at the detector resets).
    assert!(data >= 8, "{data} data polylines");
    // The late ticks' rug: one mark per burst, at the bottom of the axes.
    let rug: Vec<_> = polylines(&svg, "#CC3311")
        .into_iter()
        .filter(|l| !l.iter().all(|p| p.1 == l[0].1))
        .collect();
    assert_eq!(rug.len(), 4, "{rug:?}");
    for mark in &rug {
        assert!(mark.iter().all(inside), "{mark:?}");
        assert!(
            mark.iter().all(|p| p.1 >= y1 - 0.06 * (y1 - y0) - 1.0),
            "at the bottom: {mark:?}"
        );
    }
    assert!(
        svg.contains("late tick, no sample (14)"),
        "the legend counts them"
    );
    for stem in ["fig3", "active"] {
        let s = check_pair(&files, &out.join(stem));
        assert!(s.contains("late tick, no sample (14)"), "{stem}");
    }

    // The latency figure: p50 ... p99.99 and the max (20 001 samples: no p99.999), the
    // budget lines of the verdict across the axes.
    let lat = check_pair(&files, &out.join("latency"));
    assert!(
        lat.contains("budget p99.9 ≤ 250 µs") && lat.contains("budget p99 ≤ 100 µs"),
        "{lat}"
    );
    assert!(lat.contains("20001 round trips, max 900"), "{lat}");
    let (lx0, ly0, lx1, ly1) = plot_area(&lat);
    let budget: Vec<_> = polylines(&lat, "#CC3311")
        .into_iter()
        .filter(|l| l.len() >= 2 && l[0].1 >= ly0 && l[0].1 <= ly1)
        .collect();
    // Two dashed lines from their percentile's column to the right end of the axes.
    let mut ys: Vec<f64> = budget.iter().map(|l| l[0].1).collect();
    ys.dedup();
    assert_eq!(ys.len(), 2, "{budget:?}");
    let span = |y: f64| {
        let xs = budget
            .iter()
            .filter(|l| l[0].1 == y)
            .flat_map(|l| l.iter().map(|p| p.0));
        let (lo, hi) = xs.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
        (lo, hi)
    };
    let mut starts = Vec::new();
    for &y in &ys {
        let (lo, hi) = span(y);
        assert!(
            lo > lx0 + 100.0 && hi >= lx1 - 20.0,
            "budget at y {y} spans {lo}..{hi} of {lx0}..{lx1}"
        );
        starts.push((y, lo));
    }
    // The higher line (smaller pixel y: 250 µs, p99.9) starts further right than p99's.
    starts.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(starts[0].1 > starts[1].1 + 50.0, "{starts:?}");
    // A simulation (no .hlog) has no latency figure.
    std::fs::remove_file(dir.join("plant-emulator.hlog")).unwrap();
    let files = plot::all(&[Run::load(&dir).unwrap()], &d.join("sim")).unwrap();
    assert!(
        !files
            .iter()
            .any(|f| f.to_string_lossy().contains("latency")),
        "{files:?}"
    );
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
