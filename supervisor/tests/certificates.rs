//! The certificates hold on the nonlinear plant: random parameters in each mode's box, random
//! initial states, random admissible disturbances |d(t)| <= dbar, the torque held over each
//! tick (ZOH at 1 kHz) and RK4, as in the emulator. Checked at every tick:
//! (4) for matched pairs, (5) for mismatched pairs, Assumption 3 for the xi bound.

use std::path::Path;

use nalgebra::Vector4;
use plant_emulator::{rk4_step, Disturbance, DisturbanceSpec, Params, PlantConfig};
use proptest::prelude::*;
use supervisor::{Algorithm, Bank, Event, Policy, Reference, Supervisor, SupervisorConfig};

const DT: f64 = 1e-3;

fn plant() -> PlantConfig {
    PlantConfig::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/plant.toml"
    )))
    .unwrap()
}

fn bank() -> Bank {
    Bank::<4>::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/bank.toml"
    )))
    .unwrap()
}

/// A point of mode `j`'s box from fractions in [0, 1].
fn params_in(cfg: &PlantConfig, j: usize, f: [f64; 3]) -> Params {
    let m = &cfg.modes[j];
    let lerp = |iv: [f64; 2], t: f64| iv[0] + (iv[1] - iv[0]) * t;
    Params {
        b: lerp(m.b, f[0]),
        k: lerp(m.k, f[1]),
        c: lerp(m.c, f[2]),
        ..cfg.nominal
    }
}

#[allow(clippy::too_many_arguments)]
/// Simulates `x' = f(x, -K_ctrl x) + d in mode params `p` and returns V_h along the way.
fn trajectory(
    cfg: &PlantConfig,
    bank: &Bank,
    p: &Params,
    ctrl: usize,
    lyap: usize,
    x0: Vector4<f64>,
    d: &DisturbanceSpec,
    ticks: usize,
) -> Vec<f64> {
    trajectory_in_region(cfg, bank, p, ctrl, lyap, x0, d, ticks).0
}

#[allow(clippy::too_many_arguments)]
/// [`trajectory`], and how many of its samples lie in the region of the regional
/// certificates (a prefix: up to the first sample with |theta_l| > theta_max; all of them
/// without a premise).
fn trajectory_in_region(
    cfg: &PlantConfig,
    bank: &Bank,
    p: &Params,
    ctrl: usize,
    lyap: usize,
    x0: Vector4<f64>,
    d: &DisturbanceSpec,
    ticks: usize,
) -> (Vec<f64>, usize) {
    let mut dist = Disturbance::new(d, &cfg.nominal);
    let mut x = x0;
    let mut vs = Vec::with_capacity(ticks + 1);
    let mut inside = None;
    for k in 0..=ticks {
        if inside.is_none() && bank.premise.is_some_and(|p| x[2].abs() > p.theta_l_max) {
            inside = Some(k);
        }
        vs.push(bank.controllers[lyap].lyapunov(&x));
        let u = bank.controllers[ctrl].torque(&x);
        x = rk4_step(
            p,
            cfg.spring_sign,
            &x,
            u,
            DT,
            |t, x| dist.value(t, x),
            k as f64 * DT,
        );
    }
    let n = inside.unwrap_or(vs.len());
    (vs, n)
}

fn case() -> impl Strategy<Value = (usize, usize, [f64; 3], [f64; 4], u64, f64)> {
    (
        0usize..5,
        0usize..5,
        prop::array::uniform3(0.0f64..=1.0),
        prop::array::uniform4(-1.5f64..1.5),
        any::<u64>(),
        0.005f64..0.3,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 600, ..ProptestConfig::default() })]

    /// Controller i on a plant of mode j: (4) when i == j, (5) when i != j. The regional
    /// certificate is checked while the trajectory stays in its region (its premise), the
    /// global one on the whole horizon.
    #[test]
    fn lyapunov_bounds_hold_on_the_nonlinear_plant((i, j, f, x0, seed, hold) in case()) {
        let cfg = plant();
        let bank = bank();
        let p = params_in(&cfg, j, f);
        let d = DisturbanceSpec::Random { bound: cfg.dbar, seed, hold_s: hold };
        let x0 = Vector4::from(x0);
        let c = &bank.controllers[i];
        for (cert, regional) in [(c.certificate, true), (c.global.certificate, false)] {
            // Mismatched bounds are used over a dwell; check them while their gain stays <= beta.
            let horizon = if i == j { 3000 } else { ((bank.beta.ln() / cert.growth) / DT) as usize };
            let (vs, inside) = trajectory_in_region(&cfg, &bank, &p, i, i, x0, &d, horizon);
            let n = if regional { inside } else { vs.len() };
            for (k, v) in vs.iter().enumerate().take(n) {
                let t = k as f64 * DT;
                let bound = if i == j { cert.matched_bound(vs[0], t) } else { cert.growth_bound(vs[0], t) };
                prop_assert!(*v <= bound * (1.0 + 1e-9), "u{} mode {} tick {k} (regional {regional}): V {v} > bound {bound}", i + 1, j + 1);
            }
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
        let c = &bank.controllers[i];
        for (cert, regional) in [(c.certificate, true), (c.global.certificate, false)] {
            let horizon = ((bank.beta.ln() / cert.prune) / DT) as usize;
            let (vs, inside) = trajectory_in_region(&cfg, &bank, &p, j, i, Vector4::from(x0), &d, horizon);
            let n = if regional { inside } else { vs.len() };
            for (k, v) in vs.iter().enumerate().take(n) {
                let bound = cert.prune_bound(vs[0], k as f64 * DT);
                prop_assert!(*v <= bound * (1.0 + 1e-9), "V{} under u{} tick {k} (regional {regional}): {v} > {bound}", i + 1, j + 1);
            }
        }
    }
}

