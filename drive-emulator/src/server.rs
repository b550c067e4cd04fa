//! The drive side of the UDP cyclic protocol over any [`Axis`]: sessions, the CiA 402 power
//! state machine, the setpoint watchdog, torque limiting, and (for the drive emulator)
//! injectable link faults, seeded and counted, since this machine has no netem.
//!
//! **One master at a time.** An authentic hello opens a session when none is open (or the
//! open one's master has been silent for `session_idle_ns`); from then on only frames from the
//! master's address, authentic and of this session, with a new sequence number and a tick
//! within `max_tick_jump` of the drive's, are used; everything else is counted in
//! [`ServerReport::dropped`] by the first check it fails and never answered. Only the master
//! can change the controlword.
//!
//! **The watchdog runs on the drive's own clock** (CLOCK_MONOTONIC, checked before every
//! datagram and at least every millisecond): `watchdog_ns` without a valid cyclic setpoint
//! while operation is enabled trips it. It never depends on how many periods a frame asks to
//! integrate, and no frame can ask for more than `max_tick_jump` of them.
//!
//! The drive is synchronous to its master: a valid cyclic setpoint for tick k (with the drive
//! at tick k) applies torque k for one period and answers with the state at tick k+1. Ticks
//! whose setpoints were lost are integrated with the held torque when the next setpoint
//! arrives (at most `max_tick_jump` of them); stale setpoints (an older tick) are never applied.
//! When no valid setpoint arrives for `watchdog_ns` while operation is enabled, the watchdog
//! trips: the
//! drive goes to fault (CiA 402 transitions 13, 14) and applies zero torque until a fault reset
//! and a new enable. The periods of a cut are integrated (with zero torque once tripped) when
//! setpoints come back, so the drive's time stays the master's tick time and the master keeps
//! receiving cyclic state frames (with the fault in the status word) after the cut.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use rand_xoshiro::rand_core::{Rng as _, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use drive::cia402::{self, PowerMachine, PowerState};
use drive::frame::{Auth, Frame, Kind, FLAG_END, FRAME_LEN, MODE_CST, MODE_NONE};
use drive::link::{SeqClass, SeqWindow};
use drive::session::{self, Drops};
use runtime::clock::monotonic_ns;

/// What the drive moves: one period of the physics under a held torque.
pub trait Axis {
    fn state(&self) -> [f64; 4];
    /// Integrates one period with `torque` held.
    fn step(&mut self, torque: f64);
}

/// Injected link faults, as rates in [0, 1] per state frame (drive → runtime; at most one
/// fault per frame) and per received setpoint (`rx_*`), plus a timed cut of both directions.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LinkFaults {
    pub drop: f64,
    pub delay: f64,
    /// How long a delayed frame is held [ns].
    pub delay_ns: u64,
    pub duplicate: f64,
    /// The frame is sent after the next one.
    pub reorder: f64,
    /// 1 to 3 bytes of the frame are flipped.
    pub corrupt: f64,
    pub rx_drop: f64,
    pub rx_corrupt: f64,
    pub seed: u64,
    /// After the setpoint of this tick was applied, drop everything for `cut_ns`.
    pub cut_after_tick: Option<u64>,
    pub cut_ns: u64,
}

impl LinkFaults {
    pub fn any(&self) -> bool {
        self.drop
            + self.delay
            + self.duplicate
            + self.reorder
            + self.corrupt
            + self.rx_drop
            + self.rx_corrupt
            > 0.0
            || self.cut_after_tick.is_some()
    }
}

/// How the drive runs.
#[derive(Debug, Clone)]
pub struct ServerSettings {
    /// No valid cyclic setpoint for this long while operation is enabled trips the watchdog.
    pub watchdog_ns: u64,
    /// Setpoints beyond +-limit are saturated (counted).
    pub torque_limit: f64,
    pub faults: LinkFaults,
    /// No authentic frame from the master for this long: the run is over (the master is gone).
    pub idle_exit_ns: u64,
    /// The link's MAC key, or the lab-only plaintext mode.
    pub auth: Auth,
    /// A setpoint for a tick more than this many ticks ahead of the drive's is dropped.
    pub max_tick_jump: u64,
    /// A session whose master has been silent this long may be replaced by a new hello.
    pub session_idle_ns: u64,
}

/// What was injected on the link, to compare with what the runtime counted.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Injected {
    pub dropped: u64,
    pub delayed: u64,
    pub duplicated: u64,
    pub reordered: u64,
    pub corrupted: u64,
    pub rx_dropped: u64,
    pub rx_corrupted: u64,
    /// Datagrams dropped by the cut (both directions).
    pub cut: u64,
}

