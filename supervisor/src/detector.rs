//! Fault detection by law (6): while `u_i` is active since `t_ik`, alarm at the first tick with
//!
//! ```text
//! V_i(x(t)) > phi1_i(V_i(x(t_ref)), t - t_ref) + gamma_i(dbar)
//! ```
//!
//! The reference point `t_ref` is chosen by [`Reference`]:
//! * [`Reference::Activation`], as printed: `t_ref = t_ik`, the activation tick.
//! * [`Reference::Sliding`]: `t_ref = max(t_ik, t - W)`. Sound because (4) holds from any
//!   starting instant while the mode and the controller are unchanged; more sensitive late in
//!   a run, when the bound from `t_ik` has decayed to gamma while V still carries information.
//!
//! The sliding window keeps `W + 1` values of V in a ring allocated at construction.

use crate::certificate::Certificate;

/// Where the detection threshold takes its reference point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    Activation,
    Sliding { window_ticks: usize },
}

/// What the detector found at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alarm {
    pub v: f64,
    pub threshold: f64,
}

/// Law (6) for the active controller.
#[derive(Debug, Clone)]
pub struct Detector {
    reference: Reference,
    dt: f64,
    /// V at the activation tick.
    v_activation: f64,
    /// Ticks since activation.
    age: usize,
    ring: Box<[f64]>,
    /// Last computed threshold (for telemetry).
    threshold: f64,
}

impl Detector {
    pub fn new(reference: Reference, dt: f64) -> Detector {
        let len = match reference {
            Reference::Activation => 1,
            Reference::Sliding { window_ticks } => window_ticks.max(1).saturating_add(1),
        };
        Detector {
            reference,
            dt,
            v_activation: 0.0,
            age: 0,
            ring: vec![0.0; len].into_boxed_slice(),
            threshold: f64::INFINITY,
        }
    }

    /// Restarts the reference at a switch: `v` is the new controller's V at its activation tick.
    pub fn restart(&mut self, v: f64) {
        self.v_activation = v;
        self.age = 0;
        self.ring[0] = v;
        self.threshold = f64::INFINITY;
    }

    /// The threshold of the last [`Detector::check`], `+inf` at the activation tick.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// A tick without a sample: the reference ages; the sliding window repeats its newest value
    /// (a value older than the truth, so only a looser threshold later: never a false alarm).
    pub fn skip(&mut self) {
        self.age += 1;
        if let Reference::Sliding { .. } = self.reference {
            let len = self.ring.len();
            self.ring[self.age % len] = self.ring[(self.age - 1) % len];
        }
    }

    /// Feeds the next tick's `V_i(x)`; returns an alarm when (6) is violated.
    #[inline]
    pub fn check(&mut self, v: f64, cert: &Certificate) -> Option<Alarm> {
        self.check_with_margin(v, cert, 0.0)
    }

    /// Law (6) with an extra margin on the threshold: section 3.4's `2 eps` when V is
    /// evaluated on an observer's estimate.
    #[inline]
    pub fn check_with_margin(&mut self, v: f64, cert: &Certificate, margin: f64) -> Option<Alarm> {
        self.age += 1;
        let (v_ref, lag) = match self.reference {
            Reference::Activation => (self.v_activation, self.age),
            Reference::Sliding { window_ticks } => {
                let w = window_ticks.max(1);
                let len = self.ring.len();
                self.ring[self.age % len] = v;
                if self.age <= w {
                    (self.v_activation, self.age)
                } else {
                    (self.ring[(self.age - w) % len], w)
                }
            }
        };
        self.threshold = cert.matched_bound(v_ref, lag as f64 * self.dt) + margin;
        (v > self.threshold).then_some(Alarm {
            v,
            threshold: self.threshold,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cert() -> Certificate {
        Certificate {
            decay: 1.0,
            growth: 1.0,
            prune: 1.0,
            gamma: 0.01,
            gamma_growth: 0.0,
            gamma_prune: 0.0,
        }
    }

    #[test]
    fn decay_faster_than_certified_never_alarms() {
        for reference in [
            Reference::Activation,
            Reference::Sliding { window_ticks: 50 },
        ] {
            let mut d = Detector::new(reference, 1e-3);
            d.restart(1.0);
            for k in 1..5000 {
                let v = (-2.0 * k as f64 * 1e-3).exp();
                assert_eq!(d.check(v, &cert()), None, "{reference:?} tick {k}");
            }
        }
    }

    #[test]
    fn activation_reference_alarms_when_v_stalls_above_the_bound() {
        let mut d = Detector::new(Reference::Activation, 1e-3);
        d.restart(1.0);
        // V stays at 0.5: bound e^{-t} + 0.01 drops below 0.5 at t = ln(1/0.49) = 0.7133 s.
        let k = (1..2000).find(|_| d.check(0.5, &cert()).is_some()).unwrap();
        assert_eq!(k, 714);
    }

    #[test]
    fn sliding_reference_catches_a_slowed_decay_that_activation_misses_for_long() {
        // V decays at 3/s for 1 s, then at 0.5/s (slower than the certified 1/s). The bound from
        // activation stays above V until t ~ 5 s; the sliding bound follows V and fires at once.
        let cert = Certificate {
            gamma: 1e-4,
            ..cert()
        };
        let v_of = |k: usize| {
            let t = k as f64 * 1e-3;
            if t < 1.0 {
                (-3.0 * t).exp()
            } else {
                (-3.0f64).exp() * (-0.5 * (t - 1.0)).exp()
            }
        };
        let run = |reference| {
            let mut d = Detector::new(reference, 1e-3);
            d.restart(v_of(0));
            (1..8000).find(|&k| d.check(v_of(k), &cert).is_some())
        };
        let sliding = run(Reference::Sliding { window_ticks: 200 }).unwrap();
        let activation = run(Reference::Activation).unwrap();
        assert!(sliding < 1300, "sliding {sliding}");
        assert!(activation > 4500, "activation {activation}");
    }
}
