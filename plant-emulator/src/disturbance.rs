//! The disturbance `d(t)` entering the link equation (notes section 8).
//!
//! [`DisturbanceSpec`] is the configuration (`[disturbance]` in `config/plant.toml`);
//! [`Disturbance`] evaluates it without allocating. The certificates only assume
//! `|d(t)| <= dbar`; what is injected here may exceed that bound (the paper's link-mass error
//! does for `|theta_l| > ~0.53 rad`), which is then a test of robustness, not of the theory.

use nalgebra::SVector;
#[cfg(test)]
use nalgebra::Vector4;
use rand_xoshiro::rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::model::Params;

/// Which disturbance the emulator injects.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(
    tag = "kind",
    rename_all = "kebab-case",
    deny_unknown_fields,
    from = "SpecRepr"
)]
pub enum DisturbanceSpec {
    /// `d = 0`.
    None,
    /// The paper's model error: `d = fraction (mgh/Jl) sin(theta_l)` with NOMINAL mgh and Jl
    /// (a link-mass error, unchanged by faults). Paper: `fraction = 0.1`.
    LinkMassError { fraction: f64 },
    /// `d = value`.
    Constant { value: f64 },
    /// Piecewise constant, uniform in `[-bound, bound]`, a new value every `hold_s` seconds,
    /// a pure function of `(seed, floor(t / hold_s))`: slot `s` takes draw number `s` (mod
    /// 2^64) of the stream `Xoshiro256PlusPlus::seed_from_u64(seed)` (see [`Disturbance`]).
    Random { bound: f64, seed: u64, hold_s: f64 },
}

/// Deserialization mirror of [`DisturbanceSpec`]: serde ignores `deny_unknown_fields` for an
/// internally tagged unit variant, so `kind = "none"` is read as an empty struct variant.
#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
enum SpecRepr {
    None {},
    LinkMassError { fraction: f64 },
    Constant { value: f64 },
    Random { bound: f64, seed: u64, hold_s: f64 },
}

impl From<SpecRepr> for DisturbanceSpec {
    fn from(r: SpecRepr) -> Self {
        match r {
            SpecRepr::None {} => DisturbanceSpec::None,
            SpecRepr::LinkMassError { fraction } => DisturbanceSpec::LinkMassError { fraction },
            SpecRepr::Constant { value } => DisturbanceSpec::Constant { value },
            SpecRepr::Random {
                bound,
                seed,
                hold_s,
            } => DisturbanceSpec::Random {
                bound,
                seed,
                hold_s,
            },
        }
    }
}

impl DisturbanceSpec {
    /// Checks the parameters; on error returns the offending field and a message.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        match *self {
            DisturbanceSpec::None => Ok(()),
            DisturbanceSpec::LinkMassError { fraction } if !fraction.is_finite() => Err((
                "fraction",
                format!("is {fraction}; expected a finite number"),
            )),
            DisturbanceSpec::Constant { value } if !value.is_finite() => {
                Err(("value", format!("is {value}; expected a finite number")))
            }
            DisturbanceSpec::Random { bound, .. } if !(bound.is_finite() && bound >= 0.0) => {
                Err(("bound", format!("is {bound}; expected a finite value >= 0")))
            }
            DisturbanceSpec::Random { hold_s, .. } if !(hold_s.is_finite() && hold_s > 0.0) => {
                Err((
                    "hold_s",
                    format!("is {hold_s}; expected a finite time > 0 s"),
                ))
            }
            _ => Ok(()),
        }
    }
}

/// A disturbance ready to evaluate; [`Disturbance::value`] does not allocate.
///
/// The random disturbance's stream: the value of hold slot `s = floor(t / hold_s)` is
/// `bound (2 u - 1)`, `u = (r >> 11) 2^-53` in `[0, 1)`, where `r` is output number `s`
/// (0-based, `s` taken mod 2^64 so negative times have slots too) of
/// `Xoshiro256PlusPlus::seed_from_u64(seed)`. Only the plant draws from it (the in-process
/// emulator, the drive emulator and the shadow replay each build their own from the same
/// seed, so they agree). The generator steps once per new slot; a time that skips slots or
/// goes back jumps there (`jump_ce`, a fixed-size polynomial product, no allocation), so the
/// value stays a pure function of `(seed, slot)` whatever the evaluation order.
#[derive(Debug, Clone)]
pub struct Disturbance {
    kind: Kind,
}