/// The drive's counters.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ServerReport {
    pub setpoints_received: u64,
    /// Cyclic setpoints whose torque was applied (operation enabled).
    pub setpoints_applied: u64,
    /// Datagrams failing the frame checks: never applied.
    pub setpoints_corrupted: u64,
    pub setpoints_duplicated: u64,
    /// Setpoints for a tick the drive has passed: never applied.
    pub setpoints_stale: u64,
    /// Ticks without a setpoint, integrated with the held torque (zero once the watchdog
    /// expired or torque is disabled).
    pub setpoints_lost: u64,
    /// Cyclic setpoints received while torque was not enabled (zero torque applied).
    pub setpoints_not_enabled: u64,
    pub setpoints_saturated: u64,
    pub setpoints_non_finite: u64,
    pub commands_illegal: u64,
    pub transitions: u64,
    /// Datagrams dropped before any use, by the first check they failed.
    pub dropped: Drops,
    /// Sessions opened (hellos welcomed; a hello retry with the same nonce is answered again
    /// and not counted).
    pub sessions_opened: u64,
    /// The link ran in the lab-only plaintext mode.
    pub plaintext: bool,
    pub state_frames_sent: u64,
    pub watchdog_trips: u64,
    /// The drive's tick at each trip, and the last tick a valid setpoint was applied before it.
    pub watchdog_trip_ticks: Vec<u64>,
    pub last_setpoint_before_trip: Vec<u64>,
    /// The drive re-based its tick on the master's after a re-enable.
    pub rebased: u64,
    /// The drive's tick at the end (periods integrated).
    pub ticks: u64,
    pub power_state: Option<PowerState>,
    pub ended_by: &'static str,
    pub injected: Injected,
}

/// The link-fault stream: one `Xoshiro256PlusPlus` seeded with
/// `seed_from_u64(LinkFaults::seed)` (the same seed, the same faults on the same frames).
/// Draws, in order: per cyclic state frame one uniform choosing at most one fault (then, for a
/// corruption, the count of bytes and each byte's index and mask); per received cyclic
/// setpoint, when an `rx_*` rate is set, one uniform (then, for a corruption, index and mask).
/// Public so the EtherCAT emulator draws its faults from the same stream.
#[derive(Debug, Clone)]
pub struct Rng(Xoshiro256PlusPlus);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(Xoshiro256PlusPlus::seed_from_u64(seed))
    }
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> u64 {
        self.0.next_u64()
    }
    /// Uniform in [0, 1): the top 53 bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

const MAX_DELAYED: usize = 64;

/// The drive.
pub struct DriveServer<A: Axis> {
    sock: UdpSocket,
    axis: A,
    settings: ServerSettings,
    machine: PowerMachine,
    rng: Rng,
    rx: SeqWindow,
    /// The session master's address, its nonce and the session id.
    peer: Option<SocketAddr>,
    master_nonce: u64,
    drive_nonce: u64,
    session: u64,
    last_peer_rx_ns: u64,
    tripped_since_feed: bool,
    tx_seq: u64,
    next_tick: u64,
    held: f64,
    last_valid_ns: u64,
    last_applied_tick: Option<u64>,
    was_enabled: bool,
    cut_until: Option<u64>,
    cut_done: bool,
    held_frame: Option<[u8; FRAME_LEN]>,
    delayed: [(u64, [u8; FRAME_LEN]); MAX_DELAYED],
    n_delayed: usize,
    pub report: ServerReport,
}

impl<A: Axis> DriveServer<A> {
    /// A drive listening on `sock`, in "switch on disabled".
    pub fn new(sock: UdpSocket, axis: A, settings: ServerSettings) -> DriveServer<A> {
        DriveServer {
            sock,
            axis,
            machine: PowerMachine::new(),
            rng: Rng::new(settings.faults.seed),
            rx: SeqWindow::default(),
            peer: None,
            master_nonce: 0,
            drive_nonce: 0,
            session: 0,
            last_peer_rx_ns: 0,
            tripped_since_feed: false,
            tx_seq: 0,
            next_tick: 0,
            held: 0.0,
            last_valid_ns: monotonic_ns(),
            last_applied_tick: None,
            was_enabled: false,
            cut_until: None,
            cut_done: false,
            held_frame: None,
            delayed: [(0, [0; FRAME_LEN]); MAX_DELAYED],
            n_delayed: 0,
            report: ServerReport {
                plaintext: settings.auth.is_plaintext(),
                ..ServerReport::default()
            },
            settings,
        }
    }

