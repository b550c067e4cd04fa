//! The plant process: the process executor of the plant side. It owns the clock, reads x_k
//! from the drive, publishes it, and writes the torque the [`Actuator`] node answers for tick
//! k to the drive over `[t_k, t_k+1)`. The drive is any [`Drive`]: the in-process
//! emulator ([`plant_emulator::drive::EmulatorDrive`]) or a drive on the wire
//! ([`drive::udp::UdpDrive`]); see docs/drive.md.
//!
//! Per tick k (realtime): wait for the absolute deadline t_k; read x_k from the drive (a state
//! that does not arrive before the torque deadline: the tick is not published, it counts as a
//! miss, the held torque goes out); publish `StateSample{seq k}`; wait
//! for `TorqueSample{seq k}` until `t_k + torque_deadline`; apply it, or on a miss hold the last
//! torque (flagged, counted); after `safe_state_after` consecutive misses latch the safe state
//! (zero torque, flagged on every later state sample); integrate one period. Grid points the
//! clock skipped after an overrun are integrated too, with the torque held, so plant time stays
//! wall time. Lockstep: no clock; the plant waits for torque k (up to the peer timeout, then
//! fails) before integrating.
//!
//! Actuator limits: a torque beyond `torque_limit` is saturated (counted), a non-finite one is
//! rejected (counted, the held torque goes out): the drive never sees a NaN.
//!
//! The loop allocates nothing, takes no locks and does no I/O: latencies go to preallocated
//! [`LatencyHistogram`]s, progress to an atomic, the live status (tick, applied controller,
//! late ticks, safe state, drive fault) to a [`StatusBoard`] once per tick, and (when
//! recording) one fixed-size [`PlantTick`] per published tick to a bounded [`runtime::spsc`] ring
//! that a writer thread drains (lockstep waits for room, so every tick is recorded; realtime
//! never waits and counts what it drops in `ticks_dropped`).

use std::sync::atomic::{AtomicU64, Ordering};

use drive::{Drive, DriveError, DriveHealth};
use protocol::late::{LateKind, LateLog, LateWakeLog, LongSpanLog, OffCpuLog};
use protocol::samples::{StateSample, TorqueSample, FLAG_HELD_TORQUE, FLAG_LAST, FLAG_SAFE_STATE};
use protocol::samples::{MAX_CANDIDATES, MAX_STATE};
use protocol::status::{LoopStatus, StatusBoard, NONE_U32, NONE_U64};
use protocol::timing::{Mode, Timing};
use runtime::clock::{monotonic_ns, CyclicClock};
use runtime::offcpu::{blocking, OffCpu, Switches};
use runtime::ports::{PortError, Ports};
use runtime::signals;
use runtime::spsc::Producer;
use runtime::telemetry::LatencyHistogram;
use serde::Serialize;

use plant_emulator::drive::MAX_DRIVE_STATE;
use plant_emulator::node::{Actuator, Reenable, TorqueIn};

/// The plant's latency streams, in this order (`link_round_trip`: setpoint frame out to the
/// state frame back, drives on a link only).
pub const STREAMS: [&str; 5] = [
    "round_trip",
    "hop_bank_to_plant",
    "clock_lateness",
    "switch_latency",
    "link_round_trip",
];

/// Switch instants the plant keeps (ticks where the torque's controller changed).
pub const MAX_SWITCHES: usize = 256;

/// One published tick as the plant saw it, for the recording (`run.mcap`'s `/state`,
/// `/torque/*`, `/latency`): fixed size, handed to the writer thread by value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantTick {
    pub tick: u64,
    /// The state x_k published, `x[..dim]`.
    pub x: [f64; MAX_DRIVE_STATE],
    /// The torque applied over `[t_k, t_k+1)`.
    pub torque: f64,
    /// The controller whose torque arrived (0-based); `None`: none arrived in time.
    pub controller: Option<u32>,
    /// The actuator's `FLAG_HELD_TORQUE` / `FLAG_SAFE_STATE` after this tick.
    pub flags: u32,
    /// Every candidate of the torque sample (`n_candidates` valid; none if none arrived).
    pub candidates: [f64; MAX_CANDIDATES],
    pub n_candidates: u32,
    /// State published to torque received [ns] (0: not measured, e.g. tick 0).
    pub round_trip_ns: u64,
    /// State published to the supervisor's command published [ns].
    pub state_to_command_ns: u64,
    /// Command received to torque published by the bank [ns].
    pub bank_compute_ns: u64,
    /// Torque published to received here [ns].
    pub torque_hop_ns: u64,
}

