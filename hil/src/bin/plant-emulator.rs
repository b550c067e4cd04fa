//! The plant process: owns the clock, reads x_k from the drive, publishes it, writes torque k.
//! The drive is `[runtime.drive] backend`: the in-process emulator or a drive on UDP
//! (docs/drive.md). Cycle: `plant-emulator/src/process.rs`.

use std::process::ExitCode;
use std::sync::atomic::AtomicU64;

use clap::Parser;
use hil::process::{self, ProcessArgs};
use hil::runconfig::{Backend, Role};
use plant_emulator::drive::EmulatorDrive;
use plant_emulator::{Disturbance, Plant};
use runtime::drive::udp::UdpDrive;
use runtime::drive::Drive;

static PROGRESS: AtomicU64 = AtomicU64::new(0);

fn main() -> ExitCode {
    runtime::lifeline::die_with_parent();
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
        let plant = Plant::new(&sc.plant, sc.x0, sc.fault, disturbance);
        let ds = &sc.runtime.drive;
        let mut drive: Box<dyn Drive> = match ds.backend {
            Backend::Emulator => Box::new(EmulatorDrive::new(plant, setup.timing.dt())),
            Backend::Udp => {
                let settings = hil::drivelink::udp_settings(sc, &setup.timing, &setup.out)?;
                let address = settings.address;
                Box::new(
                    UdpDrive::open(settings)
                        .map_err(|e| format!("drive at {address} (local {}): {e}", ds.local))?,
                )
            }
        };
        let torque_limit = ds.torque_limit.unwrap_or(f64::INFINITY);
        let progress = args
            .progress
            .then(|| process::progress_thread(setup.timing.ticks, &PROGRESS));
        let result = plant_emulator::process::run(
            &setup.timing,
            drive.as_mut(),
            sc.x0.len(),
            &ports,
            &mut recorders,
            &PROGRESS,
            torque_limit,
        )
        .map_err(|e| e.to_string());
        if result.is_err() {
            runtime::signals::request_stop();
            // A drive on the wire removes torque by its watchdog once the frames stop.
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
        if let Ok(r) = &result {
            let what = format!(
                "{} ticks ({} published), {} deadline misses, {} grid points skipped",
                r.states_published + r.clock_skipped,
                r.states_published,
                r.deadline_misses,
                r.clock_skipped
            );
            process::print_end(&setup, &what, &r.late);
        }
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
