//! The references a user compares the closed loop against, with the real loop's topology and
//! payloads but no control work: plant → supervisor (state), supervisor → bank (command),
//! plant → bank (state), bank → plant (torque), one round per tick at the same rate, placement
//! and wait strategy.
//!
//! * `iox`: the transport floor, three processes over the same iceoryx2 ports (`runtime::ports`).
//! * `udp`: three processes over UDP on loopback, the payloads as their `repr(C)` bytes.
//! * `threads`: the three roles as threads of one process over crossbeam channels (no IPC).
//!
//! Each writes the plant's round trip (state published → torque received) and the clock's
//! wake-up lateness into a histogram; the plant side counts late ticks by kind like the real
//! one: a *missed* deadline (the answer did not arrive within `torque_deadline` of the period)
//! and a *skipped* grid point (the plant's own wake-up came after a later grid instant, so the
//! tick never ran), and keeps the instants of each so the parent can attribute them with the
//! host's counters (`runtime::host`).
//!
//! Two critical paths ([`Hops`]):
//! * three hops (today's chain): plant → supervisor (state) → bank (command) → plant (torque);
//! * two hops: plant → {supervisor, bank} → plant. The bank publishes every candidate torque
//!   for the state at once, the supervisor publishes its command for the same tick to the
//!   plant, and the plant applies `candidates[command.active]`: same contract, no extra tick of
//!   switch delay, one hop less on the critical path.
//!
//! Scheduling ([`Sched`]): SCHED_OTHER or SCHED_FIFO at a priority for all three roles, with
//! any [`Wait`]; with [`Wait::Window`] the supervisor and bank sleep on the plant's grid (the
//! plant writes its grid instant into `x[3]` of the state) until shortly before the next state
//! is due and poll only inside that window.

use std::net::UdpSocket;
use std::path::Path;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError};
use hdrhistogram::Histogram;
use protocol::samples::{Command, StateSample, TorqueSample, FLAG_LAST};
use runtime::clock::{monotonic_ns, CyclicClock};
use runtime::ports::{Ports, RunId};
use runtime::wait::Wait;
use serde::{Deserialize, Serialize};

/// Which reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    Iox,
    Udp,
    Threads,
}

impl Transport {
    pub fn as_str(self) -> &'static str {
        match self {
            Transport::Iox => "iox",
            Transport::Udp => "udp",
            Transport::Threads => "threads",
        }
    }
}

/// The scheduling policy of all three roles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sched {
    /// SCHED_OTHER, nice 0.
    Other,
    /// SCHED_FIFO at this priority.
    Fifo(i32),
}

impl Sched {
    /// `other` or `fifo:<priority>`.
    pub fn arg(self) -> String {
        match self {
            Sched::Other => "other".into(),
            Sched::Fifo(p) => format!("fifo:{p}"),
        }
    }

    pub fn parse_arg(s: &str) -> Result<Sched, String> {
        match s {
            "other" => Ok(Sched::Other),
            _ => s
                .strip_prefix("fifo:")
                .and_then(|p| p.parse().ok())
                .map(Sched::Fifo)
                .ok_or_else(|| format!("bad sched `{s}` (other or fifo:<priority>)")),
        }
    }

    /// `other` or `fifo`, for tables.
    pub fn name(self) -> &'static str {
        match self {
            Sched::Other => "other",
            Sched::Fifo(_) => "fifo",
        }
    }

    pub fn is_fifo(self) -> bool {
        matches!(self, Sched::Fifo(_))
    }
}

/// The critical path of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Hops {
    /// plant → supervisor → bank → plant.
    Three,
    /// plant → {supervisor, bank} → plant.
    Two,
}

impl Hops {
    pub fn count(self) -> u8 {
        match self {
            Hops::Three => 3,
            Hops::Two => 2,
        }
    }

    pub fn parse_arg(s: &str) -> Result<Hops, String> {
        match s {
            "3" => Ok(Hops::Three),
            "2" => Ok(Hops::Two),
            _ => Err(format!("bad hop count `{s}` (2 or 3)")),
        }
    }
}

/// One reference cell.
#[derive(Debug, Clone, Copy)]
pub struct Cell {
    pub rate_hz: f64,
    pub ticks: u64,
    pub wait: Wait,
    /// Cores of plant, supervisor... in the order plant, bank, supervisor (as `hil run`).
    pub cores: [usize; 3],
    /// Fraction of the period the plant waits for the torque.
    pub torque_deadline: f64,
    pub sched: Sched,
    pub hops: Hops,
    /// The plant's grid sits this far past multiples of the period, ns: the real run's
    /// `[runtime] grid_phase`, so both loops meet the kernel's tick alike.
    pub grid_phase_ns: u64,
}

/// The kind of a late tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LateKind {
    /// The answer (torque, and command on two hops) did not arrive by the deadline.
    Missed,
    /// Grid points the plant's clock skipped (its wake-up came after them).
    Skipped,
}

/// One late tick (or run of skipped grid points): the interval in which it should have run.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct LateEvent {
    pub kind: LateKind,
    /// Ticks: 1 for a miss, the grid points skipped for a skip.
    pub ticks: u64,
    /// When the tick was due (state published, or the first skipped grid instant), ns.
    pub due_ns: u64,
    /// When the plant gave up (miss) or woke (skip), ns.
    pub ran_ns: u64,
}

/// Late-tick events a plant keeps (preallocated; later ones are only counted).
pub const MAX_LATE_EVENTS: usize = 4096;

