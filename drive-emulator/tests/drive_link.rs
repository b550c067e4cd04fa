//! The UDP drive link end to end in one process: the drive side ([`DriveServer`] over a toy
//! axis) on a thread, the runtime side ([`UdpDrive`]) in the test, over 127.0.0.1. Each
//! injected link fault: the runtime's counts match what the drive reports it injected, no
//! corrupted or stale state is ever returned, no corrupted torque is ever applied, and the
//! watchdog removes torque when the link is cut. Accounting only: the per-tick deadline is
//! generous (a missed tick costs it) and no latency is asserted.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use drive::cia402::PowerState;
use drive::frame::Auth;
use drive::udp::{UdpDrive, UdpSettings};
use drive::{Drive, DriveHealth};
use drive_emulator::server::{Axis, DriveServer, LinkFaults, ServerReport, ServerSettings};
use runtime::clock::monotonic_ns;

mod keys {
    use std::path::PathBuf;

    /// A key file made for the tests in a fresh temporary directory (mode 0600).
    pub fn test_key(tag: &str) -> (PathBuf, [u8; 32]) {
        let dir = std::env::temp_dir().join(format!(
            "drive-link-{tag}-{}-{}",
            std::process::id(),
            runtime::clock::monotonic_ns()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("drive.key");
        let k = drive::session::write_key(&p).expect("write a test key");
        (p, k)
    }
}

/// (tick, torque) of every period the axis integrated.
type Log = Arc<Mutex<Vec<(u64, f64)>>>;

/// A toy axis whose state names its tick and the torque of its last period, so that the test
/// can check which tick a state belongs to and which torque was applied.
struct ToyAxis {
    tick: u64,
    pos: f64,
    last_u: f64,
    log: Log,
}

impl Axis for ToyAxis {
    fn state(&self) -> [f64; 4] {
        [self.pos, self.last_u, self.tick as f64, 0.0]
    }
    fn step(&mut self, torque: f64) {
        self.log.lock().unwrap().push((self.tick, torque));
        self.pos += 1e-3 * torque;
        self.last_u = torque;
        self.tick += 1;
    }
}

/// The torque the runtime sends for tick k (distinct per tick).
fn torque(k: u64) -> f64 {
    1.0 + k as f64 * 1e-3
}

struct Rig {
    drive: UdpDrive,
    drive_addr: SocketAddr,
    server: JoinHandle<ServerReport>,
    stop: Arc<AtomicBool>,
    log: Log,
}

fn rig(faults: LinkFaults, watchdog_period_ns: u64) -> Rig {
    let (path, _) = keys::test_key("rig");
    let key = drive::session::load_key(&path).expect("the key written is accepted");
    rig_with(
        faults,
        5 * watchdog_period_ns,
        Auth::mac(&key),
        Auth::mac(&key),
    )
}

fn rig_with(faults: LinkFaults, watchdog_ns: u64, drive_auth: Auth, runtime_auth: Auth) -> Rig {
    let sock = UdpSocket::bind("127.0.0.1:0").expect("bind the drive");
    let address: SocketAddr = sock.local_addr().unwrap();
    let log: Log = Arc::default();
    let axis = ToyAxis {
        tick: 0,
        pos: 0.0,
        last_u: 0.0,
        log: log.clone(),
    };
    let settings = ServerSettings {
        watchdog_ns,
        torque_limit: f64::INFINITY,
        faults,
        // The test's own watchdog: a drive nobody talks to for 20 s ends.
        idle_exit_ns: 20_000_000_000,
        auth: drive_auth,
        max_tick_jump: 1000,
        session_idle_ns: 1_000_000_000,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let server = std::thread::spawn(move || {
        let mut srv = DriveServer::new(sock, axis, settings);
        srv.run(&|| s2.load(Ordering::Relaxed))
            .expect("server runs");
        srv.report.clone()
    });
    let mut settings = UdpSettings::new(address, "127.0.0.1:0".parse().unwrap(), runtime_auth);
    settings.max_tick_jump = 1000;
    settings.lost_after_ns = 5_000_000_000;
    let drive = UdpDrive::open(settings).expect("open the runtime side");
    Rig {
        drive,
        drive_addr: address,
        server,
        stop,
        log,
    }
}

/// Runs `ticks` lockstep-like ticks (deadline `deadline_ms` each), reads the final state and
/// ends the run; returns the states got and missed (of `ticks + 1`). Checks
/// that every state returned belongs to its tick and carries a torque the runtime sent.
fn cycle(rig: &mut Rig, ticks: u64, deadline_ms: u64) -> (u64, u64) {
    rig.drive.enable().expect("enable");
    let mut held = 0.0;
    let (mut got, mut missed) = (0, 0);
    // Like the plant process: ticks 0..ticks, then the final state (tick `ticks`).
    for k in 0..=ticks {
        match rig
            .drive
            .read_state(k, monotonic_ns() + deadline_ms * 1_000_000)
            .expect("read")
        {
            Some(x) => {
                got += 1;
                assert_eq!(
                    x[2], k as f64,
                    "state of tick {} returned for tick {k}",
                    x[2]
                );
                if k > 0 {
                    let u = x[1];
                    assert!(
                        u == 0.0 || (0..k).any(|j| torque(j).to_bits() == u.to_bits()),
                        "tick {k}: the drive applied {u}, a torque never sent"
                    );
                }
                held = torque(k);
                if k < ticks {
                    rig.drive.write_torque(k, held).expect("write");
                }
            }
            None => {
                missed += 1;
                if k < ticks {
                    rig.drive.write_torque(k, held).expect("write");
                }
            }
        }
    }
    rig.drive.finish().expect("finish");
    (got, missed)
}

fn end(rig: Rig) -> (DriveHealth, ServerReport, Vec<(u64, f64)>) {
    let h = rig.drive.health();
    rig.stop.store(true, Ordering::Relaxed);
    let r = rig.server.join().expect("server thread");
    let log = rig.log.lock().unwrap().clone();
    (h, r, log)
}

/// Every torque the axis integrated is one the runtime sent (or the held/zero torque).
fn assert_no_foreign_torque(log: &[(u64, f64)], ticks: u64) {
    for (t, u) in log {
        assert!(
            *u == 0.0 || (0..ticks).any(|j| torque(j).to_bits() == u.to_bits()),
            "tick {t}: torque {u} was never sent"
        );
    }
}

/// The identity every run satisfies: a tick without its state is explained by a lost,
/// corrupted, late or reordered frame.
fn assert_accounted(h: &DriveHealth, ticks: u64, got: u64, missed: u64) {
    assert_eq!(got + missed, ticks);
    assert_eq!(h.frames_ok, got, "{h:#?}");
    assert_eq!(h.states_missed, missed, "{h:#?}");
    assert_eq!(
        missed,
        h.frames_lost + h.frames_corrupted + h.frames_late + h.frames_reordered,
        "every missed tick explained: {h:#?}"
    );
}

const TICKS: u64 = 300;

fn faults(f: impl FnOnce(&mut LinkFaults)) -> LinkFaults {
    let mut l = LinkFaults {
        seed: 7,
        ..LinkFaults::default()
    };
    f(&mut l);
    l
}

#[test]
fn clean_link_every_tick_on_time() {
    let mut r = rig(LinkFaults::default(), 1_000_000_000);
    let (got, missed) = cycle(&mut r, TICKS, 2000);
    let (h, s, log) = end(r);
    assert_eq!((got, missed), (TICKS + 1, 0));
    assert_accounted(&h, TICKS + 1, got, missed);
    assert_eq!(h.frames_duplicated + h.frames_lost + h.frames_corrupted, 0);
    assert_eq!(s.setpoints_applied, TICKS);
    assert_eq!(
        s.setpoints_lost + s.setpoints_corrupted + s.setpoints_stale,
        0
    );
    assert_eq!(s.watchdog_trips, 0);
    assert_eq!(log.len() as u64, TICKS);
    for (i, (t, u)) in log.iter().enumerate() {
        assert_eq!((*t, u.to_bits()), (i as u64, torque(i as u64).to_bits()));
    }
    assert_eq!(s.ended_by, "end frame");
}

#[test]
fn dropped_frames_are_counted_lost() {
    let mut r = rig(faults(|f| f.drop = 0.04), 1_000_000_000);
    let (got, missed) = cycle(&mut r, TICKS, 100);
    let (h, s, log) = end(r);
    assert!(s.injected.dropped > 0, "the seed injected nothing");
    assert_eq!(h.frames_lost, s.injected.dropped, "{h:#?}\n{s:#?}");
    assert_eq!(h.frames_corrupted + h.frames_duplicated, 0);
    assert_accounted(&h, TICKS + 1, got, missed);
    assert_no_foreign_torque(&log, TICKS);
}

#[test]
fn corrupted_frames_are_detected_and_never_used() {
    let mut r = rig(faults(|f| f.corrupt = 0.05), 1_000_000_000);
    let (got, missed) = cycle(&mut r, TICKS, 100);
    let (h, s, log) = end(r);
    assert!(s.injected.corrupted > 0);
    assert_eq!(h.frames_corrupted, s.injected.corrupted, "{h:#?}\n{s:#?}");
    assert_eq!(h.frames_lost, 0);
    assert_accounted(&h, TICKS + 1, got, missed);
    assert_no_foreign_torque(&log, TICKS);
}

#[test]
fn duplicated_frames_are_counted_and_discarded() {
    let mut r = rig(faults(|f| f.duplicate = 0.05), 1_000_000_000);
    let (got, missed) = cycle(&mut r, TICKS, 2000);
    let (h, s, _) = end(r);
    assert!(s.injected.duplicated > 0);
    assert_eq!(h.frames_duplicated, s.injected.duplicated, "{h:#?}\n{s:#?}");
    assert_eq!((got, missed), (TICKS + 1, 0));
    assert_accounted(&h, TICKS + 1, got, missed);
}

#[test]
fn reordered_frames_are_counted_and_never_used() {
    let mut r = rig(faults(|f| f.reorder = 0.04), 1_000_000_000);
    let (got, missed) = cycle(&mut r, TICKS, 100);
    let (h, s, log) = end(r);
    assert!(s.injected.reordered > 0);
    // A held frame goes out after the next one (reordered); the last one, flushed before the
    // end answer, can only arrive late.
    assert_eq!(
        h.frames_reordered + h.frames_late,
        s.injected.reordered,
        "{h:#?}\n{s:#?}"
    );
    assert!(h.frames_late <= 1);
    assert_eq!(h.frames_lost, 0);
    assert_accounted(&h, TICKS + 1, got, missed);
    assert_no_foreign_torque(&log, TICKS);
}

#[test]
fn delayed_frames_never_apply_stale_states() {
    // 300 ms delay against a 100 ms deadline: each delayed frame misses its tick, and an
    // ordinary frame misses it only when a thread stalls for 100 ms (at 10 ms, a loaded
    // machine's scheduling made one more late frame than were delayed).
    let mut r = rig(
        faults(|f| {
            f.delay = 0.04;
            f.delay_ns = 300_000_000;
        }),
        1_000_000_000,
    );
    let (got, missed) = cycle(&mut r, TICKS, 100);
    let (h, s, log) = end(r);
    assert!(s.injected.delayed > 0);
    assert!(
        h.frames_late + h.frames_reordered <= s.injected.delayed,
        "{h:#?}\n{s:#?}"
    );
    assert_eq!(h.frames_lost + h.frames_corrupted, 0);
    assert_accounted(&h, TICKS + 1, got, missed);
    assert_no_foreign_torque(&log, TICKS);
}

#[test]
fn corrupted_and_dropped_setpoints_are_never_applied() {
    let mut r = rig(
        faults(|f| {
            f.rx_corrupt = 0.04;
            f.rx_drop = 0.03;
        }),
        1_000_000_000,
    );
    let (got, missed) = cycle(&mut r, TICKS, 100);
    let (h, s, log) = end(r);
    assert!(
        s.injected.rx_corrupted > 0 && s.injected.rx_dropped > 0,
        "{s:#?}"
    );
    assert_eq!(s.setpoints_corrupted, s.injected.rx_corrupted, "{s:#?}");
    // Each lost setpoint leaves a tick the drive integrated with the held torque.
    assert_eq!(
        s.setpoints_lost,
        s.injected.rx_corrupted + s.injected.rx_dropped,
        "{s:#?}"
    );
    assert_no_foreign_torque(&log, TICKS);
    // The ticks without an answer are exactly those whose setpoint was lost (+ late ones).
    assert_eq!(missed, s.setpoints_lost + h.frames_late, "{h:#?}\n{s:#?}");
    assert_eq!(got + missed, TICKS + 1);
    // One period per tick, lost ones included (but for a lost last setpoint).
    assert!(log.len() as u64 + 1 >= TICKS && log.len() as u64 <= TICKS);
}

#[test]
fn watchdog_removes_torque_when_the_link_is_cut() {
    // 4 ms watchdog periods, limit 5 (20 ms: a loaded machine's stall of a few ms before the
    // cut must not trip it); the link is cut for 200 ms after tick 20.
    let mut r = rig(
        faults(|f| {
            f.cut_after_tick = Some(20);
            f.cut_ns = 200_000_000;
        }),
        4_000_000,
    );
    r.drive.enable().expect("enable");
    let mut k = 0u64;
    let mut held = 0.0;
    let mut saw_fault_at = None;
    // Bounded: at most 200 ticks of at most 5 ms.
    while k < 200 {
        let x = r
            .drive
            .read_state(k, monotonic_ns() + 5_000_000)
            .expect("read");
        if x.is_some() {
            held = torque(k);
        }
        r.drive.write_torque(k, held).expect("write");
        k += 1;
        if r.drive.health().power_state == Some(PowerState::Fault) {
            saw_fault_at = Some(k);
            break;
        }
    }
    let seen = saw_fault_at.expect("the runtime never saw the drive in fault");
    let h = r.drive.health();
    assert!(h.states_missed > 0, "{h:#?}");
    assert!(h.fault_frames > 0 && h.first_fault_tick.is_some(), "{h:#?}");
    assert_eq!(h.error_code, drive::cia402::ERROR_WATCHDOG);
    // Leave the fault and power up again (transitions 15, 2, 3, 4).
    r.drive.fault_reset().expect("fault reset");
    r.drive.enable().expect("re-enable");
    assert_eq!(
        r.drive.health().power_state,
        Some(PowerState::OperationEnabled)
    );
    r.drive.finish().expect("finish");
    let (_, s, log) = end(r);
    assert_eq!(s.watchdog_trips, 1, "{s:#?}");
    assert_eq!(s.last_setpoint_before_trip, vec![20], "{s:#?}");
    let trip_tick = s.watchdog_trip_ticks[0];
    assert_eq!(
        trip_tick, 21,
        "nothing integrated between the last setpoint and the trip"
    );
    // From the trip on, the drive applied zero torque (the periods of the cut, integrated when
    // setpoints came back, and every setpoint after) until the re-enable.
    let after: Vec<&(u64, f64)> = log.iter().filter(|(t, _)| *t >= trip_tick).collect();
    assert!(!after.is_empty() && s.setpoints_not_enabled > 0, "{s:#?}");
    for (t, u) in after {
        assert_eq!(
            *u, 0.0,
            "torque {u} applied at tick {t} after the watchdog tripped"
        );
    }
    assert!(seen > 20);
}

// ---------------------------------------------------------------------------------------------
// Attacks (issue 11): a foreign socket on the same host, without the key, sends what the old
// protocol accepted; a spoofer (raw socket, root only) sends from the peers' own addresses.
// Every attack frame is counted exactly where it was dropped, nothing foreign is ever applied
// or answered, and the states the runtime gets are those of the same run without the attack.

use drive::frame::{crc32, Frame, Kind, FRAME_LEN, KEY_LEN, MAGIC, MODE_CST};
use drive::session::{load_key, Drops, KeyError};

/// A version 1 setpoint (84 bytes, valid CRC-32), as the old protocol accepted it.
fn v1_setpoint(seq: u64, tick: u64, word: u16, torque: f64) -> Vec<u8> {
    let mut b = vec![0u8; 84];
    b[0..4].copy_from_slice(&MAGIC.to_le_bytes());
    b[4] = 1;
    b[5] = 1;
    b[6..8].copy_from_slice(&word.to_le_bytes());
    b[8..16].copy_from_slice(&seq.to_le_bytes());
    b[16..24].copy_from_slice(&tick.to_le_bytes());
    b[40] = 10;
    b[48..56].copy_from_slice(&torque.to_le_bytes());
    let crc = crc32(&b[..80]);
    b[80..].copy_from_slice(&crc.to_le_bytes());
    b
}

/// A version 2 frame under a key the attacker made up.
fn forged(kind: Kind, session: u64, seq: u64, tick: u64, word: u16, payload: [f64; 4]) -> Vec<u8> {
    let mut f = Frame::setpoint(session, seq, tick, word, MODE_CST, payload[0]);
    f.kind = kind;
    f.payload = payload;
    let mut b = [0u8; FRAME_LEN];
    f.encode(&Auth::mac(&[0xA5; KEY_LEN]), &mut b);
    b.to_vec()
}

/// The attack datagrams of the table, for a drive at tick `k` in session `session`.
fn drive_attacks(k: u64, session: u64) -> Vec<Vec<u8>> {
    vec![
        // torque 1e6, 400 ticks ahead, valid CRC (version 1).
        v1_setpoint(k, k + 400, 0x000F, 1e6),
        // tick + 10^12.
        v1_setpoint(k + 1, k + 1_000_000_000_000, 0x000F, 1.0),
        forged(
            Kind::Setpoint,
            session,
            k + 1,
            k + 1_000_000_000_000,
            0x000F,
            [1.0; 4],
        ),
        // controlword 0 (disable voltage).
        v1_setpoint(k + 2, k, 0x0000, 0.0),
        forged(Kind::Setpoint, session, k + 2, k, 0x0000, [0.0; 4]),
        // NaN torque.
        forged(
            Kind::Setpoint,
            session,
            k + 3,
            k + 50,
            0x000F,
            [f64::NAN; 4],
        ),
        // A hello to take the session over.
        forged(Kind::Hello, 12345, 0, 0, 0, [0.0; 4]),
        // Garbage and truncated datagrams.
        vec![0xFF; 7],
        vec![],
        vec![0u8; FRAME_LEN],
    ]
}

/// The attack datagrams at the runtime's port.
fn runtime_attacks(k: u64, session: u64) -> Vec<Vec<u8>> {
    vec![
        // A spoofed state frame with seq 2^63 (it poisoned the old sequence window).
        forged(Kind::State, session, 1 << 63, k + 1, 0x0027, [1e3; 4]),
        // A foreign state frame for the awaited tick, with a huge state.
        forged(Kind::State, session, k + 5, k + 1, 0x0027, [21_465.0; 4]),
        forged(Kind::Welcome, session, 3, 0, 0, [0.0; 4]),
        v1_setpoint(k, k, 0x0027, 1.0),
        vec![1, 2, 3],
        vec![],
        vec![0xAB; FRAME_LEN + 1],
    ]
}

/// Runs `ticks` ticks; before the ticks in `at`, `attack(k, rig)` may send. Returns the states
/// the runtime got, in order.
fn attacked_run(
    rig: &mut Rig,
    ticks: u64,
    at: &[u64],
    mut attack: impl FnMut(u64, &Rig),
) -> Vec<[u64; 4]> {
    rig.drive.enable().expect("enable");
    let mut states = Vec::new();
    for k in 0..=ticks {
        if at.contains(&k) {
            attack(k, rig);
        }
        // Lockstep: wait (bounded) for the one state of this tick.
        let x = rig
            .drive
            .read_state(k, monotonic_ns() + 5_000_000_000)
            .expect("read")
            .expect("the state of every tick arrives");
        states.push(x.map(f64::to_bits));
        if k < ticks {
            rig.drive.write_torque(k, torque(k)).expect("write");
        }
    }
    rig.drive.finish().expect("finish");
    states
}

const ATTACK_TICKS: u64 = 400;
const ATTACK_AT: [u64; 5] = [0, 1, 50, 200, 399];

fn clean_reference() -> Vec<[u64; 4]> {
    let mut r = rig(LinkFaults::default(), 1_000_000_000);
    let states = attacked_run(&mut r, ATTACK_TICKS, &[], |_, _| {});
    let (_, s, log) = end(r);
    assert_eq!(s.dropped, Drops::default(), "{s:#?}");
    assert_no_foreign_torque(&log, ATTACK_TICKS);
    states
}

/// Nothing ever came back to the attacker's socket.
fn assert_unanswered(sock: &UdpSocket) {
    sock.set_nonblocking(true).unwrap();
    let mut b = [0u8; 256];
    match sock.recv_from(&mut b) {
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
        other => panic!("the attacker got an answer: {other:?}"),
    }
}

#[test]
fn a_foreign_socket_is_dropped_counted_and_never_answered() {
    let reference = clean_reference();
    let mut r = rig(LinkFaults::default(), 1_000_000_000);
    let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();
    let drive_addr = r.drive_addr;
    let runtime_addr = r.drive.local_addr().unwrap();
    let (mut to_drive, mut to_runtime) = (0u64, 0u64);
    let states = attacked_run(&mut r, ATTACK_TICKS, &ATTACK_AT, |k, rig| {
        let session = rig.drive.session();
        for d in drive_attacks(k, session) {
            attacker.send_to(&d, drive_addr).unwrap();
            to_drive += 1;
        }
        for d in runtime_attacks(k, session) {
            attacker.send_to(&d, runtime_addr).unwrap();
            to_runtime += 1;
        }
    });
    let (h, s, log) = end(r);
    // k = 0 attacks reach the drive before the first cyclic frame but after the handshake:
    // the session is open for all of them.
    assert_eq!(
        s.dropped,
        Drops {
            foreign_source: to_drive,
            ..Drops::default()
        },
        "{s:#?}"
    );
    assert_eq!(
        h.dropped,
        Drops {
            foreign_source: to_runtime,
            ..Drops::default()
        },
        "{h:#?}"
    );
    assert_eq!(to_drive, 5 * 10);
    assert_eq!(to_runtime, 5 * 7);
    assert_eq!(s.sessions_opened, 1);
    assert_eq!(s.commands_illegal, 0);
    assert_eq!(s.setpoints_saturated + s.setpoints_non_finite, 0, "{s:#?}");
    assert_eq!(s.ticks, ATTACK_TICKS, "no tick jump integrated");
    assert_eq!(
        h.frames_corrupted + h.frames_lost + h.states_missed,
        0,
        "{h:#?}"
    );
    assert_no_foreign_torque(&log, ATTACK_TICKS);
    assert_eq!(
        states, reference,
        "the attacked run differs from the clean one"
    );
    assert_unanswered(&attacker);
}

#[test]
fn a_run_without_the_key_gets_no_session() {
    // The drive has the key, the runtime another one: the handshake never completes, every
    // hello is counted unauthentic, nothing is integrated.
    let (p, k) = keys::test_key("nokey");
    let _ = p;
    let mut r = rig_with(
        LinkFaults::default(),
        1_000_000_000,
        Auth::mac(&k),
        Auth::mac(&[0x11; KEY_LEN]),
    );
    // The handshake timeout of the rig is 10 s: use a copy with a short one.
    drop(r.drive);
    let mut s = UdpSettings::new(
        r.drive_addr,
        "127.0.0.1:0".parse().unwrap(),
        Auth::mac(&[0x11; KEY_LEN]),
    );
    s.handshake_timeout_ns = 200_000_000;
    r.drive = UdpDrive::open(s).unwrap();
    let err = r.drive.enable().expect_err("no session without the key");
    assert!(err.to_string().contains("handshake"), "{err}");
    let hellos = r.drive.health().frames_sent;
    let (_, s, log) = end(r);
    assert_eq!(s.sessions_opened, 0);
    assert_eq!(
        s.dropped,
        Drops {
            unauthenticated: hellos,
            ..Drops::default()
        }
    );
    assert!(log.is_empty());
}

#[test]
fn plaintext_on_one_side_only_is_refused() {
    let (_, k) = keys::test_key("plain");
    let mut r = rig_with(
        LinkFaults::default(),
        1_000_000_000,
        Auth::mac(&k),
        Auth::Plaintext,
    );
    drop(r.drive);
    let mut s = UdpSettings::new(
        r.drive_addr,
        "127.0.0.1:0".parse().unwrap(),
        Auth::Plaintext,
    );
    s.handshake_timeout_ns = 100_000_000;
    r.drive = UdpDrive::open(s).unwrap();
    assert!(r.drive.enable().is_err());
    let (_, s, _) = end(r);
    assert_eq!(s.sessions_opened, 0);
    assert!(s.dropped.unauthenticated > 0);
    // Both in plaintext: a session (lab only).
    let mut r = rig_with(
        LinkFaults::default(),
        1_000_000_000,
        Auth::Plaintext,
        Auth::Plaintext,
    );
    let (got, missed) = cycle(&mut r, 20, 5_000);
    let (_, s, _) = end(r);
    assert_eq!((got, missed), (21, 0));
    assert!(s.plaintext && s.sessions_opened == 1);
}

#[test]
fn key_files_must_be_user_only() {
    use std::os::unix::fs::PermissionsExt;
    let (p, k) = keys::test_key("perm");
    assert_eq!(load_key(&p).unwrap(), k);
    for mode in [0o644, 0o640, 0o604, 0o660, 0o666] {
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        match load_key(&p) {
            Err(KeyError::Permissions { mode: m, .. }) => assert_eq!(m, mode),
            other => panic!("mode {mode:o} accepted: {other:?}"),
        }
    }
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o400)).unwrap();
    assert_eq!(load_key(&p).unwrap(), k);
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    std::fs::write(&p, "not a key\n").unwrap();
    assert!(matches!(load_key(&p), Err(KeyError::Format(..))));
    assert!(matches!(
        load_key(&p.with_file_name("absent")),
        Err(KeyError::Io(..))
    ));
    let link = p.with_file_name("link");
    std::os::unix::fs::symlink(&p, &link).unwrap();
    assert!(matches!(load_key(&link), Err(KeyError::NotAFile(_))));
    // A second write_key never overwrites.
    assert!(drive::session::write_key(&p).is_err());
}

/// (towards the drive?, datagram) of everything the wire carried.
type Captured = Arc<Mutex<Vec<(bool, Vec<u8>)>>>;

/// The wire between the runtime and the drive, with an on-path attacker: it forwards every
/// datagram and keeps a copy; the attacker sends through its sockets, so that its frames come
/// from the very addresses the peers expect (as a spoofer on the wire would).
struct Wire {
    /// Faces the runtime (the runtime's "drive").
    to_runtime: UdpSocket,
    /// Faces the drive (the drive's "master").
    to_drive: UdpSocket,
    runtime_addr: Arc<Mutex<Option<SocketAddr>>>,
    drive_addr: SocketAddr,
    /// Datagrams seen: (towards the drive?, bytes).
    captured: Captured,
    stop: Arc<AtomicBool>,
}

impl Wire {
    fn new(drive_addr: SocketAddr) -> Wire {
        let to_runtime = UdpSocket::bind("127.0.0.1:0").unwrap();
        let to_drive = UdpSocket::bind("127.0.0.1:0").unwrap();
        let w = Wire {
            to_runtime,
            to_drive,
            runtime_addr: Arc::default(),
            drive_addr,
            captured: Arc::default(),
            stop: Arc::default(),
        };
        for towards_drive in [true, false] {
            let (rx, tx) = if towards_drive {
                (
                    w.to_runtime.try_clone().unwrap(),
                    w.to_drive.try_clone().unwrap(),
                )
            } else {
                (
                    w.to_drive.try_clone().unwrap(),
                    w.to_runtime.try_clone().unwrap(),
                )
            };
            rx.set_read_timeout(Some(std::time::Duration::from_millis(20)))
                .unwrap();
            let (cap, stop, raddr) = (w.captured.clone(), w.stop.clone(), w.runtime_addr.clone());
            std::thread::spawn(move || {
                let mut b = [0u8; 2048];
                while !stop.load(Ordering::Relaxed) {
                    let Ok((n, from)) = rx.recv_from(&mut b) else {
                        continue;
                    };
                    cap.lock().unwrap().push((towards_drive, b[..n].to_vec()));
                    if towards_drive {
                        *raddr.lock().unwrap() = Some(from);
                        let _ = tx.send_to(&b[..n], drive_addr);
                    } else if let Some(r) = *raddr.lock().unwrap() {
                        let _ = tx.send_to(&b[..n], r);
                    }
                }
            });
        }
        w
    }

