//! Bad configuration files: `hil sim` and `hil design` exit 2 and the message names the file,
//! the line (`file:N:`) and the key. Each test edits one copy of the shipped files in a
//! temporary directory; the unedited copies run (see `unedited_copies_run`).

mod common;

use std::path::{Path, PathBuf};

use common::{bad_input, config, hil, line_of, ok, read, replace_once, TempDir};

/// Copies of config/plant.toml, config/bank.toml and a scenario that points at them.
struct Fixture {
    tmp: TempDir,
    plant: PathBuf,
    bank: PathBuf,
    scenario: PathBuf,
}

impl Fixture {
    /// `scenario` is a file name under config/scenarios/.
    fn new(scenario: &str) -> Fixture {
        let tmp = TempDir::new("bad-input");
        let plant = tmp.join("plant.toml");
        let bank = tmp.join("bank.toml");
        std::fs::copy(config("plant.toml"), &plant).unwrap();
        std::fs::copy(config("bank.toml"), &bank).unwrap();
        let text = read(&config(&format!("scenarios/{scenario}")));
        let text = replace_once(&text, "plant = \"../plant.toml\"", "plant = \"plant.toml\"");
        let text = replace_once(&text, "bank = \"../bank.toml\"", "bank = \"bank.toml\"");
        let path = tmp.join("scenario.toml");
        std::fs::write(&path, text).unwrap();
        Fixture {
            tmp,
            plant,
            bank,
            scenario: path,
        }
    }

    fn paper() -> Fixture {
        Fixture::new("paper-case1.toml")
    }

    /// Rewrites `file` with `edit` applied; returns the new text.
    fn edit(&self, file: &Path, edit: impl FnOnce(&str) -> String) -> String {
        let text = edit(&read(file));
        std::fs::write(file, &text).unwrap();
        text
    }

    fn out(&self) -> PathBuf {
        self.tmp.join("out")
    }

    fn sim(&self) -> std::process::Output {
        hil([
            "sim".as_ref(),
            self.scenario.as_os_str(),
            "--out".as_ref(),
            self.out().as_os_str(),
        ])
    }

    /// Runs `hil sim`, expects exit 2 and nothing written; returns stderr.
    fn sim_err(&self) -> String {
        let err = bad_input(&self.sim());
        assert!(!self.out().exists(), "no output is written for bad input");
        err
    }
}

/// Asserts `err` reads ``<file>:<line>: key `<key>`: ...``.
fn assert_located(err: &str, file: &Path, line: usize, key: &str) {
    let want = format!("{}:{line}: key `{key}`: ", file.display());
    assert!(err.contains(&want), "expected `{want}` in:\n{err}");
    assert_eq!(err.lines().count(), 1, "one line per error:\n{err}");
}

#[test]
fn unedited_copies_run() {
    let f = Fixture::paper();
    ok(&f.sim());
    assert!(f.out().join("summary.json").is_file());
}

// ---- the scenario file ----

#[test]
fn unknown_scenario_key() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "\nrate_hz = ", "\nrate_hzz = ")
    });
    let err = f.sim_err();
    assert_located(&err, &f.scenario, line_of(&text, "rate_hzz"), "rate_hzz");
    assert!(
        err.contains("unknown field `rate_hzz`") && err.contains("`rate_hz`"),
        "lists the expected keys:\n{err}"
    );
}

#[test]
fn unknown_key_in_a_scenario_table() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "\nonset_s = ", "\nonset = ")
    });
    let err = f.sim_err();
    assert_located(&err, &f.scenario, line_of(&text, "onset = "), "onset");
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "[supervisor]\n", "[supervisor]\nseeds = 3\n")
    });
    let err = f.sim_err();
    assert_located(&err, &f.scenario, line_of(&text, "seeds = 3"), "seeds");
}

