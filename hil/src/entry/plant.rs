//! The plant process: owns the clock, reads x_k from the drive, publishes it, writes torque k.
//! The drive is `[runtime.drive] backend`: the in-process emulator or a drive on UDP
//! (docs/drive.md). Cycle: `plant-emulator/src/process.rs`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use drive::udp::UdpDrive;
use drive::Drive;
use plant_emulator::drive::EmulatorDrive;
use plant_emulator::{Disturbance, Plant};
use protocol::status::StatusBoard;

use super::{ProcessArgs, Setup};
use crate::runconfig::Backend;

/// The loop's tick count, read by the progress thread.
static PROGRESS: AtomicU64 = AtomicU64::new(0);

pub fn run(setup: &Setup, args: &ProcessArgs) -> Result<(), String> {
    let sc = &setup.scenario;
    let ports = setup.ports()?;
    let (writer, mut recorders) = setup.telemetry(executor::plant::STREAMS)?;
    let board = Arc::new(StatusBoard::new());
    let status = super::status::start(
        setup,
        board.clone(),
        writer.last_intervals(),
        [(0, "round_trip"), (2, "clock_lateness")],
    );
    let disturbance = Disturbance::new(&sc.disturbance, &sc.plant.nominal);
    let plant = Plant::new(&sc.plant, sc.x0, sc.fault, disturbance);
    let ds = &sc.runtime.drive;
    let mut drive: Box<dyn Drive> = match ds.backend {
        Backend::Emulator => Box::new(EmulatorDrive::new(plant, setup.timing.dt())),
        Backend::Udp => {
            let settings = crate::drivelink::udp_settings(sc, &setup.timing, &setup.out)?;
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
        .then(|| crate::progress::ticks(setup.timing.ticks, &PROGRESS));
    let result = executor::plant::run(
        &setup.timing,
        drive.as_mut(),
        sc.x0.len(),
        &ports,
        &mut recorders,
        &PROGRESS,
        torque_limit,
        &board,
    )
    .map_err(|e| e.to_string());
    status.finish(result.is_ok());
    if result.is_err() {
        runtime::signals::request_stop();
        // A drive on the wire removes torque by its watchdog once the frames stop.
    }
    if let Some(p) = progress {
        // The bar ends on the ticks actually run (not the total after a Ctrl-C); the stop
        // flag ends the thread whatever the count.
        if let Ok(r) = &result {
            PROGRESS.store(r.states_published + r.clock_skipped, Ordering::Relaxed);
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
        super::print_end(setup, &what, &r.late);
    }
    super::finish(setup, writer, recorders, result)
}
