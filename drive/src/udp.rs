//! The runtime side of the UDP cyclic drive protocol: a handshake opens a session (a random
//! nonce from each side), then per tick one setpoint frame out (the controlword and torque k)
//! and one state frame back (x_(k+1), the status word). Every received datagram is checked in
//! order (source address, [`Frame::decode`]: format and MAC, session, [`SeqWindow`]: replay,
//! tick jump, state bounds) and, failing one, counted in [`DriveHealth::dropped`] and never
//! used; only an authentic, new state frame of this session and of the tick being waited for
//! is ever returned as a state.
//!
//! The controlword travels in every cyclic frame, as in a CiA 402 process data object: a
//! quick stop or a re-enable during the run takes effect with the next setpoint frame.

use std::io::ErrorKind;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::Duration;

use crate::cia402::{cw, sw, PowerState};
use crate::frame::{Auth, Frame, Kind, FLAG_END, FRAME_LEN, MODE_CST, MODE_NONE};
use crate::link::{SeqClass, SeqWindow};
use crate::session;
use crate::{Drive, DriveError, DriveHealth};
use runtime::clock::monotonic_ns;

/// Ticks remembered for "was this tick skipped by the clock".
const TICK_WINDOW: u64 = 1024;

/// Where the drive is, how frames are authenticated, and the bounds of what is accepted.
#[derive(Debug, Clone)]
pub struct UdpSettings {
    /// The drive's address.
    pub address: SocketAddr,
    /// This side's address (port 0: any).
    pub local: SocketAddr,
    /// The handshake (session, enable, disable, fault reset) gives up after this long.
    pub handshake_timeout_ns: u64,
    /// The end of the run (`finish`) waits at most this long for the drive's answer; keep it
    /// well below the launcher's grace period.
    pub finish_timeout_ns: u64,
    /// A wait for a state of at least this long (less 10 %) that ends without one is a lost
    /// link ([`DriveError::LinkLost`]); shorter waits (realtime deadlines) are misses.
    pub lost_after_ns: u64,
    /// The link's MAC key, or the lab-only plaintext mode.
    pub auth: Auth,
    /// State frames whose tick is further than this from the awaited tick are dropped.
    pub max_tick_jump: u64,
    /// Physical bounds of |x_i|: a state beyond them (or non-finite) is rejected.
    pub state_bounds: [f64; 4],
}

impl UdpSettings {
    /// Defaults for what is not about where the drive is: 500 ms to finish, no state bound,
    /// a tick jump of at most 10 000.
    pub fn new(address: SocketAddr, local: SocketAddr, auth: Auth) -> UdpSettings {
        UdpSettings {
            address,
            local,
            handshake_timeout_ns: 10_000_000_000,
            finish_timeout_ns: 500_000_000,
            lost_after_ns: 2_000_000_000,
            auth,
            max_tick_jump: 10_000,
            state_bounds: [f64::INFINITY; 4],
        }
    }
}

/// The last authentic frame seen from the drive (for the lost-link message).
#[derive(Debug, Clone, Copy)]
struct LastSeen {
    kind: Kind,
    tick: u64,
    seq: u64,
    word: u16,
    at_ns: u64,
}

/// A drive on the wire.
pub struct UdpDrive {
    sock: UdpSocket,
    settings: UdpSettings,
    tx_seq: u64,
    rx: SeqWindow,
    health: DriveHealth,
    controlword: u16,
    /// A state reply to a handshake, usable as x of its tick (the first tick's state).
    cached: Option<(u64, [f64; 4])>,
    last_read: Option<u64>,
    skipped: [u64; (TICK_WINDOW / 64) as usize],
    rtt: Option<u64>,
    timeout_set: Option<Duration>,
    next_tick: u64,
    /// The open session's id (0: none yet).
    session: u64,
    last_seen: Option<LastSeen>,
}