/// Late ticks attributed with the host's counters (`runtime::host::HostSeries::attribute`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, Default, PartialEq, Eq)]
pub struct Attribution {
    pub steal: u64,
    pub throttling: u64,
    pub preempted: u64,
    pub unexplained: u64,
}

/// What the plant side measured.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct RefResult {
    pub ticks: u64,
    /// Ticks whose answer missed the deadline.
    pub deadline_misses: u64,
    /// Grid points skipped by the plant's clock.
    #[serde(default)]
    pub skipped: u64,
    /// Ticks answered in time (the round-trip histogram's count).
    #[serde(default)]
    pub served: u64,
    pub round_trip_ns: Vec<(f64, u64)>,
    pub lateness_ns: Vec<(f64, u64)>,
    pub round_trip_max_ns: u64,
    pub lateness_max_ns: u64,
    #[serde(default)]
    pub late_events: Vec<LateEvent>,
    /// Late events past [`MAX_LATE_EVENTS`], not kept.
    #[serde(default)]
    pub late_events_dropped: u64,
    /// Filled by the parent (multi-process references) from the host's counters.
    #[serde(default)]
    pub attribution: Option<Attribution>,
    /// Steal over the cell, all CPUs, ns (parent).
    #[serde(default)]
    pub steal_ns: Option<u64>,
    /// Warnings of the roles' real-time setup (SCHED_FIFO refused...).
    #[serde(default)]
    pub rt_warnings: Vec<String>,
    /// The plant's first grid instant, CLOCK_MONOTONIC ns: its phase is the one the loop ran at.
    #[serde(default)]
    pub grid_start_ns: u64,
}

impl RefResult {
    /// The phase the plant's grid ran at, µs past multiples of the period (`None`: no grid).
    pub fn grid_phase_us(&self, rate_hz: f64) -> Option<f64> {
        let period = (1e9 / rate_hz).round() as u64;
        (self.grid_start_ns > 0 && period > 0).then(|| (self.grid_start_ns % period) as f64 / 1e3)
    }

    /// Late ticks of both kinds.
    pub fn late_ticks(&self) -> u64 {
        self.deadline_misses + self.skipped
    }
}

pub const QUANTILES: [f64; 7] = [0.5, 0.9, 0.99, 0.999, 0.9999, 0.99999, 1.0];

fn hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("bounds")
}

fn summarize(
    ticks: u64,
    misses: u64,
    skipped: u64,
    rt: &Histogram<u64>,
    late: &Histogram<u64>,
) -> RefResult {
    let q = |h: &Histogram<u64>| {
        QUANTILES
            .iter()
            .map(|&q| (q, h.value_at_quantile(q)))
            .collect()
    };
    RefResult {
        ticks,
        deadline_misses: misses,
        skipped,
        served: rt.len(),
        round_trip_ns: q(rt),
        lateness_ns: q(late),
        round_trip_max_ns: rt.max(),
        lateness_max_ns: late.max(),
        ..Default::default()
    }
}

fn pin(core: usize) {
    if let Some(id) =
        core_affinity::get_core_ids().and_then(|ids| ids.into_iter().find(|c| c.id == core))
    {
        core_affinity::set_for_current(id);
    }
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0u64, 0u64, 0u64) };
}

/// Pins the calling thread and applies the cell's scheduling; returns the warnings.
fn setup_role(core: usize, sched: Sched) -> Vec<String> {
    pin(core);
    match sched {
        Sched::Other => Vec::new(),
        Sched::Fifo(p) => match runtime::rt::apply(&runtime::rt::RtSettings {
            fifo_priority: Some(p),
            ..Default::default()
        }) {
            Ok(w) => w.iter().map(ToString::to_string).collect(),
            Err(e) => vec![e.to_string()],
        },
    }
}

/// The wait of the start-up handshake: a window has no grid yet, so it blocks on events
/// instead of polling (a SCHED_FIFO poll of 100 ms would be throttled).
fn handshake_wait(wait: &Wait) -> Wait {
    match wait {
        Wait::Window { .. } => Wait::Event,
        w => *w,
    }
}

/// The grid instant the plant wrote into a state (`x[3]`; 0 in the handshake).
fn grid_of(s: &StateSample) -> u64 {
    s.x[3] as u64
}

/// The next state for a supervisor or bank. With a window and a known grid: sleep until the
/// window of the next grid instant opens, poll until the sample or one period later (then the
/// next window, already open); otherwise wait by `wait` (the handshake by `handshake_wait`).
fn next_state(
    link: &mut dyn Link,
    wait: &Wait,
    period_ns: u64,
    last_grid: u64,
) -> Option<StateSample> {
    let give_up = monotonic_ns() + 10_000_000_000;
    if matches!(wait, Wait::Window { .. }) && last_grid > 0 {
        let mut expected = last_grid + period_ns;
        loop {
            wait.open_window(expected);
            if let Some(s) = link.recv_state(wait, expected + period_ns) {
                return Some(s);
            }
            if monotonic_ns() >= give_up {
                return None;
            }
            expected += period_ns;
        }
    }
    let w = if last_grid == 0 {
        handshake_wait(wait)
    } else {
        *wait
    };
    link.recv_state(&w, give_up)
}

