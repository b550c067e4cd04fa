//! The committed config/bank.toml is what `hil design` produces from config/plant.toml and
//! config/design.toml: checked through the CLI (`--check`, byte for byte) and through the
//! library (every number within a relative 1e-9, robust to libm differences in the last bits).

mod common;

use std::path::Path;

use common::{config, hil_in, read, replace_once, workspace, TempDir};
use plant_emulator::PlantConfig;
use serde::Deserialize;
use supervisor::design::DesignSettings;
use supervisor::Bank;

/// The committed bank records `plant = "config/plant.toml"`: run from the workspace root with
/// the same relative paths.
fn design_check(out: &str) -> std::process::Output {
    hil_in(
        &workspace(),
        [
            "design",
            "--plant",
            "config/plant.toml",
            "--settings",
            "config/design.toml",
            "--out",
            out,
            "--check",
        ],
    )
}

#[test]
fn committed_bank_is_up_to_date() {
    let before = read(&config("bank.toml"));
    let o = design_check("config/bank.toml");
    assert_eq!(
        o.status.code(),
        Some(0),
        "config/bank.toml differs from a fresh design; regenerate it with `hil design` from the repo root\n\
         stdout:\n{}\nstderr:\n{}",
        common::stdout(&o),
        common::stderr(&o)
    );
    assert!(common::stdout(&o).contains("config/bank.toml is up to date"));
    assert_eq!(
        read(&config("bank.toml")),
        before,
        "--check must not write the file"
    );
}

#[test]
fn check_reports_a_stale_bank_with_exit_1() {
    let tmp = TempDir::new("bank-stale");
    let stale = tmp.join("bank.toml");
    let text = replace_once(
        &read(&config("bank.toml")),
        "\ndbar = 0.017",
        "\ndbar = 0.018",
    );
    std::fs::write(&stale, &text).unwrap();
    let o = design_check(stale.to_str().unwrap());
    assert_eq!(
        o.status.code(),
        Some(1),
        "a stale bank fails --check with exit 1: {}",
        common::stderr(&o)
    );
    assert!(
        common::stderr(&o).contains("differs from a fresh design"),
        "{}",
        common::stderr(&o)
    );
    assert_eq!(read(&stale), text, "--check must not rewrite a stale file");
}

#[test]
fn check_of_a_missing_bank_is_bad_input() {
    let tmp = TempDir::new("bank-missing");
    let o = design_check(tmp.join("none.toml").to_str().unwrap());
    common::bad_input(&o);
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SettingsFile {
    design: DesignSettings,
}

fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-12)
}

fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(close(*g, *w), "{what}[{i}]: committed {g} vs fresh {w}");
    }
}

