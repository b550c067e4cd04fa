//! `EthercatDrive` against the EtherCAT SubDevice emulator over a veth pair (in process) with
//! seeded link faults on the process-data frames: every fault the emulator injected is
//! counted exactly once by the MainDevice (a reply dropped, a request dropped, a request
//! failing the frame check, a cut: a lost frame; a reply with its working counter altered: a
//! wrong working counter, its inputs never used), and the lockstep loop stays exact: every state
//! read is the emulator's state of that tick, every setpoint applied once. Skipped without root.

mod ecat;

use drive::ethercat::{EthercatDrive, EthercatSettings};
use drive::Drive;
use drive_emulator::server::{Axis, LinkFaults};
use ethercat_emulator::drive::Clock;
use runtime::clock::monotonic_ns;

#[test]
fn every_injected_fault_is_counted_once_and_the_loop_stays_exact() {
    let faults = LinkFaults {
        drop: 0.03,
        delay: 0.03,
        delay_ns: 200_000,
        corrupt: 0.03,
        rx_drop: 0.03,
        rx_corrupt: 0.03,
        seed: 11,
        cut_after_tick: Some(200),
        cut_ns: 20_000_000,
        ..LinkFaults::default()
    };
    let bus = match ecat::Bus::start("f", Clock::Lockstep, faults) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("SKIPPED every_injected_fault_is_counted: {e}");
            return;
        }
    };
    let mut s = EthercatSettings::new(&bus.ours, 0, 1_000_000_000);
    s.lockstep = true;
    s.handshake_timeout_ns = 5_000_000_000;
    // A delayed reply (200 µs) is not lost; a dropped one is after 50 ms (far above a loaded
    // machine's scheduling delays of the emulator thread).
    s.exchange_timeout_ns = 50_000_000;
    let mut d = EthercatDrive::open(s).expect("OP");
    d.enable().expect("operation enabled");
    let deadline = || monotonic_ns() + 2_000_000_000;
    let mut replica = ecat::Inertia::default();
    assert_eq!(d.read_state(0, deadline()).unwrap(), Some(replica.state()));
    const TICKS: u64 = 500;
    for k in 0..TICKS {
        let u = if k % 100 < 50 { 2.0 } else { -2.0 };
        d.write_torque(k, u).unwrap();
        replica.step(u);
        let x = d.read_state(k + 1, deadline()).unwrap();
        assert_eq!(x, Some(replica.state()), "tick {}", k + 1);
    }
    // Faults hit the end's exchanges (disable voltage) too: the counts after `finish`.
    d.finish().ok();
    let h = d.health();
    let (report, drive, _) = bus.stop();
    let inj = &report.injected;
    eprintln!("injected {inj:?}\nruntime {h:?}");
    assert!(
        inj.dropped > 0
            && inj.delayed > 0
            && inj.corrupted > 0
            && inj.rx_dropped > 0
            && inj.rx_corrupted > 0
            && inj.cut > 0,
        "{inj:?}"
    );
    // A reply can come after its exchange gave up (a delayed one, or any when the emulator's
    // thread is descheduled past the timeout on a loaded machine): lost to its exchange,
    // counted late when it arrives, never used. A corrupted answer that came late was never
    // read, so it is late, not a working counter error.
    assert_eq!(
        h.frames_lost,
        inj.dropped + inj.rx_dropped + inj.rx_corrupted + inj.cut + h.frames_late,
        "lost frames: {h:?} vs {inj:?}"
    );
    assert!(
        h.working_counter_errors <= inj.corrupted
            && inj.corrupted - h.working_counter_errors <= h.frames_late,
        "{h:?} vs {inj:?}"
    );
    assert_eq!(h.frames_corrupted, 0, "{h:?}");
    // Every tick's state, nothing else; every setpoint applied exactly once.
    assert_eq!(h.frames_ok, TICKS + 1, "{h:?}");
    assert_eq!(drive.setpoints_applied, TICKS, "{drive:?}");
    assert_eq!(drive.ticks, TICKS, "{drive:?}");
    assert_eq!(
        drive.commands_illegal + drive.setpoints_non_finite,
        0,
        "{drive:?}"
    );
}
