//! The second plant (the two-mass drive train, N = 3) through the scenario loader and the
//! in-process executor: a scenario whose plant file says `model = "two-mass"` loads as that
//! model, its own schema's refusals name file, line and key, and the executors run it.

mod common;

use common::{config, read};
use hil::scenario::{AnyScenario, Scenario};
use hil::sim::{self, Row};
use plant_emulator::two_mass::TwoMassConfig;
use plant_emulator::PlantModel;
use supervisor::Policy;

const SHAFT: &str = "scenarios/two-mass-shaft-stiffness.toml";

/// The shaft scenario's text with one line replaced; the error of parsing it.
fn refused(from: &str, to: &str) -> runtime::config::ConfigError {
    let path = config(SHAFT);
    let text = common::replace_once(&read(&path), from, to);
    let err = AnyScenario::parse(&path, &text).expect_err("the edit must be refused");
    assert_eq!(err.file, path, "{err}");
    assert_eq!(err.line, Some(common::line_of(&text, to)), "{err}");
    err
}

#[test]
fn a_two_mass_plant_file_gives_a_two_mass_scenario() {
    match AnyScenario::load(&config(SHAFT)).expect("loads") {
        AnyScenario::TwoMass(sc) => {
            assert_eq!(sc.x0.len(), 3);
            assert_eq!(sc.bank.len(), 4);
            // `k_scale` resolved against the two-mass plant's own nominal stiffness.
            let f = sc.fault.expect("a fault");
            assert_eq!((f.mode, f.params.k), (1, 0.3 * sc.plant.nominal.k));
        }
        AnyScenario::FlexibleJoint(_) => panic!("the plant file names the two-mass model"),
    }
}

#[test]
fn the_two_mass_schema_refuses_what_is_not_its_own() {
    // Four initial states for a three-state model.
    let e = refused("x0 = [0.1, 20.0, -10.0]", "x0 = [0.1, 20.0, -10.0, 0.0]");
    assert_eq!(e.key.as_deref(), Some("x0"), "{e}");
    assert!(
        e.message.contains("3 states (phi, omega_m, omega_l)"),
        "{e}"
    );
    // The flexible joint's friction `b` is not a parameter of this model (its is `bm`).
    let e = refused("k_scale = 0.3", "b = 1.5");
    assert_eq!(e.key.as_deref(), Some("fault.b"), "{e}");
    assert!(e.message.contains("bm, k, c"), "{e}");
    // Its own friction parameter is resolved against its own box.
    let e = refused("k_scale = 0.3", "bm = 0.5");
    assert_eq!(e.key.as_deref(), Some("fault.bm"), "{e}");
    assert!(e.message.contains("outside mode 2"), "{e}");
    // No link mass, so no link-mass error.
    let path = config(SHAFT);
    let text = format!(
        "{}\n[disturbance]\nkind = \"link-mass-error\"\nfraction = 0.1\n",
        read(&path)
    );
    let e = AnyScenario::parse(&path, &text).expect_err("refused");
    assert_eq!(e.key.as_deref(), Some("disturbance.kind"), "{e}");
    assert!(e.message.contains("no link mass"), "{e}");
}

/// Every shipped scenario on the two-mass plant.
fn shipped() -> Vec<(std::path::PathBuf, Scenario<3, TwoMassConfig>)> {
    let mut out = Vec::new();
    let mut paths: Vec<_> = std::fs::read_dir(config("scenarios"))
        .expect("config/scenarios")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    paths.sort();
    for p in paths {
        if let AnyScenario::TwoMass(sc) = AnyScenario::load(&p).expect("shipped scenario") {
            out.push((p, sc));
        }
    }
    out
}

