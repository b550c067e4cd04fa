//! The supervisor process: the process executor of the [`SupervisorNode`] (Algorithm 1, 2
//! or the standard FI baseline, with the observer of section 3.4) on every state sample.
//!
//! Per state sample k: `SupervisorNode::step(k, x_k)` decides the controller for
//! `[t_k, t_k+1)` and `Command{seq k, active, x̂_k}` goes to the bank, so a switch takes effect
//! on torque k itself: zero ticks of extra delay, as in the paper. The costs `J_i` use the
//! candidate torques the node computes from the same gains as the bank (bit-identical to the
//! bank's), so no tick waits for the bank and none is judged on a missing cost.
//!
//! Realtime gaps (state samples the supervisor never saw) advance the node's clock without
//! judging stale data (`SupervisorNode::skip`), so a dwell counted in ticks never lasts longer
//! in time than (14) allows; each is a late tick (`state_missed`). Every state sample passes
//! the [`guard`](crate::guard) first: a repeated, reordered or implausible sequence number or
//! a clock going backwards is ignored (a repeat must not step the state machine's clock twice,
//! which would end a dwell early); a NaN, infinite or out-of-range state is treated as a
//! missing sample (never judged). Both are counted per kind.
//!
//! Telemetry rows (state, V_i, threshold, torque, events) leave through a bounded
//! [`runtime::spsc`] ring to a writer thread: lockstep waits for room (every row,
//! deterministic), realtime never waits and counts what it drops.
//!
//! In real time at SCHED_FIFO the command goes out before the tick's row, status and meters,
//! and the thread then yields (`hand_over`): a bank polling for the command on the same core
//! runs at once, and the bookkeeping follows after the round trip. (The rows of ticks filled
//! without a sample are emitted before the command.) With the bank on the same core
//! `hop_bank_to_supervisor` then mostly measures this tick's torque, read after the yield;
//! on another core, or before 2026-12-24, the previous tick's, a period later.

use nalgebra::SVector;
use plant_emulator::PlantModel;
use protocol::late::{LateKind, LateLog, LateWakeLog, LongSpanLog, OffCpuLog, UnseenLog};
use protocol::samples::padded;
use protocol::samples::{
    Command, StateSample, TorqueSample, EVENT_ACCEPTED, EVENT_DETECTED, EVENT_EXHAUSTED,
    EVENT_PREMISE, EVENT_PRUNED, EVENT_REJECTED, EVENT_SWITCHED, FLAG_HELD_TORQUE, FLAG_LAST,
    FLAG_SAFE_STATE,
};
use protocol::status::{LoopStatus, StatusBoard};
use protocol::timing::{Mode, Timing};
use runtime::clock::monotonic_ns;
use runtime::offcpu::{blocking, OffCpu, WindowTicks};
use runtime::ports::{PortError, Ports};
use runtime::signals;
use runtime::spsc::Producer;
use runtime::telemetry::LatencyHistogram;
use serde::Serialize;

use crate::guard::{state, Drained, Guards, Rejections, StateGuard, Verdict};
use supervisor::algorithm::Event;
use supervisor::bank::Bank;
use supervisor::node::{PrevTorque, SupervisorNode, SupervisorTick};

/// The supervisor's latency streams, in this order.
pub const STREAMS: [&str; 3] = [
    "supervisor_compute",
    "hop_plant_to_supervisor",
    "hop_bank_to_supervisor",
];

