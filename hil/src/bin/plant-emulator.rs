//! The plant-emulator process: owns the clock, publishes x_k, applies torque k.
//! Cycle: `plant-emulator/src/process.rs`.

use std::process::ExitCode;
use std::sync::atomic::AtomicU64;

use clap::Parser;
use hil::process::{self, ProcessArgs};
use hil::runconfig::Role;
use plant_emulator::{Disturbance, Plant};

static PROGRESS: AtomicU64 = AtomicU64::new(0);

fn main() -> ExitCode {
    let args = ProcessArgs::parse();
    let setup = match process::setup(Role::Plant, &args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("plant-emulator: error: {e}");
            return ExitCode::from(2);
        }
    };
    let run = || -> Result<(), String> {
        let sc = &setup.scenario;
        let ports = setup.ports()?;
        let (writer, mut recorders) = setup.telemetry(plant_emulator::process::STREAMS)?;
        let disturbance = Disturbance::new(&sc.disturbance, &sc.plant.nominal);
        let mut plant = Plant::new(&sc.plant, sc.x0, sc.fault, disturbance);
        let progress = args
            .progress
            .then(|| process::progress_thread(setup.timing.ticks, &PROGRESS));
        let result = plant_emulator::process::run(
            &setup.timing,
            &mut plant,
            &ports,
            &mut recorders,
            &PROGRESS,
        )
        .map_err(|e| e.to_string());
        if result.is_err() {
            runtime::signals::request_stop();
        }
        if let Some(p) = progress {
            // The last line shows the ticks actually run (not the total after a Ctrl-C); the
            // stop flag ends the thread whatever the count.
            if let Ok(r) = &result {
                let k = r.states_published + r.clock_skipped;
                PROGRESS.store(k, std::sync::atomic::Ordering::Relaxed);
            }
            runtime::signals::request_stop();
            let _ = p.join();
        }
        drop(ports);
        process::finish(&setup, writer, recorders, result)
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("plant-emulator: error: {e}");
            ExitCode::from(1)
        }
    }
}
