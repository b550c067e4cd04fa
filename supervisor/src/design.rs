//! Design of the bank: LQR with a prescribed degree of stability per mode, `H_i` from its
//! Riccati solution, and certificates computed over every vertex of every mode's box.
//!
//! For mode i with box centre `p_i`: `P_i` solves the CARE of `(A(p_i) + alpha I, B(p_i), Q, R)`,
//! `K_i = R^-1 B' P_i`, `H_i = P_i` (Anderson and Moore's prescribed-degree LQR: at the centre,
//! `V_i' <= -2 alpha V_i`). The certificates then do not rely on the centre: the closed loop
//! `A(p, s) - B(p) K` is affine in `(b, k, c)` and in the sector value `s = sin(theta_l)/theta_l`,
//! and the rate of `V = x'Hx` (largest generalized eigenvalue of `(A'H + HA, H)`) is convex in
//! them, so its maximum over the box times the sector is attained at a vertex. Checking every
//! vertex is therefore a proof for the whole interval and for the sin nonlinearity.

use nalgebra::{Matrix4, Vector4};
use plant_emulator::config::PlantConfig;
use plant_emulator::model::{self, Params};
use serde::{Deserialize, Serialize};
use std::fmt::{self, Write as _};

use crate::bank::{Bank, Controller, MAX_CONTROLLERS};
use crate::certificate::Certificate;
use crate::dwell;
use crate::linalg;

/// How the bank is designed; stored in the bank file so a bank records its own recipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignSettings {
    /// Only `"lqr-prescribed-degree"` today.
    pub method: String,
    /// Prescribed degree of stability alpha [1/s] of the LQR (the CARE is solved for A + alpha I).
    pub alpha: f64,
    /// Diagonal of the state weight Q.
    pub q: [f64; 4],
    /// Input weight R.
    pub r: f64,
    /// Share of the certified decay traded against the disturbance: eps_i = split * (-r_ii).
    pub disturbance_split: f64,
    /// Smallest growth rate m_i, n_i written [1/s] (a controller that also stabilizes other
    /// modes gets a finite dwell instead of an infinite one).
    pub growth_floor: f64,
    /// beta of Theorem 1.
    pub beta: f64,
}

impl DesignSettings {
    pub const METHOD: &'static str = "lqr-prescribed-degree";

    pub(crate) fn to_toml_body(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "method = {:?}", self.method);
        let _ = writeln!(s, "alpha = {:?}", self.alpha);
        let q: Vec<String> = self.q.iter().map(|v| format!("{v:?}")).collect();
        let _ = writeln!(s, "q = [{}]", q.join(", "));
        let _ = writeln!(s, "r = {:?}", self.r);
        let _ = writeln!(s, "disturbance_split = {:?}", self.disturbance_split);
        let _ = writeln!(s, "growth_floor = {:?}", self.growth_floor);
        let _ = writeln!(s, "beta = {:?}", self.beta);
        s
    }

    /// Checks the settings; the error names the key.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.method != Self::METHOD {
            return Err((
                "method",
                format!(
                    "unknown design method `{}`; expected `{}`",
                    self.method,
                    Self::METHOD
                ),
            ));
        }
        if !(self.alpha >= 0.0 && self.alpha.is_finite()) {
            return Err(("alpha", format!("must be >= 0, got {}", self.alpha)));
        }
        if self.q.iter().any(|v| !(*v >= 0.0 && v.is_finite())) {
            return Err(("q", "every weight must be >= 0 and finite".into()));
        }
        if !(self.r > 0.0 && self.r.is_finite()) {
            return Err(("r", format!("must be > 0, got {}", self.r)));
        }
        if !(self.disturbance_split > 0.0 && self.disturbance_split < 1.0) {
            return Err((
                "disturbance_split",
                format!("must be in (0, 1), got {}", self.disturbance_split),
            ));
        }
        if !(self.growth_floor > 0.0 && self.growth_floor.is_finite()) {
            return Err((
                "growth_floor",
                format!("must be > 0, got {}", self.growth_floor),
            ));
        }
        Ok(())
    }
}

/// Why a design failed.
#[derive(Debug, Clone, PartialEq)]
pub enum DesignError {
    Settings {
        key: &'static str,
        message: String,
    },
    TooManyModes(usize),
    /// The Riccati equation of a mode has no stabilizing solution.
    Riccati {
        mode: String,
    },
    /// A controller's V does not decay over its own mode's box (rate >= 0).
    NotCertified {
        controller: String,
        mode: String,
        rate: f64,
    },
    Beta(dwell::DwellError),
}

