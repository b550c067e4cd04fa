//! The supervisor process's cycle: the supervision [`Strategy`] (Algorithm 1, 2 or the
//! standard FI baseline) on every state sample.
//!
//! Per state sample k: `Strategy::step(x_k)` decides the controller for `[t_k, t_k+1)` and
//! `Command{seq k}` goes to the bank, so a switch takes effect on torque k itself: zero ticks of
//! extra delay, as in the paper. Then the bank's `TorqueSample{seq k}` (every candidate
//! `u_i(x_k)`) goes into the costs `J_i` used from tick k+1 on (lockstep waits for it; realtime
//! waits until the plant's torque deadline and counts a missing one).
//!
//! Realtime gaps (state samples the supervisor never saw) advance the state machine's clock
//! without judging stale data (`Supervisor::skip_tick`), so a dwell counted in ticks never lasts
//! longer in time than (14) allows; each filled tick is counted. Every state sample passes the
//! [`guard`](super::guard) first: a repeated, reordered or implausible sequence number or a clock
//! going backwards is ignored (a repeat must not step the state machine's clock twice, which
//! would end a dwell early); a NaN, infinite or out-of-range state is treated as a missing
//! sample (never judged). Both are counted per kind.
//!
//! Telemetry rows (state, V_i, threshold, torque, events) leave through a bounded crossbeam
//! channel to a writer thread: lockstep blocks on it (every row, deterministic), realtime never
//! blocks and counts what it drops.

use crossbeam_channel::Sender;
use nalgebra::Vector4;
use runtime::clock::monotonic_ns;
use runtime::ports::{PortError, Ports, Topic};
use runtime::samples::{
    Command, StateSample, TorqueSample, EVENT_ACCEPTED, EVENT_DETECTED, EVENT_EXHAUSTED,
    EVENT_PREMISE, EVENT_PRUNED, EVENT_REJECTED, EVENT_SWITCHED, FLAG_LAST,
};
use runtime::signals;
use runtime::telemetry::Recorder;
use runtime::timing::{Mode, Timing};
use serde::Serialize;

use super::guard::{Guards, Rejections, StateGuard, Verdict};
use crate::algorithm::{Event, MAX_EVENTS};
use crate::bank::{Bank, MAX_CONTROLLERS};
use crate::strategy::Strategy;

/// The supervisor's latency streams, in this order.
pub const STREAMS: [&str; 3] = [
    "supervisor_compute",
    "hop_plant_to_supervisor",
    "hop_bank_to_supervisor",
];

/// One tick as the supervisor saw it, for the trajectory and the summary.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    pub tick: u64,
    pub x: [f64; 4],
    pub active: usize,
    pub v: [f64; MAX_CONTROLLERS],
    pub threshold: f64,
    /// The torque the bank published for this tick (NaN if it never arrived).
    pub torque: f64,
    pub events: [Event; MAX_EVENTS],
    pub n_events: usize,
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
    /// Torque samples that did not arrive in time for the cost (realtime).
    pub costs_missing: u64,
    pub commands_published: u64,
    pub rows_dropped: u64,
    pub saw_last: bool,
    /// This supervisor joined a running loop: the controller it found active (1-based),
    /// read from the bank's torque samples.
    pub reattached_to: Option<u32>,
    /// The first tick this supervisor saw.
    pub first_tick: Option<u64>,
}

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
    BankGone {
        seq: u64,
        waited_ms: u64,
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
                    "no state sample for {waited_ms} ms after seq {after_seq:?}: the plant is gone"
                )
            }
            ProcessError::BankGone { seq, waited_ms } => {
                write!(f, "no torque sample for tick {seq} within {waited_ms} ms: the controller bank is gone")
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

struct Loop<'a> {
    timing: &'a Timing,
    sup: Strategy,
    m: usize,
    rows: &'a Sender<Row>,
    report: SupervisorReport,
}

