//! The controller bank: one state-feedback law `u_i = -K_i x` per mode, its Lyapunov
//! matrix `H_i` and certificate. Interface boundary: `config/bank.toml` is read and written here.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Cholesky, RowSVector, SMatrix, SVector};
use runtime::config::{self, ConfigError, Source};
use serde::{Deserialize, Serialize};

use crate::certificate::Certificate;
use crate::design::DesignSettings;
use crate::dwell;

/// Most controllers a bank may hold (the candidate set M* is a 32-bit mask; 16 keeps the
/// per-tick arrays small).
pub const MAX_CONTROLLERS: usize = 16;

/// One pre-computed controller `u_i` and its certificate.
#[derive(Debug, Clone, PartialEq)]
pub struct Controller<const N: usize = 4> {
    /// The paper's name, `u1`, `u2`, ...
    pub name: String,
    /// The fault mode it is designed for (a mode name of the plant file).
    pub mode: String,
    /// `K_i`: `u_i(x) = -K_i x`.
    pub gain: RowSVector<f64, N>,
    /// `H_i` of `V_i(x) = x' H_i x`, symmetric positive definite.
    pub h: SMatrix<f64, N, N>,
    pub certificate: Certificate,
    /// Worst-case rate of `V_i` under `u_i` in each mode j (row i of the design's rate table).
    pub rates: Vec<f64>,
    /// Rate of `V_i` in mode i under each controller j (for `n_i`; entry i is the matched rate).
    pub prune_rates: Vec<f64>,
    /// The certificate of the same `V_i` on the global sector: what the supervisor falls back to
    /// when the premise of [`Controller::certificate`] fails (equal to it without a premise).
    pub global: GlobalCertificate,
}

/// A controller's certificate valid everywhere (the global sector of sin), with its rate tables.
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalCertificate {
    pub certificate: Certificate,
    pub rates: Vec<f64>,
    pub prune_rates: Vec<f64>,
}

/// The premise of the regional certificates: `|x_s| <= theta_l_max` on the state component
/// `s` of the model's sector (for the flexible joint `theta_l`, s = 2), checked by the
/// supervisor on every sample with a guard band (`|x_s| <= theta_l_max - guard`) that covers
/// the motion between two samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Premise {
    /// The bound of `|x_s|` (rad for the flexible joint).
    pub theta_l_max: f64,
    /// In the unit of `x_s`.
    pub guard: f64,
    /// Index `s` of the state component (`premise_state` in bank files; default 2, the
    /// flexible joint's theta_l).
    pub state_index: usize,
}

impl Premise {
    /// The flexible joint's premise state (theta_l), the default of `premise_state`.
    pub const STATE_INDEX: usize = 2;

    /// Whether the sample `theta_l` lies inside the region, guard band included.
    #[inline]
    pub fn holds(&self, theta_l: f64) -> bool {
        theta_l.abs() <= self.theta_l_max - self.guard
    }

    /// The limit the sample is compared with.
    pub fn limit(&self) -> f64 {
        self.theta_l_max - self.guard
    }
}

impl<const N: usize> Controller<N> {
    /// `u_i(x) = -K_i x`.
    #[inline]
    pub fn torque(&self, x: &SVector<f64, N>) -> f64 {
        -(self.gain * x)[0]
    }

    /// `V_i(x) = x' H_i x`.
    #[inline]
    pub fn lyapunov(&self, x: &SVector<f64, N>) -> f64 {
        x.dot(&(self.h * x))
    }
}

/// The bank with the parameters the switching algorithms need.
#[derive(Debug, Clone, PartialEq)]
pub struct Bank<const N: usize = 4> {
    pub controllers: Vec<Controller<N>>,
    /// Index (0-based) of the controller of the healthy mode (the paper's u_M).
    pub healthy: usize,
    /// chi of Assumption 2 (12); 1 for exponential bounds.
    pub chi: f64,
    /// beta of Theorem 1, admissible for this M and chi.
    pub beta: f64,
    /// The region on which [`Controller::certificate`] holds; `None`: it holds everywhere.
    pub premise: Option<Premise>,
    /// The disturbance bound the certificates were computed for.
    pub dbar: f64,
    /// What produced this bank.
    pub design: DesignSettings,
    /// The plant file the bank was designed from, as given to `hil design`.
    pub plant: String,
}

