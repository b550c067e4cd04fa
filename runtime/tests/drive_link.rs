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

use runtime::clock::monotonic_ns;
use runtime::drive::cia402::PowerState;
use runtime::drive::server::{Axis, DriveServer, LinkFaults, ServerReport, ServerSettings};
use runtime::drive::udp::{UdpDrive, UdpSettings};
use runtime::drive::{Drive, DriveHealth};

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
    server: JoinHandle<ServerReport>,
    stop: Arc<AtomicBool>,
    log: Log,
}

fn rig(faults: LinkFaults, watchdog_period_ns: u64) -> Rig {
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
        watchdog_period_ns,
        watchdog_periods: 5,
        torque_limit: f64::INFINITY,
        faults,
        // The test's own watchdog: a drive nobody talks to for 20 s ends.
        idle_exit_ns: 20_000_000_000,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let server = std::thread::spawn(move || {
        let mut srv = DriveServer::new(sock, axis, settings);
        srv.run(&|| s2.load(Ordering::Relaxed))
            .expect("server runs");
        srv.report.clone()
    });
    let drive = UdpDrive::open(UdpSettings {
        address,
        local: "127.0.0.1:0".parse().unwrap(),
        handshake_timeout_ns: 10_000_000_000,
    })
    .expect("open the runtime side");
    Rig {
        drive,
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
    // 30 ms delay against a 10 ms deadline: each delayed frame misses its tick.
    let mut r = rig(
        faults(|f| {
            f.delay = 0.04;
            f.delay_ns = 30_000_000;
        }),
        1_000_000_000,
    );
    let (got, missed) = cycle(&mut r, TICKS, 10);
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
    // 1 ms watchdog periods, limit 5; the link is cut for 60 ms after tick 20.
    let mut r = rig(
        faults(|f| {
            f.cut_after_tick = Some(20);
            f.cut_ns = 60_000_000;
        }),
        1_000_000,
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
    assert_eq!(h.error_code, runtime::drive::cia402::ERROR_WATCHDOG);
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