impl UdpDrive {
    /// Binds the local socket; nothing is sent until [`Drive::enable`].
    pub fn open(settings: UdpSettings) -> Result<UdpDrive, DriveError> {
        let sock = UdpSocket::bind(settings.local)?;
        // Kernel receive timestamps: the round trip ends when the frame arrived, not when the
        // cycle got to read it. Without them the round trip is measured at the read.
        let on: libc::c_int = 1;
        // SAFETY: a valid fd and a c_int option value of the right size.
        unsafe {
            libc::setsockopt(
                sock.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_TIMESTAMPNS,
                (&on as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
        Ok(UdpDrive {
            sock,
            settings,
            tx_seq: 0,
            rx: SeqWindow::default(),
            health: DriveHealth {
                backend: "udp",
                ..DriveHealth::default()
            },
            controlword: cw::DISABLE_VOLTAGE,
            cached: None,
            last_read: None,
            skipped: [0; (TICK_WINDOW / 64) as usize],
            rtt: None,
            timeout_set: None,
            next_tick: 0,
            session: 0,
            last_seen: None,
        })
    }

    /// The open session's id (0 before the handshake).
    pub fn session(&self) -> u64 {
        self.session
    }

    /// Opens a session: hello frames with a fresh nonce (resent every 20 ms) until the drive
    /// welcomes this nonce, up to the handshake timeout.
    fn open_session(&mut self) -> Result<(), DriveError> {
        let nonce = session::nonce()?;
        let t_end = monotonic_ns() + self.settings.handshake_timeout_ns;
        loop {
            let mut f = Frame::setpoint(nonce, self.tx_seq, self.next_tick, 0, MODE_NONE, 0.0);
            f.kind = Kind::Hello;
            self.send_frame(f)?;
            let t_retry = (monotonic_ns() + 20_000_000).min(t_end);
            while let Some((f, _)) = self.recv_raw(t_retry)? {
                if f.kind == Kind::Welcome && f.payload[0].to_bits() == nonce {
                    let id = session::session_id(nonce, f.payload[1].to_bits());
                    if f.session == id {
                        self.session = id;
                        // The drive's sequence numbers of this session start here.
                        self.rx = SeqWindow::default();
                        self.rx.observe(f.seq);
                        return Ok(());
                    }
                }
                self.health.dropped.wrong_session += 1;
            }
            if monotonic_ns() >= t_end {
                return Err(DriveError::Power(format!(
                    "session: the drive at {} did not answer the handshake within {} ms \
                     (is it running, and does it use the same key file?)",
                    self.settings.address,
                    self.settings.handshake_timeout_ns / 1_000_000
                )));
            }
        }
    }

    fn describe_last(&self) -> Option<String> {
        self.last_seen.map(|l| {
            format!(
                "{:?} frame for tick {}, seq {}, status word 0x{:04x} ({:?}), {} ms ago",
                l.kind,
                l.tick,
                l.seq,
                l.word,
                PowerState::from_status_word(l.word),
                monotonic_ns().saturating_sub(l.at_ns) / 1_000_000
            )
        })
    }

    /// The local address actually bound.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    fn send(
        &mut self,
        tick: u64,
        controlword: u16,
        mode: u8,
        torque: f64,
        flags: u8,
    ) -> Result<(), DriveError> {
        let mut f = Frame::setpoint(self.session, self.tx_seq, tick, controlword, mode, torque);
        f.flags = flags;
        self.send_frame(f)
    }

    fn send_frame(&mut self, mut f: Frame) -> Result<(), DriveError> {
        f.t_send_ns = monotonic_ns();
        let mut buf = [0u8; FRAME_LEN];
        f.encode(&self.settings.auth, &mut buf);
        self.tx_seq += 1;
        self.health.frames_sent += 1;
        match self.sock.send_to(&buf, self.settings.address) {
            Ok(_) => Ok(()),
            // The drive is not (yet) listening: the frame is lost like on a cut wire.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(e.into()),
        }
    }

    /// Receives one authentic datagram from the drive until `deadline_ns`; `None` at the
    /// deadline. Foreign, malformed and unauthentic datagrams are counted here and never
    /// returned.
    fn recv_raw(&mut self, deadline_ns: u64) -> Result<Option<(Frame, Option<u64>)>, DriveError> {
        let mut buf = [0u8; FRAME_LEN + 1];
        loop {
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            let wait = Duration::from_nanos((deadline_ns - now).max(1_000));
            // Never wait past the deadline; re-arm only when the timeout is far off the wait.
            if self.timeout_set.is_none_or(|t| t > wait || t * 2 < wait) {
                self.sock.set_read_timeout(Some(wait))?;
                self.timeout_set = Some(wait);
            }
            let (n, from, t_arrival) = match recv_stamped(&self.sock, &mut buf) {
                Ok(r) => r,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) =>
                {
                    continue;
                }
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e.into()),
            };
            if from != self.settings.address {
                self.health.dropped.foreign_source += 1;
                continue;
            }
            match Frame::decode(&self.settings.auth, &buf[..n]) {
                Ok(f) => return Ok(Some((f, t_arrival))),
                Err(e) => {
                    self.health.frames_corrupted += 1;
                    if e.malformed() {
                        self.health.dropped.malformed += 1;
                    } else {
                        self.health.dropped.unauthenticated += 1;
                    }
                }
            }
        }
    }

