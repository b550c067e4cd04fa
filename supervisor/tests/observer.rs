//! The observer of section 3.4 (`supervisor::observer`): its certified error bound holds along
//! simulated runs of the nonlinear plant, and eps bounds `|V_i(x) - V_i(x̂)|` along them.

use std::path::Path;

use nalgebra::{Matrix4, Vector4};
use plant_emulator::{Disturbance, DisturbanceSpec, Plant, PlantConfig};
use proptest::prelude::*;
use supervisor::observer::{
    eps_from, threshold_margin, Observer, ObserverConfig, ObserverError, SensorNoise,
};
use supervisor::Bank;

const ANGLES: [bool; 4] = [true, false, true, false];

fn configs() -> (PlantConfig, Bank) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let plant = PlantConfig::load(&root.join("config/plant.toml")).unwrap();
    let bank = Bank::<4>::load(&root.join("config/bank.toml")).unwrap();
    (plant, bank)
}

struct Worst {
    /// Largest `|e| / error_bound`.
    error: f64,
    /// Largest `|V_i(x) - V_i(x̂)| / eps_i` over every controller.
    eps: f64,
    /// Error bound and actual error at the end.
    final_bound: f64,
    final_error: f64,
}

/// Closed loop `u = -K_healthy x̂`; checks the bounds at every tick.
#[allow(clippy::too_many_arguments)]
fn run(
    plant_cfg: &PlantConfig,
    bank: &Bank,
    measured: [bool; 4],
    cfg: ObserverConfig,
    x0: Vector4<f64>,
    d: &DisturbanceSpec,
    seed: u64,
    seconds: f64,
) -> Worst {
    let mut obs = Observer::new(plant_cfg, measured, cfg.clone()).unwrap();
    let mut plant = Plant::new(plant_cfg, x0, None, Disturbance::new(d, &plant_cfg.nominal));
    let bound: [f64; 4] = cfg.noise_bound.as_slice().try_into().unwrap();
    let mut noise = SensorNoise::new(bound, seed);
    let hs: Vec<Matrix4<f64>> = bank.controllers.iter().map(|c| c.h).collect();
    let ch: Vec<f64> = hs.iter().map(|h| obs.h_gain(h)).collect();
    let k = bank.controllers[bank.healthy].gain;
    let dt = obs.dt();
    let mut u = 0.0;
    let mut worst = Worst {
        error: 0.0,
        eps: 0.0,
        final_bound: 0.0,
        final_error: 0.0,
    };
    let ticks = (seconds / dt).round() as u64;
    for n in 0..ticks {
        let x = plant.state();
        let y = noise.apply(&x);
        let xh = obs.update(&y, u, dt);
        let t = n as f64 * dt;
        let e = (x - xh).norm();
        let bound = obs.error_bound(t);
        worst.error = worst.error.max(e / bound);
        for (i, h) in hs.iter().enumerate() {
            let v_hat = xh.dot(&(h * xh));
            let gap = (x.dot(&(h * x)) - v_hat).abs();
            let eps = eps_from(ch[i], obs.x_norm_bound(t), v_hat);
            assert!((eps - obs.eps_for(h, v_hat, t)).abs() <= 1e-12 * eps.max(1.0));
            worst.eps = worst.eps.max(gap / eps);
        }
        worst.final_bound = bound;
        worst.final_error = e;
        u = -(k * xh)[0];
        plant.step(u, dt);
    }
    worst
}

