//! Plant models behind one interface, [`PlantModel`], and the paper's plant, the one-link
//! flexible-joint manipulator (paper section 5, notes section 8).
//!
//! # The interface
//!
//! A plant model is what the design, the observer of section 3.4 and the isolation baseline
//! need to know about a plant (the role of ros2_control's hardware interface: the rest of the
//! workspace talks to a plant only through it):
//!
//! - its dimensions: `N` states (the const generic of [`PlantModel<N>`]) and one input u;
//! - the names and units of the states ([`PlantModel::state_names`], [`PlantModel::state_units`]);
//! - the right-hand side `x' = f(p, x, u) + b_d d` ([`PlantModel::derivative`],
//!   [`PlantModel::disturbance_input`]);
//! - the affine/sector form design uses, `x' = A(p, sigma) x + B(p) u + b_d d`
//!   ([`PlantModel::linear`]), exact for the nonlinear plant whenever `sigma` equals the
//!   model's [`Sector`] function of the state, together with the sector's global range and its
//!   range on a region `|x_s| <= r` (the premise of the regional certificates);
//! - the Jacobian `df/dx` in the same affine form over a slope range ([`PlantModel::jacobian`]):
//!   the observer's certificate ranges over it;
//! - the parameter boxes per fault mode: the uncertain parameters theta ([`PlantModel::theta_names`],
//!   at most [`MAX_THETA`]), each mode a box of theta ([`PlantModel::mode_box`]), the other
//!   parameters nominal; the last mode is the fault-free one;
//! - for the isolation baseline, the regressors `df/dtheta_q` ([`PlantModel::regressor`]) and a
//!   bound of `|df/dx|` over every mode ([`PlantModel::jacobian_abs_bound`]).
//!
//! Implementations: [`crate::PlantConfig`] (the flexible joint, `model = "flexible-joint"`,
//! `N = 4`) and [`crate::two_mass::TwoMassConfig`] (`model = "two-mass"`, `N = 3`).
//!
//! # The flexible joint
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

use nalgebra::{Matrix4, SMatrix, SVector, Vector4};
use serde::{Deserialize, Serialize};

/// The most uncertain parameters a model's fault boxes range over.
pub const MAX_THETA: usize = 4;

/// The sector nonlinearity of a model: `g(x_s) = sigma x_s` with `sigma` a function of the
/// state component `x_s` (for the flexible joint `sin(theta_l)/theta_l`).
#[derive(Debug, Clone, Copy)]
pub struct Sector {
    /// Index `s` of the state component the sector depends on.
    pub state_index: usize,
    /// The range of `sigma` valid for every state, `[lo, hi]`.
    pub global: [f64; 2],
    /// The sector function `sigma(z)`, even and decreasing in `|z|` on the regions used:
    /// on `|x_s| <= r` the sector is `[max(sigma(r), global lo), global hi]`.
    pub sigma: fn(f64) -> f64,
    /// Name of the state component, e.g. `theta_l` (bank files name the premise by it).
    pub state_name: &'static str,
}

/// `sin(z)/z` (1 at 0): the flexible joint's sector function.
pub fn sinc(z: f64) -> f64 {
    if z == 0.0 {
        1.0
    } else {
        z.sin() / z
    }
}

