//! The ESC model against hand-built frames: the working counter of each command, the AL state
//! machine with its refusals, the sync-manager watchdog on a virtual clock, hostile frames.

mod common;

use common::*;
use drive::cia402::{cw, PowerState};
use ethercat_emulator::esc::{al_code, reg, AlState, Verdict};
use ethercat_emulator::frame::{self, physical, Command, Malformed};
use ethercat_emulator::SubDevice;
use proptest::prelude::*;

const ME: u16 = 0x1000;
const MAIN: [u8; 6] = [0x10; 6];

/// Sends one datagram; returns its data and working counter as they came back.
fn send(
    esc: &mut SubDevice<Inertia>,
    c: Command,
    addr: u32,
    data: &[u8],
    t: u64,
) -> (Vec<u8>, u16) {
    let mut f = frame::build(MAIN, &[(c, 7, addr, data, 0)]);
    assert_eq!(esc.process(&mut f, t), Verdict::Reply);
    assert_eq!(
        f[6], 0x12,
        "the source MAC carries the locally administered bit"
    );
    let n = f.len();
    let d = f[n - 2 - data.len()..n - 2].to_vec();
    (d, u16::from_le_bytes([f[n - 2], f[n - 1]]))
}

fn fpwr(esc: &mut SubDevice<Inertia>, reg: u16, data: &[u8]) -> u16 {
    send(esc, Command::Fpwr, physical(ME, reg), data, 0).1
}

fn fprd(esc: &mut SubDevice<Inertia>, reg: u16, n: usize) -> Vec<u8> {
    send(esc, Command::Fprd, physical(ME, reg), &vec![0; n], 0).0
}

fn sm(start: u16, len: u16, control: u8, enable: bool) -> [u8; 8] {
    let [a, b] = start.to_le_bytes();
    let [c, d] = len.to_le_bytes();
    [a, b, c, d, control, 0, u8::from(enable), 0]
}

fn fmmu(logical: u32, len: u16, physical: u16, write: bool) -> [u8; 16] {
    let mut f = [0u8; 16];
    f[0..4].copy_from_slice(&logical.to_le_bytes());
    f[4..6].copy_from_slice(&len.to_le_bytes());
    f[7] = 7;
    f[8..10].copy_from_slice(&physical.to_le_bytes());
    f[11] = if write { 0x02 } else { 0x01 };
    f[12] = 1;
    f
}

fn request(esc: &mut SubDevice<Inertia>, state: u16) -> (AlState, bool, u16) {
    fpwr(esc, 0x0120, &state.to_le_bytes());
    (esc.al_state(), esc.al_error(), esc.al_status_code())
}

/// A SubDevice with its station address and mailbox sync managers set, in PRE-OP.
fn pre_op() -> SubDevice<Inertia> {
    let mut esc = subdevice();
    assert_eq!(
        send(
            &mut esc,
            Command::Apwr,
            physical(0, 0x0010),
            &ME.to_le_bytes(),
            0
        )
        .1,
        1
    );
    let mut smx = sm(0x1000, 128, 0x26, true).to_vec();
    smx.extend_from_slice(&sm(0x1080, 128, 0x22, true));
    assert_eq!(fpwr(&mut esc, 0x0800, &smx), 1);
    assert_eq!(request(&mut esc, 2), (AlState::PreOp, false, 0));
    esc
}

/// Process-data sync managers and FMMUs as ethercrab sets them (inputs first in the image).
fn configure_process_data(esc: &mut SubDevice<Inertia>, out_len: u16, in_len: u16) {
    let mut s = sm(0x1100, out_len, 0x64, out_len > 0).to_vec();
    s.extend_from_slice(&sm(0x1180, in_len, 0x20, in_len > 0));
    assert_eq!(fpwr(esc, 0x0810, &s), 1);
    let mut f = fmmu(u32::from(in_len), out_len, 0x1100, true).to_vec();
    f.extend_from_slice(&fmmu(0, in_len, 0x1180, false));
    assert_eq!(fpwr(esc, 0x0600, &f), 1);
}

fn op() -> SubDevice<Inertia> {
    let mut esc = pre_op();
    configure_process_data(&mut esc, 20, 54);
    assert_eq!(request(&mut esc, 4), (AlState::SafeOp, false, 0));
    assert_eq!(request(&mut esc, 8), (AlState::Op, false, 0));
    esc
}