/// Each shipped two-mass scenario, simulated: law (6) fires only after the onset, the
/// supervisor ends on the controller certified for the fault's mode, and from the instant
/// that controller is applied its V obeys the certificate (4) of that mode on every tick (the
/// state stays bounded by what the design proved, not by a figure copied from a run).
#[test]
fn the_two_mass_sim_detects_and_switches_to_the_certified_controller() {
    let scenarios = shipped();
    assert!(
        scenarios.len() >= 2,
        "two-mass scenarios: {}",
        scenarios.len()
    );
    let mut algorithms = std::collections::BTreeSet::new();
    for (path, sc) in &scenarios {
        let name = path.display();
        let fault = sc
            .fault
            .expect("the shipped two-mass scenarios inject a fault");
        let mut rows: Vec<Row<3>> = Vec::new();
        let s = sim::run(sc, None, &mut rows);
        algorithms.insert(s.algorithm);
        let onset = sim::onset_tick(sc);
        assert!(!s.detection_ticks.is_empty(), "{name}: no detection");
        assert!(
            s.detection_ticks.iter().all(|&k| k >= onset),
            "{name}: a detection before the onset tick {onset}: {:?}",
            s.detection_ticks
        );
        // The final controller is the one the bank designed for the fault's mode.
        let fin = sc
            .bank
            .controllers
            .iter()
            .position(|c| c.name == s.final_controller)
            .expect("a bank controller");
        assert_eq!(
            sc.bank.controllers[fin].mode,
            sc.plant.mode_name(fault.mode),
            "{name}: ends on {}",
            s.final_controller
        );
        assert!(s.final_controller_matches_fault, "{name}");
        // (4) from the tick the final controller took over to the end of the run.
        let from = rows
            .iter()
            .rposition(|r| r.active != fin)
            .map_or(0, |k| k + 1);
        assert!(from > onset as usize, "{name}: switched at {from}");
        let cert = sc.bank.controllers[fin].certificate;
        let (v0, t0) = (rows[from].v[fin], rows[from].time_s);
        for r in &rows[from..] {
            assert!(
                r.torque.abs() <= sc.torque_limit(),
                "{name}: tick {}: the torque saturates, (4) does not apply",
                r.tick
            );
            let bound = cert.matched_bound(v0, r.time_s - t0);
            assert!(
                r.v[fin] <= bound * (1.0 + 1e-9),
                "{name}: tick {}: V{} = {} > (4) {bound}",
                r.tick,
                fin + 1,
                r.v[fin]
            );
        }
        if let Policy::Probability { priors } = sc.supervisor.policy {
            // The candidates in the order of the priors, each tried once (Algorithm 2's
            // episode never applies a candidate twice), up to the fault's own.
            let tried: Vec<usize> = s
                .switches
                .iter()
                .filter(|w| w.why != "accepted" && w.why != "pruned")
                .map(|w| {
                    sc.bank
                        .controllers
                        .iter()
                        .position(|c| c.name == w.controller)
                        .unwrap()
                })
                .collect();
            let mut order: Vec<usize> = (0..sc.bank.len())
                .filter(|&i| i != sc.supervisor.initial)
                .collect();
            order.sort_by(|a, b| priors[*b].total_cmp(&priors[*a]));
            let end = order.iter().position(|&i| i == fin).unwrap();
            assert_eq!(tried, order[..=end], "{name}: tried {tried:?}");
            assert!(
                tried.len() >= 2,
                "{name}: switches through one candidate only"
            );
        }
    }
    assert_eq!(
        algorithms.into_iter().collect::<Vec<_>>(),
        [Some(1), Some(2)],
        "both algorithms are shipped on the two-mass plant"
    );
}

/// The same scenarios without their fault: no alarm, the healthy controller kept.
#[test]
fn the_two_mass_sim_raises_no_alarm_without_a_fault() {
    for (path, mut sc) in shipped() {
        sc.fault = None;
        let s = sim::run(&sc, None, &mut sim::Discard);
        assert_eq!(
            s.detections,
            0,
            "{}: {:?}",
            path.display(),
            s.detection_ticks
        );
        assert_eq!(
            s.final_controller,
            sc.bank.controllers[sc.bank.healthy].name
        );
    }
}
