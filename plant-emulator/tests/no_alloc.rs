//! `Plant::step` does not allocate: a counting global allocator watches this thread.

use nalgebra::Vector4;
use plant_emulator::{Disturbance, DisturbanceSpec, FaultSpec, Plant, PlantConfig};

#[global_allocator]
static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;

#[test]
fn step_does_not_allocate() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/plant.toml");
    let mut cfg = PlantConfig::load(path.as_ref()).unwrap();
    cfg.substeps = 3;
    let fault = FaultSpec {
        mode: 1,
        onset_s: 0.5,
        b: Some(11.69),
        ..Default::default()
    }
    .resolve(&cfg)
    .unwrap();
    let specs = [
        cfg.disturbance,
        DisturbanceSpec::Random {
            bound: 0.017,
            seed: 3,
            hold_s: 0.01,
        },
        DisturbanceSpec::Constant { value: 0.01 },
        DisturbanceSpec::None,
    ];
    for spec in specs {
        let d = Disturbance::new(&spec, &cfg.nominal);
        let mut plant = Plant::new(&cfg, Vector4::new(1.0, 0.4, 0.5, 0.1), Some(fault), d);
        let counting = test_support::Section::start();
        let mut acc = 0.0;
        for n in 0..2000 {
            plant.step((n as f64 * 1e-3).cos(), 1e-3);
            acc += plant.truth().params.b + plant.state()[0] + plant.time();
        }
        let allocations = counting.stop();
        assert!(acc.is_finite());
        assert_eq!(
            allocations, 0,
            "{spec:?}: {allocations} allocations in 2000 steps"
        );
    }
}

#[test]
fn the_counter_sees_allocations() {
    assert!(test_support::counter_sees_allocations());
}
