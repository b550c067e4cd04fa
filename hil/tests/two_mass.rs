//! The second plant (the two-mass drive train, N = 3) through the scenario loader and the
//! in-process executor: a scenario whose plant file says `model = "two-mass"` loads as that
//! model, its own schema's refusals name file, line and key, and the executors run it.

mod common;

use common::{config, read};
use hil::scenario::AnyScenario;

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