/// A role's view of the three topics, whatever the transport.
trait Link {
    fn send_state(&mut self, s: &StateSample);
    fn send_command(&mut self, c: &Command);
    fn send_torque(&mut self, t: &TorqueSample);
    fn recv_state(&mut self, wait: &Wait, deadline: u64) -> Option<StateSample>;
    fn recv_command(&mut self, wait: &Wait, deadline: u64) -> Option<Command>;
    fn recv_torque(&mut self, wait: &Wait, deadline: u64) -> Option<TorqueSample>;
}

fn plant_loop(link: &mut dyn Link, cell: &Cell) -> RefResult {
    let mut clock = CyclicClock::new(cell.rate_hz, 0).expect("rate validated");
    let period = clock.period_ns();
    let (mut rt, mut late) = (hist(), hist());
    let mut misses = 0;
    let mut skipped = 0;
    let mut events: Vec<LateEvent> = Vec::with_capacity(MAX_LATE_EVENTS);
    let mut dropped = 0u64;
    let mut note = |events: &mut Vec<LateEvent>, e: LateEvent| {
        if events.len() < MAX_LATE_EVENTS {
            events.push(e);
        } else {
            dropped += 1;
        }
    };
    let hs_wait = handshake_wait(&cell.wait);
    // Handshake tick, as the real plant: round 0 without a deadline (re-sent until answered,
    // so a peer that binds late does not lose it).
    let t_give_up = monotonic_ns() + 10_000_000_000;
    'handshake: while monotonic_ns() < t_give_up {
        link.send_state(&StateSample {
            seq: 0,
            t_pub_ns: monotonic_ns(),
            ..Default::default()
        });
        let retry = monotonic_ns() + 100_000_000;
        while let Some(t) = link.recv_torque(&hs_wait, retry) {
            if t.seq == 0 {
                break 'handshake;
            }
        }
    }
    // Aligned as the real plant's grid (same phase), so the kernel's tick and the sampler
    // fall alike for both loops.
    clock.start_at(runtime::clock::grid_start_at_phase(
        monotonic_ns() + period,
        period,
        cell.grid_phase_ns % period,
    ));
    let mut applied = 0.0f64;
    // Grid index i serves seq k = i + 1; the run is the grid points 0..ticks-1 (seq
    // 1..ticks), skipped ones included, so served + missed + skipped = ticks - 1.
    let last = cell.ticks.saturating_sub(1);
    loop {
        let tick = clock.wait();
        let k = tick.index + 1;
        // Skipped grid points of the run (those past its end do not count).
        let first_skipped = tick.index - tick.missed;
        let in_run = tick.missed.min(last.saturating_sub(first_skipped));
        if in_run > 0 {
            skipped += in_run;
            note(
                &mut events,
                LateEvent {
                    kind: LateKind::Skipped,
                    ticks: in_run,
                    due_ns: tick.deadline_ns - tick.missed * period,
                    ran_ns: tick.woke_ns,
                },
            );
        }
        if k > last {
            break;
        }
        late.saturating_record(tick.lateness_ns.max(1));
        let t_pub = monotonic_ns();
        link.send_state(&StateSample {
            seq: k,
            t_pub_ns: t_pub,
            x: protocol::samples::padded(&[0.1, 0.2, 0.3, tick.deadline_ns as f64]).0,
            dim: 4,
            ..Default::default()
        });
        let deadline = t_pub + (cell.torque_deadline * period as f64) as u64;
        let mut torque = None;
        while let Some(t) = link.recv_torque(&cell.wait, deadline) {
            if t.seq == k {
                torque = Some(t);
                break;
            }
        }
        let got = match (cell.hops, torque) {
            (Hops::Three, Some(_)) => true,
            (Hops::Two, Some(t)) => {
                let mut command = None;
                while let Some(c) = link.recv_command(&cell.wait, deadline) {
                    if c.seq == k {
                        command = Some(c);
                        break;
                    }
                }
                if let Some(c) = command {
                    applied += t.candidates[(c.active as usize).min(t.candidates.len() - 1)];
                }
                command.is_some()
            }
            (_, None) => false,
        };
        let now = monotonic_ns();
        if got {
            rt.saturating_record((now - t_pub).max(1));
        } else {
            misses += 1;
            note(
                &mut events,
                LateEvent {
                    kind: LateKind::Missed,
                    ticks: 1,
                    due_ns: t_pub,
                    ran_ns: now,
                },
            );
        }
    }
    std::hint::black_box(applied);
    link.send_state(&StateSample {
        seq: cell.ticks,
        flags: FLAG_LAST,
        ..Default::default()
    });
    let mut r = summarize(last, misses, skipped, &rt, &late);
    r.late_events = events;
    r.late_events_dropped = dropped;
    r.grid_start_ns = clock.t0_ns();
    r
}

fn supervisor_loop(link: &mut dyn Link, cell: &Cell) {
    let period = (1e9 / cell.rate_hz).round() as u64;
    let mut grid = 0;
    loop {
        let Some(s) = next_state(link, &cell.wait, period, grid) else {
            return;
        };
        if s.flags & FLAG_LAST != 0 {
            return;
        }
        grid = grid_of(&s);
        // Two hops: the command goes to the plant (the link knows where), for the same tick.
        link.send_command(&Command {
            seq: s.seq,
            t_state_ns: s.t_pub_ns,
            t_pub_ns: monotonic_ns(),
            active: 4,
            ..Default::default()
        });
    }
}

