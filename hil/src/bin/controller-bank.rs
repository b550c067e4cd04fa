//! The controller-bank process: every candidate torque, and the one the supervisor selects.
//! Cycle: `executor/src/bank.rs`.

use std::process::ExitCode;

use clap::Parser;
use hil::entry::{self, ProcessArgs};
use hil::runconfig::Role;

fn main() -> ExitCode {
    runtime::lifeline::die_with_parent();
    let args = ProcessArgs::parse();
    let setup = match entry::setup(Role::Bank, &args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("controller-bank: error: {e}");
            return ExitCode::from(2);
        }
    };
    let run = || -> Result<(), String> {
        let sc = &setup.scenario;
        let ports = setup.ports()?;
        let (writer, mut recorders) = setup.telemetry(executor::bank::STREAMS)?;
        let result = executor::bank::run(
            &setup.timing,
            &sc.bank,
            sc.supervisor.initial,
            sc.guards(&setup.timing),
            &ports,
            &mut recorders,
        );
        drop(ports);
        if let Ok(r) = &result {
            let what = format!(
                "{} torques published, {} commands late",
                r.torques_published, r.commands_late
            );
            entry::print_end(&setup, &what, &r.late);
        }
        match result {
            Ok(r) => entry::finish(&setup, writer, recorders, Ok(r)),
            // A peer gone: the counters up to then stay in the report.
            Err(e) => {
                let counters = e.report().cloned();
                entry::finish_with(&setup, writer, recorders, counters, Some(e.to_string()))
            }
        }
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("controller-bank: error: {e}");
            ExitCode::from(1)
        }
    }
}