/// A plant model with `N` states and one input (see the module docs).
pub trait PlantModel<const N: usize>: core::fmt::Debug + Clone + Send + Sync + 'static {
    /// The model's physical parameters.
    type Params: Copy + core::fmt::Debug + PartialEq + Send + Sync + 'static;

    /// The name plant files give in `model = ".."`.
    fn model_name(&self) -> &'static str;
    /// Short names of the states (CSV headers, plots), e.g. `theta_m`.
    fn state_names(&self) -> [&'static str; N];
    /// Units of the states, e.g. `rad`.
    fn state_units(&self) -> [&'static str; N];
    /// The nominal (fault-free) parameters.
    fn nominal(&self) -> Self::Params;
    /// `f(p, x, u) + b_d d`.
    fn derivative(&self, p: &Self::Params, x: &SVector<f64, N>, u: f64, d: f64) -> SVector<f64, N>;
    /// `(A(p, sigma), B(p))` of `x' = A x + B u + b_d d` (the sector nonlinearity replaced by
    /// `sigma x_s`); a linear model ignores `sigma`.
    fn linear(&self, p: &Self::Params, sigma: f64) -> (SMatrix<f64, N, N>, SVector<f64, N>);
    /// `b_d`: where the disturbance d enters.
    fn disturbance_input(&self) -> SVector<f64, N>;
    /// The sector nonlinearity, `None` for a linear model.
    fn sector(&self) -> Option<Sector>;
    /// The sector range design covers globally (the plant file may narrow the model's global
    /// range); `[1, 1]` for a linear model.
    fn sector_global(&self) -> [f64; 2] {
        self.sector().map_or([1.0, 1.0], |s| s.global)
    }
    /// The sector range on the region `|x_s| <= r` (the premise of the regional
    /// certificates): `[max(sigma(r), global lo), global hi]`.
    fn sector_on_region(&self, r: f64) -> [f64; 2] {
        let g = self.sector_global();
        match self.sector() {
            Some(s) => [(s.sigma)(r).max(g[0]), g[1]],
            None => g,
        }
    }
    /// `df/dx` at parameters `p` with the nonlinearity's slope `slope` (for the flexible joint
    /// `cos(theta_l)`): affine in `slope`, which ranges over [`PlantModel::slope_range`].
    fn jacobian(&self, p: &Self::Params, slope: f64) -> SMatrix<f64, N, N> {
        self.linear(p, slope).0
    }
    /// The range of the Jacobian's slope over every state; `[1, 1]` for a linear model.
    fn slope_range(&self) -> [f64; 2] {
        [1.0, 1.0]
    }
    /// The certified disturbance bound `|d| <= dbar`.
    fn dbar(&self) -> f64;
    /// RK4 substeps per control tick (the torque is held over the tick).
    fn substeps(&self) -> u32 {
        1
    }

    /// Names of the uncertain parameters theta (at most [`MAX_THETA`]).
    fn theta_names(&self) -> &'static [&'static str];
    /// `p` with theta replaced (the other parameters nominal).
    fn with_theta(&self, theta: &[f64; MAX_THETA]) -> Self::Params;
    /// Number of modes: the fault modes, then the fault-free mode last.
    fn mode_count(&self) -> usize;
    /// The mode's name (a plant-file mode name).
    fn mode_name(&self, mode: usize) -> &str;
    /// The mode's box of theta, `[lo, hi]` per parameter (entries past the model's theta: 0).
    fn mode_box(&self, mode: usize) -> [[f64; 2]; MAX_THETA];
    /// 0-based index of the fault-free mode.
    fn healthy_mode(&self) -> usize {
        self.mode_count() - 1
    }
    /// All corners of mode `mode`'s box (degenerate intervals give one value; theta 0
    /// outermost, low before high).
    fn mode_vertices(&self, mode: usize) -> Vec<Self::Params> {
        let bx = self.mode_box(mode);
        let p = self.theta_names().len();
        let mut thetas: Vec<[f64; MAX_THETA]> = vec![[0.0; MAX_THETA]];
        for (q, iv) in bx.iter().enumerate().take(p) {
            let ends: &[f64] = if iv[0] == iv[1] { &iv[..1] } else { &iv[..] };
            thetas = thetas
                .iter()
                .flat_map(|t| {
                    ends.iter().map(move |&v| {
                        let mut t = *t;
                        t[q] = v;
                        t
                    })
                })
                .collect();
        }
        thetas.iter().map(|t| self.with_theta(t)).collect()
    }
    /// The center of mode `mode`'s box.
    fn mode_center(&self, mode: usize) -> Self::Params {
        let bx = self.mode_box(mode);
        let mut t = [0.0; MAX_THETA];
        for (tq, iv) in t.iter_mut().zip(bx) {
            *tq = 0.5 * (iv[0] + iv[1]);
        }
        self.with_theta(&t)
    }

    /// `df/dtheta_q (x, u)` at nominal parameters: the isolation baseline's regressor (the
    /// flexible joint is affine in its theta).
    fn regressor(&self, q: usize, x: &SVector<f64, N>, u: f64) -> SVector<f64, N>;
    /// `|G_q| v`, `G_q` the Jacobian of the regressor `q` in x.
    fn regressor_growth(&self, q: usize, v: &SVector<f64, N>) -> SVector<f64, N>;
    /// A bound of `|df/dx|` (entrywise) over every state and every mode's box.
    fn jacobian_abs_bound(&self) -> SMatrix<f64, N, N>;
}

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