    fn runtime_facing_addr(&self) -> SocketAddr {
        self.to_runtime.local_addr().unwrap()
    }

    /// Sends to the drive from the master's address.
    fn inject_to_drive(&self, d: &[u8]) {
        self.to_drive.send_to(d, self.drive_addr).unwrap();
    }

    /// Sends to the runtime from the drive's address.
    fn inject_to_runtime(&self, d: &[u8]) {
        let r = self
            .runtime_addr
            .lock()
            .unwrap()
            .expect("the runtime spoke");
        self.to_runtime.send_to(d, r).unwrap();
    }

    /// Captured datagrams of one direction, of the given kind byte.
    fn captured(&self, towards_drive: bool, kind: u8) -> Vec<Vec<u8>> {
        self.captured
            .lock()
            .unwrap()
            .iter()
            .filter(|(t, b)| *t == towards_drive && b.len() == FRAME_LEN && b[5] == kind)
            .map(|(_, b)| b.clone())
            .collect()
    }
}

impl Drop for Wire {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

#[test]
fn an_on_path_attacker_without_the_key_replays_and_forges_in_vain() {
    const TICKS: u64 = 1300;
    let reference = {
        let mut r = rig(LinkFaults::default(), 1_000_000_000);
        let states = attacked_run(&mut r, TICKS, &[], |_, _| {});
        let _ = end(r);
        states
    };
    let (p, _) = keys::test_key("wire");
    let key_auth = Auth::mac(&load_key(&p).unwrap());
    let mut r = rig_with(
        LinkFaults::default(),
        5_000_000_000,
        key_auth.clone(),
        key_auth.clone(),
    );
    // The runtime talks to the drive through the wire.
    let wire = Wire::new(r.drive_addr);
    let mut s = UdpSettings::new(
        wire.runtime_facing_addr(),
        "127.0.0.1:0".parse().unwrap(),
        key_auth,
    );
    s.max_tick_jump = 1000;
    r.drive = UdpDrive::open(s).unwrap();
    let mut expect_drive = Drops::default();
    let mut expect_runtime = Drops::default();
    let (mut dup_setpoints, mut dup_states) = (0u64, 0u64);
    let mut expect_corrupted = 0u64;
    let states = attacked_run(&mut r, TICKS, &[1100, 1200, 1299], |k, _| {
        let setpoints = wire.captured(true, Kind::Setpoint as u8);
        let hellos = wire.captured(true, Kind::Hello as u8);
        let states = wire.captured(false, Kind::State as u8);
        let welcomes = wire.captured(false, Kind::Welcome as u8);
        // To the drive, from the master's address.
        wire.inject_to_drive(&v1_setpoint(k, k + 400, 0x000F, 1e6));
        expect_drive.malformed += 1;
        wire.inject_to_drive(&v1_setpoint(k, k, 0x0000, 0.0));
        expect_drive.malformed += 1;
        wire.inject_to_drive(&forged(
            Kind::Setpoint,
            1,
            k,
            k + 1_000_000_000_000,
            0x0F,
            [1.0; 4],
        ));
        expect_drive.unauthenticated += 1;
        wire.inject_to_drive(&[0xEE; 13]);
        expect_drive.malformed += 1;
        // A captured setpoint with its torque changed.
        let mut flipped = setpoints[setpoints.len() - 2].clone();
        flipped[60] ^= 0x40;
        wire.inject_to_drive(&flipped);
        expect_drive.unauthenticated += 1;
        // Replays: the hello, the first setpoints (older than the window), a recent one.
        wire.inject_to_drive(&hellos[0]);
        expect_drive.replayed += 1;
        for old in &setpoints[..3] {
            wire.inject_to_drive(old);
            expect_drive.replayed += 1;
        }
        wire.inject_to_drive(&setpoints[setpoints.len() - 20]);
        dup_setpoints += 1;
        // To the runtime, from the drive's address.
        wire.inject_to_runtime(&forged(Kind::State, 1, 1 << 63, k + 1, 0x27, [1e3; 4]));
        expect_runtime.unauthenticated += 1;
        expect_corrupted += 1;
        let mut flipped = states[states.len() - 2].clone();
        flipped[70] ^= 0x01;
        wire.inject_to_runtime(&flipped);
        expect_runtime.unauthenticated += 1;
        expect_corrupted += 1;
        wire.inject_to_runtime(&[0u8; 5]);
        expect_runtime.malformed += 1;
        expect_corrupted += 1;
        for old in &states[..3] {
            wire.inject_to_runtime(old);
            expect_runtime.replayed += 1;
        }
        wire.inject_to_runtime(&states[states.len() - 20]);
        dup_states += 1;
        wire.inject_to_runtime(&welcomes[0]);
        expect_runtime.wrong_session += 1;
    });
    let (h, s, log) = end(r);
    assert_eq!(s.dropped, expect_drive, "{s:#?}");
    assert_eq!(s.setpoints_duplicated, dup_setpoints, "{s:#?}");
    assert_eq!(h.dropped, expect_runtime, "{h:#?}");
    assert_eq!(h.frames_duplicated, dup_states, "{h:#?}");
    assert_eq!(h.frames_corrupted, expect_corrupted, "{h:#?}");
    assert_eq!(h.states_missed, 0, "{h:#?}");
    assert_eq!(s.ticks, TICKS);
    assert_eq!(
        s.commands_illegal + s.setpoints_saturated + s.setpoints_non_finite,
        0
    );
    assert_eq!(s.sessions_opened, 1);
    assert_no_foreign_torque(&log, TICKS);
    assert_eq!(
        states, reference,
        "the attacked run differs from the clean one"
    );
}

/// A master written out by hand (it has the key): what a buggy or hostile master can do.
struct HandMaster {
    sock: UdpSocket,
    drive: SocketAddr,
    auth: Auth,
    session: u64,
    seq: u64,
}

impl HandMaster {
    fn send(&mut self, kind: Kind, tick: u64, word: u16, mode: u8, u: f64) {
        let mut f = Frame::setpoint(self.session, self.seq, tick, word, mode, u);
        f.kind = kind;
        self.seq += 1;
        let mut b = [0u8; FRAME_LEN];
        f.encode(&self.auth, &mut b);
        self.sock.send_to(&b, self.drive).unwrap();
    }