    /// Receives one state frame of this session until `deadline_ns`; `None` at the deadline.
    /// Every other datagram is counted and never returned: foreign, malformed, unauthentic,
    /// of another session or kind, duplicated, reordered, replayed, or a tick jump.
    fn recv(&mut self, deadline_ns: u64) -> Result<Option<Frame>, DriveError> {
        while let Some((frame, t_arrival)) = self.recv_raw(deadline_ns)? {
            if frame.kind != Kind::State {
                if frame.kind == Kind::Welcome {
                    // A repeated welcome (the drive answers each hello retry).
                    self.health.dropped.wrong_session += 1;
                } else {
                    self.health.dropped.wrong_kind += 1;
                }
                continue;
            }
            if frame.session != self.session || self.session == 0 {
                self.health.dropped.wrong_session += 1;
                continue;
            }
            match self.rx.observe(frame.seq) {
                SeqClass::Duplicate => {
                    self.health.frames_duplicated += 1;
                    continue;
                }
                SeqClass::Reordered => {
                    self.health.frames_reordered += 1;
                    continue;
                }
                SeqClass::Stale => {
                    self.health.dropped.replayed += 1;
                    continue;
                }
                SeqClass::Jump => {
                    self.health.dropped.seq_jump += 1;
                    continue;
                }
                SeqClass::New => {}
            }
            if frame.tick.abs_diff(self.next_tick) > self.settings.max_tick_jump {
                self.health.dropped.tick_jump += 1;
                continue;
            }
            self.last_seen = Some(LastSeen {
                kind: frame.kind,
                tick: frame.tick,
                seq: frame.seq,
                word: frame.word,
                at_ns: monotonic_ns(),
            });
            self.health.status_word = frame.word;
            self.health.power_state = PowerState::from_status_word(frame.word);
            self.health.error_code = frame.error_code;
            if frame.word & sw::FAULT != 0 {
                self.health.fault_frames += 1;
                self.health.first_fault_tick.get_or_insert(frame.tick);
            }
            if frame.t_echo_ns != 0 {
                let t = t_arrival.unwrap_or_else(monotonic_ns);
                self.rtt = Some(t.saturating_sub(frame.t_echo_ns));
            }
            return Ok(Some(frame));
        }
        Ok(None)
    }

    /// Whether a state is finite and within the physical bounds.
    fn in_bounds(&self, x: &[f64; 4]) -> bool {
        x.iter()
            .zip(self.settings.state_bounds)
            .all(|(v, b)| v.is_finite() && v.abs() <= b)
    }

    fn power_state(&self) -> Option<PowerState> {
        self.health.power_state
    }