#[derive(Debug, Clone)]
enum Kind {
    Zero,
    /// `d = gain sin(theta_l)`, `gain = fraction mgh/Jl` (nominal).
    LinkMass {
        gain: f64,
        /// The state component of `theta_l`.
        index: usize,
    },
    Constant(f64),
    Random {
        bound: f64,
        hold_s: f64,
        /// The stream at its start (for a time that goes back).
        start: Xoshiro256PlusPlus,
        /// The stream after `drawn` outputs.
        rng: Xoshiro256PlusPlus,
        drawn: u64,
        /// Cache: the slot last drawn and its value.
        slot: i64,
        value: f64,
    },
}

/// Times within this fraction of a hold below a slot boundary count as the next slot, so that
/// `t = n dt` lands in the intended slot despite rounding.
const SLOT_EPS: f64 = 1e-9;

impl Disturbance {
    /// Builds the disturbance of `spec`; the link-mass error uses `nominal`'s mgh/Jl.
    pub fn new(spec: &DisturbanceSpec, nominal: &Params) -> Self {
        Self::with_link_mass(spec, nominal.mgh / nominal.jl, 2)
    }

    /// Builds the disturbance of `spec` for any model: the link-mass error is
    /// `fraction * scale * sin(x[index])` (a model without one rejects that kind in its file).
    pub fn with_link_mass(spec: &DisturbanceSpec, scale: f64, index: usize) -> Self {
        let kind = match *spec {
            DisturbanceSpec::None => Kind::Zero,
            DisturbanceSpec::LinkMassError { fraction } => Kind::LinkMass {
                gain: fraction * scale,
                index,
            },
            DisturbanceSpec::Constant { value } => Kind::Constant(value),
            DisturbanceSpec::Random {
                bound,
                seed,
                hold_s,
            } => Kind::Random {
                bound,
                hold_s,
                start: Xoshiro256PlusPlus::seed_from_u64(seed),
                rng: Xoshiro256PlusPlus::seed_from_u64(seed),
                drawn: 0,
                slot: i64::MIN,
                value: 0.0,
            },
        };
        Disturbance { kind }
    }

    /// `d = 0`.
    pub fn none() -> Self {
        Disturbance { kind: Kind::Zero }
    }

    /// `d(t, x)`.
    #[inline]
    pub fn value<const N: usize>(&mut self, t: f64, x: &SVector<f64, N>) -> f64 {
        match &mut self.kind {
            Kind::Zero => 0.0,
            Kind::LinkMass { gain, index } => *gain * x[*index].sin(),
            Kind::Constant(v) => *v,
            Kind::Random {
                bound,
                hold_s,
                start,
                rng,
                drawn,
                slot,
                value,
            } => {
                let s = (t / *hold_s + SLOT_EPS).floor() as i64;
                if s != *slot {
                    *slot = s;
                    // Draw number `index` of the stream.
                    let index = s as u64;
                    if index < *drawn {
                        *rng = start.clone();
                        *drawn = 0;
                    }
                    if index > *drawn {
                        rng.jump_ce(index - *drawn, 0);
                    }
                    *drawn = index.wrapping_add(1);
                    *value = *bound * (2.0 * unit(rng.next_u64()) - 1.0);
                }
                *value
            }
        }
    }
}