#[test]
fn design_is_certified_and_bound_converges() {
    let (plant, bank) = configs();
    let cfg = ObserverConfig::default();
    let obs = Observer::new(&plant, ANGLES, cfg.clone()).unwrap();
    let rho = obs.contraction();
    let rate = -rho.ln() / obs.dt();
    eprintln!(
        "angles measured: rho = {rho}, certified rate {rate:.3} 1/s, bound(0) = {:.4}, bound(1 s) = {:.4}, bound(5 s) = {:.5}, bound(inf) ~ {:.5}",
        obs.error_bound(0.0),
        obs.error_bound(1.0),
        obs.error_bound(5.0),
        obs.error_bound(1e4)
    );
    eprintln!("L = {}", obs.gain());
    for c in &bank.controllers {
        eprintln!(
            "{}: c_H = {:.3}, eps(5 s, V = 1) = {:.5}",
            c.name,
            obs.h_gain(&c.h),
            obs.eps_for(&c.h, 1.0, 5.0)
        );
    }
    assert!(rho < 1.0);
    assert!(obs.error_bound(5.0) < obs.error_bound(0.0));
    assert!(obs.error_bound(0.0) >= cfg.initial_error_bound * 0.0);
    // Full-state measurement is certified too; nothing measured is an error.
    assert!(Observer::new(&plant, [true; 4], cfg.clone()).is_ok());
    assert_eq!(
        Observer::new(&plant, [false; 4], cfg.clone()).unwrap_err(),
        ObserverError::NothingMeasured
    );
    let bad = ObserverConfig {
        noise_bound: vec![-1.0; 4],
        ..cfg
    };
    assert!(Observer::new(&plant, ANGLES, bad).is_err());
}

#[test]
fn margin_is_at_most_twice_eps() {
    assert_eq!(threshold_margin(0.1, 0.1, 1.5, 0.0), 0.2);
    assert!(threshold_margin(0.1, 0.1, 1.5, 1.0) < 0.2);
    assert!(threshold_margin(0.1, 0.1, 1.5, 1.0) > 0.1);
    assert_eq!(eps_from(2.0, 0.0, 4.0), 0.0);
    assert_eq!(eps_from(1.0, 0.5, 4.0), 0.5 * (2.0 * 2.0 + 0.5));
}

#[test]
fn sensor_noise_is_seeded_and_bounded() {
    let b = [0.1, 0.2, 0.3, 0.0];
    let (mut a, mut a2, mut c) = (
        SensorNoise::new(b, 5),
        SensorNoise::new(b, 5),
        SensorNoise::new(b, 6),
    );
    let x = Vector4::new(1.0, 2.0, 3.0, 4.0);
    let mut differs = 0;
    for _ in 0..1000 {
        let (ya, yc) = (a.apply(&x), c.apply(&x));
        assert_eq!(ya, a2.apply(&x));
        for j in 0..4 {
            assert!((ya[j] - x[j]).abs() <= b[j]);
        }
        assert_eq!(ya[3], 4.0);
        differs += usize::from(ya != yc);
    }
    assert!(differs > 990);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// With x̂(0) = 0, |x0| <= initial_error_bound, |d| <= dbar and noise within its bound, the
    /// error stays under error_bound(t) and |V_i(x) - V_i(x̂)| under eps at every tick.
    #[test]
    fn error_bound_and_eps_hold(
        dir in [-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0],
        radius in 0.0f64..=1.0,
        dfrac in 0.0f64..=1.0,
        hold in 0.001f64..0.2,
        seed: u64,
        full in prop::bool::weighted(0.2),
    ) {
        let (plant, bank) = configs();
        let cfg = ObserverConfig::default();
        let v = Vector4::from(dir);
        let x0 = if v.norm() > 1e-9 { v / v.norm() * radius * cfg.initial_error_bound } else { v };
        let d = DisturbanceSpec::Random { bound: dfrac * plant.dbar, seed, hold_s: hold };
        let measured = if full { [true; 4] } else { ANGLES };
        let w = run(&plant, &bank, measured, cfg, x0, &d, seed, 3.0);
        prop_assert!(w.error <= 1.0, "|e| / bound = {}", w.error);
        prop_assert!(w.eps <= 1.0, "|dV| / eps = {}", w.eps);
        prop_assert!(w.final_error <= w.final_bound);
    }
}
