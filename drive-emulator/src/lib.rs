//! The drive side of the UDP cyclic drive protocol: what stands on the wire in place of a
//! real drive, for tests and for `hil run` without hardware.
//!
//! **For:** [`server::DriveServer`] (sessions, the CiA 402 power state machine, the setpoint
//! watchdog on the drive's own clock, torque limiting) over any [`server::Axis`], with seeded,
//! counted link-fault injection ([`server::LinkFaults`], [`server::Injected`]) since this
//! machine has no netem; [`PlantAxis`], any plant model as such an axis. The
//! `drive-emulator` binary (`hil/src/bin/drive-emulator.rs`) serves a scenario's plant with it.
//!
//! **Not for:** the plant, bank or supervisor processes: none of them links this crate (the
//! master side of the link is `drive::udp::UdpDrive`). No iceoryx2.

pub mod server;

use plant_emulator::drive::drive_state;
use plant_emulator::{Plant, PlantConfig, PlantModel};

/// The plant as the axis of a drive (one control period per step), stepped exactly like the
/// simulator and the in-process `EmulatorDrive` step it. Any model of at most
/// `MAX_DRIVE_STATE` states (the frame's payload; the state zero-padded).
#[derive(Debug, Clone)]
pub struct PlantAxis<const N: usize = 4, M: PlantModel<N> = PlantConfig> {
    pub plant: Plant<N, M>,
    pub dt: f64,
}

impl<const N: usize, M: PlantModel<N>> server::Axis for PlantAxis<N, M> {
    fn state(&self) -> [f64; 4] {
        drive_state(&self.plant.state())
    }

    fn step(&mut self, torque: f64) {
        self.plant.step(torque, self.dt);
    }
}
