//! The controller-bank process: the process executor of the [`BankNode`]: every candidate
//! torque `u_i(x̂_k)`, and the one the supervisor's command for tick k selects.
//!
//! Per state sample k: wait for `Command{seq k, active, x̂_k}` (realtime: until
//! `t_k + command_deadline`; lockstep: up to the peer timeout); publish
//! `TorqueSample{seq k, torque = u_active(x̂_k), every candidate}`. A late command: keep
//! the last active controller and set `FLAG_STALE_COMMAND`; `degraded_after` late commands in a
//! row (the supervisor is gone) also set `FLAG_DEGRADED` until a command arrives again; while
//! degraded the bank waits only a tenth of the period, or the command deadline when shorter
//! (the torque must not come close to the plant's deadline because a supervisor is missing). Every
//! state sample passes the [`guard`](crate::guard) first: a repeated, reordered or implausible
//! sequence number, a clock going backwards, a NaN, infinite or out-of-range value: rejected
//! and counted per kind; no torque is published for it (the plant holds its last torque). A
//! torque that is not finite is never published. No state for the peer timeout: the plant is
//! gone, the bank stops publishing.

use protocol::late::{LateKind, LateLog, LateWakeLog, LongSpanLog, OffCpuLog};
use protocol::samples::{
    Command, StateSample, TorqueSample, FLAG_LAST, FLAG_STALE_COMMAND, MAX_CANDIDATES,
};
use protocol::status::{LoopStatus, StatusBoard};
use protocol::timing::{Mode, Timing};
use runtime::clock::monotonic_ns;
use runtime::offcpu::{OffCpu, WindowTicks};
use runtime::ports::{PortError, Ports};
use runtime::signals;
use runtime::telemetry::LatencyHistogram;
use serde::Serialize;

use crate::guard::{state, Drained, Guards, Rejections, StateGuard, Verdict};
use supervisor::bank::Bank;
use supervisor::node::{BankNode, CommandIn};

/// The bank's latency streams, in this order.
pub const STREAMS: [&str; 3] = [
    "bank_compute",
    "hop_plant_to_bank",
    "hop_supervisor_to_bank",
];

#[derive(Debug, Clone, Default, Serialize)]
pub struct BankReport {
    pub states_received: u64,
    /// States the bank fell behind on and skipped to the newest.
    pub states_skipped: u64,
    /// State samples rejected, of every kind (see `rejections`).
    pub states_rejected: u64,
    /// Rejected state samples per kind (the guard's counters).
    pub rejections: Rejections,
    /// Torques that came out non-finite (a gain or state the guard let through): never
    /// published.
    pub torques_nonfinite: u64,
    pub torques_published: u64,
    pub commands_received: u64,
    /// Commands of an older tick, discarded.
    pub commands_stale: u64,
    /// Ticks served with the last command because this tick's was late.
    pub commands_late: u64,
    /// Commands naming a controller the bank does not have, rejected.
    pub commands_rejected: u64,
    /// The plant's final sample arrived (a clean end of the run).
    pub saw_last: bool,
    /// First tick served degraded: `degraded_after` consecutive late commands (the supervisor
    /// is late or gone); the last active controller keeps running, `FLAG_DEGRADED` is set.
    pub degraded_at: Option<u64>,
    pub degraded_ticks: u64,
    /// First tick with a command again after being degraded (a supervisor re-attached).
    pub recovered_at: Option<u64>,
    /// Every degraded episode (the first [`MAX_EPISODES`]): from its first degraded tick to
    /// the first tick with a command again (`to` null: still degraded at the end).
    pub degraded_episodes: Vec<Episode>,
    /// Ticks served on a stale command (`command_stale`).
    pub late: LateLog,
    /// Realtime: the loop thread's off-CPU time per tick served, from the window's opening to
    /// the next one's (the torque, the status, the hand-overs), blocking calls left out.
    pub off_cpu: OffCpuLog,
    /// Realtime: the loop thread's timed sleeps that returned late (the timer's lateness, which
    /// the launcher weighs against the thread's run-queue wait).
    pub late_wakes: LateWakeLog,
    /// Realtime: the loop thread's spans (wake-up to next sleep) of at least a period, with
    /// what it ran and blocked on in each.
    pub long_spans: LongSpanLog,
}