#[test]
fn wrong_type() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "rate_hz = 1000.0", "rate_hz = \"fast\"")
    });
    let err = f.sim_err();
    assert_located(&err, &f.scenario, line_of(&text, "\"fast\""), "rate_hz");
    assert!(err.contains("invalid type"), "{err}");
}

#[test]
fn fault_value_outside_its_modes_interval() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| replace_once(t, "\nb = 11.69", "\nb = 9.0"));
    let err = f.sim_err();
    assert_located(&err, &f.scenario, line_of(&text, "b = 9.0"), "fault.b");
    assert!(
        err.contains("[10, 15]") && err.contains("friction"),
        "names the interval and the mode:\n{err}"
    );
}

#[test]
fn fault_mode_out_of_range() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| replace_once(t, "mode = 1\n", "mode = 9\n"));
    let err = f.sim_err();
    assert_located(&err, &f.scenario, line_of(&text, "mode = 9"), "fault.mode");
    assert!(err.contains("1..=5"), "{err}");
}

/// A scaled fault value outside the interval should point at the key the user wrote.
#[test]
fn scaled_fault_value_outside_the_interval_names_the_scale_key() {
    let f = Fixture::new("case2-stiffness-severe.toml");
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "k_scale = 0.375", "k_scale = 0.9")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "k_scale = 0.9"),
        "fault.k_scale",
    );
}

#[test]
fn unknown_policy() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "policy = \"pessimistic\"", "policy = \"greedy\"")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "\"greedy\""),
        "supervisor.policy",
    );
    assert!(
        err.contains("unknown policy `greedy`") && err.contains("pessimistic"),
        "{err}"
    );
}

#[test]
fn algorithm_out_of_range() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "algorithm = 1", "algorithm = 3")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "algorithm = 3"),
        "supervisor.algorithm",
    );
}

#[test]
fn sliding_reference_needs_window_s() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "reference = \"activation\"", "reference = \"sliding\"")
    });
    let err = f.sim_err();
    // window_s is absent: the error points at its table.
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "[detector]"),
        "detector.window_s",
    );
    assert!(err.contains("sliding"), "{err}");
}

#[test]
fn window_s_without_sliding_reference() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(
            t,
            "reference = \"activation\"",
            "reference = \"activation\"\nwindow_s = 0.1",
        )
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "window_s = 0.1"),
        "detector.window_s",
    );
}

/// The loop rate the committed bank needs: one tick within its shortest dwell.
fn min_rate_hz(bank: &Path) -> f64 {
    let bank = supervisor::Bank::<4>::load(bank).expect("the copied bank loads");
    let max_growth = bank
        .controllers
        .iter()
        .map(|c| c.certificate.growth)
        .fold(f64::NEG_INFINITY, f64::max);
    let (tau, _) =
        supervisor::dwell::shortest_dwell(bank.len(), bank.beta, bank.chi, max_growth).unwrap();
    (1.0 / tau).ceil()
}

#[test]
fn rate_too_low_for_the_shortest_dwell_names_the_minimum_rate() {
    let f = Fixture::paper();
    let need = min_rate_hz(&f.bank);
    assert!(
        need > 100.0 && need < 1000.0,
        "test premise: the bank needs {need} Hz"
    );
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "rate_hz = 1000.0", "rate_hz = 100.0")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "rate_hz = 100.0"),
        "rate_hz",
    );
    assert!(
        err.contains(&format!("at least {need} Hz")),
        "names the minimum loop rate {need} Hz:\n{err}"
    );

    // The rate the message names is accepted; one below is not.
    let f = Fixture::paper();
    f.edit(&f.scenario, |t| {
        replace_once(t, "rate_hz = 1000.0", &format!("rate_hz = {need:.1}"))
    });
    ok(&f.sim());
    let f = Fixture::paper();
    f.edit(&f.scenario, |t| {
        replace_once(
            t,
            "rate_hz = 1000.0",
            &format!("rate_hz = {:.1}", need - 1.0),
        )
    });
    f.sim_err();
}

