//! The SubDevice on a wire: a raw AF_PACKET socket bound to one interface and EtherType
//! 0x88A4 (root or `CAP_NET_RAW`), every EtherCAT frame handed to the [`crate::esc::Esc`] and
//! its answer sent back, with the link faults of the UDP drive emulator injected (seeded,
//! counted, the same `[runtime.drive.faults]` keys and the same stream:
//! [`drive_emulator::server::Rng`]).
//!
//! Faults hit process-data frames only (a frame with a logical datagram while the SubDevice is
//! in OP), so bus scan and configuration stay reliable, as the UDP emulator spares its
//! handshake. Per received process-data frame one uniform picks at most one of `rx_drop` (the
//! frame never reaches the ESC: the MainDevice sees a lost frame) and `rx_corrupt` (the frame
//! fails its frame check at port 0: dropped unprocessed and counted in the ESC's RX error
//! counter 0x0300, a lost frame for the MainDevice; no byte of it is ever used); per answer one
//! uniform picks at most one of `drop` (not sent), `delay` (sent `delay_ns` later) and
//! `corrupt` (sent with every datagram's working counter altered, a frame the ESC did not
//! process correctly: the MainDevice sees a wrong working counter). `cut_after_tick`: once the
//! drive's state tick reached it, nothing passes either way for `cut_ns`.
//!
//! The loop allocates nothing per frame: one receive buffer, a fixed queue of delayed frames.

use std::io;

use serde::Serialize;

use drive_emulator::server::{Axis, Injected, LinkFaults, Rng};
use runtime::clock::monotonic_ns;

use crate::esc::{AlState, EscCounters, Verdict};
use crate::frame::{Command, Datagrams, Header, MAX_FRAME_LEN};
use crate::SubDevice;

/// The segment's raw socket, shared with the MainDevice side (`drive::ethercat`).
pub use drive::ethercat::socket::RawSocket;

/// How the server runs.
#[derive(Debug, Clone)]
pub struct ServerSettings {
    pub faults: LinkFaults,
    /// No frame from the MainDevice for this long: the run is over.
    pub idle_exit_ns: u64,
}

/// The server's report: what the ESC, the drive and the link saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ServerReport {
    pub frames_received: u64,
    /// Longer than an Ethernet frame: dropped before the ESC.
    pub frames_oversize: u64,
    pub frames_sent: u64,
    pub send_errors: u64,
    /// Process-data frames (the ones faults may hit).
    pub process_data_frames: u64,
    /// Delayed answers sent at once because the delay queue was full.
    pub delay_overflow: u64,
    pub injected: Injected,
    pub esc: EscCounters,
    pub al_state: Option<AlState>,
    pub al_status_code: u16,
    pub ended_by: &'static str,
}

const MAX_DELAYED: usize = 64;
/// After INIT following OP: exit once the MainDevice was silent this long.
const FINISH_GRACE_NS: u64 = 100_000_000;

/// What to do with an answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TxAction {
    Send,
    /// Not sent (dropped, or the link is cut).
    Discard,
    /// Sent at this time [ns].
    Delay(u64),
}

/// The link faults between the wire and the ESC: one seeded stream, every fault counted in
/// [`Injected`]. Used by [`Server`], and by tests with any other wire.
pub struct LinkFaultInjector {
    faults: LinkFaults,
    rng: Rng,
    cut_until: Option<u64>,
    cut_done: bool,
    pub injected: Injected,
}

impl LinkFaultInjector {
    pub fn new(faults: LinkFaults) -> LinkFaultInjector {
        LinkFaultInjector {
            rng: Rng::new(faults.seed),
            faults,
            cut_until: None,
            cut_done: false,
            injected: Injected::default(),
        }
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

    /// A received frame: whether the ESC gets it. `cyclic`: a process-data frame in OP.
    pub fn rx<X: Axis>(&mut self, esc: &mut SubDevice<X>, cyclic: bool, now: u64) -> bool {
        if self.cut_active(now) {
            self.injected.cut += 1;
            return false;
        }
        let fl = self.faults;
        if cyclic && (fl.rx_drop > 0.0 || fl.rx_corrupt > 0.0) {
            let r = self.rng.uniform();
            if r < fl.rx_drop {
                self.injected.rx_dropped += 1;
                return false;
            }
            if r < fl.rx_drop + fl.rx_corrupt {
                self.injected.rx_corrupted += 1;
                esc.count_rx_error();
                return false;
            }
        }
        true
    }

    /// An answer of the ESC (possibly corrupted in place): what happens to it.
    pub fn tx<X: Axis>(
        &mut self,
        esc: &SubDevice<X>,
        frame: &mut [u8],
        cyclic: bool,
        now: u64,
    ) -> TxAction {
        let fl = self.faults;
        if let (Some(t), false) = (fl.cut_after_tick, self.cut_done) {
            if esc.app.tick() >= t {
                self.cut_done = true;
                self.cut_until = Some(now + fl.cut_ns);
                self.injected.cut += 1;
                return TxAction::Discard;
            }
        }
        if !cyclic {
            return TxAction::Send;
        }
        let r = self.rng.uniform();
        if r < fl.drop {
            self.injected.dropped += 1;
            TxAction::Discard
        } else if r < fl.drop + fl.delay {
            self.injected.delayed += 1;
            TxAction::Delay(now + fl.delay_ns)
        } else if r < fl.drop + fl.delay + fl.corrupt {
            self.injected.corrupted += 1;
            corrupt_working_counters(frame, &mut self.rng);
            TxAction::Send
        } else {
            TxAction::Send
        }
    }
}

/// The SubDevice serving one interface.
pub struct Server<X: Axis> {
    sock: RawSocket,
    pub esc: SubDevice<X>,
    settings: ServerSettings,
    faults: LinkFaultInjector,
    delayed: [(u64, usize, [u8; MAX_FRAME_LEN]); MAX_DELAYED],
    n_delayed: usize,
    pub report: ServerReport,
}

/// Whether a frame carries process data (a logical datagram).
pub fn is_process_data(frame: &[u8]) -> bool {
    let Ok(d) = Datagrams::parse(frame) else {
        return false;
    };
    d.spans().iter().any(|s| {
        matches!(
            Command::from_code(Header::read(frame, s).code),
            Some(Command::Lrd | Command::Lwr | Command::Lrw)
        )
    })
}

/// Alters the working counter of every datagram (a frame not processed as sent).
fn corrupt_working_counters(frame: &mut [u8], rng: &mut Rng) {
    let Ok(d) = Datagrams::parse(frame) else {
        return;
    };
    for s in d.spans() {
        let w = s.wkc_at();
        let mask = (rng.next() % 0xFFFF + 1) as u16;
        let v = u16::from_le_bytes([frame[w], frame[w + 1]]) ^ mask;
        frame[w..w + 2].copy_from_slice(&v.to_le_bytes());
    }
}

impl<X: Axis> Server<X> {
    pub fn new(sock: RawSocket, esc: SubDevice<X>, settings: ServerSettings) -> Server<X> {
        Server {
            sock,
            esc,
            faults: LinkFaultInjector::new(settings.faults),
            settings,
            delayed: [(0, 0, [0; MAX_FRAME_LEN]); MAX_DELAYED],
            n_delayed: 0,
            report: ServerReport::default(),
        }
    }

