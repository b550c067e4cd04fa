//! The plant process: owns the clock, reads x_k from the drive, publishes it, writes torque k.
//! The drive is `[runtime.drive] backend`: the in-process emulator, a drive on UDP
//! (docs/drive.md) or on EtherCAT (docs/ethercat.md). Cycle: `executor/src/plant.rs`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use drive::ethercat::EthercatDrive;
use drive::udp::UdpDrive;
use drive::Drive;
use executor::plant::PlantError;
use plant_emulator::drive::{EmulatorDrive, MAX_DRIVE_STATE};
use plant_emulator::PlantFile;
use protocol::status::StatusBoard;

use super::{ProcessArgs, Setup};
use crate::runconfig::Backend;

/// Who the plant waits for before tick 0.
const PEERS: &str = "controller-bank and supervisor";

/// The loop's tick count, read by the progress thread.
static PROGRESS: AtomicU64 = AtomicU64::new(0);

pub fn run<const N: usize, M: PlantFile<N>>(
    setup: &Setup<N, M>,
    args: &ProcessArgs,
) -> Result<(), String> {
    let sc = &setup.scenario;
    if N > MAX_DRIVE_STATE {
        return Err(format!(
            "the {} model has {N} states; the drive interface carries at most {MAX_DRIVE_STATE}",
            sc.plant.model_name()
        ));
    }
    let ports = setup.ports()?;
    let (writer, mut recorders) = setup.telemetry(executor::plant::STREAMS)?;
    let board = Arc::new(StatusBoard::new());
    let status = super::status::start(
        setup,
        board.clone(),
        writer.last_intervals(),
        [(0, "round_trip"), (2, "clock_lateness")],
    );
    let plant = crate::sim::new_plant(sc)?;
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
        Backend::Ethercat => {
            let settings = crate::ecatlink::ethercat_settings(sc, &setup.timing)?;
            let at = format!("on `{}` position {}", settings.interface, settings.position);
            Box::new(
                EthercatDrive::open(settings).map_err(|e| format!("EtherCAT drive {at}: {e}"))?,
            )
        }
    };
    let torque_limit = ds.torque_limit.unwrap_or(f64::INFINITY);
    let progress = args
        .progress
        .then(|| crate::progress::ticks(setup.timing.ticks, &PROGRESS));
    // The recording's queue, preallocated; its writer thread is SCHED_OTHER and sleeps
    // between drains (crate::recording).
    let (recording, writer_thread) = if setup.mcap {
        let layout = crate::recording::layout(sc)?;
        let path = setup.out.join(crate::recording::PLANT_PART);
        let (tx, rx) = runtime::spsc::channel(crate::recording::QUEUE);
        let t = runtime::rt::spawn_other("mcap-writer", move || {
            crate::recording::write_plant_part(&path, &layout, &rx)
        })
        .map_err(|e| format!("mcap writer: {e}"))?;
        (Some(tx), Some(t))
    } else {
        (None, None)
    };
    setup.announce(PEERS);
    let result = executor::plant::run(
        &setup.timing,
        drive.as_mut(),
        sc.x0.len(),
        &ports,
        &mut recorders,
        &PROGRESS,
        torque_limit,
        &board,
        recording.as_ref(),
    );
    drop(recording);
    if let Some(t) = writer_thread {
        match t.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => eprintln!("plant-emulator: warning: {e}"),
            Err(_) => eprintln!("plant-emulator: warning: the mcap writer panicked"),
        }
    }
    let unconnected = matches!(result, Err(PlantError::NotConnected { .. }));
    let result = result.map_err(|e| e.to_string());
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
    match result {
        Err(e) if unconnected => {
            super::finish_unconnected::<executor::plant::PlantReport, _, _, _>(
                setup,
                writer,
                recorders,
                &e,
                PEERS,
                &[crate::recording::PLANT_PART],
            )
        }
        result => super::finish(setup, writer, recorders, result),
    }
}
