//! The flexible-joint model behind the drive interface: [`EmulatorDrive`], the `emulator`
//! backend, in process. It steps [`Plant`] exactly like the simulator does (and like the drive
//! emulator's `PlantAxis` behind the UDP protocol), so a run reproduces `hil sim` bit for bit
//! in lockstep.

use drive::{Drive, DriveError, DriveHealth};

use crate::config::PlantConfig;
use crate::model::PlantModel;
use crate::plant::Plant;

/// The most states the drive interface carries (the UDP frame's payload): a plant model with
/// more states runs on the `emulator` backend only through a wider frame.
pub const MAX_DRIVE_STATE: usize = 4;

/// `x` in the drive interface's 4 entries (zero-padded; `N <= MAX_DRIVE_STATE`, checked when
/// the plant process starts).
#[inline]
pub fn drive_state<const N: usize>(x: &nalgebra::SVector<f64, N>) -> [f64; MAX_DRIVE_STATE] {
    let mut out = [0.0; MAX_DRIVE_STATE];
    for (o, v) in out.iter_mut().zip(x.iter()) {
        *o = *v;
    }
    out
}

/// The in-process backend: the plant stepped by the plant process itself.
#[derive(Debug, Clone)]
pub struct EmulatorDrive<const N: usize = 4, M: PlantModel<N> = PlantConfig> {
    plant: Plant<N, M>,
    dt: f64,
    enabled: bool,
    stopped: bool,
}

impl<const N: usize, M: PlantModel<N>> EmulatorDrive<N, M> {
    /// A drive over `plant`, integrating `dt` per tick; starts disabled.
    pub fn new(plant: Plant<N, M>, dt: f64) -> EmulatorDrive<N, M> {
        EmulatorDrive {
            plant,
            dt,
            enabled: false,
            stopped: false,
        }
    }

    pub fn plant(&self) -> &Plant<N, M> {
        &self.plant
    }
}

impl<const N: usize, M: PlantModel<N>> Drive for EmulatorDrive<N, M> {
    fn enable(&mut self) -> Result<(), DriveError> {
        self.enabled = true;
        self.stopped = false;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), DriveError> {
        self.enabled = false;
        Ok(())
    }

    fn fault_reset(&mut self) -> Result<(), DriveError> {
        Ok(())
    }

    fn safe_stop(&mut self) -> Result<(), DriveError> {
        self.stopped = true;
        Ok(())
    }

    fn read_state(&mut self, _k: u64, _deadline_ns: u64) -> Result<Option<[f64; 4]>, DriveError> {
        Ok(Some(drive_state(&self.plant.state())))
    }

    fn write_torque(&mut self, _k: u64, torque: f64) -> Result<(), DriveError> {
        let u = if self.enabled && !self.stopped && torque.is_finite() {
            torque
        } else {
            0.0
        };
        self.plant.step(u, self.dt);
        Ok(())
    }

    fn health(&self) -> DriveHealth {
        DriveHealth {
            backend: "emulator",
            ..DriveHealth::default()
        }
    }
}
