//! `Supervisor::step` allocates nothing per tick: a counting global allocator watches a scripted
//! run through detection, switching, rejection, pruning (Algorithm 2) and acceptance.
//!
//! Only allocations made by the measuring thread while it is armed are counted, so the test
//! harness (and the other test of this file, running in parallel) cannot disturb the count.

use std::path::Path;

use nalgebra::{RowVector4, Vector4};
use supervisor::algorithm::{candidate_torques, MAX_EVENTS};
use supervisor::{
    Algorithm, Bank, Event, Policy, Reference, Supervisor, SupervisorConfig, Why, MAX_CONTROLLERS,
};

use test_support::counted;

#[global_allocator]
static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;

fn bank() -> Bank {
    Bank::<4>::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/bank.toml"
    )))
    .expect("config/bank.toml loads")
}

fn config(bank: &Bank) -> SupervisorConfig {
    SupervisorConfig {
        algorithm: Algorithm::Two,
        policy: Policy::Pessimistic,
        rate_hz: 1000.0,
        reference: Reference::Sliding { window_ticks: 250 },
        cost_input_weight: 0.1,
        initial: bank.healthy,
        keep_current: false,
        beta: None,
        quiet_s: 2.0,
    }
}

/// A fixed-capacity event log (a `Vec` would allocate inside the measured section).
struct Log {
    events: [(u64, Event); 64],
    len: usize,
}

impl Log {
    fn new() -> Log {
        Log {
            events: [(
                0,
                Event::Detected {
                    controller: 0,
                    v: 0.0,
                    threshold: 0.0,
                },
            ); 64],
            len: 0,
        }
    }
    fn push(&mut self, k: u64, e: Event) {
        assert!(
            self.len < self.events.len(),
            "more events than the log holds"
        );
        self.events[self.len] = (k, e);
        self.len += 1;
    }
    fn seen(&self) -> &[(u64, Event)] {
        &self.events[..self.len]
    }
    fn has(&self, pred: impl Fn(&Event) -> bool) -> bool {
        self.seen().iter().any(|(_, e)| pred(e))
    }
}

#[test]
fn the_counter_sees_allocations() {
    let (v, n) = counted(|| std::hint::black_box(vec![1u8; 64]));
    drop(v);
    assert!(n >= 1, "the counting allocator missed a Vec allocation");
}

/// Scripted V sequence (M = 5, healthy u5, pessimistic order fixed by the candidate torques
/// u1 > u2 > u3 > u4):
/// * every V_i = 1 and constant: law (6) fires for u5 once e^{-l t} + gamma < 1 (~20 ticks);
/// * u1 is applied (Detected) and its V stays 1, above its bound (4) at the end of the dwell:
///   Rejected;
/// * V_2 jumps to 10 right after u1's activation, faster than its xi rate: u2 is Pruned (16);
/// * u3 is applied (DwellExpired); V_3 drops to 0.5 after its activation: Accepted;
/// * V_3 then stays at 0.5, so (6) fires again inside the fault episode: the search continues
///   with u4, the last candidate (no dwell limit); its constant V fires (6) once more and the
///   episode is Exhausted: u4, the cheapest candidate other than sigma(t_f) = u5, is held.
#[test]
fn step_values_allocates_nothing_through_detection_switching_pruning_and_acceptance() {
    let bank = bank();
    let m = bank.len();
    assert_eq!(m, 5, "the script assumes the paper's 5-controller bank");
    let mut sup = Supervisor::new(&bank, config(&bank)).unwrap();
    // |u_i| decreasing with i: J_1 > J_2 > J_3 > J_4 > J_5, so Pessimistic tries u1, u2, u3, u4.
    let candidates = [4.0, 3.0, 2.0, 1.0, 0.5];
    let mut values = [1.0; MAX_CONTROLLERS];
    let mut log = Log::new();
    let mut max_events = 0;

    let ((), allocations) = counted(|| {
        for k in 0..3000u64 {
            let d = sup.tick_values(&values[..m], 1.0, &candidates[..m]);
            max_events = max_events.max(d.events.len());
            for &e in d.events {
                log.push(k, e);
                match e {
                    Event::Switched { to: 0, .. } => values[1] = 10.0,
                    Event::Switched { to: 2, .. } => values[2] = 0.5,
                    _ => {}
                }
            }
        }
    });

    let seen = log.seen();
    assert!(max_events <= MAX_EVENTS);
    assert!(
        log.has(|e| matches!(e, Event::Detected { controller: 4, .. })),
        "{seen:?}"
    );
    assert!(
        log.has(|e| matches!(
            e,
            Event::Switched {
                to: 0,
                why: Why::Detected,
                step: 0,
                ..
            }
        )),
        "{seen:?}"
    );
    assert!(
        log.has(|e| matches!(e, Event::Rejected { controller: 0, .. })),
        "{seen:?}"
    );
    assert!(
        log.has(|e| matches!(e, Event::Pruned { controller: 1, .. })),
        "{seen:?}"
    );
    assert!(
        log.has(|e| matches!(
            e,
            Event::Switched {
                to: 2,
                why: Why::DwellExpired,
                step: 1,
                ..
            }
        )),
        "{seen:?}"
    );
    assert!(
        log.has(|e| matches!(e, Event::Accepted { controller: 2, .. })),
        "{seen:?}"
    );
    // The order of the story, and nothing after the exhaustion (its alarms are not re-reported).
    let kinds: Vec<&str> = seen
        .iter()
        .map(|(_, e)| match e {
            Event::Detected { .. } => "detected",
            Event::Switched { .. } => "switched",
            Event::Rejected { .. } => "rejected",
            Event::Pruned { .. } => "pruned",
            Event::Accepted { .. } => "accepted",
            Event::Premise { .. } => "premise",
            Event::Exhausted { .. } => "exhausted",
        })
        .collect();
    assert_eq!(
        kinds,
        [
            "detected",
            "switched",
            "rejected",
            "pruned",
            "switched",
            "accepted",
            "detected",
            "switched",
            "detected",
            "exhausted"
        ],
        "{seen:?}"
    );
    assert_eq!(sup.active(), 3);
    assert_eq!(
        allocations, 0,
        "Supervisor::step_values allocated {allocations} times over 3000 ticks"
    );
}