/// A uniform number in `[0, 1)` from one 64-bit draw: its top 53 bits.
fn unit(r: u64) -> f64 {
    (r >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn nominal() -> Params {
        Params {
            jm: 0.935,
            jl: 23.303,
            k: 45.44,
            b: 1.169,
            c: 20.196,
            mgh: 7.76,
        }
    }

    fn random(bound: f64, seed: u64, hold_s: f64) -> Disturbance {
        Disturbance::new(
            &DisturbanceSpec::Random {
                bound,
                seed,
                hold_s,
            },
            &nominal(),
        )
    }

    #[test]
    fn link_mass_error_uses_nominal_ratio() {
        let mut d = Disturbance::new(
            &DisturbanceSpec::LinkMassError { fraction: 0.1 },
            &nominal(),
        );
        let x = Vector4::new(0.0, 0.0, 0.5, 0.0);
        let want = 0.1 * 7.76 / 23.303 * 0.5f64.sin();
        assert!((d.value(0.0, &x) - want).abs() < 1e-15);
        // Exceeds the paper's dbar = 0.017 beyond |theta_l| ~ 0.53 rad.
        assert!(d.value(0.0, &Vector4::new(0.0, 0.0, 0.52, 0.0)) < 0.017);
        assert!(d.value(0.0, &Vector4::new(0.0, 0.0, 0.54, 0.0)) > 0.017);
    }

    #[test]
    fn random_is_deterministic_piecewise_constant_and_seeded() {
        let (mut a, mut b, mut c) = (
            random(0.02, 7, 0.01),
            random(0.02, 7, 0.01),
            random(0.02, 8, 0.01),
        );
        let x = Vector4::zeros();
        let mut va = Vec::new();
        for n in 0..2000 {
            let t = n as f64 * 1e-3;
            let v = a.value(t, &x);
            assert_eq!(v.to_bits(), b.value(t, &x).to_bits());
            assert!(v.abs() <= 0.02);
            va.push(v);
        }
        // Constant within each 10-tick hold, changing between holds.
        for hold in va.chunks(10) {
            assert!(hold.iter().all(|&v| v == hold[0]));
        }
        let distinct = va
            .chunks(10)
            .zip(va.chunks(10).skip(1))
            .filter(|(p, q)| p[0] != q[0])
            .count();
        assert!(distinct > 190, "{distinct}");
        // Another seed gives another sequence.
        let vc: Vec<f64> = (0..2000).map(|n| c.value(n as f64 * 1e-3, &x)).collect();
        assert!(va.iter().zip(&vc).filter(|(p, q)| p != q).count() > 1900);
        // Evaluation order does not matter: a fresh instance queried backwards agrees.
        let mut r = random(0.02, 7, 0.01);
        for n in (0..2000).rev() {
            assert_eq!(r.value(n as f64 * 1e-3, &x), va[n]);
        }
    }

    #[test]
    fn random_slot_s_is_draw_s_of_the_seeded_stream() {
        // The documented stream, drawn by hand, against the disturbance at slots taken in
        // order, skipped and backwards.
        let mut reference = Xoshiro256PlusPlus::seed_from_u64(7);
        let draws: Vec<f64> = (0..50)
            .map(|_| 0.02 * (2.0 * unit(reference.next_u64()) - 1.0))
            .collect();
        let x = Vector4::zeros();
        let mut d = random(0.02, 7, 0.01);
        for s in [0usize, 1, 2, 5, 49, 3, 3, 0, 17] {
            assert_eq!(d.value(s as f64 * 0.01, &x), draws[s], "slot {s}");
        }
    }

    #[test]
    fn random_fills_the_interval() {
        let mut d = random(1.0, 1, 1.0);
        let vs: Vec<f64> = (0..10_000)
            .map(|n| d.value(n as f64, &Vector4::zeros()))
            .collect();
        let mean = vs.iter().sum::<f64>() / vs.len() as f64;
        let (lo, hi) = vs
            .iter()
            .fold((1.0f64, -1.0f64), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(mean.abs() < 0.03, "{mean}");
        assert!(lo < -0.99 && hi > 0.99, "{lo} {hi}");
    }

    #[test]
    fn validate_names_the_field() {
        let bad = [
            (
                DisturbanceSpec::LinkMassError { fraction: f64::NAN },
                "fraction",
            ),
            (
                DisturbanceSpec::Constant {
                    value: f64::INFINITY,
                },
                "value",
            ),
            (
                DisturbanceSpec::Random {
                    bound: -1.0,
                    seed: 0,
                    hold_s: 0.1,
                },
                "bound",
            ),
            (
                DisturbanceSpec::Random {
                    bound: 1.0,
                    seed: 0,
                    hold_s: 0.0,
                },
                "hold_s",
            ),
        ];
        for (spec, field) in bad {
            assert_eq!(spec.validate().unwrap_err().0, field, "{spec:?}");
        }
        assert!(DisturbanceSpec::None.validate().is_ok());
        assert!(DisturbanceSpec::Random {
            bound: 0.0,
            seed: 0,
            hold_s: 0.1
        }
        .validate()
        .is_ok());
    }

    proptest! {
        #[test]
        fn random_stays_within_bound(bound in 0.0f64..10.0, seed: u64, hold in 1e-4f64..1.0, t in -1e3f64..1e3) {
            let mut d = random(bound, seed, hold);
            let v = d.value(t, &Vector4::zeros());
            prop_assert!(v.abs() <= bound);
            prop_assert_eq!(v, random(bound, seed, hold).value(t, &Vector4::zeros()));
        }
    }
}