/// File schema of `bank.toml` (row-major matrices).
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BankFile {
    bank: BankHeader,
    design: DesignSettings,
    controller: Vec<ControllerFile>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BankHeader {
    plant: String,
    healthy: String,
    chi: f64,
    beta: f64,
    dbar: f64,
    #[serde(default)]
    premise_theta_l_max: Option<f64>,
    #[serde(default)]
    premise_guard: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    premise_state: Option<usize>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GlobalFile {
    decay: f64,
    growth: f64,
    prune: f64,
    gamma: f64,
    gamma_growth: f64,
    gamma_prune: f64,
    rates: Vec<f64>,
    prune_rates: Vec<f64>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerFile {
    name: String,
    mode: String,
    k: Vec<f64>,
    h: Vec<Vec<f64>>,
    decay: f64,
    growth: f64,
    prune: f64,
    gamma: f64,
    gamma_growth: f64,
    gamma_prune: f64,
    rates: Vec<f64>,
    prune_rates: Vec<f64>,
    /// Required with a premise; without one the global certificate is the certificate above.
    #[serde(default)]
    global: Option<GlobalFile>,
}

/// Checks the six numbers of a certificate; `Err((key, message))`.
fn check_certificate(c: &Certificate) -> Result<(), (&'static str, String)> {
    for (name, v, positive) in [
        ("decay", c.decay, true),
        ("growth", c.growth, true),
        ("prune", c.prune, true),
        ("gamma", c.gamma, false),
        ("gamma_growth", c.gamma_growth, false),
        ("gamma_prune", c.gamma_prune, false),
    ] {
        let ok = v.is_finite() && if positive { v > 0.0 } else { v >= 0.0 };
        if !ok {
            let want = if positive {
                "a positive"
            } else {
                "a non-negative"
            };
            return Err((name, format!("must be {want} finite number, got {v}")));
        }
    }
    Ok(())
}

impl<const N: usize> Bank<N> {
    pub fn len(&self) -> usize {
        self.controllers.len()
    }

    pub fn is_empty(&self) -> bool {
        self.controllers.is_empty()
    }

    /// Reads and validates a bank file; errors name the file, line and key.
    pub fn load(path: &Path) -> Result<Bank<N>, ConfigError> {
        let (file, src) = config::load::<BankFile>(path)?;
        Self::from_file(file, &src)
    }

    /// Parses a bank from text (tests, embedded banks).
    pub fn parse(path: &Path, text: &str) -> Result<Bank<N>, ConfigError> {
        let (file, src) = config::parse::<BankFile>(path, text)?;
        Self::from_file(file, &src)
    }

    fn from_file(file: BankFile, src: &Source) -> Result<Bank<N>, ConfigError> {
        let m = file.controller.len();
        if !(3..=MAX_CONTROLLERS).contains(&m) {
            return Err(src.error(
                "controller",
                format!("a bank needs between 3 and {MAX_CONTROLLERS} controllers, found {m}"),
            ));
        }
        let mut controllers = Vec::with_capacity(m);
        for (i, c) in file.controller.into_iter().enumerate() {
            let key = |k: &str| format!("controller[{i}].{k}");
            if c.k.len() != N {
                return Err(src.error(
                    &key("k"),
                    format!("has {} gains; this plant model has {N} states", c.k.len()),
                ));
            }
            if c.h.len() != N || c.h.iter().any(|row| row.len() != N) {
                return Err(src.error(
                    &key("h"),
                    format!("must be {N} rows of {N} entries (the plant model's states)"),
                ));
            }
            let h = SMatrix::<f64, N, N>::from_fn(|r, col| c.h[r][col]);
            if let Some(j) = c.k.iter().position(|v| !v.is_finite()) {
                return Err(src.error(
                    &key("k"),
                    format!("every gain must be finite, k[{j}] is {}", c.k[j]),
                ));
            }
            if h.iter().any(|v| !v.is_finite()) {
                return Err(src.error(&key("h"), "every entry of H must be finite"));
            }
            let asym = (h - h.transpose()).abs().max();
            if asym > 1e-9 * h.abs().max() {
                return Err(src.error(
                    &key("h"),
                    format!("H must be symmetric (largest |H - H'| entry {asym:e})"),
                ));
            }
            if Cholesky::new(h).is_none() {
                return Err(src.error(&key("h"), "H must be positive definite (Cholesky failed)"));
            }
            let certificate = Certificate {
                decay: c.decay,
                growth: c.growth,
                prune: c.prune,
                gamma: c.gamma,
                gamma_growth: c.gamma_growth,
                gamma_prune: c.gamma_prune,
            };
            check_certificate(&certificate).map_err(|(k, msg)| src.error(&key(k), msg))?;
            let global = match &c.global {
                Some(g) => {
                    let gc = Certificate {
                        decay: g.decay,
                        growth: g.growth,
                        prune: g.prune,
                        gamma: g.gamma,
                        gamma_growth: g.gamma_growth,
                        gamma_prune: g.gamma_prune,
                    };
                    check_certificate(&gc)
                        .map_err(|(k, msg)| src.error(&key(&format!("global.{k}")), msg))?;
                    for (name, v) in [
                        ("global.rates", &g.rates),
                        ("global.prune_rates", &g.prune_rates),
                    ] {
                        if v.len() != m {
                            return Err(src.error(
                                &key(name),
                                format!("needs one entry per controller ({m}), found {}", v.len()),
                            ));
                        }
                    }
                    GlobalCertificate {
                        certificate: gc,
                        rates: g.rates.clone(),
                        prune_rates: g.prune_rates.clone(),
                    }
                }
                None if file.bank.premise_theta_l_max.is_some() => {
                    return Err(src.error(
                        &key("global"),
                        "a bank with a premise needs every controller's global certificate",
                    ))
                }
                None => GlobalCertificate {
                    certificate,
                    rates: c.rates.clone(),
                    prune_rates: c.prune_rates.clone(),
                },
            };
            controllers.push(Controller {
                name: c.name,
                mode: c.mode,
                gain: RowSVector::<f64, N>::from_row_slice(&c.k),
                h,
                certificate,
                rates: c.rates,
                prune_rates: c.prune_rates,
                global,
            });
        }
        let healthy = controllers
            .iter()
            .position(|c| c.mode == file.bank.healthy)
            .ok_or_else(|| {
                src.error(
                    "bank.healthy",
                    format!("no controller is designed for mode `{}`", file.bank.healthy),
                )
            })?;
        if let Err(e) = dwell::check_parameters(m, file.bank.beta, file.bank.chi) {
            let key = if matches!(e, dwell::DwellError::ChiBelowOne(_)) {
                "bank.chi"
            } else {
                "bank.beta"
            };
            return Err(src.error(key, e.to_string()));
        }
        if !(file.bank.dbar >= 0.0 && file.bank.dbar.is_finite()) {
            return Err(src.error(
                "bank.dbar",
                format!(
                    "must be a non-negative finite number, got {}",
                    file.bank.dbar
                ),
            ));
        }
        let premise = match (file.bank.premise_theta_l_max, file.bank.premise_guard) {
            (None, None) => None,
            (Some(t), g) => {
                let guard = g.unwrap_or(0.0);
                if !(t > 0.0 && t < std::f64::consts::PI) {
                    return Err(src.error(
                        "bank.premise_theta_l_max",
                        format!("must be in (0, pi) rad, got {t}"),
                    ));
                }
                if !(guard >= 0.0 && guard < t) {
                    return Err(src.error(
                        "bank.premise_guard",
                        format!("must be in [0, premise_theta_l_max), got {guard}"),
                    ));
                }
                let state_index = file.bank.premise_state.unwrap_or(Premise::STATE_INDEX);
                if state_index >= N {
                    return Err(src.error(
                        "bank.premise_state",
                        format!("is {state_index}; this plant model has {N} states"),
                    ));
                }
                Some(Premise {
                    theta_l_max: t,
                    guard,
                    state_index,
                })
            }
            (None, Some(_)) => {
                return Err(src.error(
                    "bank.premise_guard",
                    "given without bank.premise_theta_l_max",
                ))
            }
        };
        Ok(Bank {
            controllers,
            healthy,
            premise,
            chi: file.bank.chi,
            beta: file.bank.beta,
            dbar: file.bank.dbar,
            design: file.design,
            plant: file.bank.plant,
        })
    }

    /// The human-readable TOML form (row-major matrices, one controller per table). Floats
    /// are written in their shortest round-trip form, so a re-read bank is bit-identical.
    pub fn to_toml(&self) -> String {
        let mut out = String::new();
        let w = &mut out;
        let _ = writeln!(
            w,
            "# Controller bank generated by `hil design`; regenerate instead of editing."
        );
        let _ = writeln!(w, "# u_i(x) = -k x;  V_i(x) = x' h x;  rates in 1/s.");
        let _ = writeln!(w, "# Certificates (see supervisor/src/certificate.rs):");
        let _ = writeln!(
            w,
            "#   own mode (4):     V(t) <= exp(-decay t) V(0) + gamma"
        );
        let _ = writeln!(
            w,
            "#   other modes (5):  V(t) <= exp(growth t) V(0) + gamma_growth (exp(growth t) - 1)"
        );
        let _ = writeln!(
            w,
            "#   Assumption 3:     V(t) <= exp(prune t) V(0) + gamma_prune (exp(prune t) - 1)"
        );
        let _ = writeln!(w, "# rates[j]: worst-case rate of V_i under u_i in mode j; prune_rates[j]: of V_i in mode i under u_j.");
        let _ = writeln!(w);
        let _ = writeln!(w, "[bank]");
        let _ = writeln!(w, "plant = {:?}", self.plant);
        let _ = writeln!(w, "healthy = {:?}", self.controllers[self.healthy].mode);
        let _ = writeln!(w, "chi = {:?}", self.chi);
        let _ = writeln!(w, "beta = {:?}", self.beta);
        let _ = writeln!(w, "dbar = {:?}", self.dbar);
        if let Some(p) = &self.premise {
            let _ = writeln!(
                w,
                "# The certificates below hold while |theta_l| <= premise_theta_l_max (checked on every"
            );
            let _ = writeln!(
                w,
                "# sample with the guard); each controller's [controller.global] holds everywhere."
            );
            let _ = writeln!(w, "premise_theta_l_max = {:?}", p.theta_l_max);
            let _ = writeln!(w, "premise_guard = {:?}", p.guard);
            if p.state_index != Premise::STATE_INDEX {
                let _ = writeln!(w, "premise_state = {}", p.state_index);
            }
        }
        let _ = writeln!(w);
        let _ = writeln!(w, "[design]");
        let _ = w.write_str(&self.design.to_toml_body());
        for c in &self.controllers {
            let cert = &c.certificate;
            let _ = writeln!(w);
            let _ = writeln!(w, "[[controller]]");
            let _ = writeln!(w, "name = {:?}", c.name);
            let _ = writeln!(w, "mode = {:?}", c.mode);
            let _ = writeln!(w, "k = {}", fmt_row(c.gain.iter()));
            let _ = writeln!(w, "h = [");
            for r in 0..N {
                let _ = writeln!(w, "  {},", fmt_row(c.h.row(r).iter()));
            }
            let _ = writeln!(w, "]");
            let _ = writeln!(w, "decay = {:?}", cert.decay);
            let _ = writeln!(w, "growth = {:?}", cert.growth);
            let _ = writeln!(w, "prune = {:?}", cert.prune);
            let _ = writeln!(w, "gamma = {:?}", cert.gamma);
            let _ = writeln!(w, "gamma_growth = {:?}", cert.gamma_growth);
            let _ = writeln!(w, "gamma_prune = {:?}", cert.gamma_prune);
            let _ = writeln!(w, "rates = {}", fmt_row(c.rates.iter()));
            let _ = writeln!(w, "prune_rates = {}", fmt_row(c.prune_rates.iter()));
            if self.premise.is_some() {
                let g = &c.global.certificate;
                let _ = writeln!(w);
                let _ = writeln!(w, "[controller.global]");
                let _ = writeln!(w, "decay = {:?}", g.decay);
                let _ = writeln!(w, "growth = {:?}", g.growth);
                let _ = writeln!(w, "prune = {:?}", g.prune);
                let _ = writeln!(w, "gamma = {:?}", g.gamma);
                let _ = writeln!(w, "gamma_growth = {:?}", g.gamma_growth);
                let _ = writeln!(w, "gamma_prune = {:?}", g.gamma_prune);
                let _ = writeln!(w, "rates = {}", fmt_row(c.global.rates.iter()));
                let _ = writeln!(w, "prune_rates = {}", fmt_row(c.global.prune_rates.iter()));
            }
        }
        out
    }
}

fn fmt_row<'a>(values: impl Iterator<Item = &'a f64>) -> String {
    let items: Vec<String> = values.map(|v| format!("{v:?}")).collect();
    format!("[{}]", items.join(", "))
}