#[test]
fn rate_out_of_range() {
    for bad in ["99.0", "20001.0", "0.0", "-1000.0", "nan", "inf"] {
        let f = Fixture::paper();
        let text = f.edit(&f.scenario, |t| {
            replace_once(t, "rate_hz = 1000.0", &format!("rate_hz = {bad}"))
        });
        let err = f.sim_err();
        assert_located(
            &err,
            &f.scenario,
            line_of(&text, &format!("rate_hz = {bad}")),
            "rate_hz",
        );
        assert!(err.contains("100..=20000"), "{bad}: {err}");
    }
    // The ends are inclusive.
    let f = Fixture::paper();
    f.edit(&f.scenario, |t| {
        replace_once(t, "rate_hz = 1000.0", "rate_hz = 20000.0")
    });
    let t = f.edit(&f.scenario, |t| {
        let t = replace_once(t, "duration_s = 6.0", "duration_s = 0.01");
        replace_once(&t, "onset_s = 1.5", "onset_s = 0.005")
    });
    assert!(t.contains("20000.0"));
    ok(&f.sim());
}

#[test]
fn missing_plant_file_is_named() {
    let f = Fixture::paper();
    f.edit(&f.scenario, |t| {
        replace_once(
            t,
            "plant = \"plant.toml\"",
            "plant = \"no-such-plant.toml\"",
        )
    });
    let err = f.sim_err();
    let missing = f.tmp.join("no-such-plant.toml");
    // The scenario's error, at the `plant` key, naming the file it could not open.
    assert!(
        err.contains(&format!("{}, which cannot be read", missing.display()))
            && err.contains(&format!("{}:", f.scenario.display()))
            && err.contains("key `plant`"),
        "names the missing file:\n{err}"
    );
}

#[test]
fn missing_bank_file_is_named() {
    let f = Fixture::paper();
    f.edit(&f.scenario, |t| {
        replace_once(t, "bank = \"bank.toml\"", "bank = \"no-such-bank.toml\"")
    });
    let err = f.sim_err();
    let missing = f.tmp.join("no-such-bank.toml");
    // The scenario's error, at the `bank` key, naming the file it could not open.
    assert!(
        err.contains(&format!("{}, which cannot be read", missing.display()))
            && err.contains(&format!("{}:", f.scenario.display()))
            && err.contains("key `bank`"),
        "names the missing file:\n{err}"
    );
}

#[test]
fn missing_scenario_file_is_named() {
    let f = Fixture::paper();
    let missing = f.tmp.join("nothing.toml");
    let err = bad_input(&hil([
        "sim".as_ref(),
        missing.as_os_str(),
        "--out".as_ref(),
        f.out().as_os_str(),
    ]));
    assert!(
        err.contains(&format!("{}: cannot read", missing.display())),
        "{err}"
    );
}

// ---- the bank file ----

/// Applies `f` to row 0 of `controller[0].h` (the line after the first `h = [`), keeping
/// every line where it is.
fn edit_h_row0(text: &str, f: impl FnOnce(&mut [f64; 4])) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let at = lines
        .iter()
        .position(|l| l.trim() == "h = [")
        .expect("an `h = [` line")
        + 1;
    let inner = lines[at]
        .trim()
        .trim_end_matches(',')
        .trim_start_matches('[')
        .trim_end_matches(']');
    let vals: Vec<f64> = inner
        .split(',')
        .map(|v| v.trim().parse().expect("a number"))
        .collect();
    let mut row: [f64; 4] = vals.try_into().expect("4 entries");
    f(&mut row);
    let items: Vec<String> = row.iter().map(|v| format!("{v:?}")).collect();
    lines[at] = format!("  [{}],", items.join(", "));
    lines.join("\n") + "\n"
}