    /// The open session's id (0: none).
    pub fn session(&self) -> u64 {
        self.session
    }

    pub fn axis(&self) -> &A {
        &self.axis
    }

    pub fn power_state(&self) -> PowerState {
        self.machine.state()
    }

    fn cut_active(&mut self, now: u64) -> bool {
        match self.cut_until {
            Some(t) if now < t => true,
            Some(_) => {
                self.cut_until = None;
                false
            }
            None => false,
        }
    }

    fn raw_send(&mut self, buf: &[u8; FRAME_LEN]) {
        if let Some(peer) = self.peer {
            // A send error is a lost frame, as on a wire.
            let _ = self.sock.send_to(buf, peer);
        }
    }

    /// Sends a state frame; cyclic ones go through the fault injection.
    fn send_state(&mut self, mode: u8, t_echo_ns: u64) {
        let x = self.axis.state();
        let f = Frame {
            kind: Kind::State,
            session: self.session,
            word: self.machine.state().status_word()
                | if self.report.watchdog_trips > 0 && self.machine.state() == PowerState::Fault {
                    cia402::sw::WATCHDOG
                } else {
                    0
                },
            seq: self.tx_seq,
            tick: self.next_tick,
            t_send_ns: monotonic_ns(),
            t_echo_ns,
            mode,
            flags: 0,
            error_code: if self.machine.state() == PowerState::Fault
                && self.report.watchdog_trips > 0
            {
                cia402::ERROR_WATCHDOG
            } else {
                0
            },
            payload: x,
        };
        self.tx_seq += 1;
        self.report.state_frames_sent += 1;
        let mut buf = [0u8; FRAME_LEN];
        f.encode(&self.settings.auth, &mut buf);
        let now = monotonic_ns();
        if self.cut_active(now) {
            self.report.injected.cut += 1;
            return;
        }
        if mode != MODE_CST {
            // Handshake answers are not faulted: they would only slow the tests down.
            self.raw_send(&buf);
            return;
        }
        let fl = self.settings.faults;
        let r = self.rng.uniform();
        let mut edge = 0.0;
        let mut hit = |rate: f64| {
            let lo = edge;
            edge += rate;
            r >= lo && r < edge
        };
        if hit(fl.drop) {
            self.report.injected.dropped += 1;
        } else if hit(fl.delay) && self.n_delayed < MAX_DELAYED {
            self.report.injected.delayed += 1;
            self.delayed[self.n_delayed] = (now + fl.delay_ns, buf);
            self.n_delayed += 1;
        } else if hit(fl.duplicate) {
            self.report.injected.duplicated += 1;
            self.raw_send(&buf);
            self.raw_send(&buf);
        } else if hit(fl.reorder) && self.held_frame.is_none() {
            self.report.injected.reordered += 1;
            self.held_frame = Some(buf);
            return;
        } else if hit(fl.corrupt) {
            self.report.injected.corrupted += 1;
            let n = 1 + self.rng.next() % 3;
            for _ in 0..n {
                let i = (self.rng.next() % FRAME_LEN as u64) as usize;
                let mask = (self.rng.next() % 255 + 1) as u8;
                buf[i] ^= mask;
            }
            self.raw_send(&buf);
        } else {
            self.raw_send(&buf);
        }
        if let Some(h) = self.held_frame.take() {
            self.raw_send(&h);
        }
    }

    fn flush(&mut self) {
        if let Some(h) = self.held_frame.take() {
            self.raw_send(&h);
        }
        for i in 0..self.n_delayed {
            let b = self.delayed[i].1;
            self.raw_send(&b);
        }
        self.n_delayed = 0;
    }

    fn send_due(&mut self, now: u64) {
        let mut i = 0;
        while i < self.n_delayed {
            if self.delayed[i].0 <= now {
                let b = self.delayed[i].1;
                self.raw_send(&b);
                self.n_delayed -= 1;
                self.delayed[i] = self.delayed[self.n_delayed];
            } else {
                i += 1;
            }
        }
    }

    /// One period of the physics at the drive's tick.
    fn integrate(&mut self, torque: f64) {
        self.axis.step(torque);
        self.next_tick += 1;
    }

    fn trip(&mut self) {
        if self.machine.fault() {
            self.report.watchdog_trips += 1;
            self.report.watchdog_trip_ticks.push(self.next_tick);
            self.report
                .last_setpoint_before_trip
                .push(self.last_applied_tick.unwrap_or(0));
            self.held = 0.0;
        }
    }