fn bank_loop(link: &mut dyn Link, cell: &Cell) {
    let period = (1e9 / cell.rate_hz).round() as u64;
    let wait = &cell.wait;
    let mut grid = 0;
    loop {
        let Some(mut s) = next_state(link, wait, period, grid) else {
            return;
        };
        // Fallen behind (a starved role): serve the newest state, as the real bank does.
        while s.flags & FLAG_LAST == 0 {
            match link.recv_state(&Wait::Spin, 0) {
                Some(newer) => s = newer,
                None => break,
            }
        }
        if s.flags & FLAG_LAST != 0 {
            return;
        }
        grid = grid_of(&s);
        let mut candidates = [0.0; protocol::samples::MAX_CANDIDATES];
        for (i, c) in candidates.iter_mut().enumerate().take(5) {
            *c = i as f64 * 0.1 + s.x[0];
        }
        let mut active = 4;
        if cell.hops == Hops::Three {
            // A command later than this is no answer to this state (the supervisor may be gone).
            let w = handshake_wait(wait);
            let w = if s.seq == 0 { &w } else { wait };
            let deadline = monotonic_ns() + 100_000_000;
            while let Some(c) = link.recv_command(w, deadline) {
                if c.seq == s.seq {
                    active = c.active;
                    break;
                }
            }
        }
        link.send_torque(&TorqueSample {
            seq: s.seq,
            t_state_ns: s.t_pub_ns,
            t_pub_ns: monotonic_ns(),
            torque: candidates[active as usize],
            active,
            n_candidates: 5,
            candidates,
            ..Default::default()
        });
    }
}

// ---- iceoryx2 -------------------------------------------------------------------------

struct IoxLink {
    _ports: Ports,
    state_pub: Option<runtime::ports::Publisher<StateSample>>,
    state_sub: Option<runtime::ports::Subscriber<StateSample>>,
    cmd_pub: Option<runtime::ports::Publisher<Command>>,
    cmd_sub: Option<runtime::ports::Subscriber<Command>>,
    torque_pub: Option<runtime::ports::Publisher<TorqueSample>>,
    torque_sub: Option<runtime::ports::Subscriber<TorqueSample>>,
}

impl Link for IoxLink {
    fn send_state(&mut self, s: &StateSample) {
        let _ = self.state_pub.as_mut().expect("plant").send(s);
    }
    fn send_command(&mut self, c: &Command) {
        let _ = self.cmd_pub.as_mut().expect("supervisor").send(c);
    }
    fn send_torque(&mut self, t: &TorqueSample) {
        let _ = self.torque_pub.as_mut().expect("bank").send(t);
    }
    fn recv_state(&mut self, wait: &Wait, deadline: u64) -> Option<StateSample> {
        self.state_sub
            .as_mut()
            .expect("sub")
            .wait(wait, Some(deadline))
            .ok()
            .flatten()
    }
    fn recv_command(&mut self, wait: &Wait, deadline: u64) -> Option<Command> {
        self.cmd_sub
            .as_mut()
            .expect("bank")
            .wait(wait, Some(deadline))
            .ok()
            .flatten()
    }
    fn recv_torque(&mut self, wait: &Wait, deadline: u64) -> Option<TorqueSample> {
        self.torque_sub
            .as_mut()
            .expect("plant")
            .wait(wait, Some(deadline))
            .ok()
            .flatten()
    }
}

fn iox_link(run: &RunId, role: &str, hops: Hops) -> Result<IoxLink, String> {
    let ports = Ports::open(run, role).map_err(|e| e.to_string())?;
    let e = |e: runtime::ports::PortError| e.to_string();
    let mut l = IoxLink {
        _ports: ports,
        state_pub: None,
        state_sub: None,
        cmd_pub: None,
        cmd_sub: None,
        torque_pub: None,
        torque_sub: None,
    };
    let p = &l._ports;
    let two = hops == Hops::Two;
    match role {
        "plant" => {
            l.state_pub = Some(p.publisher().map_err(e)?);
            l.torque_sub = Some(p.subscriber().map_err(e)?);
            if two {
                l.cmd_sub = Some(p.subscriber().map_err(e)?);
            }
        }
        "supervisor" => {
            l.state_sub = Some(p.subscriber().map_err(e)?);
            l.cmd_pub = Some(p.publisher().map_err(e)?);
        }
        _ => {
            l.state_sub = Some(p.subscriber().map_err(e)?);
            if !two {
                l.cmd_sub = Some(p.subscriber().map_err(e)?);
            }
            l.torque_pub = Some(p.publisher().map_err(e)?);
        }
    }
    // Wait for the peers (the real processes do the same before their first tick).
    let t0 = monotonic_ns();
    loop {
        let has_pub = |s: &Option<runtime::ports::Subscriber<Command>>| {
            s.as_ref().is_none_or(|s| s.publisher_count() >= 1)
        };
        let ready = match role {
            "plant" => {
                l.state_pub.as_ref().unwrap().subscriber_count() >= 2
                    && l.torque_sub.as_ref().unwrap().publisher_count() >= 1
                    && has_pub(&l.cmd_sub)
            }
            "supervisor" => {
                l.state_sub.as_ref().unwrap().publisher_count() >= 1
                    && l.cmd_pub.as_ref().unwrap().subscriber_count() >= 1
            }
            _ => {
                l.state_sub.as_ref().unwrap().publisher_count() >= 1
                    && has_pub(&l.cmd_sub)
                    && l.torque_pub.as_ref().unwrap().subscriber_count() >= 1
            }
        };
        if ready {
            return Ok(l);
        }
        if monotonic_ns() - t0 > 10_000_000_000 {
            return Err(format!("{role}: peers did not connect"));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

// ---- UDP ------------------------------------------------------------------------------

fn as_bytes<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: the samples are plain `repr(C)` data without padding holes read as values.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, std::mem::size_of::<T>()) }
}

