//! The supervisor process: detector and Algorithm 1 or 2 on every state sample; writes the
//! run's trajectory.csv, summary.json and its part of run.mcap (`supervisor.mcap`) from a
//! writer thread (SCHED_OTHER, off the loop).
//! Cycle: `executor/src/supervise.rs`.

use std::sync::Arc;

use executor::supervise;
use nalgebra::SVector;
use plant_emulator::PlantFile;
use protocol::status::StatusBoard;
use record::trajectory::{self, Writer};
use record::Summary;
use supervisor::node::SupervisorNode;

use super::Setup;

/// Who the supervisor waits for: the plant's states, the bank's torques and its commands'
/// reader.
const PEERS: &str = "plant-emulator and controller-bank";
use crate::scenario::Scenario;
use crate::sim::{self, onset_tick, Row, Tracker};

pub fn run<const N: usize, M: PlantFile<N>>(setup: &Setup<N, M>) -> Result<(), String> {
    let sc = setup.scenario.clone();
    let ports = setup.ports()?;
    let (writer, mut recorders) = setup.telemetry(supervise::STREAMS)?;
    setup.announce(PEERS);
    let board = Arc::new(StatusBoard::new());
    let status = super::status::start(
        setup,
        board.clone(),
        writer.last_intervals(),
        [(0, "supervisor_compute"), (1, "hop_plant_to_supervisor")],
    );
    let (tx, rx) = runtime::spsc::channel::<supervise::Row<N>>(4096);
    let out = setup.out.clone();
    let dt = setup.timing.dt();
    let ticks = setup.timing.ticks;
    let scw = sc.clone();
    let part = if setup.mcap {
        let path = setup.out.join(crate::recording::SUPERVISOR_PART);
        Some(crate::recording::SupervisorPart::create(&path, &sc)?)
    } else {
        None
    };
    // SCHED_OTHER (the loop may be SCHED_FIFO) and sleeping between drains.
    let writer_thread = runtime::rt::spawn_other("trajectory-writer", move || {
        write_rows(&scw, &out, dt, &rx, part)
    });
    // Alone on its CPU, its poll loop's yields hand the CPU to nobody: a stop while it polls
    // is off-CPU time, not blocking.
    runtime::offcpu::set_yields_hand_over(
        setup.timing.mode != protocol::timing::Mode::Realtime
            || !sc.runtime.own_cpu(crate::runconfig::Role::Supervisor),
    );
    let result = supervise::run(
        &setup.timing,
        &sc.bank,
        sc.supervisor.initial,
        |initial| {
            let strategy = sc.strategy(None, Some(initial))?;
            SupervisorNode::new(
                strategy,
                &sc.bank,
                &sc.plant,
                sc.observer.as_ref(),
                sc.torque_limit(),
            )
        },
        sc.guards(&setup.timing),
        &ports,
        &mut recorders,
        &tx,
        &board,
    );
    status.finish(result.is_ok());
    drop(tx);
    let seen = writer_thread
        .map_err(|e| format!("trajectory writer: {e}"))?
        .join()
        .map_err(|_| "writer thread panicked".to_string())??;
    let report = match &result {
        Ok(r) => Some(r),
        Err(e) => e.report(),
    };
    let (seen, part) = seen.take_part();
    match part.map(|p| p.finish(report.map(|r| &r.events))) {
        Some(Ok(n)) if n > 0 => eprintln!(
            "supervisor: {n} event(s) of dropped rows written to {} from the loop's log",
            crate::recording::SUPERVISOR_EVENTS_PART
        ),
        Some(Err(e)) => eprintln!("supervisor: warning: {e}"),
        _ => {}
    }
    if let Some(r) = report.filter(|r| r.events.dropped > 0 && r.rows_dropped > 0) {
        eprintln!(
            "supervisor: warning: the loop's event log was full ({} events not kept) and {} rows \
             were dropped: run.mcap's /events may lack some of theirs",
            r.events.dropped, r.rows_dropped
        );
    }
    summarize(&sc, seen, report, ticks)
        .write(&setup.out.join("summary.json"))
        .map_err(|e| e.to_string())?;
    drop(ports);
    if let Ok(r) = &result {
        let what = format!(
            "{} commands published, {} ticks filled, {} states rejected",
            r.commands_published, r.ticks_filled, r.states_rejected
        );
        super::print_end(setup, &what, &r.late);
    }
    match result {
        Ok(r) => super::finish(setup, writer, recorders, Ok(r)),
        Err(e @ supervise::ProcessError::NotConnected { .. }) => {
            super::finish_unconnected::<supervise::SupervisorReport, _, _, _>(
                setup,
                writer,
                recorders,
                &e.to_string(),
                PEERS,
                &[
                    "trajectory.csv",
                    "summary.json",
                    crate::recording::SUPERVISOR_PART,
                ],
            )
        }
        // A peer gone: the counters up to then stay in the report.
        Err(e) => {
            let counters = e.report().cloned();
            super::finish_with(setup, writer, recorders, counters, Some(e.to_string()))
        }
    }
}

