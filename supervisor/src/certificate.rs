//! Certified Lyapunov bounds of one controller, `V_i(x) = x' H_i x` (Assumptions 1 and 3).
//!
//! With `V' <= r V + 2 x'H e4 d` and Young's inequality `2 x'H e4 d <= eps V + h44 d^2 / eps`
//! (`h44 = e4' H e4`, `|d| <= dbar`) the comparison lemma gives, for a rate `a = r + eps`:
//!
//! ```text
//! V(t) <= e^{a t} V(0) + (h44 dbar^2 / (eps a)) (e^{a t} - 1)
//! ```
//!
//! * matched, (4): `a = -l < 0`, so `V(t) <= e^{-l t} V(0) + gamma` with `gamma = h44 dbar^2 / (eps l)`;
//! * mismatched, (5): `a = m > 0`, `V(t) <= e^{m t} V(0) + gamma_m (e^{m t} - 1)`;
//! * Assumption 3 (xi): `a = n > 0`, `V(t) <= e^{n t} V(0) + gamma_n (e^{n t} - 1)`.
//!
//! Departure from the paper, marked: the paper writes one constant `gamma(dbar)` for all three;
//! for a growing bound the disturbance term grows with the elapsed time, so it is kept
//! explicit here (it is what makes (5) sound over a dwell). chi = 1 for these bounds (12).

use serde::{Deserialize, Serialize};

/// The exponential bounds certified for one controller `u_i`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Certificate {
    /// `l_i` [1/s]: decay of `V_i` under its own mode, phi1_i(v, t) = e^{-l_i t} v (4).
    pub decay: f64,
    /// `m_i` [1/s]: worst-case growth of `V_i` under any other mode, phi2_i(v, t) = e^{m_i t} v (5).
    pub growth: f64,
    /// `n_i` [1/s]: growth of `V_i` under mode i while another controller runs, xi_i (Assumption 3).
    pub prune: f64,
    /// `gamma_i(dbar)` of (4) and (6).
    pub gamma: f64,
    /// Disturbance coefficient of the growth bound (5): `gamma_m (e^{m t} - 1)`.
    pub gamma_growth: f64,
    /// Disturbance coefficient of the xi bound: `gamma_n (e^{n t} - 1)`.
    pub gamma_prune: f64,
}

impl Certificate {
    /// Right side of (4) and of the detection law (6): `phi1(v0, t) + gamma`.
    #[inline]
    pub fn matched_bound(&self, v0: f64, t: f64) -> f64 {
        (-self.decay * t).exp() * v0 + self.gamma
    }

    /// Right side of (5): `phi2(v0, t)` plus the disturbance term.
    #[inline]
    pub fn growth_bound(&self, v0: f64, t: f64) -> f64 {
        let g = (self.growth * t).exp();
        g * v0 + self.gamma_growth * (g - 1.0)
    }

    /// Right side of the pruning test (16): `xi(v0, t)` plus the disturbance term.
    #[inline]
    pub fn prune_bound(&self, v0: f64, t: f64) -> f64 {
        let g = (self.prune * t).exp();
        g * v0 + self.gamma_prune * (g - 1.0)
    }

    /// Gain of phi2 over a dwell of `t` seconds, `g = phi2(v, t) / v` (the factors of (14)).
    #[inline]
    pub fn growth_gain(&self, t: f64) -> f64 {
        (self.growth * t).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cert() -> Certificate {
        Certificate {
            decay: 2.0,
            growth: 3.0,
            prune: 1.0,
            gamma: 0.1,
            gamma_growth: 0.2,
            gamma_prune: 0.3,
        }
    }

    #[test]
    fn bounds_at_zero_time_are_the_start_value_plus_matched_gamma() {
        let c = cert();
        assert_eq!(c.matched_bound(5.0, 0.0), 5.1);
        assert_eq!(c.growth_bound(5.0, 0.0), 5.0);
        assert_eq!(c.prune_bound(5.0, 0.0), 5.0);
    }

    #[test]
    fn bounds_follow_their_exponentials() {
        let c = cert();
        assert!((c.matched_bound(1.0, 0.5) - ((-1.0f64).exp() + 0.1)).abs() < 1e-15);
        let g = 1.5f64.exp();
        assert!((c.growth_bound(1.0, 0.5) - (g + 0.2 * (g - 1.0))).abs() < 1e-12);
        assert_eq!(c.growth_gain(0.5), g);
    }
}
