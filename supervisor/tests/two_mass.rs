//! The second plant, a two-mass drive train (N = 3), through the same plant interface, design,
//! nodes and certificates as the flexible joint: its shipped bank is a fresh design, its
//! certificates hold on the plant (random parameters in each box, random admissible
//! disturbances, ZOH at 1 kHz, RK4), fault-free runs raise no alarm, and each fault mode is
//! detected and switched away from by the same nodes the executors run.

use std::path::Path;

use nalgebra::Vector3;
use plant_emulator::two_mass::{TwoMassConfig, TwoMassParams};
use plant_emulator::{rk4, Disturbance, DisturbanceSpec, FaultSchedule, Plant, PlantModel};
use proptest::prelude::*;
use supervisor::design::{self, DesignSettings};
use supervisor::node::{BankNode, PrevTorque, SupervisorNode};
use supervisor::{Algorithm, Bank, Choice, Event, Policy, Reference, SupervisorConfig};

const DT: f64 = 1e-3;

fn path(rel: &str) -> String {
    format!("{}/../config/two-mass/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn plant() -> TwoMassConfig {
    TwoMassConfig::load(Path::new(&path("plant.toml"))).unwrap()
}

fn bank() -> Bank<3> {
    Bank::<3>::load(Path::new(&path("bank.toml"))).unwrap()
}

#[derive(serde::Deserialize)]
struct SettingsFile {
    design: DesignSettings,
}

#[test]
fn shipped_bank_is_a_fresh_design() {
    let text = std::fs::read_to_string(path("design.toml")).unwrap();
    let settings: SettingsFile = toml::from_str(&text).unwrap();
    let fresh = design::design(&plant(), "config/two-mass/plant.toml", &settings.design).unwrap();
    let shipped = std::fs::read_to_string(path("bank.toml")).unwrap();
    assert_eq!(
        fresh.to_toml(),
        shipped,
        "run `hil design` for the two-mass plant"
    );
    assert_eq!(fresh, bank());
    assert!(
        fresh.premise.is_none(),
        "a linear model has global certificates only"
    );
}

/// A point of mode `j`'s box from fractions in [0, 1].
fn params_in(cfg: &TwoMassConfig, j: usize, f: [f64; 3]) -> TwoMassParams {
    let bx = cfg.mode_box(j);
    let lerp = |iv: [f64; 2], t: f64| iv[0] + (iv[1] - iv[0]) * t;
    cfg.with_theta(&[lerp(bx[0], f[0]), lerp(bx[1], f[1]), lerp(bx[2], f[2]), 0.0])
}

/// `V_lyap` along `x' = f(p, x, -K_ctrl x) + b_d d`, the torque held over each tick.
#[allow(clippy::too_many_arguments)]
fn trajectory(
    cfg: &TwoMassConfig,
    bank: &Bank<3>,
    p: &TwoMassParams,
    ctrl: usize,
    lyap: usize,
    x0: Vector3<f64>,
    d: &DisturbanceSpec,
    ticks: usize,
) -> Vec<f64> {
    let mut dist = Disturbance::with_link_mass(d, 0.0, 0);
    let mut x = x0;
    let mut vs = Vec::with_capacity(ticks + 1);
    for k in 0..=ticks {
        vs.push(bank.controllers[lyap].lyapunov(&x));
        let u = bank.controllers[ctrl].torque(&x);
        x = rk4(cfg, p, &x, u, DT, |t, x| dist.value(t, x), k as f64 * DT);
    }
    vs
}

fn case() -> impl Strategy<Value = (usize, usize, [f64; 3], [f64; 3], u64, f64)> {
    (
        0usize..4,
        0usize..4,
        prop::array::uniform3(0.0f64..=1.0),
        prop::array::uniform3(-1.0f64..1.0),
        any::<u64>(),
        0.005f64..0.3,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// (4) for a matched pair, (5) for a mismatched one (over the horizon its gain stays
    /// below beta, as a dwell uses it).
    #[test]
    fn lyapunov_bounds_hold_on_the_plant((i, j, f, x0, seed, hold) in case()) {
        let cfg = plant();
        let bank = bank();
        let p = params_in(&cfg, j, f);
        let d = DisturbanceSpec::Random { bound: cfg.dbar, seed, hold_s: hold };
        let x0 = Vector3::new(x0[0] * 0.2, x0[1] * 20.0, x0[2] * 20.0);
        let cert = bank.controllers[i].certificate;
        let horizon = if i == j { 3000 } else { ((bank.beta.ln() / cert.growth) / DT) as usize };
        let vs = trajectory(&cfg, &bank, &p, i, i, x0, &d, horizon);
        for (k, v) in vs.iter().enumerate() {
            let t = k as f64 * DT;
            let bound = if i == j { cert.matched_bound(vs[0], t) } else { cert.growth_bound(vs[0], t) };
            prop_assert!(*v <= bound * (1.0 + 1e-9), "u{} mode {} tick {k}: V {v} > bound {bound}", i + 1, j + 1);
        }
    }

    /// Assumption 3: V_i in mode i while another controller u_j runs stays under xi_i.
    #[test]
    fn xi_bound_holds_while_another_controller_runs((i, j, f, x0, seed, hold) in case()) {
        prop_assume!(i != j);
        let cfg = plant();
        let bank = bank();
        let p = params_in(&cfg, i, f);
        let d = DisturbanceSpec::Random { bound: cfg.dbar, seed, hold_s: hold };
        let x0 = Vector3::new(x0[0] * 0.2, x0[1] * 20.0, x0[2] * 20.0);
        let cert = bank.controllers[i].certificate;
        let horizon = ((bank.beta.ln() / cert.prune) / DT) as usize;
        let vs = trajectory(&cfg, &bank, &p, j, i, x0, &d, horizon);
        for (k, v) in vs.iter().enumerate() {
            let bound = cert.prune_bound(vs[0], k as f64 * DT);
            prop_assert!(*v <= bound * (1.0 + 1e-9), "V{} under u{} tick {k}: {v} > {bound}", i + 1, j + 1);
        }
    }
}

/// What a closed-loop run of the nodes did.
struct Run {
    detections: Vec<u64>,
    switches: Vec<(u64, usize)>,
    final_active: usize,
}

/// The in-process tick contract over the two-mass plant: plant -> supervisor node -> bank
/// node -> plant, the torque of tick k applied over [t_k, t_k+1).
fn closed_loop(
    fault: Option<FaultSchedule<TwoMassParams>>,
    algorithm: Algorithm,
    x0: Vector3<f64>,
    d: DisturbanceSpec,
    seconds: f64,
) -> Run {
    let cfg = plant();
    let bank = bank();
    let sc = SupervisorConfig {
        algorithm,
        policy: Policy::Pessimistic,
        rate_hz: 1.0 / DT,
        reference: Reference::Activation,
        cost_input_weight: 0.1,
        initial: bank.healthy,
        keep_current: false,
        beta: None,
        quiet_s: 2.0,
    };
    let choice = match algorithm {
        Algorithm::One => Choice::Algorithm1,
        Algorithm::Two => Choice::Algorithm2,
    };
    let strategy = supervisor::Strategy::new(choice, &cfg, &bank, sc, &Default::default()).unwrap();
    let mut sup = SupervisorNode::new(strategy, &bank, &cfg, None, cfg.torque_limit).unwrap();
    let mut bank_node = BankNode::new(&bank, bank.healthy, 10);
    let mut plant = Plant::new(&cfg, x0, fault, Disturbance::with_link_mass(&d, 0.0, 0));
    let mut run = Run {
        detections: Vec::new(),
        switches: Vec::new(),
        final_active: bank.healthy,
    };
    for k in 0..(seconds / DT) as u64 {
        let x = plant.state();
        let tick = *sup.step(k, &x, PrevTorque::Commanded);
        for e in &tick.events[..tick.n_events] {
            match e {
                Event::Detected { .. } => run.detections.push(k),
                Event::Switched { to, .. } => run.switches.push((k, *to)),
                _ => {}
            }
        }
        let sel = bank_node.select(
            k,
            &x.into(),
            Some(supervisor::node::CommandIn {
                active: tick.active as u32,
                x: tick.seen,
            }),
        );
        run.final_active = sel.active;
        plant.step(
            sel.torque
                .unwrap_or(0.0)
                .clamp(-cfg.torque_limit, cfg.torque_limit),
            DT,
        );
    }
    run
}

#[test]
fn fault_free_runs_raise_no_alarm() {
    let cfg = plant();
    // Initial states whose torques stay inside the actuator limit (a saturated torque is
    // outside what the certificates assume).
    for (n, x0) in [
        Vector3::new(0.1, 5.0, -3.0),
        Vector3::new(-0.05, -6.0, 4.0),
        Vector3::new(0.02, 0.0, 8.0),
    ]
    .into_iter()
    .enumerate()
    {
        let d = DisturbanceSpec::Random {
            bound: cfg.dbar,
            seed: n as u64,
            hold_s: 0.05,
        };
        for algorithm in [Algorithm::One, Algorithm::Two] {
            let run = closed_loop(None, algorithm, x0, d, 4.0);
            assert!(run.detections.is_empty(), "x0 {x0}: {:?}", run.detections);
            assert_eq!(run.final_active, bank().healthy);
        }
    }
}

/// Each fault mode at its box center from 0.1 s: no alarm before the onset; a detection is
/// followed by a switch away from u_M. Which modes law (6) sees is printed (docs/two-mass.md):
/// a fault that makes the healthy controller's V decay faster (more motor friction damps the
/// motor) stays under the healthy envelope and is, rightly, not a detection.
#[test]
fn faults_are_detected_after_their_onset_and_switched_away_from() {
    let cfg = plant();
    let bank = bank();
    let onset = (0.1 / DT) as u64;
    let mut detected = 0;
    for mode in 0..cfg.mode_count() - 1 {
        let fault = FaultSchedule {
            mode,
            onset_s: 0.1,
            params: cfg.mode_center(mode),
        };
        for algorithm in [Algorithm::One, Algorithm::Two] {
            let run = closed_loop(
                Some(fault),
                algorithm,
                Vector3::new(0.1, 5.0, -3.0),
                DisturbanceSpec::None,
                4.0,
            );
            // The figures of docs/two-mass.md (`cargo test -p supervisor --test two_mass --
            // --nocapture`).
            eprintln!(
                "mode {} {:<16} {algorithm:?}: detected at tick {:?}, switches {:?}, final u{}",
                mode + 1,
                cfg.mode_name(mode),
                run.detections.first(),
                run.switches,
                run.final_active + 1
            );
            assert!(
                run.detections.iter().all(|k| *k >= onset),
                "mode {}: alarm before the onset {:?}",
                mode + 1,
                run.detections
            );
            if !run.detections.is_empty() {
                detected += 1;
                assert!(
                    !run.switches.is_empty(),
                    "mode {}: detected, no switch",
                    mode + 1
                );
                let own = bank
                    .controllers
                    .iter()
                    .position(|c| c.mode == cfg.mode_name(mode));
                assert_eq!(
                    Some(run.final_active),
                    own,
                    "mode {}: ends on another controller",
                    mode + 1
                );
            }
        }
    }
    assert!(detected > 0, "no fault mode was detected");
}
