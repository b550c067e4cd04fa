//! `hil dwell`: the paper's worked dwell schedules (section 5) and its argument errors.

mod common;

use common::{bad_input, hil, ok, round4};

const ALG1_RATES: &str = "6.2893,18.8439,1.4031";
const ALG2_RATES: &str = "6.2893,1.4031";

fn dwell(extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "dwell",
        "--controllers",
        "5",
        "--beta",
        "6.5",
        "--chi",
        "1",
        "--start",
        "2.343",
    ];
    args.extend_from_slice(extra);
    hil(args)
}

/// The dwell column of every step row and the time of the "next candidate applied" line.
fn parse_table(out: &str) -> (Vec<f64>, Option<f64>) {
    let mut dwells = Vec::new();
    let mut next = None;
    for line in out.lines() {
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.len() == 5 && cols[0].parse::<usize>().is_ok() {
            dwells.push(
                cols[3]
                    .parse::<f64>()
                    .unwrap_or_else(|e| panic!("dwell column of `{line}`: {e}")),
            );
        }
        if let Some(rest) = line.strip_prefix("next candidate applied for t >= ") {
            let t = rest.trim_end_matches(" s").trim();
            next = Some(
                t.parse::<f64>()
                    .unwrap_or_else(|e| panic!("time in `{line}`: {e}")),
            );
        }
    }
    (dwells, next)
}

#[test]
fn algorithm1_example_prints_the_papers_dwells() {
    let out = ok(&dwell(&["--rates", ALG1_RATES]));
    let (dwells, next) = parse_table(&out);
    assert_eq!(dwells, vec![0.0245, 0.0020, 0.3750], "{out}");
    assert_eq!(next, Some(2.7445), "{out}");
    // The table prints the applied-at times too: 2.343, 2.3675, 2.3695.
    let starts: Vec<&str> = out
        .lines()
        .filter_map(|l| l.split_whitespace().nth(4))
        .filter(|s| s.starts_with("2."))
        .collect();
    assert_eq!(starts, vec!["2.3430", "2.3675", "2.3695"], "{out}");
}

#[test]
fn algorithm2_example_prints_the_papers_dwells() {
    let out = ok(&dwell(&["--rates", ALG2_RATES]));
    let (dwells, next) = parse_table(&out);
    assert_eq!(dwells, vec![0.0245, 0.0269], "{out}");
    assert_eq!(next, Some(2.3944), "{out}");
}

fn json(rates: &str) -> serde_json::Value {
    let out = ok(&dwell(&["--rates", rates, "--json"]));
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("--json output is not JSON ({e}):\n{out}"))
}

fn json_dwells(v: &serde_json::Value) -> Vec<f64> {
    v["steps"]
        .as_array()
        .expect("steps array")
        .iter()
        .map(|s| round4(s["dwell_s"].as_f64().expect("numeric dwell_s")))
        .collect()
}

#[test]
fn json_form_matches_the_table() {
    let v = json(ALG1_RATES);
    assert_eq!(v["controllers"].as_u64(), Some(5), "{v}");
    assert_eq!(v["beta"].as_f64(), Some(6.5), "{v}");
    assert_eq!(v["chi"].as_f64(), Some(1.0), "{v}");
    assert_eq!(json_dwells(&v), vec![0.0245, 0.0020, 0.3750], "{v}");
    assert_eq!(v["final_start_s"].as_f64().map(round4), Some(2.7445), "{v}");
    let steps = v["steps"].as_array().unwrap();
    let idx: Vec<u64> = steps.iter().map(|s| s["step"].as_u64().unwrap()).collect();
    assert_eq!(idx, vec![0, 1, 2]);
    let rates: Vec<f64> = steps.iter().map(|s| s["rate"].as_f64().unwrap()).collect();
    assert_eq!(rates, vec![6.2893, 18.8439, 1.4031]);
    // B_s = beta / (M - 2 - s) - 1 for chi = 1.
    let budgets: Vec<f64> = steps
        .iter()
        .map(|s| s["budget"].as_f64().unwrap())
        .collect();
    for (b, want) in budgets
        .iter()
        .zip([6.5 / 3.0 - 1.0, 6.5 / 2.0 - 1.0, 6.5 - 1.0])
    {
        assert!((b - want).abs() < 1e-12, "budget {b} != {want}");
    }
    // Each step starts where the previous one's dwell ends.
    let mut t = 2.343;
    for s in steps {
        assert!((s["start_s"].as_f64().unwrap() - t).abs() < 1e-12, "{s}");
        t += s["dwell_s"].as_f64().unwrap();
    }
    assert!((v["final_start_s"].as_f64().unwrap() - t).abs() < 1e-12);

    let v = json(ALG2_RATES);
    assert_eq!(json_dwells(&v), vec![0.0245, 0.0269], "{v}");
    assert_eq!(v["final_start_s"].as_f64().map(round4), Some(2.3944), "{v}");
}