/// The full `step(&x, ..)` path (V_i = x'H_i x computed inside) with real torques `-K_i x`:
/// a constant state makes law (6) fire and the first candidate fail its dwell; the state then
/// shrinks, so the next candidate is accepted.
#[test]
fn step_allocates_nothing_on_the_full_path() {
    let bank = bank();
    let m = bank.len();
    let gains: Vec<RowVector4<f64>> = bank.controllers.iter().map(|c| c.gain).collect();
    let mut sup = Supervisor::new(&bank, config(&bank)).unwrap();
    let mut x = Vector4::new(1.0, 0.4, 0.5, 0.1);
    let mut candidates = [0.0; MAX_CONTROLLERS];
    let mut log = Log::new();
    let mut switches = 0;

    let ((), allocations) = counted(|| {
        for k in 0..1500u64 {
            candidate_torques(&gains, &x, &mut candidates[..m]);
            let d = sup.tick(&x, &candidates[..m]);
            for &e in d.events {
                log.push(k, e);
                if let Event::Switched { .. } = e {
                    switches += 1;
                    if switches == 2 {
                        x *= 0.1;
                    }
                }
            }
        }
    });

    let seen = log.seen();
    assert!(log.has(|e| matches!(e, Event::Detected { .. })), "{seen:?}");
    assert!(switches >= 2, "{seen:?}");
    assert!(log.has(|e| matches!(e, Event::Rejected { .. })), "{seen:?}");
    assert!(log.has(|e| matches!(e, Event::Accepted { .. })), "{seen:?}");
    assert_eq!(
        allocations, 0,
        "Supervisor::step allocated {allocations} times over 1500 ticks"
    );
}

/// The nodes of the tick contract allocate nothing per tick either: the supervisor node with
/// the observer of section 3.4, the bank node (fresh and stale commands), the actuator and
/// the plant, driven as the executors drive them, through a fault, detection and switching.
#[test]
fn the_nodes_allocate_nothing_per_tick() {
    use plant_emulator::node::{Actuator, TorqueIn};
    use plant_emulator::{Disturbance, DisturbanceSpec, FaultSpec, Plant, PlantConfig};
    use supervisor::node::{BankNode, CommandIn, ObserverSpec, PrevTorque, SupervisorNode};
    use supervisor::observer::ObserverConfig;

    let bank = bank();
    let plant_cfg = PlantConfig::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/plant.toml"
    )))
    .expect("config/plant.toml loads");
    let mut cfg = config(&bank);
    cfg.reference = Reference::Activation;
    let strategy = supervisor::Strategy::new(
        supervisor::Choice::Algorithm1,
        &plant_cfg,
        &bank,
        cfg,
        &supervisor::isolation::IsolationConfig::default(),
    )
    .unwrap();
    let observer = ObserverSpec {
        measured: [true, false, true, false],
        seed: 7,
        noise: [1e-4, 0.0, 1e-4, 0.0],
        design: ObserverConfig::default(),
    };
    let mut sup = SupervisorNode::new(strategy, &bank, &plant_cfg, Some(&observer), 20.0).unwrap();
    let mut bank_node = BankNode::new(&bank, bank.healthy, 3);
    let mut actuator = Actuator::new(20.0, 5);
    // The stiffness fault of case 2 at 0.1 s: the detector fires and the supervisor switches.
    let fault = FaultSpec {
        mode: 2,
        onset_s: 0.1,
        k_scale: Some(0.3),
        ..FaultSpec::default()
    }
    .resolve(&plant_cfg)
    .expect("case 2");
    let disturbance = Disturbance::new(
        &DisturbanceSpec::LinkMassError { fraction: 0.1 },
        &plant_cfg.nominal,
    );
    let x0 = Vector4::new(1.0, 0.4, 0.5, 0.1);
    let mut plant = Plant::new(&plant_cfg, x0, Some(fault), disturbance);
    let mut events = 0usize;

    let ((), allocations) = counted(|| {
        for k in 0..4000u64 {
            let x = plant.state();
            let out = sup.step(k, &x, PrevTorque::Commanded);
            events += out.n_events;
            let command = (k % 97 != 0).then_some(CommandIn {
                active: out.active as u32,
                x: out.seen,
            });
            let sel = bank_node.select(k, &x.into(), command);
            let input = match sel.torque {
                Some(torque) => TorqueIn::Arrived {
                    torque,
                    active: sel.active as u32,
                },
                None => TorqueIn::Missing,
            };
            let applied = actuator.apply(k, input);
            plant.step(applied.torque, 1e-3);
        }
        sup.skip(4000);
        actuator.skipped(4000);
    });
    assert!(events > 0, "the run exercised no supervisor event");
    assert!(bank_node.counters.commands_late > 0);
    assert_eq!(
        allocations, 0,
        "the nodes allocated {allocations} times over 4000 ticks"
    );
}