    fn recv(&mut self) -> Frame {
        let mut b = [0u8; 256];
        let (n, _) = self.sock.recv_from(&mut b).expect("the drive answers");
        Frame::decode(&self.auth, &b[..n]).expect("authentic")
    }
}

#[test]
fn a_master_with_the_key_still_cannot_jump_ticks_or_stall_the_watchdog() {
    use drive::cia402::cw;
    use drive::frame::MODE_NONE;
    let (p, _) = keys::test_key("hand");
    let auth = Auth::mac(&load_key(&p).unwrap());
    // 20 ms watchdog.
    let r = rig_with(
        LinkFaults::default(),
        20_000_000,
        auth.clone(),
        auth.clone(),
    );
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(5)))
        .unwrap();
    let mut m = HandMaster {
        sock,
        drive: r.drive_addr,
        auth,
        session: 777,
        seq: 0,
    };
    m.send(Kind::Hello, 0, 0, MODE_NONE, 0.0);
    let w = m.recv();
    assert_eq!(w.kind, Kind::Welcome);
    assert_eq!(w.payload[0].to_bits(), 777);
    m.session = w.session;
    for word in [cw::SHUTDOWN, cw::SWITCH_ON, cw::ENABLE_OPERATION] {
        m.send(Kind::Setpoint, 0, word, MODE_NONE, 0.0);
        m.recv();
    }
    for k in 0..10 {
        m.send(Kind::Setpoint, k, cw::ENABLE_OPERATION, MODE_CST, torque(k));
        assert_eq!(m.recv().tick, k + 1);
    }
    // Tick + 10^12 and tick + 1001 (bound 1000): dropped, never integrated, no answer; the
    // controlword riding on them (disable voltage) is never evaluated.
    m.send(
        Kind::Setpoint,
        1_000_000_000_000,
        cw::DISABLE_VOLTAGE,
        MODE_CST,
        1.0,
    );
    m.send(
        Kind::Setpoint,
        10 + 1001,
        cw::DISABLE_VOLTAGE,
        MODE_CST,
        1.0,
    );
    // A NaN torque is held (counted); tick 10 + 1000 is within the bound: integrated.
    m.send(Kind::Setpoint, 10, cw::ENABLE_OPERATION, MODE_CST, f64::NAN);
    assert_eq!(m.recv().tick, 11);
    // The watchdog on the drive's clock: silence beyond 20 ms trips it whatever came before.
    std::thread::sleep(std::time::Duration::from_millis(60));
    m.send(
        Kind::Setpoint,
        11,
        cw::ENABLE_OPERATION,
        MODE_CST,
        torque(11),
    );
    let f = m.recv();
    assert_eq!(
        PowerState::from_status_word(f.word),
        Some(PowerState::Fault),
        "the watchdog tripped"
    );
    m.send(Kind::Setpoint, 12, cw::DISABLE_VOLTAGE, MODE_NONE, 0.0);
    m.recv();
    let mut end_frame = Frame::setpoint(m.session, m.seq, 12, cw::DISABLE_VOLTAGE, MODE_NONE, 0.0);
    end_frame.flags = drive::frame::FLAG_END;
    let mut b = [0u8; FRAME_LEN];
    end_frame.encode(&m.auth, &mut b);
    m.sock.send_to(&b, m.drive).unwrap();
    m.recv();
    let (_, s, log) = end(r);
    assert_eq!(
        s.dropped,
        Drops {
            tick_jump: 2,
            ..Drops::default()
        },
        "{s:#?}"
    );
    assert_eq!(s.setpoints_non_finite, 1);
    assert_eq!(s.watchdog_trips, 1);
    assert_eq!(s.ticks, 12, "{s:#?}");
    assert_eq!(log.len(), 12);
    // The NaN tick held the torque of tick 9.
    assert_eq!(log[10], (10, torque(9)));
}