fn from_bytes<T: Copy + Default>(b: &[u8]) -> Option<T> {
    if b.len() != std::mem::size_of::<T>() {
        return None;
    }
    let mut v = T::default();
    // SAFETY: sizes checked; every bit pattern of these f64/u64/u32 structs is valid.
    unsafe { std::ptr::copy_nonoverlapping(b.as_ptr(), &mut v as *mut T as *mut u8, b.len()) };
    Some(v)
}

struct UdpLink {
    sock: UdpSocket,
    /// Plant, supervisor, bank addresses.
    peers: [std::net::SocketAddr; 3],
    /// Where commands go: 2 (bank) on three hops, 0 (plant) on two.
    cmd_to: usize,
    buf: [u8; 512],
    /// A sample of another kind read while waiting for one kind (the bank gets both).
    stash_state: Option<StateSample>,
    stash_cmd: Option<Command>,
}

impl UdpLink {
    fn recv_any(&mut self, wait: &Wait, deadline: u64) -> Option<usize> {
        let spin_until = match wait {
            Wait::Hybrid { spin_ns } => monotonic_ns() + spin_ns,
            _ => 0,
        };
        let mut nonblocking = None;
        loop {
            let now = monotonic_ns();
            let blocking = matches!(wait, Wait::Event)
                || (matches!(wait, Wait::Hybrid { .. }) && now >= spin_until);
            if blocking {
                if now >= deadline {
                    return None;
                }
                if nonblocking != Some(false) {
                    let _ = self.sock.set_nonblocking(false);
                    nonblocking = Some(false);
                }
                let _ = self
                    .sock
                    .set_read_timeout(Some(Duration::from_nanos((deadline - now).max(1000))));
            } else if nonblocking != Some(true) {
                let _ = self.sock.set_nonblocking(true);
                nonblocking = Some(true);
            }
            match self.sock.recv(&mut self.buf) {
                Ok(n) => return Some(n),
                Err(_) if monotonic_ns() >= deadline => return None,
                Err(_) => {
                    if matches!(wait, Wait::Yield | Wait::Window { .. }) {
                        unsafe { libc::sched_yield() };
                    }
                }
            }
        }
    }

    fn recv_kind<T: Copy + Default>(&mut self, wait: &Wait, deadline: u64) -> Option<T> {
        loop {
            let n = self.recv_any(wait, deadline)?;
            let size = std::mem::size_of::<T>();
            if n == size {
                return from_bytes(&self.buf[..n]);
            }
            if n == std::mem::size_of::<StateSample>() {
                self.stash_state = from_bytes(&self.buf[..n]);
                // The run is over: stop waiting for the other kind.
                if self
                    .stash_state
                    .is_some_and(|s: StateSample| s.flags & FLAG_LAST != 0)
                {
                    return None;
                }
            } else if n == std::mem::size_of::<Command>() {
                self.stash_cmd = from_bytes(&self.buf[..n]);
            }
        }
    }
}

impl Link for UdpLink {
    fn send_state(&mut self, s: &StateSample) {
        let _ = self.sock.send_to(as_bytes(s), self.peers[1]);
        let _ = self.sock.send_to(as_bytes(s), self.peers[2]);
    }
    fn send_command(&mut self, c: &Command) {
        let _ = self.sock.send_to(as_bytes(c), self.peers[self.cmd_to]);
    }
    fn send_torque(&mut self, t: &TorqueSample) {
        let _ = self.sock.send_to(as_bytes(t), self.peers[0]);
    }
    fn recv_state(&mut self, wait: &Wait, deadline: u64) -> Option<StateSample> {
        self.stash_state
            .take()
            .or_else(|| self.recv_kind(wait, deadline))
    }
    fn recv_command(&mut self, wait: &Wait, deadline: u64) -> Option<Command> {
        self.stash_cmd
            .take()
            .or_else(|| self.recv_kind(wait, deadline))
    }
    fn recv_torque(&mut self, wait: &Wait, deadline: u64) -> Option<TorqueSample> {
        self.recv_kind(wait, deadline)
    }
}

// ---- threads --------------------------------------------------------------------------

struct ChanLink {
    tx_state: Vec<Sender<StateSample>>,
    tx_cmd: Option<Sender<Command>>,
    tx_torque: Option<Sender<TorqueSample>>,
    rx_state: Option<Receiver<StateSample>>,
    rx_cmd: Option<Receiver<Command>>,
    rx_torque: Option<Receiver<TorqueSample>>,
}

fn chan_wait<T>(rx: &Receiver<T>, wait: &Wait, deadline: u64) -> Option<T> {
    let spin_until = match wait {
        Wait::Hybrid { spin_ns } => monotonic_ns() + spin_ns,
        _ => u64::MAX,
    };
    loop {
        match rx.try_recv() {
            Ok(v) => return Some(v),
            Err(TryRecvError::Disconnected) => return None,
            Err(TryRecvError::Empty) => {}
        }
        let now = monotonic_ns();
        if now >= deadline {
            return None;
        }
        match wait {
            Wait::Spin => std::hint::spin_loop(),
            Wait::Yield | Wait::Window { .. } => unsafe {
                libc::sched_yield();
            },
            Wait::Event => return rx.recv_timeout(Duration::from_nanos(deadline - now)).ok(),
            Wait::Hybrid { .. } if now >= spin_until => {
                return rx.recv_timeout(Duration::from_nanos(deadline - now)).ok()
            }
            Wait::Hybrid { .. } => std::hint::spin_loop(),
        }
    }
}

