//! A second plant behind the same interface: a two-mass drive train, a motor and a load
//! coupled by a backlash-free elastic shaft (`model = "two-mass"`, `N = 3`).
//!
//! State `x = [phi, omega_m, omega_l]` (shaft twist `phi = theta_m - theta_l`, motor and load
//! speeds), input `u` (motor torque command), disturbance `d` (a load torque per unit load
//! inertia):
//!
//! ```text
//! phi'     = omega_m - omega_l
//! omega_m' = (c u - k phi - b_s (omega_m - omega_l) - b_m omega_m) / J_m
//! omega_l' = (k phi + b_s (omega_m - omega_l) - b_l omega_l) / J_l + d
//! ```
//!
//! Linear: no sector nonlinearity, so the design's certificates are global and the bank has
//! no premise. The uncertain parameters theta = (b_m, k, c) enter affinely, as the flexible
//! joint's do, so the certificates over the vertices of a mode's box hold on the whole box.
//! Why this plant: a different state dimension (3), a different structure (no gravity, an
//! elastic mode between two inertias, the disturbance on the load), the same fault kinds a
//! drive train has (motor friction, shaft stiffness loss, actuator gain loss).
//!
//! The plant file (`config/two-mass/plant.toml`) is read by [`TwoMassConfig::load`]; every
//! rejection names the file, the line and the key.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use runtime::config::{self, ConfigError, Source};
use serde::Deserialize;

use crate::config::interval_contains;
use crate::disturbance::DisturbanceSpec;
use crate::model::{PlantModel, Sector, MAX_THETA};

/// `model = ".."` of a two-mass plant file.
pub const TWO_MASS: &str = "two-mass";

/// Physical parameters of the drive train.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwoMassParams {
    /// Motor inertia J_m [kg m^2].
    pub jm: f64,
    /// Load inertia J_l [kg m^2].
    pub jl: f64,
    /// Shaft stiffness k [N m/rad].
    pub k: f64,
    /// Shaft damping b_s [N m s/rad].
    pub bs: f64,
    /// Motor viscous friction b_m [N m s/rad].
    pub bm: f64,
    /// Load viscous friction b_l [N m s/rad].
    pub bl: f64,
    /// Actuator gain c [N m per unit command].
    pub c: f64,
}

/// One mode: a box of (b_m, k, c), the other parameters nominal.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoMassMode {
    pub name: String,
    pub description: String,
    /// `[lo, hi]` of b_m, k and c, in this order.
    pub theta: [[f64; 2]; 3],
    pub healthy: bool,
}

/// A validated two-mass plant file.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoMassConfig {
    pub nominal: TwoMassParams,
    /// Certified bound `|d| <= dbar`.
    pub dbar: f64,
    /// What the emulator injects (`none`, `constant`, `random`; no link-mass error here).
    pub disturbance: DisturbanceSpec,
    /// RK4 substeps per control tick.
    pub substeps: u32,
    /// Fault modes, then the fault-free mode last.
    pub modes: Vec<TwoMassMode>,
    /// The actuator's torque limit.
    pub torque_limit: f64,
    /// Bounds of |phi| [rad], |omega_m| [rad/s], |omega_l| [rad/s].
    pub state_limits: [f64; 3],
}

/// Names of theta, in order.
const THETA: [&str; 3] = ["bm", "k", "c"];

impl TwoMassConfig {
    /// Reads, parses and validates the file at `path`.
    pub fn load(path: &Path) -> Result<TwoMassConfig, ConfigError> {
        let (raw, src) = config::load::<RawFile>(path)?;
        raw.convert(&src)
    }

    /// Parses and validates `text` as if read from `path`.
    pub fn from_str(path: &Path, text: &str) -> Result<TwoMassConfig, ConfigError> {
        let (raw, src) = config::parse::<RawFile>(path, text)?;
        raw.convert(&src)
    }

    fn theta_of(p: &TwoMassParams) -> [f64; 3] {
        [p.bm, p.k, p.c]
    }