    /// The watchdog, on the drive's own clock: trips once when `watchdog_ns` passed since the
    /// last valid cyclic setpoint while operation is enabled (armed from the first one).
    fn watch(&mut self, now: u64) {
        if !self.tripped_since_feed
            && self.machine.state().torque_enabled()
            && self.was_enabled
            && now.saturating_sub(self.last_valid_ns) > self.settings.watchdog_ns
        {
            self.tripped_since_feed = true;
            self.trip();
        }
    }

    /// Answers a hello: opens a session if none is open (or the open one is idle), or repeats
    /// the welcome of the open one for a retry of the same hello.
    fn hello(&mut self, f: &Frame, from: SocketAddr, now: u64) {
        let idle = now.saturating_sub(self.last_peer_rx_ns) > self.settings.session_idle_ns;
        let open = self.session != 0;
        if open && self.peer == Some(from) && f.session == self.master_nonce {
            // A retry (the welcome was lost) has a new sequence number; a replay does not.
            match self.rx.observe(f.seq) {
                SeqClass::New | SeqClass::Reordered => {}
                SeqClass::Duplicate | SeqClass::Stale => {
                    self.report.dropped.replayed += 1;
                    return;
                }
                SeqClass::Jump => {
                    self.report.dropped.seq_jump += 1;
                    return;
                }
            }
        } else if !open || idle {
            let Ok(nonce) = session::nonce() else {
                return;
            };
            self.peer = Some(from);
            self.master_nonce = f.session;
            self.drive_nonce = nonce;
            self.session = session::session_id(f.session, nonce);
            self.rx = SeqWindow::default();
            self.rx.observe(f.seq);
            self.report.sessions_opened += 1;
        } else {
            self.report.dropped.wrong_session += 1;
            return;
        }
        self.last_peer_rx_ns = now;
        let w = Frame {
            kind: Kind::Welcome,
            word: self.machine.state().status_word(),
            session: self.session,
            seq: self.tx_seq,
            tick: self.next_tick,
            t_send_ns: monotonic_ns(),
            t_echo_ns: f.t_send_ns,
            mode: MODE_NONE,
            flags: 0,
            error_code: 0,
            payload: [
                f64::from_bits(self.master_nonce),
                f64::from_bits(self.drive_nonce),
                0.0,
                0.0,
            ],
        };
        self.tx_seq += 1;
        let mut buf = [0u8; FRAME_LEN];
        w.encode(&self.settings.auth, &mut buf);
        self.raw_send(&buf);
    }