impl fmt::Display for DesignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DesignError::Settings { key, message } => write!(f, "design setting `{key}`: {message}"),
            DesignError::TooManyModes(n) => write!(f, "{n} modes; a bank holds at most {MAX_CONTROLLERS}"),
            DesignError::Riccati { mode } => write!(f, "no stabilizing Riccati solution for mode `{mode}`"),
            DesignError::NotCertified { controller, mode, rate } => write!(
                f,
                "{controller} is not certified on its own mode `{mode}`: V grows at rate {rate:.4} 1/s at a vertex \
                 (raise alpha or the weights, or narrow the mode's interval)"
            ),
            DesignError::Beta(e) => write!(f, "design setting `beta`: {e}"),
        }
    }
}

impl std::error::Error for DesignError {}

/// Worst-case rate of `V = x'Hx` along `x' = (A(p, s) - B(p) K) x` over the vertices `ps` and
/// the sector ends.
fn worst_rate(
    plant: &PlantConfig,
    ps: &[Params],
    gain: &nalgebra::RowVector4<f64>,
    h: &Matrix4<f64>,
) -> f64 {
    let mut worst = f64::NEG_INFINITY;
    for p in ps {
        for s in [plant.sector_min, 1.0] {
            let (a, b) = model::linear(p, plant.spring_sign, s);
            worst = worst.max(linalg::lyapunov_rate(&(a - b * gain), h));
        }
    }
    worst
}

/// Designs the bank for every mode of the plant file. Deterministic: the same inputs give
/// the same bank, bit for bit, on the same platform.
pub fn design(
    plant: &PlantConfig,
    plant_label: &str,
    settings: &DesignSettings,
) -> Result<Bank, DesignError> {
    settings
        .validate()
        .map_err(|(key, message)| DesignError::Settings { key, message })?;
    let m = plant.modes.len();
    if m > MAX_CONTROLLERS {
        return Err(DesignError::TooManyModes(m));
    }
    dwell::check_parameters(m, settings.beta, 1.0).map_err(DesignError::Beta)?;
    let q = Matrix4::from_diagonal(&Vector4::from(settings.q));
    let shift = Matrix4::identity() * settings.alpha;
    let vertices: Vec<Vec<Params>> = plant
        .modes
        .iter()
        .map(|mode| mode.vertices(&plant.nominal))
        .collect();

    let mut laws = Vec::with_capacity(m);
    for mode in &plant.modes {
        let (a, b) = model::linear(&mode.center(&plant.nominal), plant.spring_sign, 1.0);
        let p =
            linalg::care(&(a + shift), &b, &q, settings.r).ok_or_else(|| DesignError::Riccati {
                mode: mode.name.clone(),
            })?;
        let gain = b.transpose() * p / settings.r;
        laws.push((gain, p));
    }

    // rates[i][j]: V_i under u_i in mode j.  cross[i][j]: V_i in mode i under u_j.
    let rates: Vec<Vec<f64>> = (0..m)
        .map(|i| {
            (0..m)
                .map(|j| worst_rate(plant, &vertices[j], &laws[i].0, &laws[i].1))
                .collect()
        })
        .collect();
    let cross: Vec<Vec<f64>> = (0..m)
        .map(|i| {
            (0..m)
                .map(|j| worst_rate(plant, &vertices[i], &laws[j].0, &laws[i].1))
                .collect()
        })
        .collect();

    let dbar2 = plant.dbar * plant.dbar;
    let mut controllers = Vec::with_capacity(m);
    for i in 0..m {
        let name = format!("u{}", i + 1);
        let own = rates[i][i];
        if own >= 0.0 {
            return Err(DesignError::NotCertified {
                controller: name,
                mode: plant.modes[i].name.clone(),
                rate: own,
            });
        }
        let (gain, h) = laws[i];
        let eps = settings.disturbance_split * -own;
        let decay = -own - eps;
        let h44 = h[(3, 3)];
        let others = |row: &[f64]| {
            row.iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, r)| *r)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let growth = (others(&rates[i]) + eps).max(settings.growth_floor);
        let prune = (others(&cross[i]) + eps).max(settings.growth_floor);
        let certificate = Certificate {
            decay,
            growth,
            prune,
            gamma: h44 * dbar2 / (eps * decay),
            gamma_growth: h44 * dbar2 / (eps * growth),
            gamma_prune: h44 * dbar2 / (eps * prune),
        };
        controllers.push(Controller {
            name,
            mode: plant.modes[i].name.clone(),
            gain,
            h,
            certificate,
            rates: rates[i].clone(),
            prune_rates: cross[i].clone(),
        });
    }
    Ok(Bank {
        controllers,
        healthy: plant.healthy_mode(),
        chi: 1.0,
        beta: settings.beta,
        dbar: plant.dbar,
        design: settings.clone(),
        plant: plant_label.to_string(),
    })
}