    /// The parameters of a fault in mode `mode` (0-based) with theta given per name (missing
    /// ones at the box center); errors name the parameter and the box.
    pub fn fault_params(
        &self,
        mode: usize,
        given: &[(&str, f64)],
    ) -> Result<TwoMassParams, String> {
        let m = self
            .modes
            .get(mode)
            .ok_or_else(|| format!("mode {}: expected 1..={}", mode + 1, self.modes.len()))?;
        let mut theta = [0.0; MAX_THETA];
        for (q, name) in THETA.iter().enumerate() {
            let iv = m.theta[q];
            let v = given
                .iter()
                .find(|(n, _)| n == name)
                .map_or(0.5 * (iv[0] + iv[1]), |(_, v)| *v);
            if !interval_contains(iv, v) {
                return Err(format!(
                    "{name} = {v} is outside mode {} (`{}`): {name} in [{}, {}]",
                    mode + 1,
                    m.name,
                    iv[0],
                    iv[1]
                ));
            }
            theta[q] = v;
        }
        Ok(self.with_theta(&theta))
    }
}

impl PlantModel<3> for TwoMassConfig {
    type Params = TwoMassParams;

    fn model_name(&self) -> &'static str {
        TWO_MASS
    }

    fn state_names(&self) -> [&'static str; 3] {
        ["phi", "omega_m", "omega_l"]
    }

    fn state_units(&self) -> [&'static str; 3] {
        ["rad", "rad/s", "rad/s"]
    }

    fn nominal(&self) -> TwoMassParams {
        self.nominal
    }

    #[inline]
    fn derivative(&self, p: &TwoMassParams, x: &Vector3<f64>, u: f64, d: f64) -> Vector3<f64> {
        let slip = x[1] - x[2];
        let shaft = p.k * x[0] + p.bs * slip;
        Vector3::new(
            slip,
            (p.c * u - shaft - p.bm * x[1]) / p.jm,
            (shaft - p.bl * x[2]) / p.jl + d,
        )
    }

    fn linear(&self, p: &TwoMassParams, _sigma: f64) -> (Matrix3<f64>, Vector3<f64>) {
        #[rustfmt::skip]
        let a = Matrix3::new(
            0.0,          1.0,                     -1.0,
            -p.k / p.jm,  -(p.bs + p.bm) / p.jm,   p.bs / p.jm,
            p.k / p.jl,   p.bs / p.jl,             -(p.bs + p.bl) / p.jl,
        );
        (a, Vector3::new(0.0, p.c / p.jm, 0.0))
    }

    fn disturbance_input(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, 1.0)
    }

    fn sector(&self) -> Option<Sector> {
        None
    }

    fn dbar(&self) -> f64 {
        self.dbar
    }

    fn substeps(&self) -> u32 {
        self.substeps
    }

    fn theta_names(&self) -> &'static [&'static str] {
        &THETA
    }

    fn with_theta(&self, theta: &[f64; MAX_THETA]) -> TwoMassParams {
        TwoMassParams {
            bm: theta[0],
            k: theta[1],
            c: theta[2],
            ..self.nominal
        }
    }

    fn mode_count(&self) -> usize {
        self.modes.len()
    }

    fn mode_name(&self, mode: usize) -> &str {
        &self.modes[mode].name
    }

    fn mode_box(&self, mode: usize) -> [[f64; 2]; MAX_THETA] {
        let t = self.modes[mode].theta;
        [t[0], t[1], t[2], [0.0; 2]]
    }

    fn healthy_mode(&self) -> usize {
        self.modes.len() - 1
    }

    fn regressor(&self, q: usize, x: &Vector3<f64>, u: f64) -> Vector3<f64> {
        let n = &self.nominal;
        match q {
            0 => Vector3::new(0.0, -x[1] / n.jm, 0.0),
            1 => Vector3::new(0.0, -x[0] / n.jm, x[0] / n.jl),
            _ => Vector3::new(0.0, u / n.jm, 0.0),
        }
    }

    fn regressor_growth(&self, q: usize, v: &Vector3<f64>) -> Vector3<f64> {
        let n = &self.nominal;
        match q {
            0 => Vector3::new(0.0, v[1] / n.jm, 0.0),
            1 => Vector3::new(0.0, v[0] / n.jm, v[0] / n.jl),
            _ => Vector3::zeros(),
        }
    }

    fn jacobian_abs_bound(&self) -> Matrix3<f64> {
        let n = &self.nominal;
        let (mut bm, mut k) = (n.bm, n.k);
        for m in &self.modes {
            bm = bm.max(m.theta[0][1]);
            k = k.max(m.theta[1][1]);
        }
        #[rustfmt::skip]
        let j = Matrix3::new(
            0.0,       1.0,                   1.0,
            k / n.jm,  (n.bs + bm) / n.jm,    n.bs / n.jm,
            k / n.jl,  n.bs / n.jl,           (n.bs + n.bl) / n.jl,
        );
        j
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    model: String,
    #[serde(default = "one")]
    substeps: u32,
    nominal: TwoMassParams,
    uncertainty: RawUncertainty,
    disturbance: DisturbanceSpec,
    modes: Vec<RawMode>,
    limits: RawLimits,
}

