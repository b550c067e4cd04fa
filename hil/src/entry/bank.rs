//! The controller-bank process: every candidate torque, and the one the supervisor selects.
//! Cycle: `supervisor/src/process/bank.rs`.

use std::sync::Arc;

use protocol::status::StatusBoard;

use super::Setup;

pub fn run(setup: &Setup) -> Result<(), String> {
    let sc = &setup.scenario;
    let ports = setup.ports()?;
    let (writer, mut recorders) = setup.telemetry(executor::bank::STREAMS)?;
    let board = Arc::new(StatusBoard::new());
    let status = super::status::start(
        setup,
        board.clone(),
        writer.last_intervals(),
        [(0, "bank_compute"), (1, "hop_plant_to_bank")],
    );
    let result = executor::bank::run(
        &setup.timing,
        &sc.bank,
        sc.supervisor.initial,
        sc.guards(&setup.timing),
        &ports,
        &mut recorders,
        &board,
    );
    status.finish(result.is_ok());
    drop(ports);
    if let Ok(r) = &result {
        let what = format!(
            "{} torques published, {} commands late",
            r.torques_published, r.commands_late
        );
        super::print_end(setup, &what, &r.late);
    }
    match result {
        Ok(r) => super::finish(setup, writer, recorders, Ok(r)),
        // A peer gone: the counters up to then stay in the report.
        Err(e) => {
            let counters = e.report().cloned();
            super::finish_with(setup, writer, recorders, counters, Some(e.to_string()))
        }
    }
}
