//! The flexible-joint model behind the drive interface: [`EmulatorDrive`], the `emulator`
//! backend, in process. It steps [`Plant`] exactly like the simulator does (and like the drive
//! emulator's `PlantAxis` behind the UDP protocol), so a run reproduces `hil sim` bit for bit
//! in lockstep.

use drive::{Drive, DriveError, DriveHealth};

use crate::plant::Plant;

/// The in-process backend: the plant stepped by the plant process itself.
#[derive(Debug, Clone)]
pub struct EmulatorDrive {
    plant: Plant,
    dt: f64,
    enabled: bool,
    stopped: bool,
}

impl EmulatorDrive {
    /// A drive over `plant`, integrating `dt` per tick; starts disabled.
    pub fn new(plant: Plant, dt: f64) -> EmulatorDrive {
        EmulatorDrive {
            plant,
            dt,
            enabled: false,
            stopped: false,
        }
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }
}

impl Drive for EmulatorDrive {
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
        Ok(Some(self.plant.state().into()))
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
