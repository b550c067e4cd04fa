//! The drive-side CiA 402 power state machine: every transition of the table, every other
//! (state, command) pair either a documented no-op or rejected with the state unchanged; the
//! controlword decoding and status words; the setpoint watchdog's count.

use drive::cia402::{cw, decode, Command, PowerMachine, PowerState, Watchdog};

use Command as C;
use PowerState as S;

const COMMANDS: [Command; 6] = [
    C::Shutdown,
    C::SwitchOn,
    C::EnableOperation,
    C::DisableVoltage,
    C::QuickStop,
    C::FaultReset,
];

/// A machine brought into `state` by legal commands (or a fault).
fn machine_in(state: PowerState) -> PowerMachine {
    let mut m = PowerMachine::new();
    let path: &[Command] = match state {
        S::SwitchOnDisabled => &[],
        S::ReadyToSwitchOn => &[C::Shutdown],
        S::SwitchedOn => &[C::Shutdown, C::SwitchOn],
        S::OperationEnabled => &[C::Shutdown, C::SwitchOn, C::EnableOperation],
        S::QuickStopActive => &[C::Shutdown, C::SwitchOn, C::EnableOperation, C::QuickStop],
        S::Fault => {
            m.fault();
            &[]
        }
        other => panic!("{other:?} is transient"),
    };
    for c in path {
        m.command(*c).expect("legal path");
    }
    assert_eq!(m.state(), state);
    m
}

/// The CiA 402 table, written out independently of the implementation: (from, command) →
/// (to, transition number). Pairs absent here and from NOOPS are illegal.
const TABLE: [(PowerState, Command, PowerState, u8); 16] = [
    (S::SwitchOnDisabled, C::Shutdown, S::ReadyToSwitchOn, 2),
    (S::ReadyToSwitchOn, C::SwitchOn, S::SwitchedOn, 3),
    (S::ReadyToSwitchOn, C::EnableOperation, S::SwitchedOn, 3),
    (S::SwitchedOn, C::EnableOperation, S::OperationEnabled, 4),
    (S::OperationEnabled, C::SwitchOn, S::SwitchedOn, 5),
    (S::SwitchedOn, C::Shutdown, S::ReadyToSwitchOn, 6),
    (
        S::ReadyToSwitchOn,
        C::DisableVoltage,
        S::SwitchOnDisabled,
        7,
    ),
    (S::ReadyToSwitchOn, C::QuickStop, S::SwitchOnDisabled, 7),
    (S::OperationEnabled, C::Shutdown, S::ReadyToSwitchOn, 8),
    (
        S::OperationEnabled,
        C::DisableVoltage,
        S::SwitchOnDisabled,
        9,
    ),
    (S::SwitchedOn, C::DisableVoltage, S::SwitchOnDisabled, 10),
    (S::SwitchedOn, C::QuickStop, S::SwitchOnDisabled, 10),
    (S::OperationEnabled, C::QuickStop, S::QuickStopActive, 11),
    (
        S::QuickStopActive,
        C::DisableVoltage,
        S::SwitchOnDisabled,
        12,
    ),
    (S::Fault, C::FaultReset, S::SwitchOnDisabled, 15),
    (
        S::QuickStopActive,
        C::EnableOperation,
        S::OperationEnabled,
        16,
    ),
];

/// Commands that keep the state (level-triggered controlword held, or nothing to reset).
const NOOPS: [(PowerState, Command); 11] = [
    (S::SwitchOnDisabled, C::DisableVoltage),
    (S::SwitchOnDisabled, C::QuickStop),
    (S::SwitchOnDisabled, C::FaultReset),
    (S::ReadyToSwitchOn, C::Shutdown),
    (S::ReadyToSwitchOn, C::FaultReset),
    (S::SwitchedOn, C::SwitchOn),
    (S::SwitchedOn, C::FaultReset),
    (S::OperationEnabled, C::EnableOperation),
    (S::OperationEnabled, C::FaultReset),
    (S::QuickStopActive, C::QuickStop),
    (S::QuickStopActive, C::FaultReset),
];

const STATES: [PowerState; 6] = [
    S::SwitchOnDisabled,
    S::ReadyToSwitchOn,
    S::SwitchedOn,
    S::OperationEnabled,
    S::QuickStopActive,
    S::Fault,
];

#[test]
fn every_state_command_pair_follows_the_table() {
    let mut legal = 0;
    let mut illegal = 0;
    for from in STATES {
        for c in COMMANDS {
            let mut m = machine_in(from);
            let r = m.command(c);
            if let Some((_, _, to, n)) = TABLE.iter().find(|(f, cc, _, _)| *f == from && *cc == c) {
                assert_eq!(r, Ok(Some(*n)), "{from:?} + {c:?}");
                assert_eq!(m.state(), *to, "{from:?} + {c:?}");
                legal += 1;
            } else if NOOPS.contains(&(from, c)) {
                assert_eq!(r, Ok(None), "{from:?} + {c:?} should keep the state");
                assert_eq!(m.state(), from);
            } else {
                let e = r.expect_err("illegal transition accepted");
                assert_eq!((e.state, e.command), (from, c));
                assert_eq!(m.state(), from, "a rejected command changed the state");
                illegal += 1;
            }
        }
    }
    assert_eq!(legal, 16, "the 16 distinct (state, command) transitions");
    // Among them: enable operation from switch-on disabled, anything but reset in fault.
    assert_eq!(illegal, 36 - 16 - NOOPS.len(), "the rest is illegal");
    let mut m = machine_in(S::SwitchOnDisabled);
    assert!(m.command(C::EnableOperation).is_err());
    let mut m = machine_in(S::Fault);
    assert!(m.command(C::EnableOperation).is_err());
    assert_eq!(m.state(), S::Fault);
}

