//! `hil campaign`: every CSV row is the single `hil sim` of its grid point; a bad spec is
//! refused before any run; four shards merged equal one unsharded run byte for byte, and a
//! merge refuses a missing, a duplicate and a foreign shard; `hil compare` and `hil plot`
//! write non-empty figures.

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

/// A grid of 50 runs: 2 fault cases x 2 values + fault-free, 2 initial states, Algorithms 1
/// and 2 under two policies (one of them random: seeded per grid group) and the baseline.
const SHARD_GRID: &str = "duration_s = 2.0\nmodes = [1, 2]\nvalues = 2\nonsets = [0.5]\n\
    initial_states = [[1.0, 0.4, 0.5, 0.1], [-1.0, 0.0, -0.5, 0.2]]\n\
    strategies = [\"algorithm-1\", \"algorithm-2\", \"standard-fi\"]\n\
    policies = [\"pessimistic\", \"random\"]\nseed = 7\n";

/// `hil campaign merge DIRS --out OUT`.
fn merge(dirs: &[&std::path::Path], out: &std::path::Path) -> std::process::Output {
    let mut args: Vec<String> = vec!["campaign".into(), "merge".into()];
    args.extend(dirs.iter().map(|d| d.display().to_string()));
    args.extend(["--out".into(), out.display().to_string()]);
    hil(args)
}

fn campaign_into(spec: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> String {
    let mut args = vec![
        "campaign".to_string(),
        spec.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--threads".into(),
        "2".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    ok(&hil(args))
}

#[test]
fn four_shards_merged_equal_one_unsharded_run_byte_for_byte() {
    let dir = TempDir::new("campaign-shards");
    let s = spec(&dir, SHARD_GRID);
    let whole = dir.join("whole");
    campaign_into(&s, &whole, &[]);
    let mut shards = Vec::new();
    for i in 0..4 {
        let out = dir.join(&format!("shard{i}"));
        // Shards run with another thread count than the whole: nothing may depend on it.
        let text = ok(&hil([
            "campaign",
            s.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--threads",
            "1",
            "--shard",
            &format!("{i}/4"),
        ]));
        assert!(text.contains("runs/s"), "{text}");
        let rec: Value = serde_json::from_str(&read(&out.join("shard.json"))).unwrap();
        assert_eq!(rec["shard"], i, "{rec}");
        assert_eq!(rec["shards"], 4);
        assert_eq!(rec["grid_size"], 50);
        // Strided: 13, 13, 12, 12 runs, each the grid indices i, i + 4, ...
        let rows = record::campaign::read_runs(&out.join("runs.csv")).unwrap();
        assert_eq!(rows.len(), if i < 2 { 13 } else { 12 }, "shard {i}");
        assert!(rows.iter().all(|r| r.index % 4 == i), "shard {i}");
        assert_eq!(rec["runs"], rows.len());
        assert!(!out.join("summary.md").exists(), "a slice has no summary");
        shards.push(out);
    }
    let whole_rec: Value = serde_json::from_str(&read(&whole.join("shard.json"))).unwrap();
    let shard_rec: Value = serde_json::from_str(&read(&shards[0].join("shard.json"))).unwrap();
    assert_eq!(whole_rec["spec_hash"], shard_rec["spec_hash"]);
    assert_eq!(whole_rec["spec_hash"].as_str().unwrap().len(), 64);
    // In another order than the shards' numbers.
    let merged = dir.join("merged");
    let text = ok(&merge(
        &[&shards[2], &shards[0], &shards[3], &shards[1]],
        &merged,
    ));
    assert!(text.contains("merged 4 shards"), "{text}");
    for f in ["runs.csv", "summary.md"] {
        let (a, b) = (
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(merged.join(f)).unwrap(),
        );
        assert!(a.len() > 1000, "{f}: {} bytes", a.len());
        assert!(
            a == b,
            "{f} differs:\n{}\n---\n{}",
            read(&whole.join(f)),
            read(&merged.join(f))
        );
    }
    assert!(read(&merged.join("summary.md")).contains("50 runs of"));

    // A missing shard is named.
    let err = bad_input(&merge(
        &[&shards[0], &shards[1], &shards[3]],
        &dir.join("never1"),
    ));
    assert!(err.contains("missing shards: 2/4"), "{err}");
    // So is a duplicate.
    let copy = dir.join("copy-of-1");
    std::fs::create_dir_all(&copy).unwrap();
    for f in ["runs.csv", "shard.json"] {
        std::fs::copy(shards[1].join(f), copy.join(f)).unwrap();
    }
    let err = bad_input(&merge(
        &[&shards[0], &shards[1], &copy, &shards[2], &shards[3]],
        &dir.join("never2"),
    ));
    assert!(
        err.contains("duplicate shards: shard 1/4") && err.contains("copy-of-1"),
        "{err}"
    );
    // A shard of another spec (another seed) is foreign, even with the right number.
    let other_dir = TempDir::new("campaign-foreign");
    let other = spec(&other_dir, &SHARD_GRID.replace("seed = 7", "seed = 8"));
    let foreign = dir.join("foreign2");
    campaign_into(&other, &foreign, &["--shard", "2/4"]);
    let err = bad_input(&merge(
        &[&shards[0], &shards[1], &foreign, &shards[3]],
        &dir.join("never3"),
    ));
    assert!(
        err.contains("foreign2") && err.contains("another spec"),
        "{err}"
    );
    for n in ["never1", "never2", "never3"] {
        assert!(!dir.join(n).exists(), "{n}: a refused merge writes nothing");
    }
}

#[test]
fn bad_shards_are_refused() {
    let dir = TempDir::new("campaign-bad-shard");
    let s = spec(&dir, SHARD_GRID);
    for (shard, words) in [
        ("4/4", "numbered from 0"),
        ("0/0", "at least 1"),
        ("x", "expected I/N"),
        ("1/two", "not a whole number"),
        ("-1/4", "not a whole number"),
    ] {
        let out = dir.join("never");
        let o = hil([
            "campaign",
            s.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--shard",
            shard,
        ]);
        assert_eq!(o.status.code(), Some(2), "{shard}: {}", common::stderr(&o));
        let err = common::stderr(&o);
        assert!(
            err.contains(words) && err.contains("--shard"),
            "{shard}: {err}"
        );
        assert!(!out.exists(), "nothing ran for {shard}");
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