#[test]
fn h_not_positive_definite() {
    let f = Fixture::paper();
    // Negating a diagonal entry keeps H symmetric but makes it indefinite.
    let text = f.edit(&f.bank, |t| edit_h_row0(t, |r| r[0] = -r[0]));
    let err = f.sim_err();
    assert_located(&err, &f.bank, line_of(&text, "h = ["), "controller[0].h");
    assert!(err.contains("positive definite"), "{err}");
}

#[test]
fn h_asymmetric() {
    let f = Fixture::paper();
    let text = f.edit(&f.bank, |t| edit_h_row0(t, |r| r[1] = 2.0 * r[1] + 1.0));
    let err = f.sim_err();
    assert_located(&err, &f.bank, line_of(&text, "h = ["), "controller[0].h");
    assert!(err.contains("symmetric"), "{err}");
}

#[test]
fn bank_beta_inadmissible_names_the_bound() {
    let f = Fixture::paper();
    // The first `beta = ` is the [bank] one ([design] records the recipe's).
    let text = f.edit(&f.bank, |t| {
        let at = t.find("\nbeta = ").expect("a beta line") + 1;
        let end = at + t[at..].find('\n').unwrap();
        format!("{}beta = 5.0{}", &t[..at], &t[end..])
    });
    let bank_header = line_of(&text, "[bank]");
    let line = line_of(&text, "beta = 5.0");
    assert!(
        line > bank_header && line < line_of(&text, "[design]"),
        "edited the [bank] beta"
    );
    let err = f.sim_err();
    assert_located(&err, &f.bank, line, "bank.beta");
    assert!(
        err.contains("not admissible") && err.trim_end().ends_with("= 6"),
        "names the bound 6:\n{err}"
    );
}

#[test]
fn unknown_bank_key() {
    let f = Fixture::paper();
    let text = f.edit(&f.bank, |t| {
        replace_once(t, "\ndbar = ", "\nextra = 1\ndbar = ")
    });
    let err = f.sim_err();
    assert_located(&err, &f.bank, line_of(&text, "extra = 1"), "extra");
    assert!(err.contains("unknown field `extra`"), "{err}");
}

// ---- the plant file ----