/// What the writer saw of the rows: the tracker fed with them, how many, the last active
/// controller; and the MCAP part, closed once the loop's event log is known.
struct Seen<const N: usize> {
    tracker: Tracker<N>,
    rows: u64,
    last_active: usize,
    part: Option<crate::recording::SupervisorPart>,
}

impl<const N: usize> Seen<N> {
    fn take_part(mut self) -> (Seen<N>, Option<crate::recording::SupervisorPart>) {
        let p = self.part.take();
        (self, p)
    }
}

/// The summary: the state figures from the rows the writer saw; the events, the final
/// controller and the tick count from the loop's own log when the loop left a report (rows
/// may have been dropped in real time, events never are).
fn summarize<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    seen: Seen<N>,
    report: Option<&supervise::SupervisorReport>,
    ticks: u64,
) -> Summary {
    let Seen {
        mut tracker,
        rows,
        last_active,
        ..
    } = seen;
    let Some(r) = report else {
        return tracker.finish(sc, sc.choice, last_active, rows.min(ticks));
    };
    // The loop's log, unless it overflowed while the rows were complete.
    if r.events.dropped == 0 || r.rows_dropped > 0 {
        tracker.forget_events();
        for (k, e) in &r.events.events {
            tracker.event(*k, e);
        }
    }
    let final_active = r.events.final_active.unwrap_or(last_active);
    // A supervisor that re-attached mid-run saw the ticks from its first one on.
    let seen_to = r.first_tick.unwrap_or(0) + rows + r.rows_dropped;
    let mut summary = tracker.finish(sc, sc.choice, final_active, seen_to.min(ticks));
    summary.rows_dropped = r.rows_dropped;
    summary
}

