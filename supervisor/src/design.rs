//! Design of the bank: LQR gains per mode, `H_i` by a convex program for the best certified
//! decay on the controller's region, and certificates computed over every vertex of every
//! mode's box.
//!
//! Gains: for mode i with box centre `p_i`, `P_i` solves the CARE of `(A(p_i) + alpha I, B(p_i),
//! Q, R)` and `K_i = R^-1 B' P_i` (Anderson and Moore's prescribed-degree LQR).
//!
//! Lyapunov matrices, two methods:
//! * `"lqr-prescribed-degree"`: `H_i = P_i` (the first bank of this project).
//! * `"lqr-gevp"` (the shipped bank): `H_i` maximizes the decay rate certified on mode i's box
//!   times the sector of `sin(theta_l)/theta_l` on the region `|theta_l| <= region_theta_l_max`,
//!   i.e. `[sin(theta_max)/theta_max, 1]`, subject to a decay of at least
//!   `global_decay_fraction` times the best global rate on the global sector `[sector_min, 1]`
//!   (so the same `V_i` also carries a certificate valid everywhere, the fallback when the state
//!   leaves the region). Solved by bisection on the rate over LMI feasibility ([`crate::lmi`]).
//!
//! Certificates: the closed loop `A(p, s) - B(p) K` is affine in `(b, k, c)` and in the sector
//! value `s`, and the rate of `V = x'Hx` (largest generalized eigenvalue of `(A'H + HA, H)`) is
//! convex in them, so its maximum over the box times the sector is attained at a vertex.
//! Checking every vertex is therefore a proof for the whole interval and for the sin
//! nonlinearity *on the sector's premise*: the regional certificate holds while
//! `|theta_l| <= region_theta_l_max`, which the supervisor checks on every sample
//! (`Premise`); the global one holds everywhere.
//!
//! Departure from the paper, marked: the paper's certificates are global (its Assumption 1); a
//! regional certificate with a monitored premise is this project's addition, needed because the
//! global sector of sin leaves u5's certified decay too loose to see case 1 (docs/results.md).

use nalgebra::{RowSVector, SMatrix, SVector};
use plant_emulator::PlantModel;
use serde::{Deserialize, Serialize};
use std::fmt::{self, Write as _};

use crate::bank::{Bank, Controller, GlobalCertificate, Premise, MAX_CONTROLLERS};
use crate::certificate::Certificate;
use crate::dwell;
use crate::linalg;
use crate::lmi;

/// How the bank is designed; stored in the bank file so a bank records its own recipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignSettings {
    /// `"lqr-gevp"` (H by the convex program on the region) or `"lqr-prescribed-degree"`
    /// (H = the Riccati solution, global sector only).
    pub method: String,
    /// Prescribed degree of stability alpha [1/s] of the LQR (the CARE is solved for A + alpha I).
    pub alpha: f64,
    /// Diagonal of the state weight Q (one entry per state of the plant model).
    pub q: Vec<f64>,
    /// Input weight R.
    pub r: f64,
    /// Share of the certified decay traded against the disturbance: eps_i = split * (-r_ii).
    pub disturbance_split: f64,
    /// Smallest growth rate m_i, n_i written [1/s] (a controller that also stabilizes other
    /// modes gets a finite dwell instead of an infinite one).
    pub growth_floor: f64,
    /// beta of Theorem 1.
    pub beta: f64,
    /// `"lqr-gevp"`: the region of the regional certificates, `|theta_l| <= region_theta_l_max`
    /// (rad), in (0, pi). Absent: global certificates only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub region_theta_l_max: Option<f64>,
    /// The supervisor leaves the regional certificates once `|theta_l| > region_theta_l_max -
    /// premise_guard` on a sample (the guard covers the motion between two samples), in rad.
    #[serde(default)]
    pub premise_guard: f64,
    /// `"lqr-gevp"`: the global decay each `H_i` must keep, as a fraction in (0, 1) of the best
    /// global rate of its controller.
    #[serde(default = "default_global_fraction")]
    pub global_decay_fraction: f64,
    /// `"lqr-gevp"`: the largest growth rate [1/s] each `V_i` may have under another mode
    /// (m_i of (5)) or while another controller runs in mode i (n_i of Assumption 3), on the
    /// global sector (so on the region too). Bounds the dwell times of (14) from below.
    #[serde(default = "default_growth_cap")]
    pub growth_cap: f64,
    /// `"lqr-gevp"`: the same for the rates n_i of Assumption 3 (they only set how much the
    /// pruning test (16) of Algorithm 2 can see, not the dwell times).
    #[serde(default = "default_prune_cap")]
    pub prune_cap: f64,
}

