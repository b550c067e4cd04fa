//! The plant configuration (`config/plant.toml`): nominal parameters, uncertainty, the fault
//! modes of paper section 5 and the disturbance the emulator injects.
//!
//! The TOML schema (private `Raw*` types) is converted into [`PlantConfig`] and validated; every
//! rejection names the file, the line and the key. Schema summary:
//!
//! ```toml
//! spring_sign = "physical"   # or "as-printed"; default "physical"
//! substeps = 1               # RK4 substeps per control tick; default 1
//! [nominal]                  # jm, jl, k, b, c, mgh (all required)
//! [uncertainty]              # dbar (required), sector_min (default SIN_SECTOR_MIN)
//! [disturbance]              # kind = "none" | "link-mass-error" | "constant" | "random"
//! [[modes]]                  # name, description, healthy; b/k/c = [lo, hi] or b_scale/... = [lo, hi]
//! [limits]                   # torque (actuator limit), state = [|theta_m|, |omega_m|, |theta_l|, |omega_l|]
//! ```

use std::path::Path;

use runtime::config::{self, ConfigError, Source};
use serde::Deserialize;

use crate::disturbance::DisturbanceSpec;
use nalgebra::{Matrix4, SMatrix, SVector, Vector4};

use crate::model::{self, Params, PlantModel, Sector, SpringSign, MAX_THETA, SIN_SECTOR_MIN};

/// Relative tolerance of [`ModeSpec::contains`], so that a value written as `11.36` lies in an
/// interval computed as `0.25 * 45.44`.
pub const CONTAINS_RTOL: f64 = 1e-9;

/// A validated plant configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    /// Sign of the spring torque on the motor (see [`SpringSign`] for the erratum).
    pub spring_sign: SpringSign,
    /// Nominal (fault-free) parameters.
    pub nominal: Params,
    /// Certified disturbance bound `|d(t)| <= dbar` used by the certificates (paper: 0.017).
    pub dbar: f64,
    /// What the emulator injects by default.
    pub disturbance: DisturbanceSpec,
    /// Lower end of the `sin(theta_l)/theta_l` sector used by design (default: the global
    /// [`SIN_SECTOR_MIN`]).
    pub sector_min: f64,
    /// RK4 substeps per control tick (>= 1).
    pub substeps: u32,
    /// Modes in paper order: fault cases 1..M-1, then the fault-free mode M last.
    pub modes: Vec<ModeSpec>,
    /// The actuator's torque limit and the physical state bounds (`[limits]`).
    pub limits: Limits,
}

/// The physical limits of the plant: every run saturates torques beyond `torque` (counted)
/// and rejects states beyond `state` (per component, absolute values).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Actuator torque command limit (same unit as the input u).
    pub torque: f64,
    /// Bounds of |theta_m| [rad], |omega_m| [rad/s], |theta_l| [rad], |omega_l| [rad/s].
    pub state: [f64; 4],
}

impl Limits {
    /// The limits of the shipped plant (`config/plant.toml`), used when a plant file has no
    /// `[limits]`.
    pub const DEFAULT: Limits = Limits {
        torque: 20.0,
        state: [10.0, 100.0, 10.0, 50.0],
    };
}

/// The most RK4 substeps per tick a plant file may ask for (each tick costs that many steps).
pub const MAX_SUBSTEPS: u32 = 1000;

/// One mode: a box of (b, k, c) values; the other parameters are nominal.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeSpec {
    /// Short unique name, e.g. `"friction"`.
    pub name: String,
    /// Human-readable description.
    pub description: String,
    /// Interval of the motor friction b (absolute, `[lo, hi]`).
    pub b: [f64; 2],
    /// Interval of the joint stiffness k.
    pub k: [f64; 2],
    /// Interval of the actuator gain c.
    pub c: [f64; 2],
    /// The fault-free mode.
    pub healthy: bool,
}

impl ModeSpec {
    /// All corners of the (b, k, c) box, other parameters from `nominal`.
    ///
    /// Degenerate intervals give one value, so the count is `2^(non-degenerate intervals)`;
    /// order: b outermost, c innermost, low before high.
    pub fn vertices(&self, nominal: &Params) -> Vec<Params> {
        let ends = |iv: [f64; 2]| -> Vec<f64> {
            if iv[0] == iv[1] {
                vec![iv[0]]
            } else {
                iv.to_vec()
            }
        };
        let mut out = Vec::with_capacity(8);
        for &b in &ends(self.b) {
            for &k in &ends(self.k) {
                for &c in &ends(self.c) {
                    out.push(Params {
                        b,
                        k,
                        c,
                        ..*nominal
                    });
                }
            }
        }
        out
    }