#[test]
fn empty_fault_interval_in_the_plant() {
    let f = Fixture::paper();
    let text = f.edit(&f.plant, |t| {
        replace_once(t, "b = [10.0, 15.0]", "b = [15.0, 10.0]")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.plant,
        line_of(&text, "b = [15.0, 10.0]"),
        "modes[0].b",
    );
    assert!(err.contains("empty interval"), "{err}");
}

// ---- hil design settings ----

fn design_err(f: &Fixture, settings: &Path) -> String {
    let out = f.tmp.join("designed.toml");
    let o = hil([
        "design".as_ref(),
        "--plant".as_ref(),
        f.plant.as_os_str(),
        "--settings".as_ref(),
        settings.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let err = bad_input(&o);
    assert!(!out.exists(), "no bank is written for bad settings");
    err
}

#[test]
fn design_settings_unknown_key() {
    let f = Fixture::paper();
    let settings = f.tmp.join("design.toml");
    let text = replace_once(
        &read(&config("design.toml")),
        "\nalpha = ",
        "\nalphaa = 2\nalpha = ",
    );
    std::fs::write(&settings, &text).unwrap();
    let err = design_err(&f, &settings);
    assert_located(&err, &settings, line_of(&text, "alphaa = 2"), "alphaa");
}

#[test]
fn design_settings_disturbance_split_out_of_range() {
    let f = Fixture::paper();
    let settings = f.tmp.join("design.toml");
    let text = replace_once(
        &read(&config("design.toml")),
        "\ndisturbance_split = 0.1",
        "\ndisturbance_split = 2",
    );
    std::fs::write(&settings, &text).unwrap();
    let err = design_err(&f, &settings);
    assert_located(
        &err,
        &settings,
        line_of(&text, "disturbance_split = 2"),
        "design.disturbance_split",
    );
    assert!(err.contains("(0, 1)"), "{err}");
}

// ---- issue 11: inputs that hung, crashed or escaped ----

#[test]
fn deep_nesting_is_refused_without_overflowing_the_stack() {
    for (open, depth) in [
        ("[", 20_000),
        ("[", 100_000),
        ("{ a = ", 20_000),
        ("{ a = ", 100_000),
    ] {
        let f = Fixture::paper();
        let line = format!("deep = {}1", open.repeat(depth));
        let text = f.edit(&f.scenario, |t| {
            replace_once(t, "duration_s = 6.0", &format!("duration_s = 6.0\n{line}"))
        });
        let err = f.sim_err();
        assert_located(&err, &f.scenario, line_of(&text, &line), "deep");
        assert!(err.contains("nested"), "{err}");
    }
    // In the plant file too.
    let f = Fixture::paper();
    let text = f.edit(&f.plant, |t| {
        replace_once(
            t,
            "substeps = 1",
            &format!("substeps = {}1", "[".repeat(50_000)),
        )
    });
    let err = f.sim_err();
    assert_located(&err, &f.plant, line_of(&text, "substeps = [[["), "substeps");
}

#[test]
fn substeps_are_bounded() {
    for bad in ["4000000000", "1001"] {
        let f = Fixture::paper();
        let text = f.edit(&f.plant, |t| {
            replace_once(t, "substeps = 1", &format!("substeps = {bad}"))
        });
        let err = f.sim_err();
        assert_located(
            &err,
            &f.plant,
            line_of(&text, &format!("substeps = {bad}")),
            "substeps",
        );
    }
}

#[test]
fn x0_beyond_the_plant_bounds_is_refused() {
    for bad in ["[1e308, 0.0, 0.5, 0.0]", "[0.0, 0.0, 0.5, 51.0]"] {
        let f = Fixture::paper();
        let text = f.edit(&f.scenario, |t| {
            let line = t
                .lines()
                .find(|l| l.starts_with("x0 = "))
                .unwrap()
                .to_string();
            replace_once(t, &line, &format!("x0 = {bad}"))
        });
        let err = f.sim_err();
        assert_located(&err, &f.scenario, line_of(&text, "x0 = "), "x0");
        assert!(err.contains("state bound"), "{err}");
    }
}

#[test]
fn scenario_names_cannot_leave_the_runs_directory() {
    // What a name that escaped would create (outside the checkout, so it may exist already).
    let escapes = [Path::new("runs/x"), Path::new("../../x")];
    let existed = escapes.map(Path::exists);
    for bad in ["../../x", "a/b", "..", ".hidden", "", "x y", "naïve", "-rf"] {
        let f = Fixture::paper();
        let text = f.edit(&f.scenario, |t| {
            replace_once(t, "name = \"paper-case1\"", &format!("name = {:?}", bad))
        });
        let err = f.sim_err();
        assert_located(&err, &f.scenario, line_of(&text, "name = "), "name");
    }
    for (p, existed) in escapes.iter().zip(existed) {
        assert!(existed || !p.exists(), "{} created", p.display());
    }
}

#[test]
fn a_fault_onset_after_the_end_is_refused() {
    for onset in ["6.0", "7.5", "1e9"] {
        let f = Fixture::paper();
        let text = f.edit(&f.scenario, |t| {
            replace_once(t, "onset_s = 1.5", &format!("onset_s = {onset}"))
        });
        let err = f.sim_err();
        assert_located(
            &err,
            &f.scenario,
            line_of(&text, &format!("onset_s = {onset}")),
            "fault.onset_s",
        );
        assert!(err.contains("end of the run"), "{err}");
    }
}

#[test]
fn a_run_too_long_to_record_is_refused() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        replace_once(t, "duration_s = 6.0", "duration_s = 1e7")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "duration_s = 1e7"),
        "duration_s",
    );
}