impl Link for ChanLink {
    fn send_state(&mut self, s: &StateSample) {
        for tx in &self.tx_state {
            let _ = tx.try_send(*s);
        }
    }
    fn send_command(&mut self, c: &Command) {
        let _ = self.tx_cmd.as_ref().expect("sup").try_send(*c);
    }
    fn send_torque(&mut self, t: &TorqueSample) {
        let _ = self.tx_torque.as_ref().expect("bank").try_send(*t);
    }
    fn recv_state(&mut self, wait: &Wait, deadline: u64) -> Option<StateSample> {
        chan_wait(self.rx_state.as_ref()?, wait, deadline)
    }
    fn recv_command(&mut self, wait: &Wait, deadline: u64) -> Option<Command> {
        chan_wait(self.rx_cmd.as_ref()?, wait, deadline)
    }
    fn recv_torque(&mut self, wait: &Wait, deadline: u64) -> Option<TorqueSample> {
        chan_wait(self.rx_torque.as_ref()?, wait, deadline)
    }
}

/// Runs the threads reference in this process.
pub fn run_threads(cell: &Cell) -> RefResult {
    let (ts_s, rs_s) = bounded(64);
    let (ts_b, rs_b) = bounded(64);
    let (tc, rc) = bounded(64);
    let (tt, rt) = bounded(64);
    let two = cell.hops == Hops::Two;
    let c = *cell;
    let (rc_bank, rc_plant) = if two {
        (None, Some(rc))
    } else {
        (Some(rc), None)
    };
    let sup = std::thread::spawn(move || {
        setup_role(c.cores[2], c.sched);
        let mut l = ChanLink {
            tx_state: vec![],
            tx_cmd: Some(tc),
            tx_torque: None,
            rx_state: Some(rs_s),
            rx_cmd: None,
            rx_torque: None,
        };
        supervisor_loop(&mut l, &c);
    });
    let bank = std::thread::spawn(move || {
        setup_role(c.cores[1], c.sched);
        let mut l = ChanLink {
            tx_state: vec![],
            tx_cmd: None,
            tx_torque: Some(tt),
            rx_state: Some(rs_b),
            rx_cmd: rc_bank,
            rx_torque: None,
        };
        bank_loop(&mut l, &c);
    });
    let plant = std::thread::spawn(move || {
        let warnings = setup_role(c.cores[0], c.sched);
        let mut l = ChanLink {
            tx_state: vec![ts_s, ts_b],
            tx_cmd: None,
            tx_torque: None,
            rx_state: None,
            rx_cmd: rc_plant,
            rx_torque: Some(rt),
        };
        let mut r = plant_loop(&mut l, &c);
        r.rt_warnings = warnings;
        r
    });
    let r = plant.join().expect("plant thread");
    let _ = sup.join();
    let _ = bank.join();
    r
}

/// Arguments of a reference role process (`bench ref-role ...`).
pub struct RoleArgs {
    pub transport: Transport,
    pub role: String,
    pub run_id: String,
    pub ports: [u16; 3],
    pub cell: Cell,
    pub out: std::path::PathBuf,
}

/// The body of a reference role process.
pub fn role_main(a: &RoleArgs) -> Result<(), String> {
    // Die with the bench (Ctrl-C, kill -9): a polling role must never outlive its cell.
    // SAFETY: plain prctl.
    unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGKILL as libc::c_ulong,
            0,
            0,
            0,
        );
    }
    let core = match a.role.as_str() {
        "plant" => a.cell.cores[0],
        "bank" => a.cell.cores[1],
        _ => a.cell.cores[2],
    };
    let warnings = setup_role(core, a.cell.sched);
    let mut link: Box<dyn Link> = match a.transport {
        Transport::Iox => Box::new(iox_link(
            &a.run_id.parse::<RunId>().map_err(|e| e.to_string())?,
            &a.role,
            a.cell.hops,
        )?),
        Transport::Udp => {
            let idx = match a.role.as_str() {
                "plant" => 0,
                "supervisor" => 1,
                _ => 2,
            };
            let addr = |p: u16| std::net::SocketAddr::from(([127, 0, 0, 1], p));
            let sock = UdpSocket::bind(addr(a.ports[idx]))
                .map_err(|e| format!("udp bind {}: {e}", a.ports[idx]))?;
            Box::new(UdpLink {
                sock,
                peers: [addr(a.ports[0]), addr(a.ports[1]), addr(a.ports[2])],
                cmd_to: if a.cell.hops == Hops::Two { 0 } else { 2 },
                buf: [0; 512],
                stash_state: None,
                stash_cmd: None,
            })
        }
        Transport::Threads => return Err("threads run in one process".into()),
    };
    match a.role.as_str() {
        "plant" => {
            let mut r = plant_loop(link.as_mut(), &a.cell);
            r.rt_warnings = warnings;
            std::fs::write(
                &a.out,
                serde_json::to_string(&r).map_err(|e| e.to_string())?,
            )
            .map_err(|e| e.to_string())?;
        }
        "supervisor" => supervisor_loop(link.as_mut(), &a.cell),
        _ => bank_loop(link.as_mut(), &a.cell),
    }
    Ok(())
}

