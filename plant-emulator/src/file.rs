//! What a scenario and the executors need of a plant beyond its model: the plant file it is
//! read from, its physical limits, the disturbances it admits and the parameters of its fault
//! modes by name. [`PlantFile`] is implemented by every plant a scenario can name
//! ([`PlantConfig`], [`TwoMassConfig`]); `hil` monomorphizes its executors on it, after
//! [`crate::model_of`] told which one a plant file holds.

use std::path::Path;

use runtime::config::ConfigError;

use crate::config::PlantConfig;
use crate::disturbance::{Disturbance, DisturbanceSpec};
use crate::model::{PlantModel, MAX_THETA};
use crate::two_mass::TwoMassConfig;

/// A plant model read from its plant file (see the module docs).
pub trait PlantFile<const N: usize>: PlantModel<N> {
    /// Reads, parses and validates the plant file at `path` (errors name file, line, key).
    fn load(path: &Path) -> Result<Self, ConfigError>
    where
        Self: Sized;
    /// The actuator's torque limit (`[limits] torque`).
    fn torque_limit(&self) -> f64;
    /// The physical bound of every state component (`[limits] state`), absolute values.
    fn state_limits(&self) -> [f64; N];
    /// What the emulator injects when a scenario sets no `[disturbance]`.
    fn default_disturbance(&self) -> DisturbanceSpec;
    /// The disturbance of `spec` for this plant, or why this plant cannot have it.
    fn disturbance(&self, spec: &DisturbanceSpec) -> Result<Disturbance, String>;
    /// The uncertain parameters theta of `p`, in the order of [`PlantModel::theta_names`].
    fn theta_of(&self, p: &Self::Params) -> [f64; MAX_THETA];

    /// The theta entries of `p` that differ from nominal, by name (a fault's summary).
    fn changed_theta(&self, p: &Self::Params) -> Vec<(&'static str, f64)> {
        let (t, n) = (self.theta_of(p), self.theta_of(&self.nominal()));
        self.theta_names()
            .iter()
            .enumerate()
            .filter(|&(q, _)| t[q] != n[q])
            .map(|(q, name)| (*name, t[q]))
            .collect()
    }

    /// The theta entries mode `mode`'s box changes (an interval, or a value other than
    /// nominal), with their intervals.
    fn mode_changes(&self, mode: usize) -> Vec<(&'static str, [f64; 2])> {
        let (bx, n) = (self.mode_box(mode), self.theta_of(&self.nominal()));
        self.theta_names()
            .iter()
            .enumerate()
            .filter(|&(q, _)| bx[q][0] != bx[q][1] || bx[q][0] != n[q])
            .map(|(q, name)| (*name, bx[q]))
            .collect()
    }
}

impl PlantFile<4> for PlantConfig {
    fn load(path: &Path) -> Result<Self, ConfigError> {
        PlantConfig::load(path)
    }

    fn torque_limit(&self) -> f64 {
        self.limits.torque
    }

    fn state_limits(&self) -> [f64; 4] {
        self.limits.state
    }

    fn default_disturbance(&self) -> DisturbanceSpec {
        self.disturbance
    }

    fn disturbance(&self, spec: &DisturbanceSpec) -> Result<Disturbance, String> {
        Ok(Disturbance::new(spec, &self.nominal))
    }

    fn theta_of(&self, p: &Self::Params) -> [f64; MAX_THETA] {
        [p.b, p.k, p.c, 0.0]
    }
}

impl PlantFile<3> for TwoMassConfig {
    fn load(path: &Path) -> Result<Self, ConfigError> {
        TwoMassConfig::load(path)
    }

    fn torque_limit(&self) -> f64 {
        self.torque_limit
    }

    fn state_limits(&self) -> [f64; 3] {
        self.state_limits
    }

    fn default_disturbance(&self) -> DisturbanceSpec {
        self.disturbance
    }

    fn disturbance(&self, spec: &DisturbanceSpec) -> Result<Disturbance, String> {
        match spec {
            DisturbanceSpec::LinkMassError { .. } => {
                Err("the two-mass model has no link mass: use none, constant or random".to_string())
            }
            // No link-mass term: the scale and index are never used.
            _ => Ok(Disturbance::with_link_mass(spec, 0.0, 0)),
        }
    }

    fn theta_of(&self, p: &Self::Params) -> [f64; MAX_THETA] {
        [p.bm, p.k, p.c, 0.0]
    }
}
