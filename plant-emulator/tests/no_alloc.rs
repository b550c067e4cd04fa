//! `Plant::step` does not allocate: a counting global allocator watches this thread.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::Vector4;
use plant_emulator::{Disturbance, DisturbanceSpec, FaultSpec, Plant, PlantConfig};

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
        let before = ALLOCS.with(Cell::get);
        let mut acc = 0.0;
        for n in 0..2000 {
            plant.step((n as f64 * 1e-3).cos(), 1e-3);
            acc += plant.truth().params.b + plant.state()[0] + plant.time();
        }
        let after = ALLOCS.with(Cell::get);
        assert!(acc.is_finite());
        assert_eq!(
            after - before,
            0,
            "{spec:?}: {} allocations in 2000 steps",
            after - before
        );
    }
}