/// Runs a multi-process reference by re-executing this binary in the three roles.
pub fn run_processes(
    transport: Transport,
    cell: &Cell,
    scratch: &Path,
    tag: &str,
) -> Result<RefResult, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let run_id = format!("bref-{}-{}", std::process::id(), tag);
    // Fresh ports per cell: a straggler of the previous cell can never answer this one.
    let cell_no: u16 = tag
        .trim_start_matches(|c: char| !c.is_ascii_digit())
        .parse()
        .unwrap_or(0);
    let base = 20000 + (std::process::id() % 10000) as u16 + 3 * (cell_no % 3000);
    let ports = [base, base + 1, base + 2];
    let out = scratch.join(format!("{run_id}.json"));
    let mut children = Vec::new();
    for role in ["bank", "supervisor", "plant"] {
        let mut c = std::process::Command::new(&exe);
        c.env(crate::load::PARENT_ENV, std::process::id().to_string())
            .arg("ref-role")
            .arg(transport.as_str())
            .arg(role)
            .arg(&run_id)
            .arg(format!("{},{},{}", ports[0], ports[1], ports[2]))
            .arg(cell.rate_hz.to_string())
            .arg(cell.ticks.to_string())
            .arg(cell.wait.to_string())
            .arg(format!(
                "{},{},{}",
                cell.cores[0], cell.cores[1], cell.cores[2]
            ))
            .arg(cell.torque_deadline.to_string())
            .arg(cell.sched.arg())
            .arg(cell.hops.count().to_string())
            .arg(cell.grid_phase_ns.to_string())
            .arg(&out);
        children.push(c.spawn().map_err(|e| e.to_string())?);
    }
    // The host's counters while the cell runs (this thread sleeps; the sampler is SCHED_OTHER).
    let tasks = ["bank", "supervisor", "plant"]
        .iter()
        .zip(&children)
        .map(|(r, c)| runtime::host::TaskId::process(r, c.id() as i32))
        .collect();
    // Off the loop's cores, as `hil run` has its sampler: the same treatment for both loops.
    let period_ns = (1e9 / cell.rate_hz).round() as u64;
    let sampler = runtime::host::HostSampler::start(runtime::host::SamplerConfig {
        tasks,
        cpus: Some(runtime::rt::helper_cpus(
            &runtime::rt::current_affinity(),
            &cell.cores,
        )),
        phase: Some(
            runtime::clock::QuietPhase::new(
                period_ns,
                cell.wait.clamped_to_period(period_ns).lead_ns(),
                runtime::host::DEFAULT_INTERVAL_NS,
            )
            .at_grid_phase(cell.grid_phase_ns),
        ),
        ..Default::default()
    })
    .ok();
    // A reference must end: three spinning processes on one core can starve a role past the
    // plant's last sample, so every role is killed 20 s after the cell's nominal end.
    let give_up = std::time::Instant::now()
        + Duration::from_secs_f64(cell.ticks as f64 / cell.rate_hz + 20.0);
    let mut ok = true;
    for mut c in children {
        let status = loop {
            match c.try_wait() {
                Ok(Some(s)) => break Some(s),
                Ok(None) if std::time::Instant::now() < give_up => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                _ => {
                    let _ = c.kill();
                    let _ = c.wait();
                    break None;
                }
            }
        };
        ok &= status.is_some_and(|s| s.success());
    }
    if transport == Transport::Iox {
        if let Ok(id) = run_id.parse::<RunId>() {
            let _ = Ports::cleanup_run(&id);
        }
    }
    // The plant's figures count; a peer killed after the plant finished does not spoil them.
    let text = std::fs::read_to_string(&out).map_err(|e| {
        format!(
            "{} reference failed (ok = {ok}): {}: {e}",
            transport.as_str(),
            out.display()
        )
    })?;
    let _ = std::fs::remove_file(&out);
    let mut r: RefResult = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    if let Some(series) = sampler.map(|s| s.stop()) {
        attribute(&mut r, &series, cell.sched.is_fifo());
    }
    Ok(r)
}

/// Attributes every late event of `r` with the host's counters: for each event the most
/// specific cause over the three roles (throttling, then steal, then preempted), else
/// unexplained. Skipped ticks count with their number of grid points.
pub fn attribute(r: &mut RefResult, series: &runtime::host::HostSeries, fifo: bool) {
    use runtime::host::LateCause;
    let throttle = runtime::host::RtThrottle::read();
    let mut a = Attribution::default();
    let rank = |c: &LateCause| match c {
        LateCause::Throttling { .. } => 3,
        LateCause::Steal { .. } => 2,
        LateCause::Preempted { .. } => 1,
        LateCause::Unexplained => 0,
    };
    for e in &r.late_events {
        let cause = (0..series.tasks().len())
            .map(|t| series.attribute(e.due_ns, e.ran_ns, Some(t), fifo, &throttle))
            .max_by_key(rank)
            .unwrap_or(LateCause::Unexplained);
        let slot = match cause {
            LateCause::Throttling { .. } => &mut a.throttling,
            LateCause::Steal { .. } => &mut a.steal,
            LateCause::Preempted { .. } => &mut a.preempted,
            LateCause::Unexplained => &mut a.unexplained,
        };
        *slot += e.ticks;
    }
    // Events past the preallocated list are not attributed: count them unexplained.
    a.unexplained += r.late_events_dropped;
    r.attribution = Some(a);
    r.steal_ns = Some(series.summary().steal.total_ns);
}