/// Fault-free runs from many random initial states raise no alarm, with either reference.
#[test]
fn no_alarm_in_fault_free_runs() {
    let cfg = plant();
    let bank = bank();
    let healthy = bank.healthy;
    let mut rng = 0x5eed_u64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut runs = 0;
    for n in 0..200 {
        let x0 = Vector4::new(
            3.0 * next() - 1.5,
            3.0 * next() - 1.5,
            3.0 * next() - 1.5,
            3.0 * next() - 1.5,
        );
        let d = if n % 2 == 0 {
            DisturbanceSpec::Random {
                bound: cfg.dbar,
                seed: n,
                hold_s: 0.05,
            }
        } else {
            DisturbanceSpec::Constant {
                value: if n % 4 == 1 { cfg.dbar } else { -cfg.dbar },
            }
        };
        for reference in [
            Reference::Activation,
            Reference::Sliding { window_ticks: 250 },
        ] {
            let sc = SupervisorConfig {
                algorithm: Algorithm::Two,
                policy: Policy::Pessimistic,
                rate_hz: 1.0 / DT,
                reference,
                cost_input_weight: 0.1,
                initial: healthy,
                keep_current: false,
                beta: None,
                quiet_s: 2.0,
            };
            let mut sup = Supervisor::new(&bank, sc).unwrap();
            let mut dist = Disturbance::new(&d, &cfg.nominal);
            let mut x = x0;
            let mut u = [0.0; 5];
            for k in 0..5000 {
                for (ui, c) in u.iter_mut().zip(&bank.controllers) {
                    *ui = c.torque(&x);
                }
                let decision = sup.tick(&x, &u);
                assert!(
                    !decision
                        .events
                        .iter()
                        .any(|e| matches!(e, Event::Detected { .. })),
                    "false alarm: run {n}, {reference:?}, tick {k}, x0 {x0:?}"
                );
                x = rk4_step(
                    &cfg.nominal,
                    cfg.spring_sign,
                    &x,
                    u[decision.active],
                    DT,
                    |t, x| dist.value(t, x),
                    k as f64 * DT,
                );
            }
            runs += 1;
        }
    }
    assert_eq!(runs, 400);
}

/// The check above has teeth: a certificate claiming three times the certified decay is
/// violated on the paper's initial state, half the certified growth from the worst direction.
#[test]
fn overstated_certificates_are_caught() {
    let cfg = plant();
    let bank = bank();
    let x0 = Vector4::new(1.0, 0.4, 0.5, 0.1);
    let d = DisturbanceSpec::None;
    let h = bank.healthy;
    let mut cert = bank.controllers[h].certificate;
    cert.decay *= 3.0;
    let vs = trajectory(&cfg, &bank, &cfg.nominal, h, h, x0, &d, 3000);
    assert!(vs
        .iter()
        .enumerate()
        .any(|(k, v)| *v > cert.matched_bound(vs[0], k as f64 * DT)));
    // u5 on the severe stiffness loss (mode 2), against half its certified growth rate, from
    // the direction where V5 grows fastest (the top generalized eigenvector of (A'H + HA, H)
    // at the worst vertex, small enough for sin(theta_l) ~ theta_l).
    let mut cert = bank.controllers[h].certificate;
    cert.growth *= 0.5;
    cert.gamma_growth = 0.0;
    let hm = bank.controllers[h].h;
    let gain = bank.controllers[h].gain;
    let l = nalgebra::Cholesky::new(hm).unwrap().l();
    let linv = l.try_inverse().unwrap();
    let (p, x0) = [0.0, 1.0]
        .into_iter()
        .map(|f| {
            let p = params_in(&cfg, 1, [0.0, f, 0.0]);
            let (a, b) = plant_emulator::model::linear(&p, cfg.spring_sign, 1.0);
            let acl = a - b * gain;
            let m = acl.transpose() * hm + hm * acl;
            let sm = linv * m * linv.transpose();
            let e = nalgebra::SymmetricEigen::new((sm + sm.transpose()) * 0.5);
            let top = e.eigenvalues.imax();
            let x = linv.transpose() * e.eigenvectors.column(top);
            (e.eigenvalues[top], p, x.normalize() * 0.01)
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, p, x)| (p, x))
        .unwrap();
    let vs = trajectory(&cfg, &bank, &p, h, h, x0, &d, 20);
    let worst = vs
        .iter()
        .enumerate()
        .map(|(k, v)| v / cert.growth_bound(vs[0], k as f64 * DT))
        .fold(0.0, f64::max);
    assert!(worst > 1.0, "worst ratio {worst}");
}