#[test]
fn al_transitions_and_their_refusals() {
    let mut esc = subdevice();
    assert_eq!(
        send(
            &mut esc,
            Command::Apwr,
            physical(0, 0x0010),
            &ME.to_le_bytes(),
            0
        )
        .1,
        1
    );
    // Straight from INIT to SAFE-OP or OP: invalid requested state change.
    assert_eq!(
        request(&mut esc, 8),
        (AlState::Init, true, al_code::INVALID_STATE_CHANGE)
    );
    // Not acknowledged: a step up is ignored, the error stays.
    assert_eq!(
        request(&mut esc, 2),
        (AlState::Init, true, al_code::INVALID_STATE_CHANGE)
    );
    // Acknowledged (bit 4) with PRE-OP but no mailbox configured.
    assert_eq!(
        request(&mut esc, 0x12),
        (AlState::Init, true, al_code::INVALID_MAILBOX_CONFIG)
    );
    assert_eq!(request(&mut esc, 0x11), (AlState::Init, false, 0));
    // BOOT is refused; unknown state codes too.
    assert_eq!(
        request(&mut esc, 3),
        (AlState::Init, true, al_code::BOOTSTRAP_NOT_SUPPORTED)
    );
    assert_eq!(
        request(&mut esc, 0x15),
        (AlState::Init, true, al_code::UNKNOWN_STATE)
    );
    assert_eq!(request(&mut esc, 0x11), (AlState::Init, false, 0));

    let mut esc = pre_op();
    assert_eq!(
        request(&mut esc, 8),
        (AlState::PreOp, true, al_code::INVALID_STATE_CHANGE)
    );
    // No process data configured: outputs first.
    assert_eq!(
        request(&mut esc, 0x14),
        (AlState::PreOp, true, al_code::INVALID_OUTPUT_CONFIG)
    );
    // Outputs right, inputs of the wrong length.
    configure_process_data(&mut esc, 20, 50);
    assert_eq!(
        request(&mut esc, 0x14),
        (AlState::PreOp, true, al_code::INVALID_INPUT_CONFIG)
    );
    configure_process_data(&mut esc, 20, 54);
    assert_eq!(request(&mut esc, 0x14), (AlState::SafeOp, false, 0));
    assert_eq!(request(&mut esc, 8), (AlState::Op, false, 0));
    assert_eq!(request(&mut esc, 4), (AlState::SafeOp, false, 0));
    assert_eq!(request(&mut esc, 2), (AlState::PreOp, false, 0));
    assert_eq!(request(&mut esc, 1), (AlState::Init, false, 0));
    assert_eq!(esc.counters.al_refusals, 3);
    // The AL status the MainDevice reads is the one the model reports.
    assert_eq!(fprd(&mut esc, 0x0130, 2), vec![1, 0]);
}

#[test]
fn working_counter_per_command() {
    let mut esc = op();
    let addr = physical(ME, 0x0010);
    let other = physical(0x2222, 0x0010);
    let st = ME.to_le_bytes();
    // Reads +1, writes +1, read-writes +3, each only when addressed.
    for (c, a, data, wkc) in [
        (Command::Nop, addr, &st[..], 0),
        (Command::Aprd, physical(0, 0x0010), &st[..], 1),
        (Command::Aprd, physical(1, 0x0010), &st[..], 0),
        (Command::Apwr, physical(0, 0x0010), &st[..], 1),
        (Command::Aprw, physical(0, 0x0010), &st[..], 3),
        (Command::Fprd, addr, &st[..], 1),
        (Command::Fprd, other, &st[..], 0),
        (Command::Fpwr, addr, &st[..], 1),
        (Command::Fprw, addr, &st[..], 3),
        (Command::Brd, physical(0, 0x0010), &st[..], 1),
        (Command::Bwr, physical(0, 0x0012), &[0, 0][..], 1),
        (Command::Brw, physical(0, 0x0012), &[0, 0][..], 3),
        (Command::Armw, physical(0, 0x0010), &st[..], 1),
        (Command::Armw, physical(5, 0x0012), &[0, 0][..], 1),
        (Command::Frmw, physical(ME, 0x0910), &[0; 8][..], 1),
        // Beyond the memory: not served.
        (Command::Fprd, physical(ME, 0xFFF0), &[0; 32][..], 0),
    ] {
        assert_eq!(send(&mut esc, c, a, data, 0).1, wkc, "{c:?} at {a:#x}");
    }
    assert_eq!(esc.station_address(), ME);
    // Logical: inputs at 0..54 (read FMMU), outputs at 54..74 (write FMMU).
    assert_eq!(send(&mut esc, Command::Lrd, 0, &[0; 74], 0).1, 1);
    assert_eq!(send(&mut esc, Command::Lwr, 0, &[0; 74], 0).1, 1);
    assert_eq!(send(&mut esc, Command::Lrw, 0, &[0; 74], 0).1, 3);
    assert_eq!(
        send(&mut esc, Command::Lrw, 1000, &[0; 8], 0).1,
        0,
        "unmapped"
    );
    // The position field of auto-increment and broadcast datagrams is incremented.
    let mut f = frame::build(MAIN, &[(Command::Brd, 1, physical(0xFFFF, 0), &[0], 0)]);
    esc.process(&mut f, 0);
    assert_eq!(u16::from_le_bytes([f[18], f[19]]), 0);
    // A mailbox read while empty and a mailbox write into SM1 are refused.
    assert_eq!(
        send(&mut esc, Command::Fprd, physical(ME, 0x1080), &[0; 128], 0).1,
        0
    );
    assert_eq!(
        send(&mut esc, Command::Fpwr, physical(ME, 0x1080), &[0; 128], 0).1,
        0
    );
    assert_eq!(esc.counters.sm_refused, 2);
    assert_eq!(esc.counters.beyond_memory, 1);
}