/// `bench ref-role TRANSPORT ROLE RUN_ID PORTS RATE TICKS WAIT CORES DEADLINE SCHED HOPS PHASE OUT`:
/// the command line of a reference role, as `bench loop` starts it (all positional).
#[derive(clap::Args, Debug, Clone)]
pub struct RoleCli {
    /// iox or udp.
    #[arg(value_parser = ["iox", "udp"])]
    transport: String,
    role: String,
    run_id: String,
    /// The three UDP ports, comma separated.
    #[arg(value_parser = triple)]
    ports: [usize; 3],
    rate_hz: f64,
    ticks: u64,
    wait: Wait,
    /// Cores of plant, bank, supervisor, comma separated.
    #[arg(value_parser = triple)]
    cores: [usize; 3],
    torque_deadline: f64,
    /// other or fifo:<priority>.
    #[arg(value_parser = Sched::parse_arg)]
    sched: Sched,
    /// 2 or 3.
    #[arg(value_parser = Hops::parse_arg)]
    hops: Hops,
    /// The grid's phase past multiples of the period, ns.
    grid_phase_ns: u64,
    out: std::path::PathBuf,
}

fn triple(s: &str) -> Result<[usize; 3], String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|p| p.parse().map_err(|_| format!("bad list {s}")))
        .collect::<Result<_, _>>()?;
    v.try_into().map_err(|_| format!("need three values: {s}"))
}

impl TryFrom<RoleCli> for RoleArgs {
    type Error = String;

    fn try_from(a: RoleCli) -> Result<RoleArgs, String> {
        let port = |p: usize| u16::try_from(p).map_err(|_| format!("port {p} out of range"));
        Ok(RoleArgs {
            transport: match a.transport.as_str() {
                "iox" => Transport::Iox,
                _ => Transport::Udp,
            },
            role: a.role,
            run_id: a.run_id,
            ports: [port(a.ports[0])?, port(a.ports[1])?, port(a.ports[2])?],
            cell: Cell {
                rate_hz: a.rate_hz,
                ticks: a.ticks,
                wait: a.wait,
                cores: a.cores,
                torque_deadline: a.torque_deadline,
                sched: a.sched,
                hops: a.hops,
                grid_phase_ns: a.grid_phase_ns,
            },
            out: a.out,
        })
    }
}

/// Parses the arguments after `bench ref-role` (for tests; the binary parses them with the
/// rest of its command line).
#[cfg(test)]
pub fn parse_role(args: &[String]) -> Result<RoleArgs, String> {
    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        role: RoleCli,
    }
    use clap::Parser;
    let cli =
        Cli::try_parse_from(std::iter::once("ref-role".to_string()).chain(args.iter().cloned()))
            .map_err(|e| e.to_string())?;
    RoleArgs::try_from(cli.role)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(wait: Wait, hops: Hops) -> Cell {
        Cell {
            rate_hz: 1000.0,
            ticks: 150,
            wait,
            cores: [0, 0, 0],
            torque_deadline: 0.5,
            sched: Sched::Other,
            hops,
            grid_phase_ns: 0,
        }
    }

    /// Every grid point of the run is served, missed or skipped, exactly once (counts only).
    #[test]
    fn threads_reference_accounts_for_every_grid_point() {
        for hops in [Hops::Three, Hops::Two] {
            for wait in [Wait::Yield, Wait::Event, Wait::Window { lead_ns: 200_000 }] {
                let r = run_threads(&cell(wait, hops));
                assert_eq!(r.ticks, 149, "{wait} {hops:?}");
                assert_eq!(
                    r.served + r.deadline_misses + r.skipped,
                    r.ticks,
                    "{wait} {hops:?}: {r:?}"
                );
                let late: u64 = r.late_events.iter().map(|e| e.ticks).sum();
                assert_eq!(late, r.late_ticks(), "{wait} {hops:?}");
                assert!(r.late_ticks() <= r.ticks);
                for e in &r.late_events {
                    assert!(e.ran_ns >= e.due_ns);
                }
            }
        }
    }

    #[test]
    fn role_arguments_round_trip() {
        assert_eq!(
            Sched::parse_arg(&Sched::Fifo(80).arg()).unwrap(),
            Sched::Fifo(80)
        );
        assert_eq!(Sched::parse_arg("other").unwrap(), Sched::Other);
        assert!(Sched::parse_arg("fifo").is_err());
        assert_eq!(Hops::parse_arg("2").unwrap(), Hops::Two);
        assert!(Hops::parse_arg("4").is_err());
        let args: Vec<String> = [
            "iox",
            "plant",
            "run",
            "1,2,3",
            "1000",
            "10",
            "window:5000",
            "0,0,0",
            "0.5",
            "fifo:70",
            "2",
            "750000",
            "/tmp/x.json",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let a = parse_role(&args).unwrap();
        assert_eq!(a.cell.sched, Sched::Fifo(70));
        assert_eq!(a.cell.hops, Hops::Two);
        assert_eq!(a.cell.wait, Wait::Window { lead_ns: 5000 });
        assert_eq!(a.cell.grid_phase_ns, 750_000);
        assert!(parse_role(&args[..12]).is_err());
    }
}