/// The writer thread: trajectory.csv row by row and the summary's tracker, until the loop
/// drops its sender.
fn write_rows<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    out: &std::path::Path,
    dt: f64,
    rx: &runtime::spsc::Consumer<supervise::Row<N>>,
    mut part: Option<crate::recording::SupervisorPart>,
) -> Result<Seen<N>, String> {
    let path = out.join("trajectory.csv");
    let file = std::fs::File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut w = Writer::new(file, sim::trajectory_layout(sc), &path).map_err(|e| e.to_string())?;
    let m = sc.bank.len();
    let every = sc.record_every();
    let mut tracker = Tracker::new(sc, dt);
    let onset = onset_tick(sc);
    let mut rows = 0u64;
    let mut last_active = sc.supervisor.initial;
    // Polls every 10 ms instead of blocking per row: a blocked receiver would be woken by
    // every send, a context switch per tick on the loop's core. Flushed after every drain,
    // so a killed supervisor loses at most ~10 ms of rows.
    loop {
        let mut disconnected = false;
        loop {
            let r = match rx.try_pop() {
                Ok(r) => r,
                Err(runtime::spsc::TryPop::Empty) => break,
                Err(runtime::spsc::TryPop::Disconnected) => {
                    disconnected = true;
                    break;
                }
            };
            let n = &r.node;
            for e in &n.events[..n.n_events] {
                tracker.event(n.tick, e);
            }
            let x = SVector::<f64, N>::from(r.x);
            tracker.sample(n.tick >= onset, &x, n.active, n.tick);
            let row = Row {
                tick: n.tick,
                time_s: n.tick as f64 * dt,
                x: r.x,
                active: n.active,
                v: n.v,
                threshold: n.threshold,
                torque: n.torque,
            };
            if trajectory::keep_row(n.tick, every) {
                w.write(&row.record(m)).map_err(|e| e.to_string())?;
            }
            rows += 1;
            last_active = n.active;
            // A recording that cannot be written stops; trajectory.csv and the summary go on.
            if let Some(p) = part.as_mut() {
                if let Err(e) = p.row(&r) {
                    eprintln!(
                        "supervisor: warning: {e}; run.mcap stops at tick {}",
                        n.tick
                    );
                    part = None;
                }
            }
        }
        w.flush().map_err(|e| e.to_string())?;
        if disconnected {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    w.flush().map_err(|e| e.to_string())?;
    Ok(Seen {
        tracker,
        rows,
        last_active,
        part,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use supervisor::algorithm::{Event, Why};

    fn scenario() -> Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config/scenarios/paper-case1.toml");
        Scenario::load(&path).unwrap()
    }

    /// A writer that fell behind saw neither the detection nor the switch, nor the last rows:
    /// the summary still has them, from the loop's log, and says how many rows it lacks.
    #[test]
    fn events_and_ticks_come_from_the_loop_when_rows_were_dropped() {
        let sc = scenario();
        let dt = 1.0 / sc.rate_hz;
        // The controller of the scenario's fault, and one that is not.
        let right = sc.fault.unwrap().mode;
        let wrong = (right + 1) % sc.bank.len();
        let seen = Seen {
            tracker: Tracker::new(&sc, dt),
            rows: 4_000,
            last_active: wrong,
            part: None,
        };
        let mut report = supervise::SupervisorReport {
            events: supervise::EventLog::with_capacity(4),
            rows_dropped: 2_000,
            ..Default::default()
        };
        let detected = Event::Detected {
            controller: wrong,
            v: 1.0,
            threshold: 0.5,
        };
        let switched = Event::Switched {
            to: right,
            why: Why::Detected,
            step: 1,
            dwell_ticks: Some(30),
        };
        report.events.events.push((1_929, detected));
        report.events.events.push((1_929, switched));
        report.events.final_active = Some(right);

        let s = summarize(&sc, seen, Some(&report), 6_000);
        assert_eq!(s.detections, 1);
        assert_eq!(s.detection_ticks, [1_929]);
        assert_eq!(s.detection_time_s, Some(1_929.0 * dt));
        assert_eq!(s.switches.len(), 1);
        assert_eq!(s.switches[0].controller, sc.bank.controllers[right].name);
        assert_eq!(s.final_controller, sc.bank.controllers[right].name);
        assert!(s.final_controller_matches_fault);
        assert_eq!(s.ticks, 6_000);
        assert_eq!(s.rows_dropped, 2_000);
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"rows_dropped\":2000"), "{json}");

        // A log that overflowed while every row reached the writer: the writer's events. A
        // supervisor that re-attached at tick 1 000 counts the run's ticks from its start.
        let mut tracker = Tracker::new(&sc, dt);
        tracker.event(1_929, &detected);
        tracker.event(1_930, &detected);
        let seen = Seen {
            tracker,
            rows: 4_000,
            last_active: right,
            part: None,
        };
        report.rows_dropped = 0;
        report.events.dropped = 1;
        report.first_tick = Some(1_000);
        let s = summarize(&sc, seen, Some(&report), 6_000);
        assert_eq!(s.detection_ticks, [1_929, 1_930]);
        assert!(s.switches.is_empty());
        assert_eq!((s.ticks, s.rows_dropped), (5_000, 0));

        // No report (a peer gone without one): what the rows said, and no `rows_dropped` key.
        let seen = Seen {
            tracker: Tracker::new(&sc, dt),
            rows: 4_000,
            last_active: wrong,
            part: None,
        };
        let s = summarize(&sc, seen, None, 6_000);
        assert_eq!((s.detections, s.ticks, s.rows_dropped), (0, 4_000, 0));
        assert!(!s.final_controller_matches_fault);
        assert!(!serde_json::to_string(&s).unwrap().contains("rows_dropped"));
    }
}
