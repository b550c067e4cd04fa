//! The "standard FI" baseline (`supervisor::isolation`) in closed loop with the emulated plant
//! and the shipped bank: the true class is never excluded while the uncertainty stays within
//! the configured bounds, fault-free runs raise no alarm, and the paper's scenario is isolated.

use std::path::Path;

use nalgebra::{RowVector4, Vector4};
use plant_emulator::{Disturbance, DisturbanceSpec, FaultSchedule, FaultSpec, Plant, PlantConfig};
use proptest::prelude::*;
use supervisor::algorithm::candidate_torques;
use supervisor::isolation::{IsolationConfig, IsolationSupervisor};
use supervisor::observer::SensorNoise;
use supervisor::{Bank, Event, Why, MAX_CONTROLLERS};

const RATE: f64 = 1000.0;

fn configs() -> (PlantConfig, Bank) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let plant = PlantConfig::load(&root.join("config/plant.toml")).unwrap();
    let bank = Bank::<4>::load(&root.join("config/bank.toml")).unwrap();
    (plant, bank)
}

/// What a closed-loop run produced.
#[derive(Debug, Default)]
struct Outcome {
    /// Ticks of the first detection and of the isolation.
    detected: Option<u64>,
    isolated: Option<u64>,
    /// Controller applied at the end.
    final_active: usize,
    /// Every class excluded, with the tick.
    exclusions: Vec<(usize, u64)>,
    /// Number of `Switched` events.
    switched_events: usize,
}

#[allow(clippy::too_many_arguments)]
fn run(
    plant_cfg: &PlantConfig,
    bank: &Bank,
    cfg: IsolationConfig,
    x0: Vector4<f64>,
    fault: Option<FaultSchedule>,
    disturbance: &DisturbanceSpec,
    noise: Option<SensorNoise>,
    seconds: f64,
    mut watch: impl FnMut(u64, &IsolationSupervisor),
) -> Outcome {
    let mut sup = IsolationSupervisor::new(plant_cfg, bank, cfg, RATE).unwrap();
    let d = Disturbance::new(disturbance, &plant_cfg.nominal);
    let mut plant = Plant::new(plant_cfg, x0, fault, d);
    let gains: Vec<RowVector4<f64>> = bank.controllers.iter().map(|c| c.gain).collect();
    let m = bank.len();
    let mut noise = noise;
    let mut cand = [0.0; MAX_CONTROLLERS];
    let mut out = Outcome::default();
    let class_of: Vec<usize> = (0..m)
        .map(|c| {
            (0..sup.classes())
                .find(|&s| sup.class_controller(s) == c)
                .unwrap_or(usize::MAX)
        })
        .collect();
    let ticks = (seconds * RATE).round() as u64;
    for k in 0..ticks {
        let x = plant.state();
        let y = match noise.as_mut() {
            Some(n) => Vector4::from(n.apply(&x)),
            None => x,
        };
        candidate_torques(&gains, &y, &mut cand[..m]);
        let dec = sup.tick(&y, &cand[..m]);
        let active = dec.active;
        for e in dec.events {
            match *e {
                Event::Detected { .. } => {
                    out.detected.get_or_insert(k);
                }
                Event::Switched {
                    why, dwell_ticks, ..
                } => {
                    assert_eq!((why, dwell_ticks), (Why::Detected, None));
                    out.switched_events += 1;
                    out.isolated.get_or_insert(k);
                }
                Event::Rejected { controller, .. } => {
                    out.exclusions.push((class_of[controller], k));
                }
                _ => panic!("unexpected event {e:?}"),
            }
        }
        watch(k, &sup);
        out.final_active = active;
        plant.step(cand[active], 1.0 / RATE);
    }
    out
}

/// A parameter value inside mode `s`'s box at fractions `r` of each interval.
fn fault_in_box(plant: &PlantConfig, s: usize, r: [f64; 3], onset_s: f64) -> FaultSchedule {
    let m = &plant.modes[s];
    let at = |iv: [f64; 2], r: f64| iv[0] + r * (iv[1] - iv[0]);
    let spec = FaultSpec {
        mode: s + 1,
        onset_s,
        b: Some(at(m.b, r[0])),
        k: Some(at(m.k, r[1])),
        c: Some(at(m.c, r[2])),
        ..Default::default()
    };
    spec.resolve(plant).unwrap()
}