/// One tick as the supervisor saw it, for the trajectory and the summary: the measured
/// sample and the node's tick.
#[derive(Debug, Clone, Copy)]
pub struct Row<const N: usize = 4> {
    /// The measured sample (the last one on a tick without a sample).
    pub x: [f64; N],
    pub node: SupervisorTick<N>,
    /// The node's step [ns] (0 on a tick filled without a sample).
    pub compute_ns: u64,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct SupervisorReport {
    pub states_received: u64,
    pub states_skipped: u64,
    /// State samples rejected, of every kind (see `rejections`).
    pub states_rejected: u64,
    /// Rejected state samples per kind (the guard's counters).
    pub rejections: Rejections,
    /// Ticks stepped again with the last sample because their state never arrived.
    pub ticks_filled: u64,
    pub torques_received: u64,
    pub commands_published: u64,
    pub rows_dropped: u64,
    pub saw_last: bool,
    /// This supervisor joined a running loop: the controller it found active (1-based),
    /// read from the bank's torque samples.
    pub reattached_to: Option<u32>,
    /// The first tick this supervisor saw.
    pub first_tick: Option<u64>,
    /// Ticks whose state this supervisor never saw or rejected (`state_missed`).
    pub late: LateLog,
    /// Realtime: the loop thread's off-CPU time per tick judged, from the window's opening to
    /// the next one's (the command, the rows, the hand-overs), blocking calls left out.
    pub off_cpu: OffCpuLog,
    /// Realtime: the loop thread's timed sleeps that returned late (the timer's lateness, which
    /// the launcher weighs against the thread's run-queue wait).
    pub late_wakes: LateWakeLog,
    /// Realtime: the loop thread's spans (wake-up to next sleep) of at least a period, with
    /// what it ran and blocked on in each.
    pub long_spans: LongSpanLog,
    /// Realtime: the states that waited while the poll loop, alone on its CPU, did not run,
    /// with how late each tick's command left.
    pub unseen: UnseenLog,
    /// The events the summary reports, kept by the loop beside the rows (which may drop).
    pub events: EventLog,
}

/// The events of the run the summary reports (detections, switches, prunings, acceptances)
/// in the order the node decided them, and the controller active after the last tick. A row
/// may be dropped when the writer falls behind in real time; an event must not be, so the
/// summary's detections, switches and final controller come from here, not from the rows.
/// Preallocated; beyond its capacity an event is counted in `dropped` (the paper's scenarios
/// make a few dozen).
#[derive(Debug, Clone, Default, Serialize)]
pub struct EventLog {
    #[serde(skip)]
    pub events: Vec<(u64, Event)>,
    /// Events not kept (the log was full).
    pub dropped: u64,
    /// The active controller (0-based) after the last tick stepped or filled.
    #[serde(skip)]
    pub final_active: Option<usize>,
}

/// Whether the summary reports `e` (and [`EventLog`] keeps it): detections, switches,
/// prunings, acceptances.
pub fn reported(e: &Event) -> bool {
    matches!(
        e,
        Event::Detected { .. }
            | Event::Switched { .. }
            | Event::Pruned { .. }
            | Event::Accepted { .. }
    )
}

impl EventLog {
    /// Room for this many events before any is dropped.
    pub const DEFAULT_CAPACITY: usize = 16_384;

    pub fn with_capacity(n: usize) -> EventLog {
        EventLog {
            events: Vec::with_capacity(n),
            dropped: 0,
            final_active: None,
        }
    }

    /// The tick's events that the summary reports (detections, switches, prunings,
    /// acceptances) and its active controller (never allocates: full means dropped).
    pub fn record<const N: usize>(&mut self, t: &SupervisorTick<N>) {
        for e in &t.events[..t.n_events] {
            if !reported(e) {
                continue;
            }
            if self.events.len() < self.events.capacity() {
                self.events.push((t.tick, *e));
            } else {
                self.dropped += 1;
            }
        }
        self.final_active = Some(t.active);
    }
}

/// Why the supervisor process stopped. It never waits on the bank (torques are only timed
/// here), so a dead bank is the plant's to detect: no variant for it.
#[derive(Debug)]
pub enum ProcessError {
    Port(PortError),
    /// The strategy could not be built.
    Strategy(String),
    /// No state sample within the peer timeout. Carries what the supervisor counted.
    PlantGone {
        after_seq: Option<u64>,
        waited_ms: u64,
        report: Box<SupervisorReport>,
    },
    NotConnected {
        topic: &'static str,
    },
}

impl std::fmt::Display for ProcessError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ProcessError::Port(e) => write!(f, "{e}"),
            ProcessError::Strategy(e) => write!(f, "{e}"),
            ProcessError::PlantGone {
                after_seq,
                waited_ms,
                ..
            } => {
                write!(
                    f,
                    "no state sample for {waited_ms} ms {}: the plant is gone",
                    crate::guard::after(*after_seq)
                )
            }
            ProcessError::NotConnected { topic } => {
                write!(f, "topic {topic}: peers did not connect in time")
            }
        }
    }
}

