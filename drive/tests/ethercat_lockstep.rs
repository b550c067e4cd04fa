//! `EthercatDrive` against the EtherCAT SubDevice emulator over a veth pair (in process, the
//! emulator in a thread): bus scan, identity, SDO configuration read back, OP, the CiA 402
//! power-up, then a lockstep closed loop of 400 ticks in which every state read is the
//! emulator's state bit for bit (replayed here), one setpoint applied per tick, no frame lost,
//! no wrong working counter, and `write_torque` + `read_state` allocate nothing. Skipped
//! without root.

mod ecat;

use drive::ethercat::{EthercatDrive, EthercatSettings};
use drive::Drive;
use drive_emulator::server::{Axis, LinkFaults};
use ethercat_emulator::drive::Clock;
use runtime::clock::monotonic_ns;

#[global_allocator]
static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;

#[test]
fn lockstep_over_a_veth_pair_is_exact_and_allocates_nothing() {
    let bus = match ecat::Bus::start("l", Clock::Lockstep, LinkFaults::default()) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("SKIPPED lockstep_over_a_veth_pair: {e}");
            return;
        }
    };
    assert!(test_support::counter_sees_allocations());
    let mut s = EthercatSettings::new(&bus.ours, 0, 1_000_000_000);
    s.lockstep = true;
    s.handshake_timeout_ns = 5_000_000_000;
    s.exchange_timeout_ns = 50_000_000;
    let mut d = EthercatDrive::open(s).expect("scan, identity, SDO configuration, OP");
    assert_eq!(d.expected_working_counter(), 3);
    d.enable().expect("operation enabled");
    let deadline = || monotonic_ns() + 2_000_000_000;
    let mut replica = ecat::Inertia::default();
    let x0 = d.read_state(0, deadline()).unwrap().expect("x_0");
    assert_eq!(x0, replica.state());
    let mut worst = 0;
    const TICKS: u64 = 400;
    for k in 0..TICKS {
        let u = (k as f64 * 0.01).sin() * 3.0;
        let (x, n) = test_support::counted(|| {
            d.write_torque(k, u).unwrap();
            d.read_state(k + 1, deadline()).unwrap()
        });
        if k >= 10 {
            // The first cycles may touch lazily initialised upstream state.
            worst = worst.max(n);
        }
        replica.step(u);
        let x = x.unwrap_or_else(|| panic!("no state for tick {}", k + 1));
        assert_eq!(
            x.map(f64::to_bits),
            replica.state().map(f64::to_bits),
            "tick {}",
            k + 1
        );
    }
    assert_eq!(worst, 0, "allocations in one write_torque + read_state");
    let h = d.health();
    assert_eq!(h.frames_ok, TICKS + 1, "{h:?}");
    for (what, v) in [
        ("frames_lost", h.frames_lost),
        ("frames_corrupted", h.frames_corrupted),
        ("working_counter_errors", h.working_counter_errors),
        ("subdevice_not_op", h.subdevice_not_op),
        ("states_missed", h.states_missed),
        ("fault_frames", h.fault_frames),
    ] {
        assert_eq!(v, 0, "{what}: {h:?}");
    }
    d.finish().expect("disable, OP -> INIT");
    let (report, drive, _) = bus.stop();
    assert_eq!(drive.setpoints_applied, TICKS, "{drive:?}");
    assert_eq!(drive.ticks, TICKS, "{drive:?}");
    assert_eq!(drive.commands_illegal, 0, "{drive:?}");
    assert_eq!(drive.watchdog_trips, 0, "{drive:?}");
    assert_eq!(report.esc.watchdog_expiries, 0, "{report:?}");
}