/// Outputs of the default mapping into the LRW image (inputs 0..54, outputs 54..74).
fn lrw(esc: &mut SubDevice<Inertia>, word: u16, torque: f64, tick: u64, t: u64) -> (Vec<u8>, u16) {
    let mut d = vec![0u8; 74];
    d[54..56].copy_from_slice(&word.to_le_bytes());
    d[58..66].copy_from_slice(&torque.to_le_bytes());
    d[66..74].copy_from_slice(&tick.to_le_bytes());
    send(esc, Command::Lrw, 0, &d, t)
}

#[test]
fn the_sm_watchdog_removes_torque_once_its_time_passed() {
    let mut esc = op();
    // 20 ms: divider 2498 (100 us units) x 200.
    assert_eq!(fpwr(&mut esc, 0x0420, &200u16.to_le_bytes()), 1);
    let wd = esc.sm_watchdog_ns().unwrap();
    assert_eq!(wd, 200 * 2500 * 40);
    let t0 = 1_000_000;
    let mut t = t0;
    for (k, w) in [
        cw::SHUTDOWN,
        cw::SWITCH_ON,
        cw::ENABLE_OPERATION,
        cw::ENABLE_OPERATION,
    ]
    .into_iter()
    .enumerate()
    {
        assert_eq!(lrw(&mut esc, w, 1.0, k as u64, t).1, 3);
        t += 1_000_000;
    }
    assert_eq!(esc.app.power_state(), PowerState::OperationEnabled);
    assert_eq!(esc.app.applied_torque(), 1.0);
    // The MainDevice stops. Exactly at the watchdog time nothing happens; 1 ns later the
    // drive removes torque, faults and the ESC drops to SAFE-OP with 0x001B.
    let last = esc.last_outputs_ns();
    esc.poll(last + wd);
    assert_eq!(esc.al_state(), AlState::Op);
    esc.poll(last + wd + 1);
    assert_eq!((esc.al_state(), esc.al_error()), (AlState::SafeOp, true));
    assert_eq!(esc.al_status_code(), al_code::SM_WATCHDOG);
    assert_eq!(esc.app.applied_torque(), 0.0);
    assert_eq!(esc.app.power_state(), PowerState::Fault);
    assert_eq!(esc.peek(reg::SM_WATCHDOG_STATUS), Some(0));
    assert_eq!(esc.counters.watchdog_expiries, 1);
    // The inputs show it: statusword fault + bit 8, error code 0x8130.
    let (i, wkc) = lrw(&mut esc, cw::ENABLE_OPERATION, 1.0, 4, last + wd + 2);
    assert_eq!(wkc, 3);
    let sw = u16::from_le_bytes([i[0], i[1]]);
    assert_eq!(PowerState::from_status_word(sw), Some(PowerState::Fault));
    assert_ne!(sw & drive::cia402::sw::WATCHDOG, 0);
    assert_eq!(
        u16::from_le_bytes([i[12], i[13]]),
        drive::cia402::ERROR_WATCHDOG
    );
    // Torque stays off: outputs in SAFE-OP are not applied.
    assert_eq!(esc.app.applied_torque(), 0.0);
    // Back to OP only with the error acknowledged, then a CiA 402 fault reset.
    assert_eq!(
        request(&mut esc, 8),
        (AlState::SafeOp, true, al_code::SM_WATCHDOG)
    );
    assert_eq!(request(&mut esc, 0x18), (AlState::Op, false, 0));
    lrw(&mut esc, cw::FAULT_RESET, 0.0, 5, last + wd + 3);
    assert_eq!(esc.app.power_state(), PowerState::SwitchOnDisabled);
    assert_eq!(esc.app.counters.watchdog_trips, 1);
}