impl std::error::Error for ProcessError {}

impl ProcessError {
    /// What the supervisor counted before the error, where the error keeps it.
    pub fn report(&self) -> Option<&SupervisorReport> {
        match self {
            ProcessError::PlantGone { report, .. } => Some(report),
            _ => None,
        }
    }
}

impl From<PortError> for ProcessError {
    fn from(e: PortError) -> Self {
        ProcessError::Port(e)
    }
}

fn event_bits(events: &[Event]) -> u32 {
    events.iter().fold(0, |acc, e| {
        acc | match e {
            Event::Detected { .. } => EVENT_DETECTED,
            Event::Switched { .. } => EVENT_SWITCHED,
            Event::Pruned { .. } => EVENT_PRUNED,
            Event::Accepted { .. } => EVENT_ACCEPTED,
            Event::Rejected { .. } => EVENT_REJECTED,
            Event::Premise { .. } => EVENT_PREMISE,
            Event::Exhausted { .. } => EVENT_EXHAUSTED,
        }
    })
}

fn emit<const N: usize>(
    timing: &Timing,
    rows: &Producer<Row<N>>,
    report: &mut SupervisorReport,
    row: Row<N>,
) {
    report.events.record(&row.node);
    // Lockstep may wait for room: not off-CPU time.
    if !blocking(|| crate::plant::offer(rows, timing.mode, row)) {
        report.rows_dropped += 1;
    }
}

/// What the plant applied over the previous tick, from the state sample's flags.
fn prev_torque(flags: u32) -> PrevTorque {
    if flags & FLAG_SAFE_STATE != 0 {
        PrevTorque::Zero
    } else if flags & FLAG_HELD_TORQUE != 0 {
        PrevTorque::Held
    } else {
        PrevTorque::Commanded
    }
}

