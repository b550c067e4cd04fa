//! The stepping plant against closed-form oracles and its own invariants.

use nalgebra::{Matrix5, Vector4};
use plant_emulator::model::linear;
use plant_emulator::{
    rk4_step, Disturbance, DisturbanceSpec, FaultSpec, Params, Plant, PlantConfig, SpringSign,
};

fn shipped() -> PlantConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/plant.toml");
    PlantConfig::load(path.as_ref()).unwrap()
}

const X0: [f64; 4] = [1.0, 0.4, 0.5, 0.1];

fn x0() -> Vector4<f64> {
    Vector4::from(X0)
}

/// `x(t) = e^{At} x0 + (int_0^t e^{As} ds) B u`, from the exponential of `[[A, B], [0, 0]]`.
fn analytic(p: &Params, sign: SpringSign, x0: &Vector4<f64>, u: f64, t: f64) -> Vector4<f64> {
    let (a, b) = linear(p, sign, 1.0);
    let mut m = Matrix5::zeros();
    m.fixed_view_mut::<4, 4>(0, 0).copy_from(&a);
    m.fixed_view_mut::<4, 1>(0, 4).copy_from(&b);
    let e = (m * t).exp();
    e.fixed_view::<4, 4>(0, 0) * x0 + e.fixed_view::<4, 1>(0, 4) * u
}

#[test]
fn rk4_matches_the_analytic_linear_solution() {
    // mgh = 0 and d = 0 make the plant linear: x' = A x + B u.
    for sign in [SpringSign::Physical, SpringSign::AsPrinted] {
        let mut cfg = shipped();
        cfg.nominal.mgh = 0.0;
        cfg.spring_sign = sign;
        let u = 0.3;
        let dt = 1e-3;
        let mut plant = Plant::new(&cfg, x0(), None, Disturbance::none());
        for n in 1..=2000 {
            plant.step(u, dt);
            if n % 500 == 0 {
                let want = analytic(&cfg.nominal, sign, &x0(), u, plant.time());
                let err = (plant.state() - want).norm() / want.norm().max(1.0);
                // RK4 global error ~ t (lambda dt)^4 lambda / 120 with |lambda| ~ 7/s: ~1e-10.
                assert!(
                    err < 1e-9,
                    "{sign:?} t = {}: relative error {err:e}",
                    plant.time()
                );
            }
        }
    }
}

#[test]
fn rk4_converges_at_fourth_order() {
    // The nonlinear plant with the link-mass disturbance, against a 100x finer RK4.
    let cfg = shipped();
    let run = |h: f64| {
        let mut d = Disturbance::new(&cfg.disturbance, &cfg.nominal);
        let mut x = x0();
        let n = (1.0 / h).round() as usize;
        for i in 0..n {
            let t = i as f64 * h;
            x = rk4_step(
                &cfg.nominal,
                cfg.spring_sign,
                &x,
                0.5,
                h,
                |t, x| d.value(t, x),
                t,
            );
        }
        x
    };
    let reference = run(1e-4);
    let e1 = (run(0.02) - reference).norm();
    let e2 = (run(0.01) - reference).norm();
    let ratio = e1 / e2;
    assert!(
        (13.0..19.0).contains(&ratio),
        "error ratio {ratio} ({e1:e} / {e2:e}), want ~16"
    );
}

#[test]
fn origin_is_a_fixed_point() {
    let cfg = shipped();
    for spec in [DisturbanceSpec::None, cfg.disturbance] {
        let d = Disturbance::new(&spec, &cfg.nominal);
        let mut plant = Plant::new(&cfg, Vector4::zeros(), None, d);
        for _ in 0..1000 {
            plant.step(0.0, 1e-3);
        }
        assert_eq!(plant.state(), Vector4::zeros(), "{spec:?}");
    }
}

/// `E = Jm wm^2/2 + Jl wl^2/2 + k (theta_l - theta_m)^2/2 + mgh (1 - cos theta_l)`.
fn energy(p: &Params, x: &Vector4<f64>) -> f64 {
    0.5 * p.jm * x[1] * x[1]
        + 0.5 * p.jl * x[3] * x[3]
        + 0.5 * p.k * (x[2] - x[0]).powi(2)
        + p.mgh * (1.0 - x[2].cos())
}