    /// Sends command frames with the controlword chosen by `next` for the reported state until
    /// `done` holds, resending every 20 ms, up to the handshake timeout.
    fn handshake(
        &mut self,
        what: &str,
        flags: u8,
        timeout_ns: u64,
        mut next: impl FnMut(Option<PowerState>) -> Result<u16, String>,
        done: impl Fn(Option<PowerState>) -> bool,
    ) -> Result<(), DriveError> {
        if self.session == 0 {
            self.open_session()?;
        }
        let t_end = monotonic_ns() + timeout_ns;
        let mut known: Option<PowerState> = None;
        loop {
            let cw = next(known).map_err(DriveError::Power)?;
            self.controlword = cw;
            self.send(self.next_tick, cw, MODE_NONE, 0.0, flags)?;
            let t_retry = (monotonic_ns() + 20_000_000).min(t_end);
            while let Some(f) = self.recv(t_retry)? {
                if f.mode == MODE_NONE {
                    known = self.power_state();
                    self.cached = Some((f.tick, f.payload));
                    break;
                }
                self.classify_stale(&f);
            }
            if done(known) {
                return Ok(());
            }
            if monotonic_ns() >= t_end {
                return Err(DriveError::Power(format!(
                    "{what}: the drive at {} did not answer (last state {}) within {} ms",
                    self.settings.address,
                    known.map_or("none reported".to_string(), |s| format!("{s:?}")),
                    timeout_ns / 1_000_000
                )));
            }
        }
    }

    /// A cyclic state frame that is not the one awaited.
    fn classify_stale(&mut self, f: &Frame) {
        if f.mode != MODE_CST {
            return;
        }
        let i = (f.tick % TICK_WINDOW) as usize;
        let skipped = self.skipped[i / 64] & (1 << (i % 64)) != 0;
        if skipped && self.next_tick.saturating_sub(f.tick) < TICK_WINDOW {
            self.health.frames_skipped += 1;
        } else {
            self.health.frames_late += 1;
        }
    }

    fn mark_skipped(&mut self, tick: u64, skipped: bool) {
        let i = (tick % TICK_WINDOW) as usize;
        if skipped {
            self.skipped[i / 64] |= 1 << (i % 64);
        } else {
            self.skipped[i / 64] &= !(1 << (i % 64));
        }
    }
}

impl Drive for UdpDrive {
    fn enable(&mut self) -> Result<(), DriveError> {
        if matches!(
            self.power_state(),
            Some(PowerState::OperationEnabled | PowerState::QuickStopActive)
        ) && self.tx_seq > 0
            && self.last_read.is_some()
        {
            // During the run: the next cyclic frame carries it (transition 16).
            self.controlword = cw::ENABLE_OPERATION;
            return Ok(());
        }
        self.handshake(
            "enable",
            0,
            self.settings.handshake_timeout_ns,
            crate::cia402::enable_step,
            |s| s == Some(PowerState::OperationEnabled),
        )
    }

    fn disable(&mut self) -> Result<(), DriveError> {
        self.handshake(
            "disable",
            0,
            self.settings.handshake_timeout_ns,
            |_| Ok(cw::DISABLE_VOLTAGE),
            crate::cia402::disabled,
        )
    }

    fn fault_reset(&mut self) -> Result<(), DriveError> {
        self.handshake(
            "fault reset",
            0,
            self.settings.handshake_timeout_ns,
            crate::cia402::fault_reset_steps(),
            |s| matches!(s, Some(PowerState::SwitchOnDisabled)),
        )
    }

    fn safe_stop(&mut self) -> Result<(), DriveError> {
        self.controlword = cw::QUICK_STOP;
        Ok(())
    }

    fn read_state(&mut self, k: u64, deadline_ns: u64) -> Result<Option<[f64; 4]>, DriveError> {
        self.last_read = Some(k);
        self.mark_skipped(k, false);
        if let Some((tick, x)) = self.cached.take() {
            if tick == k && self.in_bounds(&x) {
                self.health.frames_ok += 1;
                return Ok(Some(x));
            }
        }
        let t_start = monotonic_ns();
        while let Some(f) = self.recv(deadline_ns)? {
            if f.mode == MODE_CST && f.tick == k {
                if !self.in_bounds(&f.payload) {
                    self.health.states_out_of_bounds += 1;
                    break;
                }
                self.health.frames_ok += 1;
                return Ok(Some(f.payload));
            }
            self.classify_stale(&f);
        }
        self.health.states_missed += 1;
        let waited = deadline_ns.saturating_sub(t_start);
        // The caller's deadline is measured from just before this call: 10 % slack.
        let lost = self.settings.lost_after_ns;
        if waited >= lost - lost / 10 && monotonic_ns() >= deadline_ns {
            return Err(DriveError::LinkLost {
                address: self.settings.address,
                tick: k,
                waited_ms: waited / 1_000_000,
                last: self.describe_last(),
            });
        }
        Ok(None)
    }

