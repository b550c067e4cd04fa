//! Configuration validated before anything starts: every shipped file parses with its loader,
//! and each cross-field rule of a scenario's `[runtime]` and `[budget]` has a test whose error
//! names the file, the line and the key. (The plant, bank and scenario rules, the rate vs the
//! bank's shortest dwell and the matrices H_i symmetric positive definite, are in
//! `bad_input.rs`, through the CLI.)
//!
//! In-process: `Scenario::parse` with the shipped scenario's path, so its relative plant and
//! bank paths resolve to the shipped files; no temporary files.

mod common;

use std::path::{Path, PathBuf};

use common::{config, read};
use hil::scenario::Scenario;

fn toml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            toml_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "toml") {
            out.push(p);
        }
    }
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct DesignFile {
    design: supervisor::design::DesignSettings,
}

#[test]
fn every_shipped_config_file_parses() {
    let mut files = Vec::new();
    toml_files(&common::workspace().join("config"), &mut files);
    files.sort();
    assert!(files.len() >= 10, "{files:?}");
    let mut checked = Vec::new();
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let parent = f
            .parent()
            .unwrap()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let result = match (parent.as_str(), name.as_str()) {
            ("scenarios", _) => hil::scenario::AnyScenario::load(f).map(|_| ()),
            ("campaigns", _) => hil::campaign::AnyCampaign::load(f).map(|_| ()),
            ("two-mass", "plant.toml") => {
                plant_emulator::two_mass::TwoMassConfig::load(f).map(|_| ())
            }
            ("two-mass", "bank.toml") => supervisor::Bank::<3>::load(f).map(|_| ()),
            (_, "plant.toml") => plant_emulator::config::PlantConfig::load(f).map(|_| ()),
            (_, "bank.toml") => supervisor::Bank::<4>::load(f).map(|_| ()),
            (_, "design.toml") => runtime::config::load::<DesignFile>(f).map(|(d, src)| {
                if let Err((key, msg)) = d.design.validate() {
                    panic!("{}", src.error(&format!("design.{key}"), msg));
                }
            }),
            _ => panic!("{}: no loader for this file; add it here", f.display()),
        };
        if let Err(e) = result {
            panic!("shipped file does not load: {e}");
        }
        checked.push(name);
    }
    eprintln!("{} shipped files load: {checked:?}", checked.len());
}

/// The paper scenario with `extra` appended; the error of loading it.
fn scenario_err(extra: &str) -> (runtime::config::ConfigError, String) {
    let path = config("scenarios/paper-case1.toml");
    let text = format!("{}\n{extra}", read(&path));
    let err = Scenario::<4>::parse(&path, &text).expect_err("the edit must be refused");
    (err, text)
}

/// Asserts the error names the scenario file, the key and the line of `needle`.
fn assert_at(extra: &str, key: &str, needle: &str, message: &str) {
    let (err, text) = scenario_err(extra);
    let line = common::line_of(&text, needle);
    assert_eq!(err.file, config("scenarios/paper-case1.toml"), "{err}");
    assert_eq!(err.key.as_deref(), Some(key), "{err}");
    assert_eq!(err.line, Some(line), "{err}");
    assert!(err.message.contains(message), "`{message}` not in: {err}");
    let shown = err.to_string();
    assert!(
        shown.contains(&format!(":{line}: key `{key}`: ")),
        "{shown}"
    );
}

#[test]
fn unedited_paper_scenario_parses() {
    let path = config("scenarios/paper-case1.toml");
    Scenario::<4>::parse(&path, &read(&path)).expect("shipped text");
}

#[test]
fn keep_awake_is_off_unless_asked_and_must_be_a_bool() {
    let path = config("scenarios/paper-case1.toml");
    let shipped = Scenario::<4>::parse(&path, &read(&path)).expect("shipped text");
    assert!(!shipped.runtime.keep_awake);
    let text = format!("{}\n[runtime]\nkeep_awake = true\n", read(&path));
    let on = Scenario::<4>::parse(&path, &text).expect("keep_awake = true");
    assert!(on.runtime.keep_awake);
    let (err, text) = scenario_err("[runtime]\nkeep_awake = \"yes\"\n");
    assert_eq!(
        err.line,
        Some(common::line_of(&text, "keep_awake = \"yes\"")),
        "{err}"
    );
}