/// Degraded episodes a [`BankReport`] keeps.
pub const MAX_EPISODES: usize = 64;

/// One degraded episode of the bank.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Episode {
    pub from: u64,
    pub to: Option<u64>,
}

#[derive(Debug)]
pub enum BankError {
    Port(PortError),
    /// No state sample within the peer timeout. Carries what the bank counted up to then.
    PlantGone {
        after_seq: Option<u64>,
        waited_ms: u64,
        report: Box<BankReport>,
    },
    /// Lockstep: no command within the peer timeout.
    SupervisorGone {
        seq: u64,
        waited_ms: u64,
    },
    NotConnected {
        topic: &'static str,
    },
}

impl std::fmt::Display for BankError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BankError::Port(e) => write!(f, "{e}"),
            BankError::PlantGone {
                after_seq,
                waited_ms,
                ..
            } => {
                write!(f, "no state sample for {waited_ms} ms {}: the plant is gone; torque publishing stopped", crate::guard::after(*after_seq))
            }
            BankError::SupervisorGone { seq, waited_ms } => {
                write!(
                    f,
                    "no command for tick {seq} within {waited_ms} ms: the supervisor is gone"
                )
            }
            BankError::NotConnected { topic } => {
                write!(f, "topic {topic}: peers did not connect in time")
            }
        }
    }
}

impl std::error::Error for BankError {}

impl BankError {
    /// What the bank counted before the error, where the error keeps it.
    pub fn report(&self) -> Option<&BankReport> {
        match self {
            BankError::PlantGone { report, .. } => Some(report),
            _ => None,
        }
    }
}

impl From<PortError> for BankError {
    fn from(e: PortError) -> Self {
        BankError::Port(e)
    }
}