#[test]
fn committed_bank_matches_a_fresh_library_design() {
    let root = workspace();
    let committed = Bank::<4>::load(&config("bank.toml")).expect("the committed bank loads");
    let plant = PlantConfig::load(&config("plant.toml")).expect("the plant file loads");
    let (settings, _) = runtime::config::load::<SettingsFile>(&config("design.toml"))
        .expect("config/design.toml loads");
    let fresh = supervisor::design::design(&plant, "config/plant.toml", &settings.design)
        .expect("design succeeds");

    assert_eq!(committed.plant, "config/plant.toml");
    assert!(
        root.join(&committed.plant).is_file(),
        "the recorded plant path is relative to the repo root"
    );
    assert_eq!(
        committed.design, settings.design,
        "the bank records config/design.toml's settings"
    );
    assert_eq!(committed.design, fresh.design);
    assert_eq!(committed.healthy, fresh.healthy);
    assert_eq!(
        committed.len(),
        plant.modes.len(),
        "one controller per plant mode"
    );
    assert_close("chi", &[committed.chi], &[fresh.chi]);
    assert_close("beta", &[committed.beta], &[fresh.beta]);
    assert_close("dbar", &[committed.dbar], &[fresh.dbar]);
    assert_eq!(
        committed.dbar, plant.dbar,
        "the bank is certified for the plant file's dbar"
    );
    for (c, f) in committed.controllers.iter().zip(&fresh.controllers) {
        let n = &c.name;
        assert_eq!(c.name, f.name);
        assert_eq!(c.mode, f.mode);
        assert_close(&format!("{n}.k"), c.gain.as_slice(), f.gain.as_slice());
        assert_close(&format!("{n}.h"), c.h.as_slice(), f.h.as_slice());
        let (a, b) = (&c.certificate, &f.certificate);
        assert_close(
            &format!("{n}.certificate"),
            &[
                a.decay,
                a.growth,
                a.prune,
                a.gamma,
                a.gamma_growth,
                a.gamma_prune,
            ],
            &[
                b.decay,
                b.growth,
                b.prune,
                b.gamma,
                b.gamma_growth,
                b.gamma_prune,
            ],
        );
        assert_close(&format!("{n}.rates"), &c.rates, &f.rates);
        assert_close(&format!("{n}.prune_rates"), &c.prune_rates, &f.prune_rates);
        let (a, b) = (&c.global.certificate, &f.global.certificate);
        assert_close(
            &format!("{n}.global"),
            &[
                a.decay,
                a.growth,
                a.prune,
                a.gamma,
                a.gamma_growth,
                a.gamma_prune,
            ],
            &[
                b.decay,
                b.growth,
                b.prune,
                b.gamma,
                b.gamma_growth,
                b.gamma_prune,
            ],
        );
        assert_close(
            &format!("{n}.global.rates"),
            &c.global.rates,
            &f.global.rates,
        );
    }
    assert_eq!(committed.premise, fresh.premise);
}

#[test]
fn committed_bank_round_trips_through_to_toml() {
    let text = read(&config("bank.toml"));
    let bank = Bank::<4>::parse(Path::new("config/bank.toml"), &text).expect("parses");
    assert_eq!(
        bank.to_toml(),
        text,
        "re-writing the loaded bank reproduces the file byte for byte"
    );
}

/// docs/results.md explains why the paper's case-1 sequence (u2, u3, u4 rejected) is not
/// reproduced: no gain of this bank is destabilized by the friction fault. Checked here on the
/// linearization at theta_l = 0 (sector 1) and at the region's edge (sector sin(1)/1), at both
/// ends of b in F1: every closed-loop eigenvalue has a negative real part.
#[test]
fn no_controller_is_destabilized_by_the_friction_fault() {
    let bank = Bank::<4>::load(&config("bank.toml")).unwrap();
    let plant = PlantConfig::load(&config("plant.toml")).unwrap();
    let friction = &plant.modes[0];
    for p in friction.vertices(&plant.nominal) {
        for sector in [1.0, 1f64.sin()] {
            let (a, b) = plant_emulator::model::linear(&p, plant.spring_sign, sector);
            for c in &bank.controllers {
                let worst = (a - b * c.gain)
                    .complex_eigenvalues()
                    .iter()
                    .map(|l| l.re)
                    .fold(f64::NEG_INFINITY, f64::max);
                assert!(
                    worst < 0.0,
                    "{} at b = {}: eigenvalue real part {worst}",
                    c.name,
                    p.b
                );
            }
        }
    }
}

/// The shipped bank is regional: its certificates carry the premise |theta_l| <= 1 and a
/// global certificate of the same V_i, and u5's regional decay is what lets law (6) see case 1.
#[test]
fn shipped_bank_has_regional_and_global_certificates() {
    let bank = Bank::<4>::load(&config("bank.toml")).unwrap();
    let p = bank.premise.expect("the shipped bank has a premise");
    assert_eq!(p.theta_l_max, 1.0);
    assert!(p.guard > 0.0 && p.guard < 0.1);
    for c in &bank.controllers {
        let (r, g) = (&c.certificate, &c.global.certificate);
        assert!(
            r.decay >= g.decay,
            "{}: the region's sector is a subset of the global one",
            c.name
        );
    }
    let u5 = &bank.controllers[bank.healthy];
    assert!(u5.certificate.decay > 4.0, "l5 = {}", u5.certificate.decay);
}