    /// The center of the box, other parameters from `nominal`.
    pub fn center(&self, nominal: &Params) -> Params {
        let mid = |iv: [f64; 2]| 0.5 * (iv[0] + iv[1]);
        Params {
            b: mid(self.b),
            k: mid(self.k),
            c: mid(self.c),
            ..*nominal
        }
    }

    /// Whether b, k and c of `p` lie in the box (relative tolerance [`CONTAINS_RTOL`]);
    /// the other parameters are not checked.
    pub fn contains(&self, p: &Params) -> bool {
        interval_contains(self.b, p.b)
            && interval_contains(self.k, p.k)
            && interval_contains(self.c, p.c)
    }
}

/// `lo <= v <= hi` up to [`CONTAINS_RTOL`].
pub(crate) fn interval_contains(iv: [f64; 2], v: f64) -> bool {
    let tol = CONTAINS_RTOL * iv[0].abs().max(iv[1].abs());
    iv[0] - tol <= v && v <= iv[1] + tol
}

impl PlantConfig {
    /// Reads, parses and validates the file at `path`.
    pub fn load(path: &Path) -> Result<PlantConfig, ConfigError> {
        let (raw, src) = config::load::<RawPlant>(path)?;
        raw.convert(&src)
    }

    /// Parses and validates `text` as if read from `path`.
    pub fn from_str(path: &Path, text: &str) -> Result<PlantConfig, ConfigError> {
        let (raw, src) = config::parse::<RawPlant>(path, text)?;
        raw.convert(&src)
    }

    /// 0-based index of the healthy (fault-free) mode: the last one in a validated config.
    pub fn healthy_mode(&self) -> usize {
        self.modes
            .iter()
            .position(|m| m.healthy)
            .unwrap_or(self.modes.len().saturating_sub(1))
    }
}

/// The flexible joint behind the plant interface: `N = 4`, theta = (b, k, c), the sector
/// `sin(theta_l)/theta_l` on `theta_l`, the disturbance on the `omega_l` equation.
impl PlantModel<4> for PlantConfig {
    type Params = Params;