#[test]
fn paper_scenario_detects_and_isolates_friction() {
    let (plant, bank) = configs();
    let fault = FaultSpec {
        mode: 1,
        onset_s: 1.5,
        b: Some(11.69),
        ..Default::default()
    }
    .resolve(&plant)
    .unwrap();
    let x0 = Vector4::new(1.0, 0.4, 0.5, 0.1);
    let cfg = IsolationConfig::default();
    let out = run(
        &plant,
        &bank,
        cfg.clone(),
        x0,
        Some(fault),
        &plant.disturbance,
        None,
        6.0,
        |_, _| {},
    );
    let t = |k: Option<u64>| k.map(|k| k as f64 / RATE);
    eprintln!(
        "paper case 1, default bounds: detection {:?} s, isolation {:?} s, exclusions {:?}, final u{}",
        t(out.detected),
        t(out.isolated),
        out.exclusions,
        out.final_active + 1
    );
    let detected = out.detected.expect("the fault is detected");
    assert!(
        detected >= 1500,
        "no detection before the onset: {detected}"
    );
    assert!(out.isolated.is_some(), "isolated");
    assert_eq!(out.final_active, 0, "u1 is applied");
    assert_eq!(out.switched_events, 1);
    assert!(out.exclusions.iter().all(|&(s, _)| s != 0));

    // The same with a measurement-noise bound (and noise within it).
    let cfg = IsolationConfig {
        noise_bound: vec![1e-3, 1e-2, 1e-3, 1e-2],
        ..IsolationConfig::default()
    };
    let noise = SensorNoise::new(cfg.noise_bound.as_slice().try_into().unwrap(), 7);
    let out = run(
        &plant,
        &bank,
        cfg.clone(),
        x0,
        Some(fault),
        &plant.disturbance,
        Some(noise),
        6.0,
        |_, _| {},
    );
    eprintln!(
        "paper case 1, noise bound {:?}: detection {:?} s, isolation {:?} s, exclusions {:?}, final u{}",
        cfg.noise_bound,
        t(out.detected),
        t(out.isolated),
        out.exclusions,
        out.final_active + 1
    );
    assert!(out.detected.is_none_or(|k| k >= 1500));
    assert!(out.exclusions.iter().all(|&(s, _)| s != 0));
}

#[test]
fn no_detection_without_fault() {
    let (plant, bank) = configs();
    let specs = [
        plant.disturbance,
        DisturbanceSpec::None,
        DisturbanceSpec::Constant { value: plant.dbar },
        DisturbanceSpec::Constant { value: -plant.dbar },
        DisturbanceSpec::Random {
            bound: plant.dbar,
            seed: 3,
            hold_s: 0.002,
        },
    ];
    for (i, spec) in specs.iter().enumerate() {
        for x0 in [
            Vector4::new(1.0, 0.4, 0.5, 0.1),
            Vector4::new(-0.8, 1.0, -0.3, -0.5),
        ] {
            let mut worst: f64 = 0.0;
            let out = run(
                &plant,
                &bank,
                IsolationConfig::default(),
                x0,
                None,
                spec,
                None,
                5.0,
                |_, sup| {
                    let (r, thr) = sup.detection_residual();
                    for j in 0..4 {
                        worst = worst.max(r[j].abs() / thr[j]);
                    }
                },
            );
            assert_eq!(out.detected, None, "{spec:?} x0 = {x0:?}");
            assert_eq!(out.final_active, bank.healthy);
            if i == 3 {
                // A disturbance at the bound uses most of the threshold.
                assert!(worst > 0.5, "{worst}");
            }
        }
    }
    // With sensor noise inside the configured bound.
    let cfg = IsolationConfig {
        noise_bound: vec![1e-3, 1e-2, 1e-3, 1e-2],
        ..IsolationConfig::default()
    };
    for seed in 0..4 {
        let out = run(
            &plant,
            &bank,
            cfg.clone(),
            Vector4::new(1.0, 0.4, 0.5, 0.1),
            None,
            &DisturbanceSpec::Random {
                bound: plant.dbar,
                seed,
                hold_s: 0.01,
            },
            Some(SensorNoise::new(
                cfg.noise_bound.as_slice().try_into().unwrap(),
                seed,
            )),
            4.0,
            |_, _| {},
        );
        assert_eq!(out.detected, None, "seed {seed}");
    }
}