#[test]
fn last_candidate_has_no_dwell_limit() {
    // M = 5: the 4th candidate (s = M - 2) is unbounded; JSON has nulls, the table says so.
    let out = ok(&dwell(&["--rates", "1,1,1,1", "--json"]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let last = &v["steps"][3];
    assert!(last["budget"].is_null() && last["dwell_s"].is_null(), "{v}");
    let out = ok(&dwell(&["--rates", "1,1,1,1"]));
    assert!(out.contains("unbounded") && out.contains("none"), "{out}");
    assert!(!out.contains("next candidate applied"), "{out}");
}

#[test]
fn inadmissible_beta_names_the_bound() {
    let o = hil([
        "dwell",
        "--controllers",
        "5",
        "--beta",
        "6.0",
        "--rates",
        ALG1_RATES,
    ]);
    let err = bad_input(&o);
    assert!(err.contains("beta = 6 is not admissible"), "{err}");
    // The admissible bound for M = 5, chi = 1 is max(3 * 2, 3 * 2) = 6.
    assert!(
        err.trim_end().ends_with("= 6"),
        "message should name the bound 6:\n{err}"
    );
    assert!(o.stdout.is_empty(), "nothing on stdout on error");
}

#[test]
fn non_positive_controller_counts_are_rejected() {
    for m in ["0", "-3"] {
        let err = bad_input(&hil([
            "dwell",
            "--controllers",
            m,
            "--beta",
            "6.5",
            "--rates",
            "1",
        ]));
        assert!(
            err.contains("--controllers") && err.contains(&format!("got {m}")),
            "{err}"
        );
    }
    // M = 2 is positive but too few for (14).
    let err = bad_input(&hil([
        "dwell",
        "--controllers",
        "2",
        "--beta",
        "6.5",
        "--rates",
        "1",
    ]));
    assert!(
        err.contains("at least 3 controllers") && err.contains("M = 2"),
        "{err}"
    );
}

#[test]
fn empty_or_missing_rates_are_rejected() {
    let err = bad_input(&hil([
        "dwell",
        "--controllers",
        "5",
        "--beta",
        "6.5",
        "--rates",
        "",
    ]));
    assert!(err.contains("--rates"), "{err}");
    let err = bad_input(&hil(["dwell", "--controllers", "5", "--beta", "6.5"]));
    assert!(err.contains("no candidate growth rate"), "{err}");
}

#[test]
fn negative_rate_is_rejected_with_its_position() {
    let err = bad_input(&hil([
        "dwell",
        "--controllers",
        "5",
        "--beta",
        "6.5",
        "--rates",
        "6.2893,-2",
    ]));
    assert!(
        err.contains("growth rate #2") && err.contains("got -2"),
        "{err}"
    );
    let err = bad_input(&hil([
        "dwell",
        "--controllers",
        "5",
        "--beta",
        "6.5",
        "--rates",
        "0",
    ]));
    assert!(
        err.contains("growth rate #1") && err.contains("positive"),
        "{err}"
    );
}

#[test]
fn too_many_rates_are_rejected() {
    let err = bad_input(&hil([
        "dwell",
        "--controllers",
        "5",
        "--beta",
        "6.5",
        "--rates",
        "1,2,3,4,5",
    ]));
    assert!(
        err.contains("5 candidates") && err.contains("M - 1 = 4"),
        "{err}"
    );
}

#[test]
fn chi_below_one_and_bad_start_are_rejected() {
    let err = bad_input(&hil([
        "dwell",
        "--controllers",
        "5",
        "--beta",
        "6.5",
        "--chi",
        "0.5",
        "--rates",
        "1",
    ]));
    assert!(err.contains("chi") && err.contains("0.5"), "{err}");
    let err = bad_input(&hil([
        "dwell",
        "--controllers",
        "5",
        "--beta",
        "6.5",
        "--rates",
        "1",
        "--start",
        "inf",
    ]));
    assert!(err.contains("--start"), "{err}");
}