    fn model_name(&self) -> &'static str {
        FLEXIBLE_JOINT
    }

    fn state_names(&self) -> [&'static str; 4] {
        ["theta_m", "omega_m", "theta_l", "omega_l"]
    }

    fn state_units(&self) -> [&'static str; 4] {
        ["rad", "rad/s", "rad", "rad/s"]
    }

    fn nominal(&self) -> Params {
        self.nominal
    }

    #[inline]
    fn derivative(&self, p: &Params, x: &SVector<f64, 4>, u: f64, d: f64) -> SVector<f64, 4> {
        model::derivative(p, self.spring_sign, x, u, d)
    }

    fn linear(&self, p: &Params, sigma: f64) -> (Matrix4<f64>, Vector4<f64>) {
        model::linear(p, self.spring_sign, sigma)
    }

    fn disturbance_input(&self) -> Vector4<f64> {
        Vector4::new(0.0, 0.0, 0.0, 1.0)
    }

    fn sector(&self) -> Option<Sector> {
        Some(Sector {
            state_index: 2,
            state_name: "theta_l",
            global: [SIN_SECTOR_MIN, 1.0],
            sigma: model::sinc,
        })
    }

    fn sector_global(&self) -> [f64; 2] {
        [self.sector_min, 1.0]
    }

    /// `cos(theta_l)` in `[-1, 1]`.
    fn slope_range(&self) -> [f64; 2] {
        [-1.0, 1.0]
    }

    fn dbar(&self) -> f64 {
        self.dbar
    }

    fn substeps(&self) -> u32 {
        self.substeps
    }

    fn theta_names(&self) -> &'static [&'static str] {
        &["b", "k", "c"]
    }

    fn with_theta(&self, theta: &[f64; MAX_THETA]) -> Params {
        Params {
            b: theta[0],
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
        let m = &self.modes[mode];
        [m.b, m.k, m.c, [0.0; 2]]
    }

    fn healthy_mode(&self) -> usize {
        PlantConfig::healthy_mode(self)
    }

    fn mode_vertices(&self, mode: usize) -> Vec<Params> {
        self.modes[mode].vertices(&self.nominal)
    }

    fn mode_center(&self, mode: usize) -> Params {
        self.modes[mode].center(&self.nominal)
    }

    /// f is affine in b, k and c (through `1/Jm`, `1/Jl`).
    fn regressor(&self, q: usize, x: &Vector4<f64>, u: f64) -> Vector4<f64> {
        let n = &self.nominal;
        match q {
            0 => Vector4::new(0.0, -x[1] / n.jm, 0.0, 0.0),
            1 => {
                let spring = x[2] - x[0];
                Vector4::new(
                    0.0,
                    self.spring_sign.factor() * spring / n.jm,
                    0.0,
                    -spring / n.jl,
                )
            }
            _ => Vector4::new(0.0, u / n.jm, 0.0, 0.0),
        }
    }

    /// 0 for c: the torque is known exactly.
    fn regressor_growth(&self, q: usize, v: &Vector4<f64>) -> Vector4<f64> {
        let n = &self.nominal;
        match q {
            0 => Vector4::new(0.0, v[1] / n.jm, 0.0, 0.0),
            1 => Vector4::new(0.0, (v[0] + v[2]) / n.jm, 0.0, (v[0] + v[2]) / n.jl),
            _ => Vector4::zeros(),
        }
    }

    fn jacobian_abs_bound(&self) -> SMatrix<f64, 4, 4> {
        let n = &self.nominal;
        let (mut kmax, mut bmax) = (n.k, n.b);
        for mode in &self.modes {
            kmax = kmax.max(mode.k[1]);
            bmax = bmax.max(mode.b[1]);
        }
        #[rustfmt::skip]
        let jabs = Matrix4::new(
            0.0,           1.0,          0.0,                     0.0,
            kmax / n.jm,   bmax / n.jm,  kmax / n.jm,             0.0,
            0.0,           0.0,          0.0,                     1.0,
            kmax / n.jl,   0.0,          (kmax + n.mgh) / n.jl,   0.0,
        );
        jabs
    }
}

/// The plant models a plant file can name (`model = ".."`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantKind {
    /// `"flexible-joint"` (the default when the key is absent): [`PlantConfig`], N = 4.
    FlexibleJoint,
    /// `"two-mass"`: [`crate::two_mass::TwoMassConfig`], N = 3.
    TwoMass,
}

/// Which model the plant file at `path` names (its `model` key; absent: the flexible joint),
/// so the executors can monomorphize on it before reading the file with its own schema.
pub fn model_of(path: &Path) -> Result<PlantKind, ConfigError> {
    /// Only the `model` key; every other key is left to the model's own schema.
    #[derive(Deserialize)]
    struct Head {
        model: Option<String>,
    }
    let (head, src) = config::load::<Head>(path)?;
    match head.model.as_deref() {
        None | Some(FLEXIBLE_JOINT) => Ok(PlantKind::FlexibleJoint),
        Some(crate::two_mass::TWO_MASS) => Ok(PlantKind::TwoMass),
        Some(other) => Err(src.error(
            "model",
            format!(
                "unknown plant model `{other}`; expected `{FLEXIBLE_JOINT}` or `{}`",
                crate::two_mass::TWO_MASS
            ),
        )),
    }
}

/// `model = ".."` of the flexible joint's plant file (the default when the key is absent).
pub const FLEXIBLE_JOINT: &str = "flexible-joint";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlant {
    #[serde(default = "flexible_joint")]
    model: String,
    #[serde(default)]
    spring_sign: SpringSign,
    #[serde(default = "one")]
    substeps: u32,
    nominal: Params,
    uncertainty: RawUncertainty,
    disturbance: DisturbanceSpec,
    modes: Vec<RawMode>,
    limits: Option<Limits>,
}

fn one() -> u32 {
    1
}

