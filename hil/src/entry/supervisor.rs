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
        write_rows(&scw, &out, dt, ticks, &rx, part)
    });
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
    let summary = writer_thread
        .map_err(|e| format!("trajectory writer: {e}"))?
        .join()
        .map_err(|_| "writer thread panicked".to_string())??;
    summary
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

/// The writer thread: trajectory.csv row by row and the summary's tracker, until the loop
/// drops its sender.
fn write_rows<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    out: &std::path::Path,
    dt: f64,
    ticks: u64,
    rx: &runtime::spsc::Consumer<supervise::Row<N>>,
    mut part: Option<crate::recording::SupervisorPart>,
) -> Result<Summary, String> {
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
    if let Some(Err(e)) = part.map(|p| p.finish()) {
        eprintln!("supervisor: warning: {e}");
    }
    Ok(tracker.finish(sc, sc.choice, last_active, rows.min(ticks)))
}