/// Runs the bank until the plant's final sample (or a stop signal). `status` receives the
/// loop's numbers once per served tick (for the status thread).
pub fn run<const N: usize>(
    timing: &Timing,
    bank: &Bank<N>,
    initial: usize,
    guards: Guards,
    ports: &Ports,
    recorders: &mut [LatencyHistogram; 3],
    status: &StatusBoard,
) -> Result<BankReport, BankError> {
    let mut states = ports.subscriber::<StateSample>()?;
    let mut commands = ports.subscriber::<Command>()?;
    let mut torques = ports.publisher::<TorqueSample>()?;
    let mut report = BankReport {
        // Preallocated: the loop pushes without allocating.
        degraded_episodes: Vec::with_capacity(MAX_EPISODES),
        late: LateLog::with_capacity(LateLog::DEFAULT_CAPACITY),
        off_cpu: OffCpuLog::with_capacity(
            OffCpuLog::DEFAULT_CAPACITY,
            OffCpuLog::threshold_for(timing.period_ns()),
        ),
        late_wakes: LateWakeLog::with_capacity(
            LateWakeLog::DEFAULT_CAPACITY,
            LateWakeLog::FLOOR_NS,
        ),
        long_spans: LongSpanLog::with_capacity(LongSpanLog::DEFAULT_CAPACITY, timing.period_ns()),
        ..BankReport::default()
    };
    let [compute, hop_state, hop_cmd] = recorders;

    let t_connect = monotonic_ns() + timing.connect_timeout_ns;
    while commands.publisher_count() < 1 || torques.subscriber_count() < 2 {
        if monotonic_ns() > t_connect {
            return Err(BankError::NotConnected {
                topic: if commands.publisher_count() < 1 {
                    "command"
                } else {
                    "torque"
                },
            });
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }

    let mut node = BankNode::new(bank, initial, timing.degraded_after);
    let mut guard = StateGuard::new(guards).with_dim(N);
    let mut next_rotation = 0u64;
    let rotation_every = (timing.rate_hz as u64).max(1);
    let mut next_grid_ns = 0u64;
    let mut meter = OffCpu::new();
    report.off_cpu.fifo = runtime::rt::current_policy().is_fifo();
    report.late_wakes.fifo = report.off_cpu.fifo;
    // The tick the next window is for (the one after the newest state served).
    let mut next_tick = 0u64;
    let mut span_ticks = WindowTicks::default();
    // Tick 0, the handshake, served: the next state is tick 1's.
    let mut handshake_served = false;
    loop {
        if signals::stop_requested() {
            break;
        }
        // A polling window (realtime, once the grid is known): sleep to shortly before
        // the state is due, poll until the torque would be due, then block.
        let window_end = if timing.mode == Mode::Realtime && next_grid_ns > 0 {
            // The span of the tick served last ends here, before the sleep.
            let tick = span_ticks.window_opens();
            if let (Some(off), Some(k)) = (meter.span_end(monotonic_ns()), tick) {
                report.off_cpu.record(k, off);
                let sp = meter.last_span();
                report
                    .long_spans
                    .record(k, sp.wall_ns, sp.ran_ns, sp.blocked_ns);
            }
            crate::open_window_logged(
                &timing.wait,
                next_grid_ns,
                next_tick,
                &mut meter,
                &mut report.late_wakes,
            );
            Some(next_grid_ns + timing.torque_deadline_ns)
        } else if timing.mode == Mode::Realtime && handshake_served {
            // Tick 1: the grid's first instant comes with its state (the plant begins it
            // `first_tick_after_ns` after the handshake, on the period's next multiple).
            // Polled until then, then blocked: woken by an event, the first pickup missed
            // its deadline in most 10 kHz runs.
            Some(monotonic_ns() + timing.first_tick_within_ns())
        } else {
            None
        };
        let timeout_ns = timing.state_timeout_ns(guard.last_seq());
        let Some(first) =
            states.wait_windowed(&timing.wait, window_end, monotonic_ns() + timeout_ns)?
        else {
            if signals::stop_requested() {
                break;
            }
            node_counters(&mut report, &node);
            return Err(BankError::PlantGone {
                after_seq: guard.last_seq(),
                waited_ms: timeout_ns / 1_000_000,
                report: Box::new(report),
            });
        };
        // Every sample through the guard; serve the newest sound one (realtime: the bank fell
        // behind and skips to it).
        let mut drained = Drained::default();
        let served = guard.drain(
            first,
            || match timing.mode {
                Mode::Realtime => states.try_recv(),
                Mode::Lockstep => Ok(None),
            },
            &mut drained,
        )?;
        report.states_received += drained.received;
        report.states_skipped += drained.skipped;
        report.states_rejected = guard.counts.rejected();
        report.rejections = guard.counts;
        let Some((s, verdict)) = served else {
            continue;
        };
        let t_recv = monotonic_ns();
        span_ticks.served(s.seq);
        hop_state.record(t_recv.saturating_sub(s.t_pub_ns));
        if s.t_grid_ns > 0 {
            next_grid_ns = s.t_grid_ns + timing.period_ns();
            next_tick = s.seq + 1;
        }
        handshake_served |= s.seq == 0;
        if s.flags & FLAG_LAST != 0 {
            report.saw_last = true;
            break;
        }
        if verdict != Verdict::Accept {
            continue;
        }

        let deadline = match timing.mode {
            // Tick 0 is the plant's handshake: every process answers it, however late.
            Mode::Realtime if s.seq == 0 => t_recv + timing.connect_timeout_ns,
            // Degraded (the supervisor is gone): wait a tenth of the period only (or the
            // command deadline, when shorter), so the torque still leaves well before the
            // plant's deadline while a machine busy with, say, a supervisor restarting on the
            // same cores delays the bank.
            Mode::Realtime if node.degraded() => {
                s.t_pub_ns + (timing.period_ns() / 10).min(timing.command_deadline_ns)
            }
            Mode::Realtime => s.t_pub_ns + timing.command_deadline_ns,
            Mode::Lockstep => t_recv + timing.peer_timeout_ns,
        };
        let mut cmd = None;
        // Realtime, after the handshake: polled inside the tick (the deadline bounds it).
        let window = (timing.mode == Mode::Realtime && s.seq > 0).then_some(deadline);
        while let Some(c) = commands.wait_windowed(&timing.wait, window, deadline)? {
            if c.seq == s.seq {
                cmd = Some(c);
                break;
            }
            report.commands_stale += 1;
        }
        let (t_cmd_pub, t_cmd_recv) = match cmd {
            Some(c) => {
                let now = monotonic_ns();
                report.commands_received += 1;
                hop_cmd.record(now.saturating_sub(c.t_pub_ns));
                (c.t_pub_ns, now)
            }
            None if (timing.mode == Mode::Lockstep || s.seq == 0) && !signals::stop_requested() => {
                return Err(BankError::SupervisorGone {
                    seq: s.seq,
                    waited_ms: timing.peer_timeout_ns / 1_000_000,
                });
            }
            None => (0, 0),
        };
        let t_compute = monotonic_ns();
        let sel = node.select(
            s.seq,
            &state::<N>(&s.x),
            cmd.map(|c| CommandIn {
                active: c.active,
                x: state::<N>(&c.x),
            }),
        );
        compute.record(monotonic_ns().saturating_sub(t_compute));
        if sel.flags & FLAG_STALE_COMMAND != 0 {
            report.late.record(LateKind::CommandStale, s.seq);
        }
        if sel.degraded_now && report.degraded_episodes.len() < MAX_EPISODES {
            report.degraded_episodes.push(Episode {
                from: s.seq,
                to: None,
            });
        }
        if sel.recovered_now {
            if let Some(e) = report.degraded_episodes.last_mut() {
                e.to.get_or_insert(s.seq);
            }
        }
        // The torque first, then the CPU to the plant that polls for it (`hand_over`); the
        // status and the histograms' rotation after the round trip.
        if let Some(torque) = sel.torque {
            let mut candidates = [0.0; MAX_CANDIDATES];
            let m = node.m().min(MAX_CANDIDATES);
            candidates[..m].copy_from_slice(&sel.candidates[..m]);
            torques.send(&TorqueSample {
                seq: s.seq,
                t_state_ns: s.t_pub_ns,
                t_cmd_pub_ns: t_cmd_pub,
                t_cmd_recv_ns: t_cmd_recv,
                t_pub_ns: monotonic_ns(),
                torque,
                active: sel.active as u32,
                n_candidates: m as u32,
                candidates,
                flags: sel.flags,
                _pad: 0,
            })?;
            crate::hand_over(timing, report.off_cpu.fifo);
            report.torques_published += 1;
        }
        status.publish(&LoopStatus {
            tick: s.seq + 1,
            active: sel.active as u32,
            flags: sel.flags,
            late: LoopStatus::late_of(&report.late),
            ..LoopStatus::default()
        });
        if report.torques_published >= next_rotation {
            let now = monotonic_ns();
            // The hand-over to the writer never waits (`runtime::spsc`): the loop's own time.
            for r in [&mut *compute, &mut *hop_state, &mut *hop_cmd] {
                r.rotate(now);
            }
            next_rotation = report.torques_published + rotation_every;
        }
    }
    node_counters(&mut report, &node);
    Ok(report)
}

/// The node's counters into the process report.
fn node_counters<const N: usize>(report: &mut BankReport, node: &BankNode<N>) {
    let c = &node.counters;
    report.commands_late = c.commands_late;
    report.commands_rejected = c.commands_rejected;
    report.torques_nonfinite = c.torques_nonfinite;
    report.degraded_at = c.degraded_at;
    report.degraded_ticks = c.degraded_ticks;
    report.recovered_at = c.recovered_at;
}