fn flexible_joint() -> String {
    FLEXIBLE_JOINT.to_string()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUncertainty {
    dbar: f64,
    sector_min: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMode {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    healthy: bool,
    b: Option<[f64; 2]>,
    b_scale: Option<[f64; 2]>,
    k: Option<[f64; 2]>,
    k_scale: Option<[f64; 2]>,
    c: Option<[f64; 2]>,
    c_scale: Option<[f64; 2]>,
}

/// Which values a parameter may take: strictly positive, or zero allowed.
#[derive(Clone, Copy)]
enum Sign {
    Positive,
    NonNegative,
}

fn check_param(src: &Source, key: &str, v: f64, sign: Sign) -> Result<(), ConfigError> {
    let ok = v.is_finite()
        && match sign {
            Sign::Positive => v > 0.0,
            Sign::NonNegative => v >= 0.0,
        };
    if ok {
        return Ok(());
    }
    let want = match sign {
        Sign::Positive => "a finite value > 0",
        Sign::NonNegative => "a finite value >= 0",
    };
    Err(src.error(key, format!("is {v}; expected {want}")))
}

impl RawPlant {
    fn convert(self, src: &Source) -> Result<PlantConfig, ConfigError> {
        if self.model != FLEXIBLE_JOINT {
            return Err(src.error(
                "model",
                format!(
                    "is `{}`; this file has the flexible joint's schema, model = \"{FLEXIBLE_JOINT}\"",
                    self.model
                ),
            ));
        }
        let n = &self.nominal;
        check_param(src, "nominal.jm", n.jm, Sign::Positive)?;
        check_param(src, "nominal.jl", n.jl, Sign::Positive)?;
        check_param(src, "nominal.k", n.k, Sign::Positive)?;
        check_param(src, "nominal.b", n.b, Sign::NonNegative)?;
        check_param(src, "nominal.c", n.c, Sign::Positive)?;
        check_param(src, "nominal.mgh", n.mgh, Sign::NonNegative)?;
        if self.substeps < 1 {
            return Err(src.error("substeps", "is 0; expected at least 1 RK4 substep per tick"));
        }
        if self.substeps > MAX_SUBSTEPS {
            return Err(src.error(
                "substeps",
                format!(
                    "is {}; at most {MAX_SUBSTEPS} RK4 substeps per tick",
                    self.substeps
                ),
            ));
        }
        let limits = self.limits.unwrap_or(Limits::DEFAULT);
        if !(limits.torque.is_finite() && limits.torque > 0.0) {
            return Err(src.error(
                "limits.torque",
                format!("is {}; expected a finite torque limit > 0", limits.torque),
            ));
        }
        if let Some(i) = limits
            .state
            .iter()
            .position(|b| !(b.is_finite() && *b > 0.0))
        {
            return Err(src.error(
                "limits.state",
                format!(
                    "state[{i}] is {}; expected finite bounds > 0",
                    limits.state[i]
                ),
            ));
        }
        let dbar = self.uncertainty.dbar;
        check_param(src, "uncertainty.dbar", dbar, Sign::NonNegative)?;
        let sector_min = self.uncertainty.sector_min.unwrap_or(SIN_SECTOR_MIN);
        if !(SIN_SECTOR_MIN..1.0).contains(&sector_min) {
            return Err(src.error(
                "uncertainty.sector_min",
                format!(
                    "is {sector_min}; expected a value in [{SIN_SECTOR_MIN}, 1) \
                     (min of sin(z)/z over all z is {SIN_SECTOR_MIN})"
                ),
            ));
        }
        self.disturbance
            .validate()
            .map_err(|(field, msg)| src.error(&format!("disturbance.{field}"), msg))?;

        let modes = self
            .modes
            .iter()
            .enumerate()
            .map(|(i, m)| m.convert(src, i, n))
            .collect::<Result<Vec<_>, _>>()?;
        check_modes(src, &modes, n)?;

        Ok(PlantConfig {
            spring_sign: self.spring_sign,
            nominal: self.nominal,
            dbar,
            disturbance: self.disturbance,
            sector_min,
            substeps: self.substeps,
            modes,
            limits,
        })
    }
}

impl RawMode {
    fn convert(&self, src: &Source, i: usize, n: &Params) -> Result<ModeSpec, ConfigError> {
        let key = |k: &str| format!("modes[{i}].{k}");
        if self.name.trim().is_empty() {
            return Err(src.error(&key("name"), "must not be empty"));
        }
        let interval = |name: &str,
                        abs: Option<[f64; 2]>,
                        scale: Option<[f64; 2]>,
                        nominal: f64,
                        sign: Sign|
         -> Result<[f64; 2], ConfigError> {
            let (given, iv, k) = match (abs, scale) {
                (Some(_), Some(_)) => {
                    return Err(src.error(
                        &key(&format!("{name}_scale")),
                        format!("give either `{name}` (absolute) or `{name}_scale` (fraction of nominal), not both"),
                    ))
                }
                (Some(iv), None) => (iv, iv, key(name)),
                (None, Some(s)) => (s, [s[0] * nominal, s[1] * nominal], key(&format!("{name}_scale"))),
                (None, None) => return Ok([nominal, nominal]),
            };
            if !(given[0].is_finite() && given[1].is_finite()) {
                return Err(src.error(&k, format!("{given:?} is not finite")));
            }
            if given[0] > given[1] {
                return Err(src.error(
                    &k,
                    format!("empty interval {given:?}: expected [lo, hi] with lo <= hi"),
                ));
            }
            let ok = match sign {
                Sign::Positive => iv[0] > 0.0,
                Sign::NonNegative => iv[0] >= 0.0,
            };
            if !ok {
                let want = match sign {
                    Sign::Positive => "> 0",
                    Sign::NonNegative => ">= 0",
                };
                return Err(src.error(
                    &k,
                    format!("gives {name} in {iv:?}; every value must be {want}"),
                ));
            }
            Ok(iv)
        };
        Ok(ModeSpec {
            name: self.name.clone(),
            description: self.description.clone(),
            b: interval("b", self.b, self.b_scale, n.b, Sign::NonNegative)?,
            k: interval("k", self.k, self.k_scale, n.k, Sign::Positive)?,
            c: interval("c", self.c, self.c_scale, n.c, Sign::Positive)?,
            healthy: self.healthy,
        })
    }
}

fn check_modes(src: &Source, modes: &[ModeSpec], n: &Params) -> Result<(), ConfigError> {
    if modes.len() < 2 {
        return Err(src.error(
            "modes",
            format!(
                "{} mode(s) given; expected at least one fault mode and the fault-free mode",
                modes.len()
            ),
        ));
    }
    for (j, m) in modes.iter().enumerate() {
        if let Some(i) = modes[..j].iter().position(|o| o.name == m.name) {
            return Err(src.error(
                &format!("modes[{j}].name"),
                format!("duplicate mode name `{}` (also modes[{i}])", m.name),
            ));
        }
    }
    let healthy: Vec<usize> = (0..modes.len()).filter(|&j| modes[j].healthy).collect();
    let last = modes.len() - 1;
    match healthy.as_slice() {
        [] => Err(src.error(
            &format!("modes[{last}]"),
            "no mode has `healthy = true`; the fault-free mode must be the last [[modes]] entry",
        )),
        [j] if *j != last => Err(src.error(
            &format!("modes[{j}].healthy"),
            format!(
                "the healthy mode must be the last [[modes]] entry (paper: mode M = {})",
                modes.len()
            ),
        )),
        [_] if !modes[last].contains(n) => Err(src.error(
            &format!("modes[{last}]"),
            "the healthy mode's intervals must contain the nominal parameters",
        )),
        [_] => Ok(()),
        [_, j, ..] => Err(src.error(
            &format!("modes[{j}].healthy"),
            "more than one mode has `healthy = true`",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::disturbance::DisturbanceSpec;

    pub(crate) const BASE: &str = "\
spring_sign = \"physical\"
substeps = 1
[nominal]
jm = 0.935
jl = 23.303
k = 45.440
b = 1.169
c = 20.196
mgh = 7.760
[uncertainty]
dbar = 0.017
[disturbance]
kind = \"link-mass-error\"
fraction = 0.1
[[modes]]
name = \"friction\"
b = [10.0, 15.0]
[[modes]]
name = \"stiffness\"
k_scale = [0.25, 0.5]
[[modes]]
name = \"fault-free\"
healthy = true
";

    fn parse(text: &str) -> Result<PlantConfig, ConfigError> {
        PlantConfig::from_str(Path::new("plant.toml"), text)
    }

    #[test]
    fn base_parses_with_defaults() {
        let cfg = parse(BASE).unwrap();
        assert_eq!(cfg.modes.len(), 3);
        assert_eq!(cfg.healthy_mode(), 2);
        assert_eq!(cfg.sector_min, SIN_SECTOR_MIN);
        assert_eq!(
            cfg.disturbance,
            DisturbanceSpec::LinkMassError { fraction: 0.1 }
        );
        assert_eq!(cfg.modes[0].b, [10.0, 15.0]);
        assert_eq!(cfg.modes[0].k, [45.44, 45.44]);
        assert_eq!(cfg.modes[1].k, [0.25 * 45.44, 0.5 * 45.44]);
        assert_eq!(cfg.modes[2].vertices(&cfg.nominal), vec![cfg.nominal]);
        let defaults = BASE.replace("spring_sign = \"physical\"\nsubsteps = 1\n", "");
        let cfg = parse(&defaults).unwrap();
        assert_eq!((cfg.spring_sign, cfg.substeps), (SpringSign::Physical, 1));
    }

    /// Each rule: (replace this, with this, expected key, expected line).
    #[test]
    fn each_validation_rule_names_key_and_line() {
        let cases: &[(&str, &str, &str, usize)] = &[
            ("jm = 0.935", "jm = 0.0", "nominal.jm", 4),
            ("jl = 23.303", "jl = -1.0", "nominal.jl", 5),
            ("k = 45.440", "k = nan", "nominal.k", 6),
            ("b = 1.169", "b = -0.1", "nominal.b", 7),
            ("c = 20.196", "c = 0.0", "nominal.c", 8),
            ("mgh = 7.760", "mgh = inf", "nominal.mgh", 9),
            ("substeps = 1", "substeps = 0", "substeps", 2),
            ("dbar = 0.017", "dbar = -0.017", "uncertainty.dbar", 11),
            (
                "dbar = 0.017",
                "dbar = 0.017\nsector_min = 1.0",
                "uncertainty.sector_min",
                12,
            ),
            (
                "dbar = 0.017",
                "dbar = 0.017\nsector_min = -0.3",
                "uncertainty.sector_min",
                12,
            ),
            (
                "fraction = 0.1",
                "fraction = nan",
                "disturbance.fraction",
                14,
            ),
            ("b = [10.0, 15.0]", "b = [15.0, 10.0]", "modes[0].b", 17),
            ("b = [10.0, 15.0]", "b = [-1.0, 15.0]", "modes[0].b", 17),
            ("b = [10.0, 15.0]", "b = [10.0, inf]", "modes[0].b", 17),
            (
                "b = [10.0, 15.0]",
                "b = [10.0, 15.0]\nb_scale = [1.0, 2.0]",
                "modes[0].b_scale",
                18,
            ),
            (
                "k_scale = [0.25, 0.5]",
                "k_scale = [0.0, 0.5]",
                "modes[1].k_scale",
                20,
            ),
            (
                "k_scale = [0.25, 0.5]",
                "k_scale = [0.5, 0.25]",
                "modes[1].k_scale",
                20,
            ),
            (
                "name = \"stiffness\"",
                "name = \"friction\"",
                "modes[1].name",
                19,
            ),
            ("name = \"stiffness\"", "name = \" \"", "modes[1].name", 19),
            ("healthy = true", "healthy = false", "modes[2]", 21),
            (
                "k_scale = [0.25, 0.5]\n[[modes]]\nname = \"fault-free\"\nhealthy = true",
                "k_scale = [0.25, 0.5]\nhealthy = true\n[[modes]]\nname = \"fault-free\"",
                "modes[1].healthy",
                21,
            ),
            (
                "name = \"fault-free\"",
                "name = \"fault-free\"\nc = [30.0, 40.0]",
                "modes[2]",
                21,
            ),
        ];
        for &(from, to, key, line) in cases {
            assert!(BASE.contains(from), "{from}");
            let text = BASE.replacen(from, to, 1);
            let err = parse(&text).expect_err(&format!("{to} should be rejected"));
            assert_eq!(err.key.as_deref(), Some(key), "{to}: {err}");
            assert_eq!(err.line, Some(line), "{to}: {err}");
            assert_eq!(err.file, Path::new("plant.toml"));
        }
    }

    #[test]
    fn two_healthy_modes_name_the_second() {
        let text = BASE.replacen("b = [10.0, 15.0]", "b = [10.0, 15.0]\nhealthy = true", 1);
        let err = parse(&text).unwrap_err();
        // modes[0] and modes[2] are both healthy: the second one is reported.
        assert_eq!(err.key.as_deref(), Some("modes[2].healthy"), "{err}");
        assert!(err.message.contains("more than one"), "{err}");
    }

    #[test]
    fn too_few_modes() {
        let i = BASE.find("[[modes]]\nname = \"stiffness\"").unwrap();
        let j = BASE.find("[[modes]]\nname = \"fault-free\"").unwrap();
        let text = format!("{}{}", &BASE[..i], &BASE[j..]).replacen(
            "[[modes]]\nname = \"friction\"\nb = [10.0, 15.0]\n",
            "",
            1,
        );
        let err = parse(&text).unwrap_err();
        assert_eq!(err.key.as_deref(), Some("modes"), "{err}");
        assert_eq!(err.line, Some(15), "{err}");
    }

    #[test]
    fn schema_errors_name_key_and_line() {
        let err = parse(&BASE.replace("mgh = 7.760", "mgh = 7.760\nmgg = 1.0")).unwrap_err();
        assert_eq!(
            (err.key.as_deref(), err.line),
            (Some("mgg"), Some(10)),
            "{err}"
        );
        let err = parse(&BASE.replace("b = [10.0, 15.0]", "b = [10.0]")).unwrap_err();
        assert_eq!(
            (err.key.as_deref(), err.line),
            (Some("b"), Some(17)),
            "{err}"
        );
        let err =
            parse(&BASE.replace("kind = \"link-mass-error\"", "kind = \"gusts\"")).unwrap_err();
        assert_eq!(err.line, Some(13), "{err}");
        let err =
            parse(&BASE.replace("fraction = 0.1", "fraction = 0.1\nbound = 2.0")).unwrap_err();
        assert_eq!(
            (err.key.as_deref(), err.line),
            (Some("bound"), Some(15)),
            "{err}"
        );
        let none = BASE.replace("kind = \"link-mass-error\"", "kind = \"none\"");
        let err = parse(&none).unwrap_err();
        assert_eq!(
            (err.key.as_deref(), err.line),
            (Some("fraction"), Some(14)),
            "{err}"
        );
        let none = none.replace("fraction = 0.1\n", "");
        assert_eq!(parse(&none).unwrap().disturbance, DisturbanceSpec::None);
        let err = parse(&BASE.replace("spring_sign = \"physical\"", "spring_sign = \"printed\""))
            .unwrap_err();
        assert_eq!(
            (err.key.as_deref(), err.line),
            (Some("spring_sign"), Some(1)),
            "{err}"
        );
    }

    #[test]
    fn contains_tolerates_rounding_only() {
        let m = ModeSpec {
            name: "m".into(),
            description: String::new(),
            b: [10.0, 15.0],
            k: [0.25 * 45.44, 0.75 * 45.44],
            c: [20.196, 20.196],
            healthy: false,
        };
        let n = Params {
            jm: 1.0,
            jl: 1.0,
            k: 45.44,
            b: 1.169,
            c: 20.196,
            mgh: 1.0,
        };
        assert!(m.contains(&Params {
            b: 10.0,
            k: 34.08,
            ..n
        }));
        assert!(!m.contains(&Params {
            b: 9.999,
            k: 20.0,
            ..n
        }));
        assert!(!m.contains(&Params {
            b: 12.0,
            k: 34.1,
            ..n
        }));
        assert!(!m.contains(&Params {
            b: 12.0,
            k: 20.0,
            c: 20.2,
            ..n
        }));
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        fn interval() -> impl Strategy<Value = [f64; 2]> {
            prop_oneof![
                (0.1f64..100.0).prop_map(|v| [v, v]),
                (0.1f64..100.0, 0.0f64..50.0).prop_map(|(lo, w)| [lo, lo + w]),
            ]
        }

        proptest! {
            #[test]
            fn vertices_and_center_lie_in_the_box(b in interval(), k in interval(), c in interval()) {
                let m = ModeSpec { name: "m".into(), description: String::new(), b, k, c, healthy: false };
                let n = Params { jm: 0.9, jl: 23.0, k: 45.0, b: 1.2, c: 20.0, mgh: 7.7 };
                let vs = m.vertices(&n);
                let dims = [b, k, c].iter().filter(|iv| iv[0] != iv[1]).count();
                prop_assert_eq!(vs.len(), 1 << dims);
                for v in &vs {
                    prop_assert!(m.contains(v));
                    prop_assert_eq!((v.jm, v.jl, v.mgh), (n.jm, n.jl, n.mgh));
                }
                for (i, v) in vs.iter().enumerate() {
                    prop_assert!(vs[..i].iter().all(|w| w != v), "duplicate vertex");
                }
                prop_assert!(m.contains(&m.center(&n)));
            }
        }
    }
}