impl Loop<'_> {
    fn emit(&mut self, row: Row) {
        match self.timing.mode {
            Mode::Lockstep => {
                if self.rows.send(row).is_err() {
                    self.report.rows_dropped += 1;
                }
            }
            Mode::Realtime => {
                if self.rows.try_send(row).is_err() {
                    self.report.rows_dropped += 1;
                }
            }
        }
    }

    /// A tick never seen: time advances in the state machine, nothing is judged (see
    /// `Supervisor::skip_tick`). The row repeats the last state, flagged by a NaN torque.
    fn skip(&mut self, tick: u64, last_x: &Vector4<f64>) -> Row {
        let d = self.sup.skip_tick();
        let mut events = [Event::Detected {
            controller: 0,
            v: 0.0,
            threshold: 0.0,
        }; MAX_EVENTS];
        events[..d.events.len()].copy_from_slice(d.events);
        let n_events = d.events.len();
        let active = d.active;
        let v = [f64::NAN; MAX_CONTROLLERS];
        Row {
            tick,
            x: (*last_x).into(),
            active,
            v,
            threshold: f64::NAN,
            torque: f64::NAN,
            events,
            n_events,
        }
    }

    /// Steps the state machine on `x` as tick `tick`; returns the row (torque pending).
    fn step(&mut self, tick: u64, x: &Vector4<f64>) -> Row {
        let d = self.sup.step(x);
        let mut events = [Event::Detected {
            controller: 0,
            v: 0.0,
            threshold: 0.0,
        }; MAX_EVENTS];
        events[..d.events.len()].copy_from_slice(d.events);
        let n_events = d.events.len();
        let active = d.active;
        let mut v = [0.0; MAX_CONTROLLERS];
        v[..self.m].copy_from_slice(self.sup.lyapunov_values());
        Row {
            tick,
            x: (*x).into(),
            active,
            v,
            threshold: self.sup.threshold(),
            torque: f64::NAN,
            events,
            n_events,
        }
    }
}

