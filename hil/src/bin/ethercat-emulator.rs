//! The EtherCAT drive emulator: the scenario's plant behind an emulated EtherCAT SubDevice (an
//! ESC register space, SII, AL states, CoE SDOs, FMMU process data, the sync-manager watchdog,
//! a CiA 402 drive in cyclic synchronous torque mode) on a raw socket, with the link faults of
//! `[runtime.drive.faults]` injected (seeded) and counted. It serves one run: it exits on
//! SIGINT/SIGTERM (also when its launcher dies) or when no frame came for 30 s, and writes
//! `ethercat-emulator.json` (the ESC's, the drive's and the link's counters).
//!
//! `ethercat-emulator --scenario S --interface IF [--out DIR] [--mode lockstep|realtime]
//! [--rate HZ] [--duration S]`; raw sockets need root or `CAP_NET_RAW`, and the interface
//! (one end of a veth pair, usually in its own network namespace: `ip netns exec NS ...`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use drive_emulator::PlantAxis;
use ethercat_emulator::drive::{Clock, DriveSettings};
use ethercat_emulator::server::{RawSocket, Server, ServerReport, ServerSettings};
use hil::runconfig::Role;
use hil::scenario::{AnyScenario, Scenario};
use plant_emulator::PlantFile;
use protocol::timing::Mode;
use serde::Serialize;

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    scenario: PathBuf,
    /// The network interface to serve (raw socket, EtherType 0x88A4).
    #[arg(long)]
    interface: String,
    /// Where `ethercat-emulator.json` goes (default: the working directory).
    #[arg(long)]
    out: Option<PathBuf>,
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
    interface: &'a str,
    mode: &'static str,
    ok: bool,
    error: Option<String>,
    counters: &'a ServerReport,
    drive: &'a ethercat_emulator::drive::DriveCounters,
}

fn main() -> ExitCode {
    runtime::lifeline::die_with_parent();
    let args = Args::parse();
    let run = || -> Result<(), String> {
        let any = AnyScenario::load(&args.scenario).map_err(|e| e.to_string())?;
        hil::for_plant!(any, sc => serve(&args, sc))
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ethercat-emulator: error: {e}");
            ExitCode::from(1)
        }
    }
}

/// Serves the scenario's plant (of the model its plant file names) until the run ends.
fn serve<const N: usize, M: PlantFile<N>>(
    args: &Args,
    mut sc: Scenario<N, M>,
) -> Result<(), String> {
    if let Some(rate) = args.rate {
        sc = sc.with_rate(rate)?;
    }
    if let Some(m) = &args.mode {
        sc.runtime.mode = m.parse::<Mode>().map_err(|e| format!("--mode: {e}"))?;
    }
    if let Some(d) = args.duration {
        sc.duration_s = d;
    }
    let ds = sc.runtime.drive.clone();
    let timing = sc.runtime.timing(sc.rate_hz, sc.ticks());
    // Its error names the interface and, on EPERM, CAP_NET_RAW.
    let sock = RawSocket::open(&args.interface).map_err(|e| e.to_string())?;
    // A drive's cycle runs on its own hardware: the plant process's scheduling, as the UDP
    // drive emulator does.
    for w in runtime::rt::apply(&sc.runtime.rt(Role::Plant)).map_err(|e| e.to_string())? {
        eprintln!("ethercat-emulator: warning: {w}");
    }
    runtime::signals::install();
    // 0x2010 carries at most MAX_DRIVE_STATE states (refused with a clear error).
    hil::drivelink::drive_bounds(&sc.plant.state_limits())?;
    let plant = hil::sim::new_plant(&sc)?;
    let axis = PlantAxis {
        plant,
        dt: timing.dt(),
    };
    let torque_limit = ds.torque_limit.unwrap_or(sc.plant.torque_limit());
    let settings = DriveSettings {
        clock: match timing.mode {
            Mode::Lockstep => Clock::Lockstep,
            _ => Clock::RealTime {
                period_ns: timing.period_ns(),
            },
        },
        torque_limit,
        // 0x6071 is per mille of this: the torque limit is 1000 per mille.
        rated_torque_mnm: ((torque_limit * 1000.0).round() as u32).max(1),
        max_tick_jump: ds.max_tick_jump(&timing),
    };
    let esc = ethercat_emulator::new_subdevice(axis, settings);
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("."));
    eprintln!(
        "ethercat-emulator: serving {} ({})",
        args.interface,
        timing.mode.as_str()
    );
    let mut server = Server::new(
        sock,
        esc,
        ServerSettings {
            faults: ds.faults,
            idle_exit_ns: 30_000_000_000,
        },
    );
    let result = server
        .run(&runtime::signals::stop_requested)
        .map(|_| ())
        .map_err(|e| format!("ethercat-emulator: {e}"));
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let report = Report {
        process: "ethercat-emulator",
        interface: &args.interface,
        mode: timing.mode.as_str(),
        ok: result.is_ok(),
        error: result.as_ref().err().cloned(),
        counters: &server.report,
        drive: &server.esc.app.counters,
    };
    hil::entry::write_json(&out.join("ethercat-emulator.json"), &report)?;
    result
}