#[test]
fn pm_qos_is_on_unless_turned_off_and_must_be_a_bool() {
    let path = config("scenarios/paper-case1.toml");
    let shipped = Scenario::<4>::parse(&path, &read(&path)).expect("shipped text");
    assert!(shipped.runtime.pm_qos);
    let text = format!("{}\n[runtime]\npm_qos = false\n", read(&path));
    let off = Scenario::<4>::parse(&path, &text).expect("pm_qos = false");
    assert!(!off.runtime.pm_qos);
    let (err, text) = scenario_err("[runtime]\npm_qos = 1\n");
    assert_eq!(
        err.line,
        Some(common::line_of(&text, "pm_qos = 1")),
        "{err}"
    );
}

#[test]
fn core_must_exist() {
    for role in ["plant", "bank", "supervisor"] {
        assert_at(
            &format!("[runtime.{role}]\ncore = 4096\n"),
            &format!("runtime.{role}.core"),
            "core = 4096",
            "does not exist",
        );
    }
}

#[test]
fn priority_must_be_a_fifo_priority() {
    for p in [0, 100] {
        assert_at(
            &format!("[runtime.bank]\npriority = {p}\n"),
            "runtime.bank.priority",
            &format!("priority = {p}"),
            "1..=99",
        );
    }
}

#[test]
fn budgets_must_be_positive() {
    for key in [
        "round_trip_p99_us",
        "supervisor_p99_us",
        "round_trip_max_us",
    ] {
        for v in ["0.0", "-5.0", "nan", "inf"] {
            let (err, _) = scenario_err(&format!("[budget]\n{key} = {v}\n"));
            assert_eq!(
                err.key.as_deref(),
                Some(&*format!("budget.{key}")),
                "{v}: {err}"
            );
            assert!(err.message.contains("positive"), "{err}");
            assert!(err.line.is_some(), "{err}");
        }
    }
}

#[test]
fn deadlines_are_fractions_of_the_period_and_ordered() {
    for key in ["torque_deadline", "command_deadline"] {
        for v in ["0.0", "1.0", "1.5", "-0.1"] {
            assert_at(
                &format!("[runtime]\n{key} = {v}\n"),
                &format!("runtime.{key}"),
                &format!("{key} = {v}"),
                "(0, 1)",
            );
        }
    }
    // The bank must answer before the plant gives up.
    assert_at(
        "[runtime]\ntorque_deadline = 0.3\ncommand_deadline = 0.3\n",
        "runtime.command_deadline",
        "command_deadline = 0.3",
        "below torque_deadline",
    );
}

#[test]
fn the_grid_phase_is_a_fraction_of_the_period_from_0() {
    for v in ["1.0", "-0.25", "2"] {
        assert_at(
            &format!("[runtime]\ngrid_phase = {v}\n"),
            "runtime.grid_phase",
            &format!("grid_phase = {v}"),
            "[0, 1)",
        );
    }
}

#[test]
fn safe_state_peer_timeout_spin_mode_and_wait() {
    assert_at(
        "[runtime]\nsafe_state_after = 0\n",
        "runtime.safe_state_after",
        "safe_state_after = 0",
        "at least 1",
    );
    for v in ["0.0", "-1.0"] {
        assert_at(
            &format!("[runtime]\npeer_timeout_ms = {v}\n"),
            "runtime.peer_timeout_ms",
            &format!("peer_timeout_ms = {v}"),
            "positive",
        );
    }
    for v in ["-0.5", "nan", "2000.0"] {
        assert_at(
            &format!("[runtime]\nlockstep_pace = {v}\n"),
            "runtime.lockstep_pace",
            &format!("lockstep_pace = {v}"),
            "fraction of real time",
        );
    }
    assert_at(
        "[runtime]\nclock_spin_us = -1.0\n",
        "runtime.clock_spin_us",
        "clock_spin_us = -1.0",
        ">= 0",
    );
    assert_at(
        "[runtime]\nmode = \"fast\"\n",
        "runtime.mode",
        "mode = \"fast\"",
        "fast",
    );
    assert_at(
        "[runtime]\nwait = \"nap\"\n",
        "runtime.wait",
        "wait = \"nap\"",
        "nap",
    );
}

#[test]
fn unknown_runtime_and_budget_keys() {
    for (extra, key) in [
        ("[runtime]\ntorque_dedline = 0.5\n", "torque_dedline"),
        ("[budget]\nmax_misses = 3\n", "max_misses"),
        ("[runtime.plant]\ncores = 1\n", "cores"),
    ] {
        let (err, text) = scenario_err(extra);
        assert_eq!(err.key.as_deref(), Some(key), "{err}");
        assert_eq!(err.line, Some(common::line_of(&text, key)), "{err}");
    }
}

