//! `hil`: design the bank, compute dwell schedules, run scenarios. This file parses the
//! command line and dispatches; each subcommand lives in its own file under `cmd/`.
//!
//! Exit codes: 0 success; 1 the command ran and found a failure (`design --check` differs, a
//! process of `hil run` failed); 2 bad input (arguments, configuration files); 3 `hil run`
//! finished but its budget verdict is FAIL (late ticks, latency; `--allow-fail` keeps 0);
//! 130 `hil run` was interrupted (SIGINT/SIGTERM) and stopped cleanly.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(
    name = "hil",
    version,
    about = "Supervisory fault-tolerant control: design, dwell, simulation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Design the controller bank from a plant file and write bank.toml.
    Design(cmd::design::Args),
    /// Dwell schedule of (14)/(17) for candidates tried in a given order.
    Dwell(cmd::dwell::Args),
    /// Run a scenario through the three processes (plant emulator, controller bank,
    /// supervisor) over iceoryx2; writes the run directory (summary.json with the budget
    /// verdict, trajectory.csv, run.mcap, one .hlog and .json per process).
    Run(cmd::run::Args),
    /// Render a run directory (or several, DIR or DIR=LABEL) as the paper's Fig. 2 (V of the
    /// active controller and the threshold), Fig. 3 (the four states, every run on one set of
    /// axes) and the active controller over time, in SVG and PNG.
    Plot(cmd::plot::Args),
    /// Run a scenario under Algorithm 1, Algorithm 2 and the standard FI baseline, and plot
    /// the three side by side.
    Compare(cmd::compare::Args),
    /// Run a campaign grid in the deterministic simulator, in parallel.
    Campaign(cmd::campaign::Args),
    /// Run a scenario on a simulated clock; writes summary.json, trajectory.csv and run.mcap.
    Sim(cmd::sim::Args),
    /// Summarise an MCAP recording (run.mcap): channels, schemas, message counts, log times.
    McapInfo(cmd::mcap_info::Args),
    /// Watch a running run live (read-only): active controller and fault episode, V against
    /// the threshold, latency percentiles of the last second, late ticks, the verdict so far,
    /// each process's liveness. Without RUN_ID: list the runs it can see.
    Top(cmd::top::Args),
    /// Create a key file for the udp drive link (`[runtime.drive] key_file`): 32 random
    /// bytes as 64 hex digits, mode 0600; never overwrites. Copy it to the drive.
    DriveKey { file: PathBuf },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Design(a) => cmd::design::run(a),
        Command::Dwell(a) => cmd::dwell::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Plot(a) => cmd::plot::run(a),
        Command::DriveKey { file } => cmd::drive_key::run(&file),
        Command::Compare(a) => cmd::compare::run(a),
        Command::Campaign(a) => cmd::campaign::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::McapInfo(a) => cmd::mcap_info::run(a),
        Command::Top(a) => cmd::top::run(a),
    };
    match result {
        Ok(code) => code,
        Err(msg) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
    }
}
