//! The controller-bank process: every candidate torque, and the one the supervisor selects.
//! Cycle: `supervisor/src/process/bank.rs`.

use std::process::ExitCode;

use clap::Parser;
use hil::process::{self, ProcessArgs};
use hil::runconfig::Role;

fn main() -> ExitCode {
    let args = ProcessArgs::parse();
    let setup = match process::setup(Role::Bank, &args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("controller-bank: error: {e}");
            return ExitCode::from(2);
        }
    };
    let run = || -> Result<(), String> {
        let sc = &setup.scenario;
        let ports = setup.ports()?;
        let (writer, mut recorders) = setup.telemetry(supervisor::process::bank::STREAMS)?;
        let result = supervisor::process::bank::run(
            &setup.timing,
            &sc.bank,
            sc.supervisor.initial,
            &ports,
            &mut recorders,
        )
        .map_err(|e| e.to_string());
        drop(ports);
        process::finish(&setup, writer, recorders, result)
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("controller-bank: error: {e}");
            ExitCode::from(1)
        }
    }
}
