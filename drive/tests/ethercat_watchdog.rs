//! The SubDevice's sync-manager watchdog, as `EthercatDrive` configures it (0x0400/0x0420),
//! removes torque once the MainDevice goes silent: the emulator (in process, over a veth pair,
//! on its own 1 ms clock) trips once, not before the configured 50 ms of silence (counted in
//! its periods), goes to SAFE-OP with AL status 0x001B and applies no torque after; the
//! MainDevice then sees the fault, acknowledges it (AL control), resets the fault, enables
//! again and runs. Skipped without root.

mod ecat;

use std::time::Duration;

use drive::cia402::PowerState;
use drive::ethercat::{EthercatDrive, EthercatSettings};
use drive::Drive;
use drive_emulator::server::LinkFaults;
use ethercat_emulator::drive::Clock;
use runtime::clock::monotonic_ns;

#[test]
fn a_silent_maindevice_trips_the_watchdog_which_removes_torque() {
    let clock = Clock::RealTime {
        period_ns: 1_000_000,
    };
    let bus = match ecat::Bus::start("w", clock, LinkFaults::default()) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("SKIPPED a_silent_maindevice_trips_the_watchdog: {e}");
            return;
        }
    };
    let mut s = EthercatSettings::new(&bus.ours, 0, 50_000_000);
    s.handshake_timeout_ns = 5_000_000_000;
    s.exchange_timeout_ns = 5_000_000;
    let mut d = EthercatDrive::open(s).expect("OP");
    d.enable().expect("operation enabled");
    let deadline = || monotonic_ns() + 20_000_000;
    for k in 0..100 {
        d.read_state(k, deadline()).unwrap().expect("a state");
        d.write_torque(k, 1.0).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(!d.faulted());
    // The MainDevice goes silent (as if killed) for six watchdog times.
    std::thread::sleep(Duration::from_millis(300));
    d.read_state(100, deadline()).unwrap();
    let h = d.health();
    assert!(d.faulted(), "the drive reports its fault: {h:?}");
    assert!(h.subdevice_not_op > 0, "SAFE-OP after the trip: {h:?}");
    assert_eq!(h.error_code, drive::cia402::ERROR_WATCHDOG, "{h:?}");
    // Recovery: AL error acknowledge, fault reset, enable; then cyclic again.
    d.fault_reset().expect("fault reset");
    d.enable().expect("enabled again");
    for k in 101..120 {
        d.read_state(k, deadline()).unwrap().expect("a state");
        d.write_torque(k, 0.0).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(d.health().power_state, Some(PowerState::OperationEnabled));
    d.finish().ok();
    let (report, drive, torque) = bus.stop();
    eprintln!("emulator: {drive:?}\n{report:?}");
    assert_eq!(drive.watchdog_trips, 1, "{drive:?}");
    assert_eq!(report.esc.watchdog_expiries, 1, "{report:?}");
    assert_eq!(torque, 0.0, "the last torque applied");
    let trip = drive.watchdog_trip_ticks[0];
    // The last setpoint came before drive period `trip - 50`: at least the 50 ms configured
    // passed on the drive's clock; how many more is the emulator's scheduling (printed).
    eprintln!("watchdog tripped at drive tick {trip}");
    assert!(
        trip >= 100 + 50,
        "tripped at tick {trip}, before 50 periods of silence"
    );
}