#[test]
fn construction_checks() {
    let (plant, bank) = configs();
    let ok = IsolationSupervisor::new(&plant, &bank, IsolationConfig::default(), RATE).unwrap();
    assert_eq!(ok.classes(), 4);
    assert_eq!(ok.active(), bank.healthy);
    assert!((ok.dt() - 1e-3).abs() < 1e-15);
    for s in 0..4 {
        assert_eq!(ok.class_mode(s), s);
        assert_eq!(ok.class_controller(s), s);
    }
    assert!(IsolationSupervisor::new(&plant, &bank, IsolationConfig::default(), 0.0).is_err());
    assert!(IsolationSupervisor::new(&plant, &bank, IsolationConfig::default(), 10.0).is_err());
    let bad = IsolationConfig {
        lambda: -1.0,
        ..IsolationConfig::default()
    };
    assert!(IsolationSupervisor::new(&plant, &bank, bad, RATE).is_err());
    let bad = IsolationConfig {
        noise_bound: vec![0.0, f64::NAN, 0.0, 0.0],
        ..IsolationConfig::default()
    };
    assert!(IsolationSupervisor::new(&plant, &bank, bad, RATE).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// The true class is never excluded when |d| <= dbar and the noise stays within its bound.
    #[test]
    fn true_class_is_never_excluded(
        s in 0usize..4,
        r in [0.0f64..=1.0, 0.0f64..=1.0, 0.0f64..=1.0],
        onset in 0.05f64..2.0,
        x0 in [-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0],
        dfrac in 0.0f64..=1.0,
        hold in 0.001f64..0.2,
        seed: u64,
        noisy: bool,
    ) {
        let (plant, bank) = configs();
        let fault = fault_in_box(&plant, s, r, onset);
        let cfg = IsolationConfig {
            noise_bound: if noisy { vec![1e-3, 1e-2, 1e-3, 1e-2] } else { vec![0.0; 4] },
            ..IsolationConfig::default()
        };
        let noise = noisy.then(|| SensorNoise::new(cfg.noise_bound.as_slice().try_into().unwrap(), seed));
        let d = DisturbanceSpec::Random { bound: dfrac * plant.dbar, seed, hold_s: hold };
        let onset_tick = (onset * RATE - 1e-9).ceil() as u64;
        let out = run(&plant, &bank, cfg, Vector4::from(x0), Some(fault), &d, noise, 3.0, |_, _| {});
        if let Some(k) = out.detected {
            prop_assert!(k >= onset_tick, "detection at {} before onset {}", k, onset_tick);
        }
        prop_assert!(
            out.exclusions.iter().all(|&(c, _)| c != s),
            "true class {} excluded: {:?}", s, out.exclusions
        );
        if out.isolated.is_some() {
            prop_assert_eq!(out.final_active, s);
        }
    }
}

mod no_alloc {
    //! `IsolationSupervisor::tick` and `Observer::update` allocate nothing: a counting
    //! allocator armed per thread watches a run through detection, exclusions and isolation.

    use super::*;
    use supervisor::observer::{Observer, ObserverConfig};

    #[global_allocator]
    static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;

    #[test]
    fn per_tick_paths_do_not_allocate() {
        let (plant_cfg, bank) = configs();
        let fault = fault_in_box(&plant_cfg, 0, [0.3, 0.0, 0.0], 0.5);
        let mut sup =
            IsolationSupervisor::new(&plant_cfg, &bank, IsolationConfig::default(), RATE).unwrap();
        let mut obs = Observer::new(
            &plant_cfg,
            [true, false, true, false],
            ObserverConfig::default(),
        )
        .unwrap();
        let d = Disturbance::new(&plant_cfg.disturbance, &plant_cfg.nominal);
        let mut plant = Plant::new(&plant_cfg, Vector4::new(1.0, 0.4, 0.5, 0.1), Some(fault), d);
        let gains: Vec<RowVector4<f64>> = bank.controllers.iter().map(|c| c.gain).collect();
        let m = bank.len();
        let mut cand = [0.0; MAX_CONTROLLERS];
        let mut u = 0.0;
        let counting = test_support::Section::start();
        for _ in 0..3000 {
            let x = plant.state();
            let _ = obs.update(&x.into(), u, 1.0 / RATE);
            candidate_torques(&gains, &x, &mut cand[..m]);
            let active = sup.tick(&x, &cand[..m]).active;
            u = cand[active];
            plant.step(u, 1.0 / RATE);
        }
        let allocations = counting.stop();
        assert!(sup.isolated().is_some());
        assert_eq!(allocations, 0);
    }
}