#[test]
fn malformed_frames_are_dropped_and_counted_by_kind() {
    let mut esc = op();
    let good = frame::build(MAIN, &[(Command::Fprd, 1, physical(ME, 0x130), &[0, 0], 0)]);
    let mut cases: Vec<(Vec<u8>, Option<Malformed>)> = Vec::new();
    cases.push((good[..15].to_vec(), Some(Malformed::Length)));
    let mut f = good.clone();
    f[15] = 0x20; // type 2
    cases.push((f, Some(Malformed::HeaderType)));
    let mut f = good.clone();
    f[14] = 0xFF;
    f[15] = 0x17; // length 0x7FF
    cases.push((f, Some(Malformed::HeaderLength)));
    let mut f = good.clone();
    f[22] = 0x40; // datagram length 64 beyond the frame
    cases.push((f, Some(Malformed::DatagramLength)));
    let mut f = good.clone();
    f[23] |= 0x80; // more follows, nothing follows
    cases.push((f, Some(Malformed::DatagramLength)));
    let mut f = good.clone();
    f.extend_from_slice(&[0; 1600]);
    cases.push((f, Some(Malformed::Length)));
    let mut f = good.clone();
    f[12] = 0x08; // IPv4
    f[13] = 0x00;
    cases.push((f, None));
    let before = esc.counters.clone();
    for (mut f, why) in cases {
        let copy = f.clone();
        let v = esc.process(&mut f, 0);
        match why {
            Some(m) => assert_eq!(v, Verdict::Dropped(m)),
            None => assert_eq!(v, Verdict::NotEthercat),
        }
        assert_eq!(f, copy, "a dropped frame is not touched");
    }
    let c = &esc.counters;
    assert_eq!(c.malformed() - before.malformed(), 6);
    assert_eq!(c.malformed_length - before.malformed_length, 2);
    assert_eq!(
        c.malformed_datagram_length - before.malformed_datagram_length,
        2
    );
    assert_eq!(c.not_ethercat - before.not_ethercat, 1);
    assert_eq!(c.replies, before.replies);
    // The drive state did not move.
    assert_eq!(esc.al_state(), AlState::Op);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Random bytes after a valid Ethernet header, and random datagram chains: never a panic,
    /// every frame accounted exactly once.
    #[test]
    fn hostile_frames_never_panic_and_are_all_accounted(
        body in proptest::collection::vec(any::<u8>(), 0..1600),
        cmds in proptest::collection::vec((0u8..20, any::<u32>(), 0usize..300), 1..6),
    ) {
        let mut esc = op();
        let mut f = vec![0xFF; 6];
        f.extend_from_slice(&MAIN);
        f.extend_from_slice(&[0x88, 0xA4]);
        f.extend_from_slice(&body);
        esc.process(&mut f, 0);
        let data: Vec<Vec<u8>> = cmds.iter().map(|c| body.iter().cycle().take(c.2).copied().collect()).collect();
        let list: Vec<(Command, u8, u32, &[u8], u16)> = cmds
            .iter()
            .zip(&data)
            .map(|(c, d)| (Command::from_code(c.0 % 15).unwrap(), c.0, c.1, &d[..], 0))
            .collect();
        let mut g = frame::build(MAIN, &list);
        if g.len() <= frame::MAX_FRAME_LEN {
            prop_assert_eq!(esc.process(&mut g, 1), Verdict::Reply);
        }
        let c = &esc.counters;
        prop_assert_eq!(c.frames, c.replies + c.not_ethercat + c.malformed());
    }
}

