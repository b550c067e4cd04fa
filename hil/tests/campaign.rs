//! `hil campaign`: every CSV row is the single `hil sim` of its grid point; a bad spec is
//! refused before any run; `hil compare` and `hil plot` write non-empty figures.

mod common;

use common::{bad_input, config, hil, ok, read, TempDir};
use serde_json::Value;

const DEMO: &str = "scenarios/demo-case2-switching.toml";

fn spec(dir: &TempDir, body: &str) -> std::path::PathBuf {
    let base = config(DEMO);
    let text = format!("name = \"t\"\nbase = {:?}\n{body}", base.to_str().unwrap());
    let p = dir.join("spec.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn csv_rows_equal_single_sim_runs() {
    let dir = TempDir::new("campaign");
    let s = spec(
        &dir,
        "duration_s = 3.0\nmodes = [2]\nvalues = [13.632, 20.0]\nonsets = [0.5]\ninitial_states = [[1.0, 0.4, 0.5, 0.1]]\n\
         strategies = [\"algorithm-1\", \"algorithm-2\", \"standard-fi\"]\npolicies = [\"pessimistic\", \"probability\"]\nfault_free = true\n",
    );
    let out = dir.join("out");
    let text = ok(&hil([
        "campaign",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--threads",
        "2",
    ]));
    assert!(text.contains("runs/s"), "{text}");
    let csv = read(&out.join("runs.csv"));
    // Read back through the record's own type.
    let rows = record::campaign::read_runs(&out.join("runs.csv")).unwrap();
    // 2 values x (2 strategies x 2 policies + FI) + fault-free x 5 = 15.
    assert_eq!(rows.len(), 15, "{csv}");
    assert!(read(&out.join("summary.md")).contains("Corollary 1"));
    // Every row against the equivalent single scenario.
    let base = read(&config(DEMO));
    let plant = config("plant.toml");
    let bank = config("bank.toml");
    for (i, r) in rows.iter().enumerate() {
        let mut sc = base
            .replace(
                "plant = \"../plant.toml\"",
                &format!("plant = {:?}", plant.to_str().unwrap()),
            )
            .replace(
                "bank = \"../bank.toml\"",
                &format!("bank = {:?}", bank.to_str().unwrap()),
            )
            .replace("duration_s = 10.0", "duration_s = 3.0");
        // The fault: drop the base's and write the row's.
        let start = sc.find("[fault]").unwrap();
        let end = sc[start..].find("\n\n").map(|e| start + e).unwrap();
        assert_eq!(
            record::campaign::split_state(&r.x0).unwrap(),
            [1.0, 0.4, 0.5, 0.1],
            "row {i}"
        );
        let fault = if r.mode == "none" {
            String::new()
        } else {
            let (name, value) = r.fault_value.split_once('=').unwrap();
            format!(
                "[fault]\nmode = {}\nonset_s = {:?}\n{name} = {value}",
                r.mode, r.onset_s
            )
        };
        sc.replace_range(start..end, &fault);
        let strategy = &r.strategy;
        sc = sc.replace(
            "[supervisor]\n",
            &format!("[supervisor]\nstrategy = \"{strategy}\"\n"),
        );
        if r.policy != "none" {
            sc = sc.replace(
                "policy = \"probability\"",
                &format!("policy = \"{}\"", r.policy),
            );
        }
        let p = dir.join(&format!("row{i}.toml"));
        std::fs::write(&p, &sc).unwrap();
        let simdir = dir.join(&format!("sim{i}"));
        ok(&hil([
            "sim",
            p.to_str().unwrap(),
            "--out",
            simdir.to_str().unwrap(),
        ]));
        let s: Value = serde_json::from_str(&read(&simdir.join("summary.json"))).unwrap();
        assert_eq!(
            r.detection_time_s,
            s["detection_time_s"].as_f64(),
            "row {i}: {r:?}"
        );
        assert_eq!(r.detected, r.detection_time_s.is_some(), "row {i}");
        assert_eq!(
            r.final_controller,
            s["final_controller"].as_str().unwrap(),
            "row {i}"
        );
        let switches = s["switches"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|w| {
                matches!(
                    w["why"].as_str(),
                    Some("detected" | "dwell-expired" | "last-candidate")
                )
            })
            .count();
        assert_eq!(r.switches, switches, "row {i}");
        assert_eq!(r.settle_time_s, s["settle_time_s"].as_f64(), "row {i}");
        assert_eq!(r.strategy, s["strategy"].as_str().unwrap(), "row {i}");
    }
}

#[test]
fn bad_specs_are_refused_before_any_run() {
    let dir = TempDir::new("campaign-bad");
    let cases = [
        ("modes = []\nvalues = 2\nonsets = [0.5]\ninitial_states = [[1.0, 0.0, 0.0, 0.0]]\nstrategies = [\"algorithm-1\"]\nfault_free = false\n", "modes", "empty"),
        ("modes = [2]\nvalues = 2\nonsets = []\ninitial_states = [[1.0, 0.0, 0.0, 0.0]]\nstrategies = [\"algorithm-1\"]\n", "onsets", "empty"),
        ("modes = [2]\nvalues = 2\nonsets = [0.5]\ninitial_states = [[1.0, 0.0, 0.0, 0.0]]\nstrategies = []\n", "strategies", "empty"),
        ("modes = [2]\nvalues = 2\nonsets = [0.5]\ninitial_states = [[1.0, 0.0, 0.0, 0.0]]\nstrategies = [\"algorithm-3\"]\n", "strategies[0]", "unknown strategy"),
        ("modes = [2]\nvalues = [13.0, 40.0]\nonsets = [0.5]\ninitial_states = [[1.0, 0.0, 0.0, 0.0]]\nstrategies = [\"algorithm-1\"]\n", "values[1]", "outside mode 2"),
        ("modes = [5]\nvalues = 2\nonsets = [0.5]\ninitial_states = [[1.0, 0.0, 0.0, 0.0]]\nstrategies = [\"algorithm-1\"]\n", "modes[0]", "not a fault case"),
    ];
    for (body, key, words) in cases {
        let s = spec(&dir, body);
        let out = dir.join("never");
        let err = bad_input(&hil([
            "campaign",
            s.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]));
        assert!(
            err.contains(&format!("key `{key}`")) && err.contains(words),
            "{body}: {err}"
        );
        assert!(err.contains("spec.toml:"), "names the file and line: {err}");
        assert!(!out.exists(), "nothing ran for {body}");
    }
}

#[test]
fn compare_and_plot_write_nonempty_figures() {
    let dir = TempDir::new("figures");
    let out = dir.join("cmp");
    let text = ok(&hil([
        "compare",
        config("scenarios/demo-case2-switching.toml")
            .to_str()
            .unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(
        text.contains("standard FI") && text.contains("Algorithm 2"),
        "{text}"
    );
    for f in [
        "fig2.png",
        "fig2.svg",
        "fig3.png",
        "fig3.svg",
        "active.png",
        "active.svg",
    ] {
        let bytes = std::fs::read(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(bytes.len() > 1000, "{f} is {} bytes", bytes.len());
        if f.ends_with(".png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f}");
        } else {
            let svg = String::from_utf8(bytes).unwrap();
            assert!(svg.contains("<svg"), "{f}");
        }
    }
    let svg = read(&out.join("fig3.svg"));
    assert!(
        svg.contains("Algorithm 1") && svg.contains("standard FI"),
        "the legend names the strategies"
    );
    // hil plot on one run directory, with a label.
    let plots = dir.join("plots");
    let one = format!("{}=my run", out.join("algorithm-2").display());
    ok(&hil(["plot", &one, "--out", plots.to_str().unwrap()]));
    assert!(read(&plots.join("fig3.svg")).contains("my run"));
}
