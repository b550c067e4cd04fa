//! The recording's hand-over on the cyclic path allocates nothing: building a `PlantTick`
//! and offering it (and a supervisor row) to the preallocated queue, with room and full,
//! lockstep and realtime, while a counting global allocator watches this thread.

use executor::plant::{offer, PlantTick};
use executor::supervise::Row;
use protocol::samples::TorqueSample;
use protocol::timing::Mode;
use supervisor::algorithm::{Event, MAX_EVENTS};
use supervisor::node::SupervisorTick;
use supervisor::MAX_CONTROLLERS;

#[global_allocator]
static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;

#[test]
fn offering_ticks_to_the_recording_does_not_allocate() {
    assert!(test_support::counter_sees_allocations());
    let (tx, rx) = runtime::spsc::channel::<PlantTick>(64);
    let (rows_tx, rows_rx) = runtime::spsc::channel::<Row>(64);
    let torque = TorqueSample {
        seq: 3,
        t_state_ns: 100,
        t_cmd_pub_ns: 150,
        t_cmd_recv_ns: 160,
        t_pub_ns: 170,
        torque: 0.5,
        active: 1,
        n_candidates: 5,
        ..Default::default()
    };
    let row = Row {
        x: [0.1; 4],
        node: SupervisorTick {
            tick: 3,
            seen: [0.1; 4],
            active: 0,
            v: [1.0; MAX_CONTROLLERS],
            threshold: 2.0,
            torque: 0.5,
            events: [Event::Detected {
                controller: 0,
                v: 1.0,
                threshold: 2.0,
            }; MAX_EVENTS],
            n_events: 0,
            window_ticks: 3,
            judged: true,
        },
        compute_ns: 12,
    };
    let counting = test_support::Section::start();
    let (mut sent, mut dropped) = (0u32, 0u32);
    for k in 0..200u64 {
        let got = (k % 3 != 0).then_some(&torque);
        let t = PlantTick::new(k, &[0.1, 0.2, 0.3, 0.4], 0.5, 0, got, 100, 180);
        // Lockstep while there is room (it would wait otherwise), realtime past it.
        let mode = if k < 32 {
            Mode::Lockstep
        } else {
            Mode::Realtime
        };
        if offer(&tx, mode, t) {
            sent += 1;
        } else {
            dropped += 1;
        }
        let _ = offer(&rows_tx, Mode::Realtime, row);
    }
    let allocations = counting.stop();
    assert_eq!(allocations, 0, "the recording's hand-over allocated");
    // Accounting: the queue kept exactly its capacity, the rest was counted as dropped.
    assert_eq!((sent, dropped), (64, 136));
    let first: Vec<PlantTick> = rx.try_iter().take(2).collect();
    assert_eq!(first[0].controller, None, "tick 0 had no torque sample");
    assert_eq!(first[1].controller, Some(1));
    assert_eq!(first[1].round_trip_ns, 80);
    assert_eq!(first[1].state_to_command_ns, 50);
    assert_eq!(first[1].bank_compute_ns, 10);
    assert_eq!(first[1].torque_hop_ns, 10);
    assert_eq!(rows_rx.try_iter().count(), 64);
    // A stale command's tick: the bank served it without a command (stamps 0). Its
    // command-side figures are not measured (0, recorded as null), not the time since boot.
    let stale = TorqueSample {
        t_cmd_pub_ns: 0,
        t_cmd_recv_ns: 0,
        t_pub_ns: 1_000_000_170,
        ..torque
    };
    let t = PlantTick::new(
        4,
        &[0.1, 0.2, 0.3, 0.4],
        0.5,
        0,
        Some(&stale),
        1_000_000_000,
        1_000_000_180,
    );
    assert_eq!((t.state_to_command_ns, t.bank_compute_ns), (0, 0));
    assert_eq!((t.round_trip_ns, t.torque_hop_ns), (180, 10));
}

/// The loops' off-CPU meter and its log, and the late-wake log (one each per role,
/// preallocated) allocate nothing per tick, past the logs' capacity too (the tick is
/// counted, its index dropped).
#[test]
fn metering_off_cpu_time_does_not_allocate() {
    use protocol::late::{LateWakeLog, OffCpuLog};
    use runtime::clock::monotonic_ns;
    use runtime::offcpu::{blocking, OffCpu};
    let mut log = OffCpuLog::with_capacity(4, 0);
    let mut wakes = LateWakeLog::with_capacity(4, 0);
    let mut meter = OffCpu::new();
    let counting = test_support::Section::start();
    for k in 0..100u64 {
        let now = monotonic_ns();
        meter.woke(now);
        wakes.record(k, now - 1, now, true);
        blocking(|| std::hint::black_box(k));
        if let Some(off) = meter.span_end(monotonic_ns()) {
            log.record(k, off.max(1));
        }
    }
    assert_eq!(counting.stop(), 0, "the off-CPU meter allocated");
    assert_eq!((log.spans, log.ticks.len(), log.dropped), (100, 4, 96));
    assert_eq!(
        (wakes.sleeps, wakes.wakes.len(), wakes.dropped),
        (100, 4, 96)
    );
}