/// What the plant process counted.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PlantReport {
    /// State samples published (ticks run), not counting the final `FLAG_LAST` sample.
    pub states_published: u64,
    /// Torque samples received with the tick's sequence number.
    pub torques_applied: u64,
    /// Torque samples of an older tick, discarded.
    pub torques_stale: u64,
    /// Torque samples with a non-finite value, rejected (never applied).
    pub torques_rejected: u64,
    /// Torques beyond the actuator's `torque_limit`, applied saturated.
    pub torques_saturated: u64,
    /// The actuator's limit [N·m] (`null`: none).
    pub torque_limit: Option<f64>,
    /// Ticks without the torque before the deadline.
    pub deadline_misses: u64,
    pub max_consecutive_misses: u32,
    /// Tick at which the safe state latched (the first time).
    pub safe_state_at: Option<u64>,
    /// Ticks at which an explicit re-enable (SIGUSR1) released the safe state; a request
    /// while torque is still missing is refused and counted.
    pub reenabled_at: Vec<u64>,
    pub reenable_refused: u64,
    /// Re-enable requests while not in the safe state: ignored.
    pub reenable_ignored: u64,
    /// Grid points the clock skipped after overruns (integrated with the held torque).
    pub clock_skipped: u64,
    /// Tick at which the drive was first seen in fault (it removed torque on its own).
    pub drive_fault_at: Option<u64>,
    /// The run stopped early on SIGINT/SIGTERM at this tick.
    pub stopped_at: Option<u64>,
    /// Ticks whose torque came from another controller than the tick before: the switch
    /// instants as applied at the actuator (the first `MAX_SWITCHES`).
    pub switch_ticks: Vec<u64>,
    /// Controllers switched to, at `switch_ticks` (1-based).
    pub switch_to: Vec<u32>,
    /// The drive's counters (link health for a drive on the wire).
    pub drive: DriveHealth,
    /// CLOCK_MONOTONIC ns of tick 0 on the grid (realtime): tick k is due at
    /// `grid_t0_ns + k * period`.
    pub grid_t0_ns: Option<u64>,
    /// Late ticks by kind (`torque_deadline`, `grid_skipped`), with their indices.
    pub late: LateLog,
    /// Realtime: the loop thread's off-CPU time per tick, from its wake-up to the end of the
    /// tick, the drive's calls (which may block on the wire) left out.
    pub off_cpu: OffCpuLog,
    /// Realtime: the loop thread's timed sleeps that returned late (the timer's lateness, which
    /// the launcher weighs against the thread's run-queue wait).
    pub late_wakes: LateWakeLog,
    /// Realtime: the loop thread's spans (wake-up to next sleep) of at least a period, with
    /// what it ran and blocked on in each.
    pub long_spans: LongSpanLog,
    /// Recorded ticks handed to the recording's writer thread.
    pub ticks_recorded: u64,
    /// Ticks the recording's queue had no room for (realtime only; never waited for).
    pub ticks_dropped: u64,
}

/// Errors that end the plant's loop.
#[derive(Debug)]
pub enum PlantError {
    Port(PortError),
    /// Lockstep: no torque for the tick within the peer timeout.
    PeerTimeout {
        tick: u64,
        waited_ms: u64,
    },
    /// A peer did not connect in time.
    NotConnected {
        topic: &'static str,
        have: usize,
        want: usize,
    },
    Clock(String),
    Drive(DriveError),
}

