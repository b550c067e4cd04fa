//! The drive emulator: the scenario's flexible-joint model behind the UDP cyclic drive
//! protocol (CiA 402 power states, setpoint watchdog), a stand-in for a real drive on the wire,
//! with the link faults of `[runtime.drive.faults]` injected (seeded) and counted. It serves
//! one run: it exits on the runtime's end frame, on SIGINT/SIGTERM (also when its launcher
//! dies), or when its master was silent for 30 s, and writes `drive-emulator.json` (what it
//! applied, rejected, dropped and injected). The key file is `[runtime.drive] key_file`, or
//! `<out>/drive.key` (what `hil run` creates for the drive emulator it spawns).
//!
//! `hil run` starts it when `[runtime.drive] spawn_emulator = true`; by hand:
//! `drive-emulator --scenario S --out DIR [--listen ip:port] [--mode lockstep]`.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use drive_emulator::server::{DriveServer, ServerReport};
use drive_emulator::PlantAxis;
use hil::runconfig::Role;
use hil::scenario::Scenario;
use plant_emulator::{Disturbance, Plant};
use serde::Serialize;

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    scenario: PathBuf,
    /// Where `drive-emulator.json` goes (default: the working directory).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Listen here instead of `[runtime.drive] address`.
    #[arg(long)]
    listen: Option<SocketAddr>,
    #[arg(long)]
    mode: Option<String>,
    #[arg(long)]
    rate: Option<f64>,
    #[arg(long)]
    duration: Option<f64>,
    /// Accepted for symmetry with the other processes (the emulator uses no iceoryx2).
    #[arg(long)]
    run_id: Option<String>,
}

#[derive(Serialize)]
struct Report<'a> {
    process: &'static str,
    listen: String,
    mode: &'static str,
    ok: bool,
    error: Option<String>,
    counters: &'a ServerReport,
}

fn main() -> ExitCode {
    runtime::lifeline::die_with_parent();
    let args = Args::parse();
    let run = || -> Result<(), String> {
        let sc = Scenario::load_overridden(
            &args.scenario,
            args.rate,
            args.mode.as_deref(),
            args.duration,
        )?;
        let ds = sc.runtime.drive.clone();
        let listen = args
            .listen
            .or(ds.address)
            .ok_or("no address: give --listen or [runtime.drive] address")?;
        let timing = sc.runtime.timing(sc.rate_hz, sc.ticks());
        let sock = UdpSocket::bind(listen).map_err(|e| format!("bind {listen}: {e}"))?;
        // The emulator stands in for a drive, whose cycle runs on its own hardware: it gets the
        // plant process's scheduling (SCHED_FIFO priority, core), or a CPU hog beside the loop
        // starves it past its own watchdog and the drive faults for a reason no drive has.
        for w in runtime::rt::apply(&sc.runtime.rt(Role::Plant)).map_err(|e| e.to_string())? {
            eprintln!("drive-emulator: warning: {w}");
        }
        runtime::signals::install();
        let disturbance = Disturbance::new(&sc.disturbance, &sc.plant.nominal);
        let plant = Plant::new(&sc.plant, sc.x0, sc.fault, disturbance);
        let axis = PlantAxis {
            plant,
            dt: timing.dt(),
        };
        let out = args.out.clone().unwrap_or_else(|| PathBuf::from("."));
        let settings = hil::drivelink::server_settings(&sc, &timing, &out)?;
        eprintln!(
            "drive-emulator: listening on {listen} ({}, watchdog {} ms, {})",
            timing.mode.as_str(),
            settings.watchdog_ns as f64 / 1e6,
            if settings.auth.is_plaintext() {
                "PLAINTEXT"
            } else {
                "HMAC-SHA256"
            }
        );
        let mut server = DriveServer::new(sock, axis, settings);
        let result = server
            .run(&runtime::signals::stop_requested)
            .map(|_| ())
            .map_err(|e| format!("drive-emulator: {e}"));
        std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
        let report = Report {
            process: "drive-emulator",
            listen: listen.to_string(),
            mode: timing.mode.as_str(),
            ok: result.is_ok(),
            error: result.as_ref().err().cloned(),
            counters: &server.report,
        };
        hil::entry::write_json(&out.join("drive-emulator.json"), &report)?;
        result
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("drive-emulator: error: {e}");
            ExitCode::from(1)
        }
    }
}