/// A scenario copied elsewhere keeps its relative `plant` path, which then names no file: the
/// error is the scenario's, at that key's line, and says where the path was taken from.
#[test]
fn a_plant_or_bank_path_that_names_no_file_is_the_scenarios_error() {
    let shipped = config("scenarios/paper-case1.toml");
    let text = read(&shipped);
    let elsewhere = std::env::temp_dir()
        .join(format!("hil-moved-{}", std::process::id()))
        .join("paper-case1.toml");
    for key in ["plant", "bank"] {
        let text = text.replace(
            &format!("{key} = \"../{key}.toml\""),
            &format!("{key} = \"../no-{key}.toml\""),
        );
        let path = if key == "plant" { &elsewhere } else { &shipped };
        let e = hil::scenario::AnyScenario::parse(path, &text)
            .map(|_| ())
            .expect_err("a missing file");
        let line = text
            .lines()
            .position(|l| l.starts_with(&format!("{key} =")))
            .unwrap()
            + 1;
        assert_eq!(
            (&e.file, e.line, e.key.as_deref()),
            (path, Some(line), Some(key)),
            "{e}"
        );
        assert!(e.message.contains("cannot be read"), "{e}");
        assert!(e.message.contains(&format!("no-{key}.toml")), "{e}");
        // A blank path, and one that names a directory (which opens, but is no file; the fuzz
        // test found it, 2026-12-25).
        // And a file that is no text (`plant = "/bin/ls"`, a new user's trial).
        let binary = std::env::temp_dir().join(format!("hil-binary-{key}-{}", std::process::id()));
        std::fs::write(&binary, [0xffu8, 0xfe, 0, 0x80]).unwrap();
        for (value, says) in [
            ("  ", "is empty"),
            (".", "a directory, not a file"),
            (binary.to_str().unwrap(), "not a text file"),
        ] {
            let text = read(&shipped).replace(
                &format!("{key} = \"../{key}.toml\""),
                &format!("{key} = \"{value}\""),
            );
            let e = hil::scenario::AnyScenario::parse(&shipped, &text)
                .map(|_| ())
                .expect_err("no file");
            assert_eq!((e.line, e.key.as_deref()), (Some(line), Some(key)), "{e}");
            assert!(e.message.contains(says), "{e}");
        }
        std::fs::remove_file(&binary).unwrap();
    }
}

#[test]
fn a_bank_out_of_the_plant_files_mode_order_is_the_scenarios_error() {
    // u1 and u2 swapped: each still designed for a mode of the plant, but controller i is no
    // longer mode i's, which the supervisor and the summary assume.
    let bank = read(&config("bank.toml"));
    let swapped = bank
        .replacen("mode = \"friction\"", "mode = \"@\"", 1)
        .replacen("mode = \"stiffness-severe\"", "mode = \"friction\"", 1)
        .replacen("mode = \"@\"", "mode = \"stiffness-severe\"", 1);
    assert_ne!(swapped, bank);
    let dir = std::env::temp_dir().join(format!("hil-bank-order-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bank_path = dir.join("bank.toml");
    std::fs::write(&bank_path, swapped).unwrap();
    let text = common::shipped_scenario_text("scenarios/paper-case1.toml");
    let shipped_bank = format!("bank = {:?}", config("bank.toml").to_str().unwrap());
    let text = text.replace(
        &shipped_bank,
        &format!("bank = {:?}", bank_path.to_str().unwrap()),
    );
    let path = dir.join("s.toml");
    let e = hil::scenario::AnyScenario::parse(&path, &text)
        .map(|_| ())
        .expect_err("a bank in another order");
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(e.key.as_deref(), Some("bank"), "{e}");
    assert_eq!(e.line, Some(common::line_of(&text, "bank = ")), "{e}");
    assert!(
        e.message
            .contains("controller u1 (number 1) is designed for mode `stiffness-severe`"),
        "{e}"
    );
    // A mode the plant does not have is said as such.
    let misspelt = bank.replacen("mode = \"friction\"", "mode = \"frixion\"", 1);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(&bank_path, misspelt).unwrap();
    let e = hil::scenario::AnyScenario::parse(&path, &text)
        .map(|_| ())
        .expect_err("a mode the plant does not have");
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(e.key.as_deref(), Some("bank"), "{e}");
    assert!(
        e.message
            .contains("controller u1 is designed for mode `frixion`, which the plant file"),
        "{e}"
    );
}