impl std::fmt::Display for PlantError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlantError::Port(e) => write!(f, "{e}"),
            PlantError::PeerTimeout { tick, waited_ms } => {
                write!(
                    f,
                    "no torque for tick {tick} within {waited_ms} ms: the controller bank is gone"
                )
            }
            PlantError::NotConnected { topic, have, want } => {
                write!(
                    f,
                    "topic {topic}: {have} of {want} peers connected before the timeout"
                )
            }
            PlantError::Clock(e) => write!(f, "{e}"),
            PlantError::Drive(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for PlantError {}

impl From<DriveError> for PlantError {
    fn from(e: DriveError) -> Self {
        PlantError::Drive(e)
    }
}

impl From<PortError> for PlantError {
    fn from(e: PortError) -> Self {
        PlantError::Port(e)
    }
}

/// Runs the plant loop to the end of the run (or a stop signal). `torque_limit` is the
/// actuator's limit (`f64::INFINITY`: none); `dim` is the plant model's state dimension N
/// (the drive delivers `x[..dim]`, `dim <= MAX_DRIVE_STATE`), carried in every state sample.
/// `status` receives the loop's numbers once per tick (for the status thread).
/// `recording`: where each published tick goes for the recording (`None`: not recorded).
#[allow(clippy::too_many_arguments)]
pub fn run(
    timing: &Timing,
    drive: &mut dyn Drive,
    dim: usize,
    ports: &Ports,
    recorders: &mut [LatencyHistogram; 5],
    progress: &AtomicU64,
    torque_limit: f64,
    status: &StatusBoard,
    recording: Option<&Producer<PlantTick>>,
) -> Result<PlantReport, PlantError> {
    // MAX_DRIVE_STATE <= MAX_STATE: a state the drive delivers fits a sample.
    const _: () = assert!(MAX_DRIVE_STATE <= MAX_STATE);
    assert!(
        dim <= MAX_DRIVE_STATE,
        "a {dim}-state plant does not fit the drive interface ({MAX_DRIVE_STATE} states)"
    );
    let mut states = ports.publisher::<StateSample>()?;
    let mut torques = ports.subscriber::<TorqueSample>()?;
    let period = timing.period_ns();
    let mut report = PlantReport {
        torque_limit: torque_limit.is_finite().then_some(torque_limit),
        ..PlantReport::default()
    };

    // Both the bank and the supervisor must read every state; the bank must publish torque.
    let t_connect = monotonic_ns() + timing.connect_timeout_ns;
    loop {
        let (have_sub, have_pub) = (states.subscriber_count(), torques.publisher_count());
        if have_sub >= 2 && have_pub >= 1 {
            break;
        }
        if monotonic_ns() > t_connect {
            let (topic, have, want) = if have_sub < 2 {
                ("state", have_sub, 2)
            } else {
                ("torque", have_pub, 1)
            };
            return Err(PlantError::NotConnected { topic, have, want });
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    // Every peer is there: power the drive up (operation enabled) before tick 0.
    drive.enable()?;

    let mut clock = match timing.mode {
        Mode::Realtime => Some(
            CyclicClock::new(timing.rate_hz, timing.clock_spin_ns)
                .map_err(|e| PlantError::Clock(e.to_string()))?,
        ),
        Mode::Lockstep => None,
    };
    let [rt, hop, lateness, switch, link] = recorders;
    let mut switch_ticks = [0u64; MAX_SWITCHES];
    let mut switch_to = [0u32; MAX_SWITCHES];
    let mut n_switches = 0usize;
    let mut reenabled = [0u64; MAX_SWITCHES];
    let mut n_reenabled = 0usize;
    let mut last_x = [0.0; 4];
    // Lockstep never latches the safe state (no clock, nothing is late).
    let safe_after = match timing.mode {
        Mode::Realtime => timing.safe_state_after,
        Mode::Lockstep => u32::MAX,
    };
    let mut actuator = Actuator::new(torque_limit, safe_after);
    let mut late = LateLog::with_capacity(LateLog::DEFAULT_CAPACITY);
    let mut off_cpu = OffCpuLog::with_capacity(
        OffCpuLog::DEFAULT_CAPACITY,
        OffCpuLog::threshold_for(period),
    );
    let mut late_wakes =
        LateWakeLog::with_capacity(LateWakeLog::DEFAULT_CAPACITY, LateWakeLog::FLOOR_NS);
    let mut long_spans = LongSpanLog::with_capacity(LongSpanLog::DEFAULT_CAPACITY, period);
    let mut meter = OffCpu::new();
    off_cpu.fifo = runtime::rt::current_policy().is_fifo();
    late_wakes.fifo = off_cpu.fifo;
    // The controller whose torque was applied last (for the status).
    let mut applied_by = NONE_U32;
    let mut k = 0u64;
    let mut t_grid = 0u64;
    // Lockstep pacing: tick 0's start (`lockstep_tick_ns` > 0 only).
    let mut paced_from = 0u64;
    let mut next_rotation = 0u64;
    while k < timing.ticks {
        // Realtime: tick 0 is a handshake (waited for like lockstep, up to the connect
        // timeout) so that every peer is inside its loop; the clock starts after it.
        if let (Some(clock), true) = (clock.as_mut(), k > 0) {
            // The span of the tick run last ends here, before the sleep.
            if let Some(off) = meter.span_end(monotonic_ns()) {
                off_cpu.record(k - 1, off);
                let sp = meter.last_span();
                long_spans.record(k - 1, sp.wall_ns, sp.ran_ns, sp.blocked_ns);
            }
            let before = Switches::now();
            let tick = clock.wait();
            meter.woke(monotonic_ns());
            // The first tick a late sleep makes late is the next one to run, `k`.
            if let Some(s) = tick.slept {
                let only =
                    s.late_ns() < late_wakes.threshold_ns || before.only_slept(&Switches::now());
                late_wakes.record(k, s.due_ns, s.woke_ns, only);
            }
            lateness.record(tick.lateness_ns);
            t_grid = tick.deadline_ns;
            if tick.missed > 0 {
                // The wall clock moved on: the skipped grid points are late ticks, integrated
                // with the held torque (zero once the safe state latched).
                for _ in 0..tick.missed.min(timing.ticks - k) {
                    let a = actuator.skipped(k);
                    late.record(LateKind::GridSkipped, k);
                    if a.latched {
                        blocking(|| drive.safe_stop())?;
                    }
                    blocking(|| drive.write_torque(k, a.torque))?;
                    k += 1;
                }
                if k >= timing.ticks {
                    break;
                }
            }
        }
        if timing.mode == Mode::Lockstep && timing.lockstep_tick_ns > 0 {
            // Slowed down to be watched; the sleep is before the tick, never inside it.
            match k {
                0 => paced_from = monotonic_ns(),
                _ => runtime::clock::sleep_until_ns(paced_from + k * timing.lockstep_tick_ns),
            }
        }
        if signals::stop_requested() {
            report.stopped_at = Some(k);
            break;
        }
        let t_tick = monotonic_ns();
        let deadline = match timing.mode {
            Mode::Realtime if k > 0 => t_tick + timing.torque_deadline_ns,
            Mode::Realtime => t_tick + timing.connect_timeout_ns,
            Mode::Lockstep => t_tick + timing.peer_timeout_ns,
        };
        // The drive's calls may block on the wire: out of the off-CPU measure.
        let x = match blocking(|| drive.read_state(k, deadline))? {
            Some(x) => x,
            None if (timing.mode == Mode::Lockstep || k == 0) && !signals::stop_requested() => {
                return Err(PlantError::Drive(DriveError::Timeout {
                    tick: k,
                    waited_ms: deadline.saturating_sub(t_tick) / 1_000_000,
                }));
            }
            None => {
                // No x_k: the tick is not published (the peers fill it); late like a missing
                // torque, and the held torque goes out.
                let a = actuator.apply(k, TorqueIn::Missing);
                late.record(LateKind::TorqueDeadline, k);
                if a.latched {
                    blocking(|| drive.safe_stop())?;
                }
                blocking(|| drive.write_torque(k, a.torque))?;
                k += 1;
                progress.store(k, Ordering::Relaxed);
                publish_status(status, k, applied_by, &actuator, &late, &report);
                continue;
            }
        };
        if let Some(r) = drive.take_round_trip_ns() {
            link.record(r);
        }
        if drive.faulted() {
            // The drive removed torque on its own (its watchdog): the loop is in its safe
            // state too, flagged to the peers, until the explicit re-enable. Recorded even when
            // the loop had latched its safe state first (torque missing).
            report.drive_fault_at.get_or_insert(k);
            actuator.drive_faulted(k);
        }
        last_x = x;
        let t_pub = monotonic_ns();
        states.send(&StateSample {
            seq: k,
            t_pub_ns: t_pub,
            t_grid_ns: t_grid,
            x: sample_state(&x, dim),
            flags: actuator.flags(),
            dim: dim as u32,
        })?;
        report.states_published += 1;

        let mut got = None;
        // Realtime, after the handshake: polled inside the tick (the deadline bounds it).
        let window = (timing.mode == Mode::Realtime && k > 0).then_some(deadline);
        while let Some(t) = torques.wait_windowed(&timing.wait, window, deadline)? {
            if t.seq == k {
                got = Some(t);
                break;
            }
            report.torques_stale += 1;
        }
        let mut t_arrived = 0;
        let input = match got {
            Some(t) => {
                let now = monotonic_ns();
                t_arrived = now;
                // Tick 0 is the start-up handshake (peers entering their loops), not a
                // round trip of the running loop: it stays out of the histograms.
                if k > 0 && t.torque.is_finite() {
                    rt.record(now.saturating_sub(t_pub));
                    hop.record(now.saturating_sub(t.t_pub_ns));
                }
                TorqueIn::Arrived {
                    torque: t.torque,
                    active: t.active,
                }
            }
            None if (timing.mode == Mode::Lockstep || k == 0) && !signals::stop_requested() => {
                return Err(PlantError::PeerTimeout {
                    tick: k,
                    waited_ms: timing.peer_timeout_ns / 1_000_000,
                });
            }
            None => TorqueIn::Missing,
        };
        if let Some(t) = got {
            applied_by = t.active;
        }
        let applied = actuator.apply(k, input);
        if actuator.flags() & FLAG_HELD_TORQUE != 0 {
            late.record(LateKind::TorqueDeadline, k);
        }
        if applied.latched {
            blocking(|| drive.safe_stop())?;
        }
        if let (Some(to), Some(t)) = (applied.switched_to, got) {
            // Latency of a switch: from the state sample that triggered it (the command for
            // tick k answers state k) to the new controller's torque.
            switch.record(monotonic_ns().saturating_sub(t.t_state_ns));
            if n_switches < MAX_SWITCHES {
                switch_ticks[n_switches] = k;
                switch_to[n_switches] = to + 1;
                n_switches += 1;
            }
        }
        // Control resumes after the safe state only on an explicit re-enable, and only while
        // torque samples arrive again. The request is taken every tick: one sent while
        // healthy is ignored (counted), never kept pending for a later safe state.
        let mut torque = applied.torque;
        if signals::take_reenable() {
            match actuator.reenable() {
                Reenable::Ignored => report.reenable_ignored += 1,
                Reenable::Refused => report.reenable_refused += 1,
                Reenable::Released => {
                    if drive.faulted() {
                        blocking(|| drive.fault_reset())?;
                    }
                    blocking(|| drive.enable())?;
                    if n_reenabled < MAX_SWITCHES {
                        reenabled[n_reenabled] = k;
                        n_reenabled += 1;
                    }
                    torque = actuator.held_torque();
                }
            }
        }
        blocking(|| drive.write_torque(k, torque))?;
        if let Some(queue) = recording {
            let tick = PlantTick::new(
                k,
                &x,
                torque,
                actuator.flags(),
                got.as_ref(),
                t_pub,
                t_arrived,
            );
            // Lockstep may wait for room: not off-CPU time.
            if blocking(|| offer(queue, timing.mode, tick)) {
                report.ticks_recorded += 1;
            } else {
                report.ticks_dropped += 1;
            }
        }
        if let (Some(clock), 0) = (clock.as_mut(), k) {
            // At the timing's phase past a multiple of the period (off the kernel's tick at
            // 1 kHz), which the launcher's helpers know from the same timing
            // (`runtime::clock::grid_start_at_phase`, `QuietPhase::at_grid_phase`).
            let t1 = runtime::clock::grid_start_at_phase(
                monotonic_ns() + timing.first_tick_after_ns,
                period,
                timing.grid_phase_ns,
            );
            clock.start_at(t1);
            report.grid_t0_ns = Some(t1 - period);
        }
        k += 1;
        progress.store(k, Ordering::Relaxed);
        publish_status(status, k, applied_by, &actuator, &late, &report);
        if k >= next_rotation {
            let now = monotonic_ns();
            // The hand-over to the writer never waits (`runtime::spsc`): the loop's own time.
            for r in [
                &mut *rt,
                &mut *hop,
                &mut *lateness,
                &mut *switch,
                &mut *link,
            ] {
                r.rotate(now);
            }
            next_rotation = k + (1_000_000_000 / period).max(1);
        }
    }
    let c = actuator.counters;
    report.torques_applied = c.applied;
    report.torques_rejected = c.rejected;
    report.torques_saturated = c.saturated;
    report.deadline_misses = c.deadline_misses;
    report.clock_skipped = c.skipped;
    report.max_consecutive_misses = c.max_consecutive_misses;
    report.safe_state_at = c.safe_state_at;
    report.late = late;
    report.off_cpu = off_cpu;
    report.late_wakes = late_wakes;
    report.long_spans = long_spans;
    report.switch_ticks = switch_ticks[..n_switches].to_vec();
    report.reenabled_at = reenabled[..n_reenabled].to_vec();
    report.switch_to = switch_to[..n_switches].to_vec();
    // The final sample tells the peers the run is over (x_k if the drive delivers it, else the
    // last state read).
    let t_end = monotonic_ns() + timing.peer_timeout_ns.min(100_000_000);
    let x = drive.read_state(k, t_end)?.unwrap_or(last_x);
    states.send(&StateSample {
        seq: k,
        t_pub_ns: monotonic_ns(),
        t_grid_ns: 0,
        x: sample_state(&x, dim),
        flags: FLAG_LAST | (actuator.flags() & FLAG_SAFE_STATE),
        dim: dim as u32,
    })?;
    drive.finish()?;
    report.drive = drive.health();
    Ok(report)
}

/// Hands a tick to the recording's writer: lockstep waits for room (every tick recorded, the
/// run deterministic), realtime never waits (`runtime::spsc`: not even for a writer that is
/// reading the slot it needs). False: dropped (queue full, or the writer gone). Allocates
/// nothing (tested: `tests/no_alloc_recording.rs`).
#[inline]
pub fn offer<T>(queue: &Producer<T>, mode: Mode, tick: T) -> bool {
    match mode {
        Mode::Lockstep => queue.push_waiting(tick).is_ok(),
        Mode::Realtime => queue.try_push(tick).is_ok(),
    }
}

impl PlantTick {
    /// The recording's view of tick k: what was published (`t_pub`) and applied, and the
    /// torque sample's stamps (`got`, received at `t_arrived`) as per-tick latencies (tick 0,
    /// the handshake, is not measured).
    #[inline]
    pub fn new(
        k: u64,
        x: &[f64; MAX_DRIVE_STATE],
        torque: f64,
        flags: u32,
        got: Option<&TorqueSample>,
        t_pub: u64,
        t_arrived: u64,
    ) -> PlantTick {
        let mut tick = PlantTick {
            tick: k,
            x: *x,
            torque,
            controller: None,
            flags,
            candidates: [0.0; MAX_CANDIDATES],
            n_candidates: 0,
            round_trip_ns: 0,
            state_to_command_ns: 0,
            bank_compute_ns: 0,
            torque_hop_ns: 0,
        };
        if let Some(t) = got {
            tick.controller = Some(t.active);
            tick.candidates = t.candidates;
            tick.n_candidates = t.n_candidates.min(MAX_CANDIDATES as u32);
            if k > 0 {
                tick.round_trip_ns = t_arrived.saturating_sub(t_pub);
                tick.state_to_command_ns = t.t_cmd_pub_ns.saturating_sub(t.t_state_ns);
                // A stale command's tick has none (its stamps are 0): not measured, rather
                // than the time since boot.
                if t.t_cmd_recv_ns != 0 {
                    tick.bank_compute_ns = t.t_pub_ns.saturating_sub(t.t_cmd_recv_ns);
                }
                tick.torque_hop_ns = t_arrived.saturating_sub(t.t_pub_ns);
            }
        }
        tick
    }
}

/// The loop's hand-over to the status thread (atomic stores only).
#[inline]
fn publish_status(
    status: &StatusBoard,
    k: u64,
    active: u32,
    actuator: &Actuator,
    late: &LateLog,
    report: &PlantReport,
) {
    status.publish(&LoopStatus {
        tick: k,
        active,
        flags: actuator.flags(),
        late: LoopStatus::late_of(late),
        safe_state_at: actuator.counters.safe_state_at.unwrap_or(NONE_U64),
        drive_fault_at: report.drive_fault_at.unwrap_or(NONE_U64),
        ..LoopStatus::default()
    });
}

/// The drive's `x[..dim]` as a sample's zero-padded state.
#[inline]
fn sample_state(x: &[f64; MAX_DRIVE_STATE], dim: usize) -> [f64; MAX_STATE] {
    let mut out = [0.0; MAX_STATE];
    out[..dim].copy_from_slice(&x[..dim]);
    out
}