    /// Serves until the master's end frame, `stop`, or the idle timeout. Returns how it ended.
    pub fn run(&mut self, stop: &dyn Fn() -> bool) -> std::io::Result<&ServerReport> {
        let mut buf = [0u8; FRAME_LEN + 1];
        let mut last_rx = monotonic_ns();
        loop {
            let now = monotonic_ns();
            self.send_due(now);
            self.watch(now);
            if stop() {
                self.report.ended_by = "signal";
                break;
            }
            if now.saturating_sub(last_rx) > self.settings.idle_exit_ns {
                self.report.ended_by = "idle";
                break;
            }
            // Wake up when the watchdog is due at the latest (1 ms at most).
            let next_wd = self.last_valid_ns + self.settings.watchdog_ns + 1;
            let mut wake = if next_wd > now {
                next_wd.min(now + 1_000_000)
            } else {
                now + 1_000_000
            };
            for i in 0..self.n_delayed {
                wake = wake.min(self.delayed[i].0);
            }
            let wait = wake.saturating_sub(now).max(10_000);
            self.sock
                .set_read_timeout(Some(Duration::from_nanos(wait)))?;
            let (n, from) = match self.sock.recv_from(&mut buf) {
                Ok(r) => r,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) =>
                {
                    continue
                }
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e),
            };
            let now = monotonic_ns();
            // The watchdog first: whatever this datagram is, it cannot delay a trip.
            self.watch(now);
            let from_peer = self.peer == Some(from);
            if self.session != 0 && !from_peer {
                // One master at a time: never parsed, never answered.
                self.report.dropped.foreign_source += 1;
                continue;
            }
            if from_peer && self.cut_active(now) {
                self.report.injected.cut += 1;
                continue;
            }
            let fl = self.settings.faults;
            // Setpoint-direction faults hit the master's cyclic frames only (the handshake
            // stays reliable).
            if from_peer
                && (fl.rx_drop > 0.0 || fl.rx_corrupt > 0.0)
                && n == FRAME_LEN
                && buf[48] == MODE_CST
            {
                let r = self.rng.uniform();
                if r < fl.rx_drop {
                    self.report.injected.rx_dropped += 1;
                    continue;
                }
                if r < fl.rx_drop + fl.rx_corrupt {
                    self.report.injected.rx_corrupted += 1;
                    let i = (self.rng.next() % n as u64) as usize;
                    buf[i] ^= (self.rng.next() % 255 + 1) as u8;
                }
            }
            let f = match Frame::decode(&self.settings.auth, &buf[..n]) {
                Ok(f) => f,
                Err(e) => {
                    if from_peer {
                        self.report.setpoints_corrupted += 1;
                    }
                    if e.malformed() {
                        self.report.dropped.malformed += 1;
                    } else {
                        self.report.dropped.unauthenticated += 1;
                    }
                    continue;
                }
            };
            match f.kind {
                Kind::Hello => {
                    self.hello(&f, from, now);
                    last_rx = now;
                    continue;
                }
                Kind::Setpoint => {}
                Kind::State | Kind::Welcome => {
                    self.report.dropped.wrong_kind += 1;
                    continue;
                }
            }
            if self.session == 0 || f.session != self.session {
                self.report.dropped.wrong_session += 1;
                continue;
            }
            match self.rx.observe(f.seq) {
                SeqClass::Duplicate => {
                    self.report.setpoints_duplicated += 1;
                    continue;
                }
                SeqClass::Stale => {
                    self.report.dropped.replayed += 1;
                    continue;
                }
                SeqClass::Jump => {
                    self.report.dropped.seq_jump += 1;
                    continue;
                }
                SeqClass::New | SeqClass::Reordered => {}
            }
            // A tick too far ahead is never integrated, and its controlword never evaluated.
            if f.mode == MODE_CST
                && f.tick > self.next_tick.saturating_add(self.settings.max_tick_jump)
            {
                self.report.dropped.tick_jump += 1;
                continue;
            }
            last_rx = now;
            self.last_peer_rx_ns = now;
            self.report.setpoints_received += 1;
            match self.machine.controlword(f.word) {
                Ok(Some(_)) => self.report.transitions += 1,
                Ok(None) => {}
                Err(_) => self.report.commands_illegal += 1,
            }
            let enabled = self.machine.state().torque_enabled();
            if !enabled {
                self.was_enabled = false;
                self.tripped_since_feed = false;
            }
            if f.flags & FLAG_END != 0 {
                self.report.setpoints_lost += f.tick.saturating_sub(self.next_tick);
                self.flush();
                self.send_state(MODE_NONE, f.t_send_ns);
                self.report.ended_by = "end frame";
                break;
            }
            if f.mode != MODE_CST {
                self.send_state(MODE_NONE, f.t_send_ns);
                continue;
            }
            if enabled && !self.was_enabled {
                // Newly enabled: a master that went on while the drive ran alone sets the tick.
                if f.tick < self.next_tick {
                    self.next_tick = f.tick;
                    self.report.rebased += 1;
                }
                self.was_enabled = true;
            }
            if f.tick < self.next_tick {
                self.report.setpoints_stale += 1;
                // Answer with the status so the master sees why (not a cyclic state).
                self.send_state(MODE_NONE, f.t_send_ns);
                continue;
            }
            // A valid cyclic setpoint: the watchdog is fed.
            self.last_valid_ns = now;
            self.tripped_since_feed = false;
            // Bounded by `max_tick_jump` (checked above).
            while self.next_tick < f.tick {
                self.report.setpoints_lost += 1;
                let u = if enabled { self.held } else { 0.0 };
                self.integrate(u);
            }
            let mut u = f.payload[0];
            if !u.is_finite() {
                self.report.setpoints_non_finite += 1;
                u = self.held;
            } else if u.abs() > self.settings.torque_limit {
                self.report.setpoints_saturated += 1;
                u = u.clamp(-self.settings.torque_limit, self.settings.torque_limit);
            }
            if enabled {
                self.report.setpoints_applied += 1;
                self.last_applied_tick = Some(f.tick);
            } else {
                self.report.setpoints_not_enabled += 1;
                u = 0.0;
            }
            self.held = u;
            self.integrate(u);
            if let (Some(t), false) = (fl.cut_after_tick, self.cut_done) {
                if f.tick >= t {
                    self.cut_done = true;
                    self.cut_until = Some(now + fl.cut_ns);
                }
            }
            self.send_state(MODE_CST, f.t_send_ns);
        }
        self.report.ticks = self.next_tick;
        self.report.power_state = Some(self.machine.state());
        Ok(&self.report)
    }
}
