//! The controller-bank process: every candidate torque, and the one the supervisor selects.
//! Cycle: `executor/src/bank.rs`.

use plant_emulator::PlantFile;

use executor::bank::BankError;

use std::sync::Arc;

use protocol::status::StatusBoard;

use super::Setup;

/// Who the bank waits for: the supervisor's commands, and both readers of its torques.
const PEERS: &str = "supervisor and plant-emulator";

pub fn run<const N: usize, M: PlantFile<N>>(setup: &Setup<N, M>) -> Result<(), String> {
    let sc = &setup.scenario;
    let ports = setup.ports()?;
    let (writer, mut recorders) = setup.telemetry(executor::bank::STREAMS)?;
    setup.announce(PEERS);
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
        Err(e @ BankError::NotConnected { .. }) => {
            super::finish_unconnected::<executor::bank::BankReport, _, _, _>(
                setup,
                writer,
                recorders,
                &e.to_string(),
                PEERS,
                &[],
            )
        }
        // A peer gone: the counters up to then stay in the report.
        Err(e) => {
            let counters = e.report().cloned();
            super::finish_with(setup, writer, recorders, counters, Some(e.to_string()))
        }
    }
}
