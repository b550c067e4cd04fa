//! Fault injection: which mode the plant switches to, when, and with which parameters.
//!
//! A [`FaultSpec`] (a scenario's `[fault]` table) is resolved against the [`PlantConfig`] into a
//! [`FaultSchedule`], the exact parameters of the faulty plant. Paper scenario: mode 1 (friction)
//! at `onset_s = 1.5` with `b = 11.69`.

use serde::{Deserialize, Serialize};

use crate::config::{interval_contains, PlantConfig};
use crate::model::Params;

/// A fault as written in a scenario. Each of b, k, c may be given absolute or as a fraction of
/// nominal (`*_scale`), not both; left out, it takes the center of the mode's interval (the
/// nominal value when the mode does not change that parameter).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// The faulty mode, 1-based as in the paper (1..M-1; M is fault-free).
    pub mode: usize,
    /// Onset time (s), >= 0.
    pub onset_s: f64,
    /// Faulty motor friction b [N m s/rad].
    pub b: Option<f64>,
    /// Faulty joint stiffness k [N m/rad].
    pub k: Option<f64>,
    /// Faulty k as a fraction of nominal.
    pub k_scale: Option<f64>,
    /// Faulty b as a fraction of nominal.
    pub b_scale: Option<f64>,
    /// Faulty actuator gain c [N m/V].
    pub c: Option<f64>,
    /// Faulty c as a fraction of nominal.
    pub c_scale: Option<f64>,
}

/// A resolved fault: from `onset_s` on, the plant runs with `params` (mode `mode`, 0-based).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSchedule<P = Params> {
    /// 0-based index into the model's modes ([`PlantConfig::modes`]).
    pub mode: usize,
    /// Onset time (s).
    pub onset_s: f64,
    /// The faulty plant's parameters.
    pub params: P,
}

impl FaultSpec {
    /// Resolves against `cfg`; errors name the offending field and, for a parameter outside the
    /// mode, the mode's interval.
    pub fn resolve(&self, cfg: &PlantConfig) -> Result<FaultSchedule, String> {
        let m = cfg.modes.len();
        if self.mode < 1 || self.mode > m {
            return Err(format!(
                "mode = {}: expected a paper mode number in 1..={m}",
                self.mode
            ));
        }
        let idx = self.mode - 1;
        let spec = &cfg.modes[idx];
        if spec.healthy {
            return Err(format!(
                "mode = {}: `{}` is the fault-free mode; a fault names a faulty mode",
                self.mode, spec.name
            ));
        }
        if !(self.onset_s.is_finite() && self.onset_s >= 0.0) {
            return Err(format!(
                "onset_s = {}: expected a finite time >= 0 s",
                self.onset_s
            ));
        }
        let n = &cfg.nominal;
        let pick =
            |name: &str, abs: Option<f64>, scale: Option<f64>, nominal: f64, iv: [f64; 2]| {
                let v = match (abs, scale) {
                    (Some(_), Some(_)) => {
                        return Err(format!(
                            "{name}_scale: give either `{name}` or `{name}_scale`, not both"
                        ));
                    }
                    (Some(v), None) => v,
                    (None, Some(s)) => s * nominal,
                    (None, None) => 0.5 * (iv[0] + iv[1]),
                };
                if !v.is_finite() || !interval_contains(iv, v) {
                    let given = match scale {
                        Some(s) => format!("{name}_scale = {s} gives {name} = {v}, which"),
                        None => format!("{name} = {v}"),
                    };
                    return Err(format!(
                        "{given} is outside mode {} (`{}`): {name} in [{}, {}]",
                        self.mode, spec.name, iv[0], iv[1]
                    ));
                }
                Ok(v)
            };
        let params = Params {
            b: pick("b", self.b, self.b_scale, n.b, spec.b)?,
            k: pick("k", self.k, self.k_scale, n.k, spec.k)?,
            c: pick("c", self.c, self.c_scale, n.c, spec.c)?,
            ..*n
        };
        Ok(FaultSchedule {
            mode: idx,
            onset_s: self.onset_s,
            params,
        })
    }
}
