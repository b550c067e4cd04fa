//! Fault injection: which mode the plant switches to, when, and with which parameters.
//!
//! A [`FaultSpec`] (a scenario's `[fault]` table) is resolved against any plant file
//! ([`PlantFile`]) into a [`FaultSchedule`], the exact parameters of the faulty plant. Paper
//! scenario: mode 1 (friction) at `onset_s = 1.5` with `b = 11.69`.

use serde::{Deserialize, Serialize};

use crate::config::interval_contains;
use crate::file::PlantFile;
use crate::model::{Params, MAX_THETA};

/// A fault as written in a scenario. Each uncertain parameter of the plant's model (the
/// flexible joint's b, k, c; the two-mass drive train's bm, k, c) may be given absolute or as
/// a fraction of nominal (`*_scale`), not both; left out, it takes the center of the mode's
/// interval (the nominal value when the mode does not change that parameter).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// The faulty mode, 1-based as in the paper (1..M-1; M is fault-free).
    pub mode: usize,
    /// Onset time (s), >= 0.
    pub onset_s: f64,
    /// Faulty motor friction b [N m s/rad] (flexible joint).
    pub b: Option<f64>,
    /// Faulty joint (shaft) stiffness k [N m/rad].
    pub k: Option<f64>,
    /// Faulty k as a fraction of nominal.
    pub k_scale: Option<f64>,
    /// Faulty b as a fraction of nominal.
    pub b_scale: Option<f64>,
    /// Faulty actuator gain c [N m/V].
    pub c: Option<f64>,
    /// Faulty c as a fraction of nominal.
    pub c_scale: Option<f64>,
    /// Faulty motor friction bm [N m s/rad] (two-mass drive train).
    pub bm: Option<f64>,
    /// Faulty bm as a fraction of nominal.
    pub bm_scale: Option<f64>,
}

/// A resolved fault: from `onset_s` on, the plant runs with `params` (mode `mode`, 0-based).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSchedule<P = Params> {
    /// 0-based index into the model's modes.
    pub mode: usize,
    /// Onset time (s).
    pub onset_s: f64,
    /// The faulty plant's parameters.
    pub params: P,
}

impl FaultSpec {
    /// Every parameter a spec can name: (name, absolute, scale).
    fn given(&self) -> [(&'static str, Option<f64>, Option<f64>); 4] {
        [
            ("b", self.b, self.b_scale),
            ("bm", self.bm, self.bm_scale),
            ("k", self.k, self.k_scale),
            ("c", self.c, self.c_scale),
        ]
    }

    /// Sets the absolute value of the parameter `name` (one of the model's theta names).
    pub fn set(&mut self, name: &str, v: f64) {
        match name {
            "b" => self.b = Some(v),
            "bm" => self.bm = Some(v),
            "k" => self.k = Some(v),
            _ => self.c = Some(v),
        }
    }

    /// Resolves against the plant `cfg`; errors name the offending field and, for a parameter
    /// outside the mode, the mode's interval.
    pub fn resolve<const N: usize, M: PlantFile<N>>(
        &self,
        cfg: &M,
    ) -> Result<FaultSchedule<M::Params>, String> {
        let m = cfg.mode_count();
        if self.mode < 1 || self.mode > m {
            return Err(format!(
                "mode = {}: expected a paper mode number in 1..={m}",
                self.mode
            ));
        }
        let idx = self.mode - 1;
        let mode_name = cfg.mode_name(idx);
        if idx == cfg.healthy_mode() {
            return Err(format!(
                "mode = {}: `{mode_name}` is the fault-free mode; a fault names a faulty mode",
                self.mode
            ));
        }
        if !(self.onset_s.is_finite() && self.onset_s >= 0.0) {
            return Err(format!(
                "onset_s = {}: expected a finite time >= 0 s",
                self.onset_s
            ));
        }
        let names = cfg.theta_names();
        for (name, abs, scale) in self.given() {
            if names.contains(&name) {
                continue;
            }
            let key = match (abs, scale) {
                (Some(_), _) => name.to_string(),
                (None, Some(_)) => format!("{name}_scale"),
                (None, None) => continue,
            };
            return Err(format!(
                "{key}: the {} model has no parameter `{name}`; a fault gives {}",
                cfg.model_name(),
                names.join(", ")
            ));
        }
        let nominal = cfg.theta_of(&cfg.nominal());
        let bx = cfg.mode_box(idx);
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
                        "{given} is outside mode {} (`{mode_name}`): {name} in [{}, {}]",
                        self.mode, iv[0], iv[1]
                    ));
                }
                Ok(v)
            };
        let mut theta = [0.0; MAX_THETA];
        for (q, name) in names.iter().enumerate() {
            let (_, abs, scale) = self
                .given()
                .into_iter()
                .find(|(n, _, _)| n == name)
                .unwrap_or((name, None, None));
            theta[q] = pick(name, abs, scale, nominal[q], bx[q])?;
        }
        Ok(FaultSchedule {
            mode: idx,
            onset_s: self.onset_s,
            params: cfg.with_theta(&theta),
        })
    }
}