/// Runs the supervisor until the plant's final sample (or a stop signal). `make` builds the
/// node from the initial controller (the bank's, when this supervisor re-attaches). `status`
/// receives the loop's numbers once per tick (active controller, V_active and the threshold
/// of law (6), fault episodes, late ticks) for the status thread.
#[allow(clippy::too_many_arguments)] // the process's whole context, passed once by its main
pub fn run<const N: usize, M: PlantModel<N>>(
    timing: &Timing,
    bank: &Bank<N>,
    initial: usize,
    make: impl FnOnce(usize) -> Result<SupervisorNode<N, M>, String>,
    guards: Guards,
    ports: &Ports,
    recorders: &mut [LatencyHistogram; 3],
    rows: &Producer<Row<N>>,
    status: &StatusBoard,
) -> Result<SupervisorReport, ProcessError> {
    let mut states = ports.subscriber::<StateSample>()?;
    let mut torques = ports.subscriber::<TorqueSample>()?;
    let mut commands = ports.publisher::<Command>()?;
    let t_connect = monotonic_ns() + timing.connect_timeout_ns;
    while states.publisher_count() < 1
        || torques.publisher_count() < 1
        || commands.subscriber_count() < 1
    {
        if monotonic_ns() > t_connect {
            return Err(ProcessError::NotConnected {
                topic: "state/torque/command",
            });
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    // Re-attach: if the bank is already publishing (a supervisor restarted mid-run), start
    // from the controller it runs, so the restart causes no switch. A fresh run has no torque
    // sample yet: the plant's handshake waits for this supervisor's first command.
    let mut initial = initial;
    let mut reattached_to = None;
    let probe_until = monotonic_ns() + 20 * timing.period_ns();
    let mut latest = None;
    while let Some(t) = torques.wait_windowed(&timing.wait, None, probe_until)? {
        latest = Some(t);
        if let Some(newer) = torques.latest()? {
            latest = Some(newer);
            break;
        }
    }
    if let Some(t) = latest {
        if t.seq > 0 && (t.active as usize) < bank.len() {
            initial = t.active as usize;
            reattached_to = Some(t.active + 1);
            // Before the loop: a killed supervisor leaves no report, so say it now.
            eprintln!(
                "supervisor: re-attached to controller {} (bank's torque sample of tick {})",
                t.active + 1,
                t.seq
            );
        }
    }
    let mut node = make(initial).map_err(ProcessError::Strategy)?;
    let mut report = SupervisorReport {
        reattached_to,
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
        unseen: UnseenLog::with_capacity(UnseenLog::DEFAULT_CAPACITY, UnseenLog::THRESHOLD_NS),
        events: EventLog::with_capacity(EventLog::DEFAULT_CAPACITY),
        ..Default::default()
    };
    let [compute, hop_state, hop_torque] = recorders;

    // The next tick this supervisor expects (None until the first state sample).
    let mut expected: Option<u64> = None;
    let mut last_x = [0.0; N];
    let mut guard = StateGuard::new(guards).with_dim(N);
    let mut next_rotation = 0u64;
    let rotation_every = (timing.rate_hz as u64).max(1);
    // Fault episodes opened so far (rising edges of the strategy's open episode).
    let mut episodes = 0u32;
    let mut in_episode = false;
    // The grid instant of the next tick (realtime, once known): a polling window opens
    // shortly before it.
    let mut next_grid_ns = 0u64;
    let mut meter = OffCpu::new();
    report.off_cpu.fifo = runtime::rt::current_policy().is_fifo();
    report.late_wakes.fifo = report.off_cpu.fifo;
    report.unseen.fifo = report.off_cpu.fifo;
    report.unseen.alone = !runtime::offcpu::yields_hand_over();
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
        let after_seq = expected.and_then(|e| e.checked_sub(1));
        let timeout_ns = timing.state_timeout_ns(after_seq);
        let Some(first) =
            states.wait_windowed(&timing.wait, window_end, monotonic_ns() + timeout_ns)?
        else {
            if signals::stop_requested() {
                break;
            }
            return Err(ProcessError::PlantGone {
                after_seq,
                waited_ms: timeout_ns / 1_000_000,
                report: Box::new(report),
            });
        };
        // Every sample through the guard; serve the newest sound one (realtime: fell behind).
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
        let unseen_ns = runtime::offcpu::picked_up(s.t_pub_ns, t_recv);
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

        // Ticks never seen: time advances in the node, nothing is judged (at most the
        // guard's `max_gap`).
        let first = *expected.get_or_insert(s.seq);
        report.first_tick.get_or_insert(first);
        for missed in first..s.seq {
            let t = *node.skip(missed);
            report.ticks_filled += 1;
            report.late.record(LateKind::StateMissed, missed);
            emit(
                timing,
                rows,
                &mut report,
                Row {
                    x: last_x,
                    node: t,
                    compute_ns: 0,
                },
            );
        }
        let finite = verdict == Verdict::Accept;
        let t0 = monotonic_ns();
        let tick = if finite {
            *node.step(
                s.seq,
                &SVector::<f64, N>::from(state::<N>(&s.x)),
                prev_torque(s.flags),
            )
        } else {
            // Rejected (counted by the guard) and treated as a missing sample: never judged.
            report.late.record(LateKind::StateMissed, s.seq);
            *node.skip(s.seq)
        };
        let t1 = monotonic_ns();
        compute.record(t1.saturating_sub(t0));
        commands.send(&Command {
            seq: s.seq,
            t_state_ns: s.t_pub_ns,
            t_recv_ns: t_recv,
            t_pub_ns: monotonic_ns(),
            x: padded(&tick.seen).0,
            active: tick.active as u32,
            event: event_bits(&tick.events[..tick.n_events]),
            flags: 0,
            dim: N as u32,
        })?;
        // Visible to the bank by now (the latest instant it became so: a stop inside the
        // send makes it late too).
        let t_sent = monotonic_ns();
        crate::hand_over(timing, report.off_cpu.fifo);
        report.commands_published += 1;
        // Tick 0 is the handshake, judged by the connect timeout.
        if timing.mode == Mode::Realtime && report.unseen.alone && s.seq > 0 {
            // The bank's deadline for this command (`bank::run`; a bank degraded by this
            // supervisor's absence waits less, which only makes this lenient).
            let due = s.t_pub_ns + timing.command_deadline_ns;
            let late = t_sent.saturating_sub(due);
            // The pickup to the send takes a few microseconds.
            let after = t_sent.saturating_sub(t_recv);
            let threshold = report.unseen.threshold_ns;
            let (unseen, off_after) = if late > 0 || unseen_ns >= threshold || after >= threshold {
                // The rare tick worth the thread's CPU clock: both parts within what the
                // span lost off the CPU (interrupt time is the thread's there).
                match meter.off_so_far(t_sent) {
                    Some([total, outside]) => {
                        let unseen = unseen_ns.min(total);
                        (unseen, outside.min(after).min(total - unseen))
                    }
                    None => (0, 0),
                }
            } else {
                (unseen_ns, 0)
            };
            report.unseen.record(s.seq, unseen, off_after, late);
        }
        // The bank's torque samples: only their transport is measured here (the costs use
        // the node's own candidates).
        while let Some(t) = torques.try_recv()? {
            report.torques_received += 1;
            hop_torque.record(monotonic_ns().saturating_sub(t.t_pub_ns));
        }
        if finite {
            last_x = state::<N>(&s.x);
        }
        emit(
            timing,
            rows,
            &mut report,
            Row {
                x: last_x,
                node: tick,
                compute_ns: if finite { t1.saturating_sub(t0) } else { 0 },
            },
        );
        expected = Some(s.seq + 1);
        let now_in_episode = node.strategy().in_episode();
        episodes += u32::from(now_in_episode && !in_episode);
        in_episode = now_in_episode;
        status.publish(&LoopStatus {
            tick: s.seq + 1,
            active: tick.active as u32,
            episodes,
            in_episode,
            v_active: tick.v[tick.active],
            threshold: tick.threshold,
            late: LoopStatus::late_of(&report.late),
            ..LoopStatus::default()
        });
        if report.commands_published >= next_rotation {
            // The hand-over to the writer never waits (`runtime::spsc`): the loop's own time.
            for r in [&mut *compute, &mut *hop_state, &mut *hop_torque] {
                r.rotate(t1);
            }
            next_rotation = report.commands_published + rotation_every;
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use supervisor::algorithm::Why;

    const EXHAUSTED: Event = Event::Exhausted {
        sigma_f: 0,
        held: 0,
        cost: 0.0,
    };

    fn tick(k: u64, active: usize, events: &[Event]) -> SupervisorTick {
        let mut t = SupervisorTick {
            tick: k,
            seen: [0.0; 4],
            active,
            v: [0.0; supervisor::bank::MAX_CONTROLLERS],
            threshold: 0.0,
            torque: 0.0,
            events: [EXHAUSTED; supervisor::algorithm::MAX_EVENTS],
            n_events: events.len(),
            window_ticks: 0,
            judged: true,
        };
        t.events[..events.len()].copy_from_slice(events);
        t
    }

    /// The log keeps the summary's events in order, skips the others, counts what does not
    /// fit, never grows, and remembers the last active controller.
    #[test]
    fn the_event_log_keeps_what_the_summary_reports_and_counts_the_rest() {
        let detected = Event::Detected {
            controller: 4,
            v: 1.0,
            threshold: 0.5,
        };
        let switched = Event::Switched {
            to: 1,
            why: Why::Detected,
            step: 1,
            dwell_ticks: Some(30),
        };
        let mut log = EventLog::with_capacity(2);
        let cap = log.events.capacity();
        log.record(&tick(7, 4, &[]));
        assert_eq!((log.events.len(), log.final_active), (0, Some(4)));
        log.record(&tick(8, 1, &[detected, EXHAUSTED, switched]));
        assert_eq!(log.events, [(8, detected), (8, switched)]);
        log.record(&tick(9, 2, &[switched]));
        assert_eq!(log.events.len(), 2);
        assert_eq!(log.events.capacity(), cap);
        assert_eq!((log.dropped, log.final_active), (1, Some(2)));
    }
}