    fn raw_send(&mut self, frame: &[u8]) {
        match self.sock.send(frame) {
            Ok(_) => self.report.frames_sent += 1,
            Err(_) => self.report.send_errors += 1,
        }
    }

    fn send_due(&mut self, now: u64) {
        let mut i = 0;
        while i < self.n_delayed {
            if self.delayed[i].0 <= now {
                let (_, n, b) = self.delayed[i];
                self.raw_send(&b[..n]);
                self.n_delayed -= 1;
                self.delayed[i] = self.delayed[self.n_delayed];
            } else {
                i += 1;
            }
        }
    }

    /// Serves until `stop`, the idle timeout, or INIT requested after OP was reached (the
    /// MainDevice's end of the run: the answer to that request is sent first).
    pub fn run(&mut self, stop: &dyn Fn() -> bool) -> io::Result<&ServerReport> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let mut last_rx = monotonic_ns();
        let mut reached_op = false;
        let mut finished_at: Option<u64> = None;
        let mut grace_until: Option<u64> = None;
        loop {
            let now = monotonic_ns();
            self.send_due(now);
            self.esc.poll(now);
            if stop() {
                self.report.ended_by = "signal";
                break;
            }
            if grace_until.is_some_and(|t| now > t) {
                self.report.ended_by = "init after op";
                break;
            }
            if now.saturating_sub(last_rx) > self.settings.idle_exit_ns {
                self.report.ended_by = "idle";
                break;
            }
            // Wake for the drive's next period, a delayed frame or the watchdog: 100 us at most.
            let mut wake = now + 100_000;
            for i in 0..self.n_delayed {
                wake = wake.min(self.delayed[i].0);
            }
            if let Some(t) = self.esc.app.next_period_ns() {
                wake = wake.min(t);
            }
            let Some(n) = self
                .sock
                .recv(&mut buf, wake.saturating_sub(now).max(1_000))?
            else {
                continue;
            };
            let now = monotonic_ns();
            self.report.frames_received += 1;
            last_rx = now;
            if n > buf.len() {
                self.report.frames_oversize += 1;
                continue;
            }
            let frame = &mut buf[..n];
            let cyclic = self.esc.al_state() == AlState::Op && is_process_data(frame);
            if cyclic {
                self.report.process_data_frames += 1;
            }
            if !self.faults.rx(&mut self.esc, cyclic, now) {
                continue;
            }
            if self.esc.process(frame, now) != Verdict::Reply {
                continue;
            }
            let al = self.esc.al_state();
            reached_op |= al == AlState::Op;
            let finished = reached_op && al == AlState::Init;
            match self.faults.tx(&self.esc, frame, cyclic, now) {
                TxAction::Send => self.raw_send(&buf[..n]),
                TxAction::Discard => {}
                TxAction::Delay(at) if self.n_delayed < MAX_DELAYED => {
                    let slot = &mut self.delayed[self.n_delayed];
                    slot.0 = at;
                    slot.1 = n;
                    slot.2[..n].copy_from_slice(&buf[..n]);
                    self.n_delayed += 1;
                }
                TxAction::Delay(_) => {
                    // The queue is full: sent at once (counted as delayed by the injector,
                    // and here as an overflow).
                    self.report.delay_overflow += 1;
                    self.raw_send(&buf[..n]);
                }
            }
            if finished {
                // The MainDevice took the SubDevice back to INIT after OP: the run is over once
                // it stopped asking (it polls the AL status), at most 1 s later.
                let first = *finished_at.get_or_insert(now);
                grace_until = Some((now + FINISH_GRACE_NS).min(first + 10 * FINISH_GRACE_NS));
            }
        }
        for i in 0..self.n_delayed {
            let (_, n, b) = self.delayed[i];
            self.raw_send(&b[..n]);
        }
        self.n_delayed = 0;
        self.report.injected = self.faults.injected.clone();
        self.report.esc = self.esc.counters.clone();
        self.report.al_state = Some(self.esc.al_state());
        self.report.al_status_code = self.esc.al_status_code();
        Ok(&self.report)
    }
}