#[test]
fn energy_is_conserved_without_friction_and_dissipated_with_it() {
    let mut cfg = shipped();
    cfg.nominal.b = 0.0;
    let mut plant = Plant::new(&cfg, x0(), None, Disturbance::none());
    let e0 = energy(&cfg.nominal, &x0());
    for _ in 0..10_000 {
        plant.step(0.0, 1e-3);
        let drift = (energy(&cfg.nominal, &plant.state()) - e0).abs() / e0;
        assert!(
            drift < 1e-8,
            "energy drift {drift:e} at t = {}",
            plant.time()
        );
    }
    // dE/dt = -b wm^2 <= 0 with friction.
    let cfg = shipped();
    let mut plant = Plant::new(&cfg, x0(), None, Disturbance::none());
    let mut e = energy(&cfg.nominal, &x0());
    for _ in 0..10_000 {
        plant.step(0.0, 1e-3);
        let next = energy(&cfg.nominal, &plant.state());
        assert!(next <= e + 1e-12, "energy rose from {e} to {next}");
        e = next;
    }
    assert!(e < 0.5 * energy(&cfg.nominal, &x0()));
    // The printed spring sign is not conservative: the same energy is not kept.
    let mut cfg = shipped();
    cfg.nominal.b = 0.0;
    cfg.spring_sign = SpringSign::AsPrinted;
    let mut plant = Plant::new(&cfg, x0(), None, Disturbance::none());
    for _ in 0..1000 {
        plant.step(0.0, 1e-3);
    }
    assert!((energy(&cfg.nominal, &plant.state()) - e0).abs() > 0.01 * e0);
}

#[test]
fn fault_switches_parameters_exactly_at_the_onset_tick() {
    let cfg = shipped();
    let dt = 1e-3;
    let paper = FaultSpec {
        mode: 1,
        onset_s: 1.5,
        b: Some(11.69),
        ..Default::default()
    };
    let fault = paper.resolve(&cfg).unwrap();
    let mut d_ref = Disturbance::new(&cfg.disturbance, &cfg.nominal);
    let d = Disturbance::new(&cfg.disturbance, &cfg.nominal);
    let mut plant = Plant::new(&cfg, x0(), Some(fault), d);
    let u = |n: u64| (n as f64 * 0.01).sin();
    for n in 0..3000u64 {
        let t = plant.time();
        assert_eq!(t, n as f64 * dt);
        let truth = plant.truth();
        let faulty = n >= 1500;
        assert_eq!(truth.mode, faulty.then_some(0), "tick {n}");
        let p = if faulty { fault.params } else { cfg.nominal };
        assert_eq!(truth.params, p, "tick {n}");
        let want = rk4_step(
            &p,
            cfg.spring_sign,
            &plant.state(),
            u(n),
            dt,
            |t, x| d_ref.value(t, x),
            t,
        );
        plant.step(u(n), dt);
        assert_eq!(plant.state(), want, "tick {n}");
    }
    assert_eq!(fault.params.b, 11.69);
    assert_eq!(
        Params {
            b: cfg.nominal.b,
            ..fault.params
        },
        cfg.nominal
    );
}

#[test]
fn onset_between_ticks_applies_from_the_next_boundary() {
    let cfg = shipped();
    let fault = FaultSpec {
        mode: 4,
        onset_s: 0.0105,
        c: Some(35.0),
        ..Default::default()
    }
    .resolve(&cfg)
    .unwrap();
    let mut plant = Plant::new(&cfg, x0(), Some(fault), Disturbance::none());
    for _ in 0..10 {
        plant.step(1.0, 1e-3);
    }
    assert_eq!(plant.truth().mode, None); // t = 0.010 < 0.0105
    plant.step(1.0, 1e-3);
    assert_eq!(plant.truth().mode, Some(3)); // t = 0.011
    assert_eq!(plant.truth().params.c, 35.0);

    // With 4 substeps of 0.25 ms the switch happens at the substep boundary 0.0105.
    let mut cfg4 = cfg.clone();
    cfg4.substeps = 4;
    let mut plant = Plant::new(&cfg4, x0(), Some(fault), Disturbance::none());
    let mut x = x0();
    let h = 0.25e-3;
    for n in 0..11 {
        plant.step(1.0, 1e-3);
        for s in 0..4 {
            let t = n as f64 * 1e-3 + s as f64 * h;
            let p = if n * 4 + s >= 42 {
                fault.params
            } else {
                cfg.nominal
            };
            x = rk4_step(&p, cfg.spring_sign, &x, 1.0, h, |_, _| 0.0, t);
        }
    }
    assert!(
        (plant.state() - x).norm() < 1e-14,
        "{}",
        (plant.state() - x).norm()
    );
}

#[test]
fn time_counts_ticks_and_rebases_when_dt_changes() {
    let cfg = shipped();
    let mut plant = Plant::new(&cfg, x0(), None, Disturbance::none());
    for _ in 0..1_000_000 {
        plant.step(0.0, 1e-3);
    }
    assert_eq!(plant.time(), 1_000_000.0 * 1e-3);
    let mut plant = Plant::new(&cfg, x0(), None, Disturbance::none());
    for _ in 0..10 {
        plant.step(0.0, 1e-3);
    }
    for _ in 0..10 {
        plant.step(0.0, 2e-3);
    }
    assert_eq!(plant.time(), 10.0 * 1e-3 + 10.0 * 2e-3);
}