#[test]
fn a_nan_gain_is_reported_under_its_own_key() {
    let f = Fixture::paper();
    let text = f.edit(&f.bank, |t| {
        replace_once(t, "k = [6.131458621081707,", "k = [nan,")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.bank,
        line_of(&text, "k = [nan,"),
        "controller[0].k",
    );
    assert!(err.contains("k[0] is NaN"), "{err}");
}

#[test]
fn plant_limits_are_checked() {
    for (edit, key) in [
        ("torque = 20.0", "limits.torque"),
        ("state = [10.0, 100.0, 10.0, 50.0]", "limits.state"),
    ] {
        let f = Fixture::paper();
        let bad = if key == "limits.torque" {
            "torque = -1.0".to_string()
        } else {
            "state = [10.0, nan, 10.0, 50.0]".to_string()
        };
        let text = f.edit(&f.plant, |t| replace_once(t, edit, &bad));
        let err = f.sim_err();
        assert_located(&err, &f.plant, line_of(&text, &bad), key);
    }
    // A scenario torque limit above the actuator's is refused.
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        format!("{t}\n[runtime.drive]\ntorque_limit = 25.0\n")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "torque_limit = 25.0"),
        "runtime.drive.torque_limit",
    );
}

#[test]
fn a_huge_file_is_refused_unread() {
    let f = Fixture::paper();
    f.edit(&f.scenario, |t| format!("{t}\n# {}\n", "x".repeat(5 << 20)));
    let err = f.sim_err();
    assert!(
        err.starts_with(&format!("error: {}: ", f.scenario.display())) && err.contains("at most"),
        "{err}"
    );
}

/// `--rate -5` is a number, not a flag: refused as a rate, before anything starts (by `hil
/// run`, whose processes never spawn, and by a process binary started by hand); the other
/// numeric options take negative values the same way.
#[test]
fn negative_numbers_are_values_refused_with_a_reason() {
    let scenario = config("scenarios/paper-case1.toml");
    let tmp = TempDir::new("negative-rate");
    let out = tmp.join("never");
    for rate in ["-5", "-1000.5", "0"] {
        let err = bad_input(&hil([
            "run",
            scenario.to_str().unwrap(),
            "--rate",
            rate,
            "--out",
            out.to_str().unwrap(),
        ]));
        assert!(
            err.contains(&format!(
                "--rate {}: a loop rate is a positive frequency",
                rate.parse::<f64>().unwrap()
            )),
            "{rate}: {err}"
        );
        assert!(!err.contains("unexpected argument"), "{err}");
    }
    let err = bad_input(&hil([
        "run",
        scenario.to_str().unwrap(),
        "--duration",
        "-2",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(err.contains("--duration must be positive, got -2"), "{err}");
    assert!(!out.exists(), "nothing started");
    let plant = std::path::Path::new(env!("CARGO_BIN_EXE_hil"))
        .parent()
        .unwrap()
        .join("plant-emulator");
    let o = std::process::Command::new(plant)
        .args(["--run-id", "never-started", "--scenario"])
        .arg(&scenario)
        .args(["--rate", "-5", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("plant-emulator: error: --rate -5: a loop rate is a positive frequency"),
        "{err}"
    );
    // The dwell's numbers: a negative beta is a value too (refused by the dwell's own check).
    let o = hil([
        "dwell",
        "--controllers",
        "3",
        "--beta",
        "-6.5",
        "--rates",
        "1,2",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", common::stderr(&o));
    assert!(
        !common::stderr(&o).contains("unexpected argument"),
        "{}",
        common::stderr(&o)
    );
}

#[test]
fn unknown_placement_names_its_key() {
    let f = Fixture::paper();
    let text = f.edit(&f.scenario, |t| {
        format!("{t}\n[runtime]\nplacement = \"spread\"\n")
    });
    let err = f.sim_err();
    assert_located(
        &err,
        &f.scenario,
        line_of(&text, "placement = \"spread\""),
        "runtime.placement",
    );
    assert!(
        err.contains("unknown placement `spread`") && err.contains("auto or free"),
        "{err}"
    );
}