fn default_prune_cap() -> f64 {
    40.0
}

fn default_growth_cap() -> f64 {
    8.0
}

fn default_global_fraction() -> f64 {
    0.5
}

impl DesignSettings {
    pub const METHOD: &'static str = "lqr-prescribed-degree";
    /// LQR gains, H by bisection on the regional decay rate over LMI feasibility.
    pub const METHOD_GEVP: &'static str = "lqr-gevp";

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
        if let Some(t) = self.region_theta_l_max {
            let _ = writeln!(s, "region_theta_l_max = {t:?}");
            let _ = writeln!(s, "premise_guard = {:?}", self.premise_guard);
        }
        // The GEVP's own settings, with or without a region (a bank records its recipe).
        if self.region_theta_l_max.is_some() || self.method == Self::METHOD_GEVP {
            let _ = writeln!(
                s,
                "global_decay_fraction = {:?}",
                self.global_decay_fraction
            );
            let _ = writeln!(s, "growth_cap = {:?}", self.growth_cap);
            let _ = writeln!(s, "prune_cap = {:?}", self.prune_cap);
        }
        s
    }

    /// Checks the settings; the error names the key.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.method != Self::METHOD && self.method != Self::METHOD_GEVP {
            return Err((
                "method",
                format!(
                    "unknown design method `{}`; expected `{}` or `{}`",
                    self.method,
                    Self::METHOD_GEVP,
                    Self::METHOD
                ),
            ));
        }
        if let Some(t) = self.region_theta_l_max {
            if self.method != Self::METHOD_GEVP {
                return Err((
                    "region_theta_l_max",
                    format!("a region needs method = `{}`", Self::METHOD_GEVP),
                ));
            }
            if !(t > 0.0 && t < std::f64::consts::PI) {
                return Err((
                    "region_theta_l_max",
                    format!("must be in (0, pi) rad, got {t}"),
                ));
            }
            if !(self.premise_guard >= 0.0 && self.premise_guard < t) {
                return Err((
                    "premise_guard",
                    format!(
                        "must be in [0, region_theta_l_max = {t}), got {}",
                        self.premise_guard
                    ),
                ));
            }
        }
        for (key, v) in [
            ("growth_cap", self.growth_cap),
            ("prune_cap", self.prune_cap),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err((key, format!("must be > 0 and finite, got {v}")));
            }
        }
        if !(self.global_decay_fraction > 0.0 && self.global_decay_fraction < 1.0) {
            return Err((
                "global_decay_fraction",
                format!("must be in (0, 1), got {}", self.global_decay_fraction),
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
    /// `q` does not have one weight per state of the plant model.
    StateWeights {
        given: usize,
        states: usize,
    },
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
            DesignError::StateWeights { given, states } => write!(
                f,
                "design setting `q`: {given} weights given; the plant model has {states} states"
            ),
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
/// the sector ends `sector`.
fn worst_rate<const N: usize, M: PlantModel<N>>(
    plant: &M,
    ps: &[M::Params],
    sector: [f64; 2],
    gain: &RowSVector<f64, N>,
    h: &SMatrix<f64, N, N>,
) -> f64 {
    let mut worst = f64::NEG_INFINITY;
    for a in closed_loops(plant, ps, sector, gain) {
        worst = worst.max(linalg::lyapunov_rate(&a, h));
    }
    worst
}

/// The closed-loop matrices at every vertex of `ps` times both sector ends.
fn closed_loops<const N: usize, M: PlantModel<N>>(
    plant: &M,
    ps: &[M::Params],
    sector: [f64; 2],
    gain: &RowSVector<f64, N>,
) -> Vec<SMatrix<f64, N, N>> {
    let mut out = Vec::with_capacity(2 * ps.len());
    for p in ps {
        for s in sector {
            let (a, b) = plant.linear(p, s);
            out.push(a - b * gain);
        }
    }
    out
}

/// Upper end of the bisection: no common H decays faster than twice the smallest distance of
/// a vertex's eigenvalues to the imaginary axis.
fn rate_ceiling<const N: usize>(loops: &[SMatrix<f64, N, N>]) -> f64 {
    loops
        .iter()
        .map(|a| {
            -2.0 * linalg::eigenvalues(a)
                .iter()
                .map(|l| l.re)
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .fold(f64::INFINITY, f64::min)
}

/// `H_i` of the `"lqr-gevp"` method: the best regional decay on mode i's box, keeping
/// `global_decay_fraction` of the best global decay, every growth rate of (5) at most
/// `growth_cap` and every rate of Assumption 3 at most `prune_cap` (global sector).
#[allow(clippy::too_many_arguments)]
fn gevp_h<const N: usize, M: PlantModel<N>>(
    plant: &M,
    settings: &DesignSettings,
    vertices: &[Vec<M::Params>],
    gains: &[RowSVector<f64, N>],
    i: usize,
    local: [f64; 2],
    global: [f64; 2],
) -> Result<SMatrix<f64, N, N>, DesignError> {
    let m = gains.len();
    let not_certified = || DesignError::NotCertified {
        controller: format!("u{}", i + 1),
        mode: plant.mode_name(i).to_string(),
        rate: 0.0,
    };
    let (cap, prune_cap) = (-settings.growth_cap, -settings.prune_cap);
    let mut caps: Vec<(SMatrix<f64, N, N>, f64)> = Vec::new();
    for j in (0..m).filter(|j| *j != i) {
        // (5): V_i under u_i in mode j.  Assumption 3: V_i in mode i under u_j.
        for a in closed_loops(plant, &vertices[j], global, &gains[i]) {
            caps.push((a, cap));
        }
        for a in closed_loops(plant, &vertices[i], global, &gains[j]) {
            caps.push((a, prune_cap));
        }
    }
    let glob = closed_loops(plant, &vertices[i], global, &gains[i]);
    let loc = closed_loops(plant, &vertices[i], local, &gains[i]);
    let best_global =
        lmi::best_rate(&glob, &caps, rate_ceiling(&glob), 1e-7).ok_or_else(not_certified)?;
    let keep = settings.global_decay_fraction * best_global.decay;
    caps.extend(glob.iter().map(|a| (*a, keep)));
    let best = lmi::best_rate(&loc, &caps, rate_ceiling(&loc), 1e-7).ok_or_else(not_certified)?;
    Ok(best.h)
}

/// The flexible joint's sector `[sin(t)/t, 1]` of `|theta_l| <= t` (the model's own:
/// [`PlantModel::sector_on_region`]).
pub fn region_sector(theta_max: f64) -> f64 {
    theta_max.sin() / theta_max
}

/// The six numbers of a certificate from a rate table row: matched rate `own` < 0, the worst
/// mismatched rates, and the disturbance split (see `certificate`).
fn certificate(
    settings: &DesignSettings,
    hdd: f64,
    dbar2: f64,
    own: f64,
    others_growth: f64,
    others_prune: f64,
) -> Certificate {
    let eps = settings.disturbance_split * -own;
    let decay = -own - eps;
    let growth = (others_growth + eps).max(settings.growth_floor);
    let prune = (others_prune + eps).max(settings.growth_floor);
    Certificate {
        decay,
        growth,
        prune,
        gamma: hdd * dbar2 / (eps * decay),
        gamma_growth: hdd * dbar2 / (eps * growth),
        gamma_prune: hdd * dbar2 / (eps * prune),
    }
}

/// Designs the bank for every mode of the plant model, through the plant interface only
/// (its affine/sector form, its parameter boxes, its disturbance input). Deterministic: the
/// same inputs give the same bank, bit for bit, on the same platform.
pub fn design<const N: usize, M: PlantModel<N>>(
    plant: &M,
    plant_label: &str,
    settings: &DesignSettings,
) -> Result<Bank<N>, DesignError> {
    settings
        .validate()
        .map_err(|(key, message)| DesignError::Settings { key, message })?;
    if settings.q.len() != N {
        return Err(DesignError::StateWeights {
            given: settings.q.len(),
            states: N,
        });
    }
    if settings.region_theta_l_max.is_some() && plant.sector().is_none() {
        return Err(DesignError::Settings {
            key: "region_theta_l_max",
            message: format!(
                "the plant model `{}` has no sector nonlinearity: a region has no premise",
                plant.model_name()
            ),
        });
    }
    let m = plant.mode_count();
    if m > MAX_CONTROLLERS {
        return Err(DesignError::TooManyModes(m));
    }
    dwell::check_parameters(m, settings.beta, 1.0).map_err(DesignError::Beta)?;
    let q = SMatrix::<f64, N, N>::from_diagonal(&SVector::<f64, N>::from_fn(|j, _| settings.q[j]));
    let shift = SMatrix::<f64, N, N>::identity() * settings.alpha;
    let vertices: Vec<Vec<M::Params>> = (0..m).map(|i| plant.mode_vertices(i)).collect();
    let global = plant.sector_global();
    let local = match settings.region_theta_l_max {
        Some(t) => plant.sector_on_region(t),
        None => global,
    };

    let mut laws = Vec::with_capacity(m);
    for i in 0..m {
        let (a, b) = plant.linear(&plant.mode_center(i), 1.0);
        let p =
            linalg::care(&(a + shift), &b, &q, settings.r).ok_or_else(|| DesignError::Riccati {
                mode: plant.mode_name(i).to_string(),
            })?;
        let gain = b.transpose() * p / settings.r;
        laws.push((gain, p));
    }
    if settings.method == DesignSettings::METHOD_GEVP {
        let gains: Vec<_> = laws.iter().map(|(g, _)| *g).collect();
        for (i, law) in laws.iter_mut().enumerate() {
            law.1 = gevp_h(plant, settings, &vertices, &gains, i, local, global)?;
        }
    }

    // rates[i][j]: V_i under u_i in mode j.  cross[i][j]: V_i in mode i under u_j.
    let table = |sector: [f64; 2]| -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let rates = (0..m)
            .map(|i| {
                (0..m)
                    .map(|j| worst_rate(plant, &vertices[j], sector, &laws[i].0, &laws[i].1))
                    .collect()
            })
            .collect();
        let cross = (0..m)
            .map(|i| {
                (0..m)
                    .map(|j| worst_rate(plant, &vertices[i], sector, &laws[j].0, &laws[i].1))
                    .collect()
            })
            .collect();
        (rates, cross)
    };
    let (rates, cross) = table(local);
    let (grates, gcross) = table(global);

    let dbar2 = plant.dbar() * plant.dbar();
    let bd = plant.disturbance_input();
    let mut controllers = Vec::with_capacity(m);
    for i in 0..m {
        let name = format!("u{}", i + 1);
        let (gain, h) = laws[i];
        let others = |row: &[f64]| {
            row.iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, r)| *r)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        for own in [rates[i][i], grates[i][i]] {
            if own >= 0.0 {
                return Err(DesignError::NotCertified {
                    controller: name,
                    mode: plant.mode_name(i).to_string(),
                    rate: own,
                });
            }
        }
        // b_d' H b_d (H[(3, 3)] for the flexible joint's e4).
        let hdd = bd.dot(&(h * bd));
        let cert = certificate(
            settings,
            hdd,
            dbar2,
            rates[i][i],
            others(&rates[i]),
            others(&cross[i]),
        );
        let gcert = certificate(
            settings,
            hdd,
            dbar2,
            grates[i][i],
            others(&grates[i]),
            others(&gcross[i]),
        );
        controllers.push(Controller {
            name,
            mode: plant.mode_name(i).to_string(),
            gain,
            h,
            certificate: cert,
            rates: rates[i].clone(),
            prune_rates: cross[i].clone(),
            global: GlobalCertificate {
                certificate: gcert,
                rates: grates[i].clone(),
                prune_rates: gcross[i].clone(),
            },
        });
    }
    Ok(Bank {
        controllers,
        healthy: plant.healthy_mode(),
        chi: 1.0,
        beta: settings.beta,
        dbar: plant.dbar(),
        premise: settings.region_theta_l_max.map(|t| Premise {
            theta_l_max: t,
            guard: settings.premise_guard,
            state_index: plant
                .sector()
                .map_or(Premise::STATE_INDEX, |s| s.state_index),
        }),
        design: settings.clone(),
        plant: plant_label.to_string(),
    })
}