/// Runs the supervisor until the plant's final sample (or a stop signal).
#[allow(clippy::too_many_arguments)] // the process's whole context, passed once by its main
pub fn run(
    timing: &Timing,
    bank: &Bank,
    initial: usize,
    make: impl FnOnce(usize) -> Result<Strategy, String>,
    guards: Guards,
    ports: &Ports,
    recorders: &mut [Recorder; 3],
    rows: &Sender<Row>,
) -> Result<SupervisorReport, ProcessError> {
    let mut states = ports.subscriber::<StateSample>(Topic::State)?;
    let mut torques = ports.subscriber::<TorqueSample>(Topic::Torque)?;
    let mut commands = ports.publisher::<Command>(Topic::Command)?;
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
    while let Some(t) = torques.wait(&timing.wait, Some(probe_until))? {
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
    let sup = make(initial).map_err(ProcessError::Strategy)?;
    let report = SupervisorReport {
        reattached_to,
        ..Default::default()
    };
    let mut lp = Loop {
        timing,
        sup,
        m: bank.len(),
        rows,
        report,
    };
    let [compute, hop_state, hop_torque] = recorders;

    // The next tick this supervisor expects (None until the first state sample).
    let mut expected: Option<u64> = None;
    let mut last_x = Vector4::zeros();
    let mut guard = StateGuard::new(guards);
    let mut next_rotation = 0u64;
    let rotation_every = (timing.rate_hz as u64).max(1);
    loop {
        if signals::stop_requested() {
            break;
        }
        let Some(first) =
            states.wait(&timing.wait, Some(monotonic_ns() + timing.peer_timeout_ns))?
        else {
            if signals::stop_requested() {
                break;
            }
            return Err(ProcessError::PlantGone {
                after_seq: expected.and_then(|e| e.checked_sub(1)),
                waited_ms: timing.peer_timeout_ns / 1_000_000,
                report: Box::new(lp.report),
            });
        };
        // Every sample through the guard; serve the newest sound one (realtime: fell behind).
        let mut served: Option<(StateSample, Verdict)> = None;
        let mut next_sample = Some(first);
        while let Some(s) = next_sample {
            lp.report.states_received += 1;
            match guard.check(&s) {
                Verdict::BadHeader => {}
                v => {
                    if served.is_some() {
                        lp.report.states_skipped += 1;
                    }
                    served = Some((s, v));
                }
            }
            if served.is_some_and(|(s, _)| s.flags & FLAG_LAST != 0) {
                break;
            }
            next_sample = match timing.mode {
                Mode::Realtime => states.try_recv()?,
                Mode::Lockstep => None,
            };
        }
        lp.report.states_rejected = guard.counts.rejected();
        lp.report.rejections = guard.counts;
        let Some((s, verdict)) = served else {
            continue;
        };
        let t_recv = monotonic_ns();
        hop_state.record(t_recv.saturating_sub(s.t_pub_ns));

        if s.flags & FLAG_LAST != 0 {
            lp.report.saw_last = true;
            break;
        }

        // Ticks never seen: step the last sample again so dwells keep their length in time
        // (at most the guard's `max_gap`).
        let first = *expected.get_or_insert(s.seq);
        lp.report.first_tick.get_or_insert(first);
        let mut next = first;
        while next < s.seq {
            let row = lp.skip(next, &last_x);
            lp.report.ticks_filled += 1;
            lp.emit(row);
            next += 1;
        }
        let finite = verdict == Verdict::Accept;
        let x = if finite { Vector4::from(s.x) } else { last_x };
        let t0 = monotonic_ns();
        let row = if finite {
            lp.step(s.seq, &x)
        } else {
            // Rejected (counted by the guard) and treated as a missing sample: never judged.
            lp.skip(s.seq, &last_x)
        };
        let t1 = monotonic_ns();
        compute.record(t1.saturating_sub(t0));
        commands.send(&Command {
            seq: s.seq,
            t_state_ns: s.t_pub_ns,
            t_recv_ns: t_recv,
            t_pub_ns: monotonic_ns(),
            active: row.active as u32,
            event: event_bits(&row.events[..row.n_events]),
            flags: 0,
            _pad: 0,
        })?;
        lp.report.commands_published += 1;

        // The bank's answer for this tick: every candidate u_i(x_k) into the costs J_i, and
        // the torque into the row. Realtime waits no longer than the plant does.
        let deadline = match timing.mode {
            Mode::Lockstep => monotonic_ns() + timing.peer_timeout_ns,
            Mode::Realtime => s.t_pub_ns + timing.torque_deadline_ns,
        };
        let mut row = row;
        let mut found = None;
        while let Some(t) = torques.wait(&timing.wait, Some(deadline))? {
            lp.report.torques_received += 1;
            if t.seq == row.tick {
                hop_torque.record(monotonic_ns().saturating_sub(t.t_pub_ns));
                found = Some(t);
                break;
            }
        }
        match found {
            Some(t) => {
                lp.sup
                    .add_cost_sample(x.norm_squared(), &t.candidates[..lp.m]);
                row.torque = t.torque;
            }
            None if timing.mode == Mode::Lockstep && !signals::stop_requested() => {
                return Err(ProcessError::BankGone {
                    seq: row.tick,
                    waited_ms: timing.peer_timeout_ns / 1_000_000,
                });
            }
            None => lp.report.costs_missing += 1,
        }
        lp.emit(row);
        last_x = x;
        expected = Some(s.seq + 1);
        if lp.report.commands_published >= next_rotation {
            for r in [&mut *compute, &mut *hop_state, &mut *hop_torque] {
                r.rotate(t1);
            }
            next_rotation = lp.report.commands_published + rotation_every;
        }
    }
    Ok(lp.report)
}