#[test]
fn faults_go_through_fault_reaction_to_fault() {
    for from in STATES {
        let mut m = machine_in(from);
        assert_eq!(m.fault(), from != S::Fault, "{from:?}");
        assert_eq!(m.state(), S::Fault);
        assert!(!m.state().torque_enabled());
    }
}

#[test]
fn controlwords_decode_as_in_the_table() {
    assert_eq!(decode(cw::SHUTDOWN), C::Shutdown);
    assert_eq!(decode(0x000E), C::Shutdown); // bit 3 don't-care
    assert_eq!(decode(cw::SWITCH_ON), C::SwitchOn);
    assert_eq!(decode(cw::DISABLE_OPERATION), C::SwitchOn);
    assert_eq!(decode(cw::ENABLE_OPERATION), C::EnableOperation);
    assert_eq!(decode(cw::DISABLE_VOLTAGE), C::DisableVoltage);
    assert_eq!(decode(0x000D), C::DisableVoltage); // bit 1 low
    assert_eq!(decode(cw::QUICK_STOP), C::QuickStop);
    assert_eq!(decode(0x000B), C::QuickStop); // bit 2 low, bit 1 high
    assert_eq!(decode(cw::FAULT_RESET), C::FaultReset);
}

#[test]
fn fault_reset_needs_a_rising_edge() {
    let mut m = machine_in(S::Fault);
    assert_eq!(m.controlword(cw::FAULT_RESET), Ok(Some(15)));
    assert_eq!(m.state(), S::SwitchOnDisabled);
    m.fault();
    // Bit 7 still high: no new edge, the fault stays.
    assert_eq!(m.controlword(cw::FAULT_RESET), Ok(None));
    assert_eq!(m.state(), S::Fault);
    assert!(m.controlword(cw::DISABLE_VOLTAGE).is_err());
    assert_eq!(m.controlword(cw::FAULT_RESET), Ok(Some(15)));
}

#[test]
fn status_words_identify_the_states() {
    for s in STATES {
        assert_eq!(PowerState::from_status_word(s.status_word()), Some(s));
        // Manufacturer bits do not change the decoded state.
        assert_eq!(
            PowerState::from_status_word(s.status_word() | 0xFF00),
            Some(s)
        );
        assert_eq!(s.torque_enabled(), s == S::OperationEnabled);
    }
    assert_eq!(S::OperationEnabled.status_word() & 0x6F, 0x27);
    assert_eq!(S::SwitchOnDisabled.status_word() & 0x4F, 0x40);
    assert_eq!(S::Fault.status_word() & 0x4F, 0x08);
    assert_eq!(S::QuickStopActive.status_word() & 0x6F, 0x07);
}

#[test]
fn watchdog_trips_once_after_the_configured_periods() {
    for limit in [1u32, 2, 5, 17] {
        let mut w = Watchdog::new(limit);
        for _ in 1..limit {
            assert!(!w.period_elapsed());
            assert!(!w.expired());
        }
        assert!(w.period_elapsed(), "trips at period {limit}");
        assert!(w.expired());
        for _ in 0..10 {
            assert!(!w.period_elapsed(), "trips only once");
        }
        w.feed();
        assert!(!w.expired());
        assert_eq!(w.missed(), 0);
        // A setpoint in time every period: never trips.
        for _ in 0..100 {
            if limit > 1 {
                assert!(!w.period_elapsed());
            }
            w.feed();
        }
    }
}

/// The master's side (`enable_step`, used by the udp and ethercat backends): from every state
/// but fault, feeding each controlword it chooses to the drive's machine reaches "operation
/// enabled" in at most three frames, taking the table's transitions; in fault it refuses.
#[test]
fn the_masters_enable_sequence_reaches_operation_enabled() {
    for (start, transitions) in [
        (S::SwitchOnDisabled, vec![2, 3, 4]),
        (S::ReadyToSwitchOn, vec![3, 4]),
        (S::SwitchedOn, vec![4]),
        (S::QuickStopActive, vec![16]),
        (S::OperationEnabled, vec![]),
    ] {
        let mut m = machine_in(start);
        let mut taken = Vec::new();
        for _ in 0..3 {
            if m.state() == S::OperationEnabled {
                break;
            }
            let word = drive::cia402::enable_step(Some(m.state())).expect("not in fault");
            let n = m.controlword(word).expect("a legal command");
            taken.extend(n);
        }
        assert_eq!(m.state(), S::OperationEnabled, "from {start:?}");
        assert_eq!(taken, transitions, "from {start:?}");
    }
    // Unknown state (no status word yet): shutdown first.
    assert_eq!(drive::cia402::enable_step(None), Ok(cw::SHUTDOWN));
    for s in [S::Fault, S::FaultReactionActive] {
        let e = drive::cia402::enable_step(Some(s)).unwrap_err();
        assert!(e.contains("fault reset"), "{e}");
    }
}