fn one() -> u32 {
    1
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUncertainty {
    dbar: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    torque: f64,
    state: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMode {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    healthy: bool,
    bm: Option<[f64; 2]>,
    bm_scale: Option<[f64; 2]>,
    k: Option<[f64; 2]>,
    k_scale: Option<[f64; 2]>,
    c: Option<[f64; 2]>,
    c_scale: Option<[f64; 2]>,
}

impl RawFile {
    fn convert(self, src: &Source) -> Result<TwoMassConfig, ConfigError> {
        if self.model != TWO_MASS {
            return Err(src.error(
                "model",
                format!(
                    "is `{}`; this file has the two-mass schema, model = \"{TWO_MASS}\"",
                    self.model
                ),
            ));
        }
        let n = self.nominal;
        for (key, v, positive) in [
            ("nominal.jm", n.jm, true),
            ("nominal.jl", n.jl, true),
            ("nominal.k", n.k, true),
            ("nominal.bs", n.bs, false),
            ("nominal.bm", n.bm, false),
            ("nominal.bl", n.bl, false),
            ("nominal.c", n.c, true),
            ("uncertainty.dbar", self.uncertainty.dbar, false),
            ("limits.torque", self.limits.torque, true),
        ] {
            let ok = v.is_finite() && if positive { v > 0.0 } else { v >= 0.0 };
            if !ok {
                let want = if positive { "> 0" } else { ">= 0" };
                return Err(src.error(key, format!("is {v}; expected a finite value {want}")));
            }
        }
        if !(1..=crate::config::MAX_SUBSTEPS).contains(&self.substeps) {
            return Err(src.error(
                "substeps",
                format!(
                    "is {}; expected 1..={}",
                    self.substeps,
                    crate::config::MAX_SUBSTEPS
                ),
            ));
        }
        if let Some(i) = self
            .limits
            .state
            .iter()
            .position(|b| !(b.is_finite() && *b > 0.0))
        {
            return Err(src.error(
                "limits.state",
                format!(
                    "state[{i}] is {}; expected finite bounds > 0",
                    self.limits.state[i]
                ),
            ));
        }
        if matches!(self.disturbance, DisturbanceSpec::LinkMassError { .. }) {
            return Err(src.error(
                "disturbance.kind",
                "the two-mass model has no link mass: use none, constant or random",
            ));
        }
        self.disturbance
            .validate()
            .map_err(|(field, msg)| src.error(&format!("disturbance.{field}"), msg))?;
        let mut modes = Vec::with_capacity(self.modes.len());
        for (i, m) in self.modes.iter().enumerate() {
            let key = |k: &str| format!("modes[{i}].{k}");
            if m.name.trim().is_empty() {
                return Err(src.error(&key("name"), "must not be empty"));
            }
            let mut theta = [[0.0; 2]; 3];
            let given = [
                (m.bm, m.bm_scale, n.bm),
                (m.k, m.k_scale, n.k),
                (m.c, m.c_scale, n.c),
            ];
            for (q, (abs, scale, nominal)) in given.into_iter().enumerate() {
                let name = THETA[q];
                theta[q] = match (abs, scale) {
                    (Some(_), Some(_)) => {
                        return Err(src.error(
                            &key(&format!("{name}_scale")),
                            format!("give either `{name}` or `{name}_scale`, not both"),
                        ))
                    }
                    (Some(iv), None) => iv,
                    (None, Some(s)) => [s[0] * nominal, s[1] * nominal],
                    (None, None) => [nominal, nominal],
                };
                let iv = theta[q];
                if !(iv[0].is_finite() && iv[1].is_finite() && iv[0] <= iv[1] && iv[0] >= 0.0) {
                    return Err(src.error(
                        &key(name),
                        format!("gives {name} in {iv:?}: expected finite 0 <= lo <= hi"),
                    ));
                }
            }
            if theta[1][0] <= 0.0 || theta[2][0] <= 0.0 {
                return Err(src.error(&key("k"), "k and c must stay > 0 in every mode"));
            }
            modes.push(TwoMassMode {
                name: m.name.clone(),
                description: m.description.clone(),
                theta,
                healthy: m.healthy,
            });
        }
        let last = modes.len().saturating_sub(1);
        if modes.len() < 2 {
            return Err(src.error(
                "modes",
                "expected at least one fault mode and the fault-free mode",
            ));
        }
        for (j, m) in modes.iter().enumerate() {
            if m.healthy != (j == last) {
                return Err(src.error(
                    &format!("modes[{j}].healthy"),
                    "exactly the last [[modes]] entry is the fault-free mode (healthy = true)",
                ));
            }
            if let Some(i) = modes[..j].iter().position(|o| o.name == m.name) {
                return Err(src.error(
                    &format!("modes[{j}].name"),
                    format!("duplicate mode name `{}` (also modes[{i}])", m.name),
                ));
            }
        }
        let nominal_theta = Self::theta_of_raw(&n);
        if !(0..3).all(|q| interval_contains(modes[last].theta[q], nominal_theta[q])) {
            return Err(src.error(
                &format!("modes[{last}]"),
                "the healthy mode's intervals must contain the nominal parameters",
            ));
        }
        Ok(TwoMassConfig {
            nominal: n,
            dbar: self.uncertainty.dbar,
            disturbance: self.disturbance,
            substeps: self.substeps,
            modes,
            torque_limit: self.limits.torque,
            state_limits: self.limits.state,
        })
    }

    fn theta_of_raw(p: &TwoMassParams) -> [f64; 3] {
        TwoMassConfig::theta_of(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_loads_and_its_modes_are_boxes() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/two-mass/plant.toml");
        let cfg = TwoMassConfig::load(path.as_ref()).unwrap();
        assert_eq!(cfg.model_name(), TWO_MASS);
        assert_eq!(cfg.healthy_mode(), cfg.modes.len() - 1);
        for i in 0..cfg.mode_count() {
            let vs = cfg.mode_vertices(i);
            assert!(!vs.is_empty() && vs.len() <= 8);
            let c = cfg.mode_center(i);
            assert_eq!(
                (c.jm, c.jl, c.bs, c.bl),
                (
                    cfg.nominal.jm,
                    cfg.nominal.jl,
                    cfg.nominal.bs,
                    cfg.nominal.bl
                )
            );
        }
    }

    #[test]
    fn the_affine_form_is_the_model() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/two-mass/plant.toml");
        let cfg = TwoMassConfig::load(path.as_ref()).unwrap();
        let p = cfg.mode_center(0);
        let x = Vector3::new(0.1, -2.0, 0.7);
        let (a, b) = cfg.linear(&p, 1.0);
        let lin = a * x + b * 0.3 + cfg.disturbance_input() * 0.05;
        let f = cfg.derivative(&p, &x, 0.3, 0.05);
        assert!((lin - f).norm() < 1e-12 * (1.0 + f.norm()), "{lin} vs {f}");
        // The regressors are the exact derivatives in theta (f is affine in b_m, k, c).
        for q in 0..3 {
            let mut t = [p.bm, p.k, p.c, 0.0];
            t[q] += 1.0;
            let df = cfg.derivative(&cfg.with_theta(&t), &x, 0.3, 0.0)
                - cfg.derivative(&p, &x, 0.3, 0.0);
            let r = cfg.regressor(q, &x, 0.3);
            assert!((df - r).norm() < 1e-9, "theta {q}: {df} vs {r}");
        }
    }
}