#[test]
fn lockstep_integrates_once_per_new_setpoint_tick_and_never_on_the_sentinel() {
    let mut esc = op();
    let none = ethercat_emulator::drive::NO_SETPOINT;
    for w in [cw::SHUTDOWN, cw::SWITCH_ON, cw::ENABLE_OPERATION] {
        lrw(&mut esc, w, 0.0, none, 0);
    }
    assert_eq!(esc.app.power_state(), PowerState::OperationEnabled);
    assert_eq!((esc.app.tick(), esc.app.counters.setpoints_none), (0, 3));
    // Tick 0 twice: one period; tick 3 next: ticks 1 and 2 lost (held torque), then 3.
    let (i, _) = lrw(&mut esc, cw::ENABLE_OPERATION, 1.0, 0, 0);
    assert_eq!(
        u64::from_le_bytes(i[46..54].try_into().unwrap()),
        0,
        "read before applied"
    );
    let (i, _) = lrw(&mut esc, cw::ENABLE_OPERATION, 1.0, 0, 0);
    assert_eq!(u64::from_le_bytes(i[46..54].try_into().unwrap()), 1);
    lrw(&mut esc, cw::ENABLE_OPERATION, 1.0, 3, 0);
    let c = &esc.app.counters;
    assert_eq!(
        (esc.app.tick(), c.setpoints_repeated, c.setpoints_lost),
        (4, 1, 2)
    );
    // An older tick is never applied.
    lrw(&mut esc, cw::ENABLE_OPERATION, 5.0, 1, 0);
    assert_eq!(esc.app.counters.setpoints_stale, 1);
    assert_eq!(esc.app.applied_torque(), 1.0);
    // Four periods of 1 N m on the unit inertia.
    let x = esc.app.axis().x;
    assert!((x[1] - 4.0 * DT).abs() < 1e-15, "{x:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// A hostile MainDevice configuring anything: random writes into the sync managers, FMMUs,
    /// AL control and SII registers, then cyclic traffic. Never a panic, never memory outside
    /// the ESC touched, every frame answered.
    #[test]
    fn hostile_configuration_never_panics(
        writes in proptest::collection::vec(
            (prop_oneof![0x0600u16..0x0630, 0x0800u16..0x0820, 0x0120u16..0x0122,
                         0x0500u16..0x0510, 0x0900u16..0x09B0, 0x0FF0u16..0x3010],
             proptest::collection::vec(any::<u8>(), 1..40)),
            1..12),
        traffic in proptest::collection::vec((0u8..15, any::<u16>(), 1usize..200), 1..8),
    ) {
        let mut esc = op();
        for (a, d) in &writes {
            send(&mut esc, Command::Fpwr, physical(ME, *a), d, 0);
        }
        for (c, a, n) in &traffic {
            let cmd = Command::from_code(*c).unwrap();
            let addr = if matches!(cmd, Command::Lrd | Command::Lwr | Command::Lrw) {
                u32::from(*a)
            } else {
                physical(ME, *a)
            };
            send(&mut esc, cmd, addr, &vec![0xA5; *n], 1);
            esc.poll(2);
        }
        prop_assert_eq!(esc.counters.frames, esc.counters.replies);
    }
}

#[test]
fn real_time_integration_follows_the_sync0_grid_once_activated() {
    use ethercat_emulator::drive::Clock;
    let mut s = settings();
    s.clock = Clock::RealTime {
        period_ns: 1_000_000,
    };
    let mut esc = ethercat_emulator::new_subdevice(Inertia { x: [0.0; 2], dt: DT }, s);
    assert_eq!(send(&mut esc, Command::Apwr, physical(0, 0x0010), &ME.to_le_bytes(), 0).1, 1);
    let mut smx = sm(0x1000, 128, 0x26, true).to_vec();
    smx.extend_from_slice(&sm(0x1080, 128, 0x22, true));
    fpwr(&mut esc, 0x0800, &smx);
    request(&mut esc, 2);
    configure_process_data(&mut esc, 20, 54);
    request(&mut esc, 4);
    assert_eq!(request(&mut esc, 8), (AlState::Op, false, 0));
    esc.poll(0);
    // Its own clock first: one period per millisecond from OP on.
    esc.poll(2_000_000);
    assert_eq!(esc.app.tick(), 2);
    // SYNC0 at system time 5.5 ms + n x 1 ms (offset 0: system time = local time).
    fpwr(&mut esc, 0x0990, &5_500_000u64.to_le_bytes());
    fpwr(&mut esc, 0x09A0, &1_000_000u32.to_le_bytes());
    fpwr(&mut esc, 0x0981, &[0x03]);
    esc.poll(2_100_000);
    esc.poll(5_499_999);
    assert_eq!(esc.app.tick(), 2, "re-aligned: nothing before the first pulse");
    esc.poll(5_500_000);
    assert_eq!(esc.app.tick(), 3);
    esc.poll(7_600_000);
    assert_eq!(esc.app.tick(), 5);
    assert_eq!(esc.app.counters.sync0_alignments, 1);
}