    fn write_torque(&mut self, k: u64, torque: f64) -> Result<(), DriveError> {
        if self.last_read != Some(k) {
            // The clock skipped tick k: nobody waits for its state.
            self.mark_skipped(k, true);
        }
        // Never a non-finite value on the wire (the caller limits it already).
        let u = if torque.is_finite() { torque } else { 0.0 };
        self.next_tick = k + 1;
        self.send(k, self.controlword, MODE_CST, u, 0)
    }

    fn health(&self) -> DriveHealth {
        let mut h = self.health.clone();
        h.frames_lost = self.rx.gaps().saturating_sub(h.frames_corrupted);
        h
    }

    fn faulted(&self) -> bool {
        matches!(
            self.health.power_state,
            Some(PowerState::Fault | PowerState::FaultReactionActive)
        )
    }

    fn take_round_trip_ns(&mut self) -> Option<u64> {
        self.rtt.take()
    }

    /// Sends the end frame (disable voltage, `FLAG_END`) and drains what the drive still sends
    /// until it answers, so that the counters are complete; gives up after
    /// `finish_timeout_ns` (far below the launcher's grace period).
    fn finish(&mut self) -> Result<(), DriveError> {
        self.handshake(
            "finish",
            FLAG_END,
            self.settings.finish_timeout_ns,
            |_| Ok(cw::DISABLE_VOLTAGE),
            |s| s.is_some(),
        )
    }
}

/// `recvmsg` with the kernel's receive timestamp (SO_TIMESTAMPNS, CLOCK_REALTIME) converted to
/// CLOCK_MONOTONIC. No allocation.
fn recv_stamped(
    sock: &UdpSocket,
    buf: &mut [u8],
) -> std::io::Result<(usize, SocketAddr, Option<u64>)> {
    // SAFETY: plain C structs zero-initialized; recvmsg writes within the lengths given.
    unsafe {
        let mut addr: libc::sockaddr_storage = std::mem::zeroed();
        let mut iov = libc::iovec {
            iov_base: buf.as_mut_ptr().cast(),
            iov_len: buf.len(),
        };
        let mut control = [0u64; 8];
        let mut msg: libc::msghdr = std::mem::zeroed();
        msg.msg_name = (&mut addr as *mut libc::sockaddr_storage).cast();
        msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = control.as_mut_ptr().cast();
        msg.msg_controllen = std::mem::size_of_val(&control) as _;
        let n = libc::recvmsg(sock.as_raw_fd(), &mut msg, 0);
        if n < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let mut stamp = None;
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts: libc::timespec = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast());
                let real = ts.tv_sec as i128 * 1_000_000_000 + ts.tv_nsec as i128;
                let mut now_r: libc::timespec = std::mem::zeroed();
                libc::clock_gettime(libc::CLOCK_REALTIME, &mut now_r);
                let now_m = monotonic_ns() as i128;
                let now_r = now_r.tv_sec as i128 * 1_000_000_000 + now_r.tv_nsec as i128;
                let t = now_m - (now_r - real);
                stamp = (t > 0).then_some(t as u64);
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
        let from = match i32::from(addr.ss_family) {
            libc::AF_INET => {
                let a = *(&addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>();
                SocketAddr::V4(SocketAddrV4::new(
                    Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                    u16::from_be(a.sin_port),
                ))
            }
            libc::AF_INET6 => {
                let a = *(&addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>();
                SocketAddr::V6(SocketAddrV6::new(
                    Ipv6Addr::from(a.sin6_addr.s6_addr),
                    u16::from_be(a.sin6_port),
                    a.sin6_flowinfo,
                    a.sin6_scope_id,
                ))
            }
            _ => SocketAddr::from(([0, 0, 0, 0], 0)),
        };
        Ok((n as usize, from, stamp))
    }
}
