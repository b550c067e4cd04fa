//! The supervisor process: detector and Algorithm 1 or 2 on every state sample; writes the
//! run's trajectory.csv and summary.json from a writer thread.
//! Cycle: `supervisor/src/process/supervise.rs`.

use std::io::Write;
use std::process::ExitCode;

use clap::Parser;
use hil::process::{self, ProcessArgs};
use hil::runconfig::Role;
use hil::sim::{onset_tick, Row, Tracker};
use hil::summary;
use nalgebra::Vector4;
use supervisor::process::supervise;

fn main() -> ExitCode {
    runtime::lifeline::die_with_parent();
    let args = ProcessArgs::parse();
    let setup = match process::setup(Role::Supervisor, &args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("supervisor: error: {e}");
            return ExitCode::from(2);
        }
    };
    let run = || -> Result<(), String> {
        let sc = setup.scenario.clone();
        let ports = setup.ports()?;
        let (writer, mut recorders) = setup.telemetry(supervise::STREAMS)?;
        let (tx, rx) = crossbeam_channel::bounded::<supervise::Row>(4096);
        let out = setup.out.clone();
        let dt = setup.timing.dt();
        let choice = sc.choice;
        let ticks = setup.timing.ticks;
        let scw = sc.clone();
        // The writer: trajectory.csv row by row, and the summary's tracker.
        let writer_thread =
            std::thread::spawn(move || -> Result<(summary::Summary, u64), String> {
                let path = out.join("trajectory.csv");
                let file =
                    std::fs::File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                let mut w = std::io::BufWriter::new(file);
                let m = scw.bank.len();
                let every = scw.record_every();
                writeln!(w, "{}", summary::csv_header(m)).map_err(|e| e.to_string())?;
                let mut tracker = Tracker::new(&scw, dt);
                let onset = onset_tick(&scw);
                let mut line = String::new();
                let mut rows = 0u64;
                let mut last_active = scw.supervisor.initial;
                // Polls every 10 ms instead of blocking per row: a blocked receiver would be
                // woken by every send, a context switch per tick on the loop's core. Flushed
                // after every drain, so a killed supervisor loses at most ~10 ms of rows.
                loop {
                    let mut disconnected = false;
                    loop {
                        let r = match rx.try_recv() {
                            Ok(r) => r,
                            Err(crossbeam_channel::TryRecvError::Empty) => break,
                            Err(crossbeam_channel::TryRecvError::Disconnected) => {
                                disconnected = true;
                                break;
                            }
                        };
                        for e in &r.events[..r.n_events] {
                            tracker.event(r.tick, e);
                        }
                        let x = Vector4::from(r.x);
                        tracker.sample(r.tick >= onset, &x, r.active, r.tick);
                        let row = Row {
                            tick: r.tick,
                            time_s: r.tick as f64 * dt,
                            x: r.x,
                            active: r.active,
                            v: r.v,
                            threshold: r.threshold,
                            torque: r.torque,
                        };
                        if summary::keep_row(r.tick, every) {
                            summary::csv_line(&row, m, &mut line);
                            writeln!(w, "{line}").map_err(|e| e.to_string())?;
                        }
                        rows += 1;
                        last_active = r.active;
                    }
                    w.flush().map_err(|e| e.to_string())?;
                    if disconnected {
                        break;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(10));
                }
                w.flush().map_err(|e| e.to_string())?;
                Ok((
                    tracker.finish(&scw, choice, last_active, rows.min(ticks)),
                    rows,
                ))
            });
        let result = supervise::run(
            &setup.timing,
            &sc.bank,
            sc.supervisor.initial,
            |initial| sc.strategy(None, Some(initial)),
            sc.guards(&setup.timing),
            &ports,
            &mut recorders,
            &tx,
        );
        drop(tx);
        let (summary, _rows) = writer_thread
            .join()
            .map_err(|_| "writer thread panicked".to_string())??;
        summary
            .write(&setup.out.join("summary.json"))
            .map_err(|e| e.to_string())?;
        drop(ports);
        match result {
            Ok(r) => process::finish(&setup, writer, recorders, Ok(r)),
            // A peer gone: the counters up to then stay in the report.
            Err(e) => {
                let counters = e.report().cloned();
                process::finish_with(&setup, writer, recorders, counters, Some(e.to_string()))
            }
        }
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("supervisor: error: {e}");
            ExitCode::from(1)
        }
    }
}
