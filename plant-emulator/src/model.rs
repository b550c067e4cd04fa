//! The one-link flexible-joint manipulator (paper section 5, notes section 8).
//!
//! State `x = [theta_m, omega_m, theta_l, omega_l]`, input `u` (motor torque command):
//!
//! ```text
//! theta_m' = omega_m
//! omega_m' = s_k (k/Jm)(theta_l - theta_m) - (b/Jm) omega_m + (c/Jm) u
//! theta_l' = omega_l
//! omega_l' = -(k/Jl)(theta_l - theta_m) - (mgh/Jl) sin(theta_l) + d
//! ```
//!
//! `s_k = +1` is the physical spring sign (Spong's model); the paper prints `s_k = -1`
//! (see [`SpringSign`]).

use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};

/// Physical parameters of the manipulator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Motor inertia Jm [kg m^2].
    pub jm: f64,
    /// Link inertia Jl [kg m^2].
    pub jl: f64,
    /// Joint stiffness k [N m/rad].
    pub k: f64,
    /// Motor viscous friction b [N m s/rad].
    pub b: f64,
    /// Actuator gain c [N m/V].
    pub c: f64,
    /// Gravity term mgh [N m].
    pub mgh: f64,
}

/// Sign of the spring torque on the motor.
///
/// Erratum: the paper prints `-(k/Jm)(theta_l - theta_m)`; the physical torque of the joint
/// spring on the motor is `+(k/Jm)(theta_l - theta_m)`. The physical sign is the default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SpringSign {
    /// `s_k = +1` (`"physical"`).
    #[default]
    Physical,
    /// `s_k = -1`, the paper's printed equation (`"as-printed"`).
    AsPrinted,
}

impl SpringSign {
    /// `s_k` as a number.
    pub fn factor(self) -> f64 {
        match self {
            SpringSign::Physical => 1.0,
            SpringSign::AsPrinted => -1.0,
        }
    }
}

/// Right-hand side `x' = f(x, u) + e4 d`.
#[inline]
pub fn derivative(p: &Params, sign: SpringSign, x: &Vector4<f64>, u: f64, d: f64) -> Vector4<f64> {
    let spring = x[2] - x[0];
    Vector4::new(
        x[1],
        sign.factor() * p.k / p.jm * spring - p.b / p.jm * x[1] + p.c / p.jm * u,
        x[3],
        -p.k / p.jl * spring - p.mgh / p.jl * x[2].sin() + d,
    )
}

/// The model written as `x' = A(sector) x + B u + e4 d`, with `sin(theta_l)` replaced by
/// `sector * theta_l`. Exact for the nonlinear plant whenever `sector = sin(theta_l)/theta_l`,
/// so a bound that holds for every `sector` in `[min sin(z)/z, 1]` holds for the plant.
pub fn linear(p: &Params, sign: SpringSign, sector: f64) -> (Matrix4<f64>, Vector4<f64>) {
    let s = sign.factor();
    #[rustfmt::skip]
    let a = Matrix4::new(
        0.0,             1.0,           0.0,                                 0.0,
        -s * p.k / p.jm, -p.b / p.jm,   s * p.k / p.jm,                      0.0,
        0.0,             0.0,           0.0,                                 1.0,
        p.k / p.jl,      0.0,           -p.k / p.jl - p.mgh / p.jl * sector, 0.0,
    );
    let b = Vector4::new(0.0, p.c / p.jm, 0.0, 0.0);
    (a, b)
}

/// Global lower end of the sector `sin(z)/z >= SIN_SECTOR_MIN` for every real z
/// (the minimum of sin(z)/z, attained at z ~ 4.4934).
pub const SIN_SECTOR_MIN: f64 = -0.217_233_628_211_221_66;
