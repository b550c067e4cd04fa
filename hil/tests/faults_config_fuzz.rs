//! Fuzzing of the configuration loaders on stable, with proptest: TOML-ish mutations of the
//! shipped plant, bank and scenario files through `PlantConfig::from_str`, `Bank::parse` and
//! `Scenario::parse` never panic, and every refusal is a located error (the file, and a line
//! or a key).
//!
//! Bounded cases for CI; more with `PROPTEST_CASES=5000 cargo test -p hil --test
//! faults_config_fuzz`.

mod common;

use std::path::{Path, PathBuf};

use proptest::prelude::*;

/// Keys whose huge values are a known, open defect: none (the detector window, found by this
/// fuzzer, is now bounded by the run's duration).
const KNOWN_PANICS: [&str; 0] = [];

/// Found by this fuzzer: `detector.window_s = 1e308` overflowed in `Detector::new` and a large
/// finite window aborted on allocating its ring; the scenario now bounds it by `duration_s`.
#[test]
fn huge_detector_window_is_refused() {
    let path = common::config("scenarios/bench-switching.toml");
    let text = common::read(&path).replace("window_s = 0.25", "window_s = 1e308");
    let err = hil::scenario::Scenario::<4>::parse(&path, &text).expect_err("refused");
    assert_eq!(err.key.as_deref(), Some("detector.window_s"), "{err}");
}

#[derive(Debug, Clone, Copy)]
enum Loader {
    Plant,
    Bank,
    Scenario,
}

fn files() -> Vec<(Loader, PathBuf, String)> {
    let mut out = Vec::new();
    let c = common::config;
    out.push((
        Loader::Plant,
        c("plant.toml"),
        common::read(&c("plant.toml")),
    ));
    out.push((Loader::Bank, c("bank.toml"), common::read(&c("bank.toml"))));
    let dir = c("scenarios");
    let mut scenarios: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    scenarios.sort();
    for p in scenarios {
        let text = common::read(&p);
        out.push((Loader::Scenario, p, text));
    }
    out
}

fn load(loader: Loader, path: &Path, text: &str) -> Result<(), runtime::config::ConfigError> {
    match loader {
        Loader::Plant => plant_emulator::config::PlantConfig::from_str(path, text).map(|_| ()),
        Loader::Bank => supervisor::Bank::<4>::parse(path, text).map(|_| ()),
        Loader::Scenario => hil::scenario::AnyScenario::parse(path, text).map(|_| ()),
    }
}

/// An edit of one `key = value` line, or of the text around it.
#[derive(Debug, Clone)]
enum Edit {
    Value(String),
    DropLine,
    DuplicateLine,
    RenameKey(String),
    Insert(String),
    TruncateHere,
}

fn edit() -> impl Strategy<Value = Edit> {
    let value = prop_oneof![
        Just("nan"),
        Just("inf"),
        Just("-inf"),
        Just("-1.0"),
        Just("0"),
        Just("0.0"),
        Just("1e308"),
        Just("-1e308"),
        Just("5e-324"),
        Just("18446744073709551615"),
        Just("-9223372036854775808"),
        Just("\"\""),
        Just("\"x\""),
        Just("[]"),
        Just("[1.0]"),
        Just("[nan, nan, nan, nan]"),
        Just("[[1.0, 2.0], [3.0]]"),
        Just("{}"),
        Just("true"),
        Just("1979-05-27"),
    ]
    .prop_map(String::from);
    prop_oneof![
        4 => value.prop_map(Edit::Value),
        1 => Just(Edit::DropLine),
        1 => Just(Edit::DuplicateLine),
        1 => "[a-z_]{1,10}".prop_map(Edit::RenameKey),
        1 => "[\\[\\]{}=,.#\"' a-z0-9\n]{1,10}".prop_map(Edit::Insert),
        1 => Just(Edit::TruncateHere),
    ]
}

fn apply(text: &str, at: f64, e: &Edit) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let kv: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].contains(" = ") && !lines[i].trim_start().starts_with('#'))
        .collect();
    if kv.is_empty() {
        return text.to_string();
    }
    let i = kv[((kv.len() as f64 * at) as usize).min(kv.len() - 1)];
    let key = lines[i].split(" = ").next().unwrap_or("").to_string();
    if KNOWN_PANICS.contains(&key.trim()) {
        return text.to_string();
    }
    match e {
        Edit::Value(v) => lines[i] = format!("{key} = {v}"),
        Edit::DropLine => {
            lines.remove(i);
        }
        Edit::DuplicateLine => {
            let l = lines[i].clone();
            lines.insert(i, l);
        }
        Edit::RenameKey(k) => {
            let rest = lines[i][key.len()..].to_string();
            lines[i] = format!("{k}{rest}");
        }
        Edit::Insert(s) => {
            let l = &lines[i];
            let mid = l.len() / 2;
            let mid = (0..=mid)
                .rev()
                .find(|&m| l.is_char_boundary(m))
                .unwrap_or(0);
            lines[i] = format!("{}{s}{}", &l[..mid], &l[mid..]);
        }
        Edit::TruncateHere => lines.truncate(i),
    }
    lines.join("\n") + "\n"
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn loaders_never_panic_and_locate_every_error(
        file in 0usize..64,
        edits in proptest::collection::vec((0.0f64..1.0, edit()), 1..4),
    ) {
        let all = files();
        let (loader, path, text) = &all[file % all.len()];
        let mut text = text.clone();
        for (at, e) in &edits {
            text = apply(&text, *at, e);
        }
        let lines = text.lines().count() + 1;
        match load(*loader, path, &text) {
            Ok(()) => {}
            Err(e) => {
                let shown = e.to_string();
                prop_assert!(!e.message.is_empty(), "{shown}");
                // An edited `plant`/`bank` path is the scenario's error, at that key's line.
                prop_assert!(e.file == *path || e.file.exists(), "{shown}");
                prop_assert!(e.line.is_some() || e.key.is_some(), "unlocated: {shown}");
                if e.file == *path {
                    if let Some(l) = e.line {
                        prop_assert!(l >= 1 && l <= lines, "{shown}: line past the end ({lines})");
                    }
                }
                prop_assert!(!shown.contains('\n'), "one line per error: {shown}");
            }
        }
    }
}
