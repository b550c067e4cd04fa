//! Without full state measurements (paper section 3.4, notes section 7): a Luenberger observer
//! with a certified estimation-error bound, the `eps` it implies for every `V_i`, and the
//! margin of the modified detection law
//! `V_i(x̂(t)) > phi1_i(V_i(x̂(t_ik)), t - t_ik) + 2 eps + gamma`.
//!
//! # Observer (current-estimator form on the tick grid, dt = 1 / rate_hz)
//!
//! ```text
//! predict:  x̂⁻_k = Φ(x̂⁺_{k-1}, u_{k-1})          (one RK4 step of the NOMINAL nonlinear model,
//!                                                 sin(theta_l) evaluated at the estimate, d = 0)
//! correct:  x̂⁺_k = x̂⁻_k + L (y_k - C x̂⁻_k)        (C: the measured rows of I)
//! ```
//!
//! the tick-grid form of `x̂' = A x̂ + B u + φ(x̂) + L (y - C x̂)`.
//!
//! **Gain.** `L` is the steady-state Kalman gain of the model linearized at the center of the
//! sector (`cos(theta_l) = 0`, `F0` = the RK4 step's Jacobian there), from the discrete Riccati
//! equation `P = F0 P F0' - F0 P C'(C P C' + R)^{-1} C P F0' + Q` solved by the structure-
//! preserving doubling algorithm; `Q = diag(process_weight)`, `R = diag(measurement_weight)` on
//! the measured components. Choice: a DARE handles any number of outputs, where
//! [`crate::linalg::care`] has one input column; the Kalman weights are tuning, not a claim
//! about the noise.
//!
//! **Certificate.** The error `e = x - x̂⁺` obeys, for the healthy plant,
//!
//! ```text
//! e_k = (I - LC) [ ∫_0^1 DΦ(x̂ + s e) ds · e_{k-1} + w_k ] - L n_k,
//! ```
//!
//! `|w_k| <= S e4 d̄ + ι 1` componentwise (the disturbance through one tick, `S = ∫_0^dt
//! e^{|J| s} ds`, plus ι, RK4's local error), `|n_j| <= n̄_j` on the measured components. `DΦ`,
//! the RK4 step's Jacobian, is multi-affine in the four stage values `cos(theta_l) ∈ [-1, 1]`,
//! so its worst case in the norm `|e|_X = sqrt(e'Xe)` is at one of the 16 vertices. With
//! `X` from the discrete Lyapunov equation `M0' X M0 - X + I = 0`, `M0 = (I - LC) F0`:
//!
//! ```text
//! rho = max_vertices |X^{1/2} (I - LC) DΦ(v) X^{-1/2}|_2 < 1      (checked at construction)
//! r   = Σ_i w̄_i |(I - LC) e_i|_X + Σ_measured n̄_j |L e_j|_X
//! z_k <= rho^k z_0 + r (1 - rho^k) / (1 - rho),   z_0 = |X^{1/2}(I - LC)|_2 ē_0 + noise part
//! |x_k - x̂⁺_k| <= z_k / sqrt(λmin(X))                              (error_bound)
//! ```
//!
//! i.e. `|e(t)| <= e^{-a t} sqrt(cond X) |e0| + r'` with `a = -ln(rho) / dt`. `ē_0` is
//! `initial_error_bound`: a bound of `|x_0 - x̂_0|` (the observer starts from `x̂_0`, e.g. 0).
//!
//! The certificate covers the nominal mode: under a fault the parameter mismatch drives the
//! error too (the paper's "observer not affected by faults" case does not hold for this plant).
//!
//! **eps.** `|V(x) - V(x̂)| = | |x|_H² - |x̂|_H² | <= η (2 sqrt(V(x̂)) + η)`, `η = c_H z_k`,
//! `c_H² = λmax(H, X)` (so `|e|_H <= c_H |e|_X`): [`Observer::eps_for`]. Along the matched
//! bound, `|phi1(V(x(t_ik))) - phi1(V(x̂(t_ik)))| <= e^{-l τ} eps(t_ik)`, so the sound margin of
//! the modified law is [`threshold_margin`] `= eps(t) + e^{-l τ} eps(t_ik) <= 2 max eps`.

use nalgebra::{Cholesky, SMatrix, SVector};
use plant_emulator::{rk4, PlantConfig, PlantModel};
use serde::{Deserialize, Serialize};

use crate::linalg;

/// Observer settings and bounds.
///
/// The three per-state lists have one entry per state of the plant model (checked by
/// [`Observer::new`]); the defaults are the flexible joint's (N = 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// Loop rate (Hz); the certificate is for this tick (default 1000).
    pub rate_hz: f64,
    /// Q of the gain design, per tick (default [1e-8, 1e-4, 1e-8, 1e-4]).
    pub process_weight: Vec<f64>,
    /// R of the gain design, for measured components (default 1e-6 each).
    pub measurement_weight: Vec<f64>,
    /// `|y_j - x_j| <= noise_bound[j]` on measured components (default 1e-4 rad).
    pub noise_bound: Vec<f64>,
    /// `d̄`; `None` (default): the plant file's dbar.
    pub model_error_bound: Option<f64>,
    /// `|x_0 - x̂_0| <= initial_error_bound` (Euclidean; default 2.0).
    pub initial_error_bound: f64,
    /// ι: RK4's local error per tick and component (default 1e-8).
    pub integration_error_bound: f64,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        ObserverConfig {
            rate_hz: 1000.0,
            process_weight: vec![1e-8, 1e-4, 1e-8, 1e-4],
            measurement_weight: vec![1e-6; 4],
            noise_bound: vec![1e-4; 4],
            model_error_bound: None,
            initial_error_bound: 2.0,
            integration_error_bound: 1e-8,
        }
    }
}

/// Construction errors.
#[derive(Debug, Clone, PartialEq)]
pub enum ObserverError {
    BadConfig(&'static str, String),
    NothingMeasured,
    /// The Riccati equation has no stabilizing solution (unobservable measured set, bad weights).
    Riccati,
    /// The certificate fails: the worst vertex does not contract (`rho >= 1`).
    NotContracting {
        rho: f64,
    },
}

impl std::fmt::Display for ObserverError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ObserverError::BadConfig(k, m) => write!(f, "observer.{k}: {m}"),
            ObserverError::NothingMeasured => write!(f, "no state is measured"),
            ObserverError::Riccati => {
                write!(
                    f,
                    "the observer Riccati equation has no stabilizing solution"
                )
            }
            ObserverError::NotContracting { rho } => write!(
                f,
                "the error bound cannot be certified: worst-case contraction {rho} >= 1 per tick"
            ),
        }
    }
}

impl std::error::Error for ObserverError {}

/// The observer with its certified error bound.
#[derive(Debug, Clone)]
pub struct Observer<const N: usize = 4, M: PlantModel<N> = PlantConfig> {
    model: M,
    nominal: M::Params,
    dt: f64,
    measured: [bool; N],
    gain: SMatrix<f64, N, N>,
    /// Lyapunov matrix X of the error and `X = R R'` (R lower triangular).
    x: SMatrix<f64, N, N>,
    rho: f64,
    /// Per-tick input of the bound in the X norm, and z_0.
    r: f64,
    z0: f64,
    /// `1 / sqrt(λmin(X))`.
    to_euclid: f64,
    xhat: SVector<f64, N>,
    /// Ticks since the first update (`None` before it).
    ticks: Option<u64>,
    /// False once `update` ran with another dt than the certificate's.
    certified: bool,
}

/// Jacobian of one RK4 step for stage Jacobians `j[0..4]`.
fn rk4_jacobian<const N: usize>(j: &[SMatrix<f64, N, N>; 4], h: f64) -> SMatrix<f64, N, N> {
    let i = SMatrix::<f64, N, N>::identity();
    let d1 = j[0];
    let d2 = j[1] * (i + d1 * (0.5 * h));
    let d3 = j[2] * (i + d2 * (0.5 * h));
    let d4 = j[3] * (i + d3 * h);
    i + (d1 + (d2 + d3) * 2.0 + d4) * (h / 6.0)
}

/// Spectral norm.
fn norm2<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    linalg::sym_eigenvalues(&(m.transpose() * m))
        .max()
        .max(0.0)
        .sqrt()
}

/// Fractions of the nominal error rate tried as the Lyapunov function's design rate.
const CERTIFIED_RATE_FRACTIONS: [f64; 5] = [0.1, 0.25, 0.5, 0.75, 0.9];

/// One candidate certificate: `X`, its worst-case contraction and the bound's constants.
struct Certificate<const N: usize> {
    x: SMatrix<f64, N, N>,
    rho: f64,
    r: f64,
    z0: f64,
    to_euclid: f64,
}

impl<const N: usize> Certificate<N> {
    /// The asymptotic radius of the Euclidean error bound.
    fn radius(&self) -> f64 {
        self.r / (1.0 - self.rho) * self.to_euclid
    }
}

/// `X` from `(M0/t)' X (M0/t) - X + I = 0` (so `|M0|_X <= t`), then the vertex check and the
/// per-tick input of the bound; `None` when a vertex does not contract.
#[allow(clippy::too_many_arguments)]
fn certify<const N: usize>(
    m0: &SMatrix<f64, N, N>,
    target: f64,
    vertices: &[SMatrix<f64, N, N>],
    gain: &SMatrix<f64, N, N>,
    ilc: &SMatrix<f64, N, N>,
    wbar: &SVector<f64, N>,
    measured: &[bool; N],
    cfg: &ObserverConfig,
) -> Option<Certificate<N>> {
    let x = linalg::discrete_lyapunov(&(m0 / target), &SMatrix::<f64, N, N>::identity())?;
    let rt = Cholesky::new(x)?.l().transpose(); // |v|_X = |rt v|
    let rt_inv = rt.try_inverse()?;
    let rho = vertices
        .iter()
        .map(|v| norm2(&(rt * v * rt_inv)))
        .fold(0.0, f64::max);
    if rho.is_nan() || rho >= 1.0 {
        return None;
    }
    let col_norm = |m: &SMatrix<f64, N, N>, j: usize| (rt * m.column(j)).norm();
    let r_w: f64 = (0..N).map(|j| wbar[j] * col_norm(ilc, j)).sum();
    let r_n: f64 = (0..N)
        .filter(|&j| measured[j])
        .map(|j| cfg.noise_bound[j] * col_norm(gain, j))
        .sum();
    let z0 = norm2(&(rt * ilc)) * cfg.initial_error_bound + r_n;
    let lmin = linalg::sym_eigenvalues(&x).min();
    Some(Certificate {
        x,
        rho,
        r: r_w + r_n,
        z0,
        to_euclid: 1.0 / lmin.sqrt(),
    })
}

impl<const N: usize, M: PlantModel<N>> Observer<N, M> {
    /// Designs the observer for `plant`'s nominal model and the `measured` components
    /// (for the flexible joint `[theta_m, omega_m, theta_l, omega_l]`); the estimate starts
    /// at zero.
    pub fn new(
        plant: &M,
        measured: [bool; N],
        cfg: ObserverConfig,
    ) -> Result<Observer<N, M>, ObserverError> {
        let bad = |k: &'static str, m: String| Err(ObserverError::BadConfig(k, m));
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
            return bad("rate_hz", format!("is {}; expected > 0", cfg.rate_hz));
        }
        for (k, v) in [
            ("process_weight", &cfg.process_weight),
            ("measurement_weight", &cfg.measurement_weight),
            ("noise_bound", &cfg.noise_bound),
        ] {
            if v.len() != N {
                return bad(
                    k,
                    format!("has {} entries; the plant model has {N} states", v.len()),
                );
            }
        }
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !cfg.process_weight.iter().all(|&v| nonneg(v)) {
            return bad("process_weight", format!("{:?}", cfg.process_weight));
        }
        if !(0..N).all(|j| !measured[j] || pos(cfg.measurement_weight[j])) {
            return bad(
                "measurement_weight",
                format!("{:?}: must be > 0", cfg.measurement_weight),
            );
        }
        if !cfg.noise_bound.iter().all(|&v| nonneg(v)) {
            return bad("noise_bound", format!("{:?}", cfg.noise_bound));
        }
        for (k, v) in [
            ("initial_error_bound", cfg.initial_error_bound),
            ("integration_error_bound", cfg.integration_error_bound),
            ("model_error_bound", cfg.model_error_bound.unwrap_or(0.0)),
        ] {
            if !nonneg(v) {
                return bad(k, format!("is {v}; expected >= 0"));
            }
        }
        if !measured.iter().any(|&m| m) {
            return Err(ObserverError::NothingMeasured);
        }
        let dt = 1.0 / cfg.rate_hz;
        let n = plant.nominal();
        let dbar = cfg.model_error_bound.unwrap_or(plant.dbar());
        // The Jacobian is affine in the slope (cos(theta_l) for the flexible joint); the
        // gain is designed at the center of its range, the certificate covers both ends.
        let [lo, hi] = plant.slope_range();
        let jac = |slope: f64| plant.jacobian(&n, slope);
        let f0 = rk4_jacobian(&[jac(0.5 * (lo + hi)); 4], dt);
        let sel = SMatrix::<f64, N, N>::from_diagonal(&SVector::<f64, N>::from_fn(|j, _| {
            f64::from(u8::from(measured[j]))
        }));
        let rinv = SMatrix::<f64, N, N>::from_diagonal(&SVector::<f64, N>::from_fn(|j, _| {
            if measured[j] {
                1.0 / cfg.measurement_weight[j]
            } else {
                0.0
            }
        }));
        let q = SMatrix::<f64, N, N>::from_diagonal(&SVector::<f64, N>::from_fn(|j, _| {
            cfg.process_weight[j]
        }));
        let g = sel * rinv * sel;
        let p = linalg::dare_sda(&f0.transpose(), &g, &q).ok_or(ObserverError::Riccati)?;
        let i4 = SMatrix::<f64, N, N>::identity();
        let res =
            f0 * p * (i4 + g * p).try_inverse().ok_or(ObserverError::Riccati)? * f0.transpose() + q
                - p;
        if res.norm() > 1e-8 * (1.0 + p.norm()) {
            return Err(ObserverError::Riccati);
        }
        // L = P C'(C P C' + R)^{-1} C, written with the selector (unmeasured columns zero).
        let rfull = SMatrix::<f64, N, N>::from_diagonal(&SVector::<f64, N>::from_fn(|j, _| {
            if measured[j] {
                cfg.measurement_weight[j]
            } else {
                1.0
            }
        }));
        let sinv = (sel * p * sel + rfull)
            .try_inverse()
            .ok_or(ObserverError::Riccati)?;
        let gain = p * sel * sinv * sel;
        let ilc = i4 - gain * sel;
        let m0 = ilc * f0;
        // The disturbance through one tick: S |b_d| dbar + iota, |J| over the slope range.
        let jabs = jac(hi).abs().zip_map(&jac(lo).abs(), f64::max);
        let mut s = SMatrix::<f64, N, N>::zeros();
        let mut term = SMatrix::<f64, N, N>::identity() * dt;
        for k in 1..=12 {
            s += term;
            term = jabs * term * (dt / (k as f64 + 1.0));
        }
        let wbar = s * plant.disturbance_input().abs() * dbar
            + SVector::<f64, N>::repeat(cfg.integration_error_bound);
        let vertices: Vec<SMatrix<f64, N, N>> = (0..16u32)
            .map(|v| {
                let c = |b: u32| if v & (1 << b) != 0 { hi } else { lo };
                ilc * rk4_jacobian(&[jac(c(0)), jac(c(1)), jac(c(2)), jac(c(3))], dt)
            })
            .collect();
        let radius = linalg::eigenvalues(&m0)
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        if radius.is_nan() || radius >= 1.0 {
            return Err(ObserverError::NotContracting { rho: radius });
        }
        let mut best: Option<Certificate<N>> = None;
        for frac in CERTIFIED_RATE_FRACTIONS {
            let Some(c) = certify(
                &m0,
                radius.powf(frac),
                &vertices,
                &gain,
                &ilc,
                &wbar,
                &measured,
                &cfg,
            ) else {
                continue;
            };
            if best.as_ref().is_none_or(|b| c.radius() < b.radius()) {
                best = Some(c);
            }
        }
        let c = best.ok_or(ObserverError::NotContracting { rho: radius })?;
        Ok(Observer {
            model: plant.clone(),
            nominal: n,
            dt,
            measured,
            gain,
            x: c.x,
            rho: c.rho,
            r: c.r,
            z0: c.z0,
            to_euclid: c.to_euclid,
            xhat: SVector::<f64, N>::zeros(),
            ticks: None,
            certified: true,
        })
    }

    /// Sets the estimate before the first update (default 0); `initial_error_bound` must
    /// bound `|x_0 - x̂_0|`.
    pub fn set_initial(&mut self, xhat0: SVector<f64, N>) {
        self.xhat = xhat0;
        self.ticks = None;
    }

    /// Feeds the sample `y_k` (unmeasured entries ignored) and the torque `u_{k-1}` applied
    /// over the last tick of length `dt`; returns `x̂⁺_k`. The first call only corrects
    /// (there is no last tick; `u` and `dt` are ignored). A `dt` other than the design's
    /// voids the certificate ([`Observer::error_bound`] is then `+inf`). Allocation-free.
    pub fn update(&mut self, y: &[f64; N], u: f64, dt: f64) -> SVector<f64, N> {
        match self.ticks {
            None => self.ticks = Some(0),
            Some(k) => {
                if (dt - self.dt).abs() > 1e-12 * self.dt {
                    self.certified = false;
                }
                self.xhat = rk4(
                    &self.model,
                    &self.nominal,
                    &self.xhat,
                    u,
                    dt,
                    |_, _| 0.0,
                    0.0,
                );
                self.ticks = Some(k + 1);
            }
        }
        let mut innov = SVector::<f64, N>::zeros();
        for j in 0..N {
            if self.measured[j] {
                innov[j] = y[j] - self.xhat[j];
            }
        }
        self.xhat += self.gain * innov;
        self.xhat
    }

    /// The current estimate.
    pub fn estimate(&self) -> SVector<f64, N> {
        self.xhat
    }

    /// The observer gain L (N x N, zero columns for unmeasured components).
    pub fn gain(&self) -> &SMatrix<f64, N, N> {
        &self.gain
    }

    /// Worst-case contraction of `|e|_X` per tick (`a = -ln(rho)/dt` is the certified rate).
    pub fn contraction(&self) -> f64 {
        self.rho
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Bound of `|e|_X` at `t` seconds after the first update (tick `round(t/dt)`).
    pub fn x_norm_bound(&self, t: f64) -> f64 {
        if !self.certified {
            return f64::INFINITY;
        }
        let k = (t / self.dt).round().max(0.0);
        let rk = self.rho.powf(k);
        rk * self.z0 + self.r * (1.0 - rk) / (1.0 - self.rho)
    }

    /// Certified `|x(t) - x̂(t)|` (Euclidean), `t` seconds after the first update.
    pub fn error_bound(&self, t: f64) -> f64 {
        self.x_norm_bound(t) * self.to_euclid
    }

    /// [`Observer::error_bound`] at the last update.
    pub fn error_bound_now(&self) -> f64 {
        self.error_bound(self.ticks.unwrap_or(0) as f64 * self.dt)
    }

    /// `c_H` with `|e|_H <= c_H |e|_X` (precompute once per controller for the per-tick path).
    pub fn h_gain(&self, h: &SMatrix<f64, N, N>) -> f64 {
        linalg::generalized_extremes(h, &self.x).1.max(0.0).sqrt()
    }

    /// `eps` bounding `|V(x) - V(x̂)|` at `t` for `V = x'Hx`, given `v_hat = V(x̂(t))`
    /// (or any upper bound of it, for a constant eps as in the paper).
    pub fn eps_for(&self, h: &SMatrix<f64, N, N>, v_hat: f64, t: f64) -> f64 {
        eps_from(self.h_gain(h), self.x_norm_bound(t), v_hat)
    }
}

/// `eps = η (2 sqrt(v_hat) + η)`, `η = c_h z`: the allocation-free core of
/// [`Observer::eps_for`] (`c_h` from [`Observer::h_gain`], `z` from [`Observer::x_norm_bound`]).
#[inline]
pub fn eps_from(c_h: f64, z: f64, v_hat: f64) -> f64 {
    let eta = c_h * z;
    eta * (2.0 * v_hat.max(0.0).sqrt() + eta)
}

/// Margin added to the detection threshold (6) with an estimated state: the law becomes
/// `V_i(x̂(t)) > phi1_i(V_i(x̂(t_ik)), tau) + gamma + threshold_margin(..)` with
/// `tau = t - t_ik`, `eps_now` the eps at t and `eps_ref` the eps at `t_ik`; `decay` is `l_i`.
/// Equals the paper's `2 eps` for a constant eps and tau = 0, and is never larger.
#[inline]
pub fn threshold_margin(eps_now: f64, eps_ref: f64, decay: f64, tau: f64) -> f64 {
    eps_now + (-decay * tau).exp() * eps_ref
}

/// Seeded uniform measurement noise in `±bound` per component, deterministic per seed.
///
/// Its stream: sample `n`, component `j` adds `bound[j] (2 u - 1)`, `u = (r >> 11) 2^-53`,
/// where `r` is output number `N n + j` of `Xoshiro256PlusPlus::seed_from_u64(seed)` (the
/// observer's `seed`; N draws per sample, in component order, whatever the bounds).
#[derive(Debug, Clone, PartialEq)]
pub struct SensorNoise<const N: usize = 4> {
    pub bound: [f64; N],
    pub seed: u64,
    rng: rand_xoshiro::Xoshiro256PlusPlus,
}

impl<const N: usize> SensorNoise<N> {
    pub fn new(bound: [f64; N], seed: u64) -> SensorNoise<N> {
        SensorNoise {
            bound,
            seed,
            rng: rand_xoshiro::rand_core::SeedableRng::seed_from_u64(seed),
        }
    }

    /// `x + n`, `|n_j| <= bound[j]`; a new draw per call.
    pub fn apply(&mut self, x: &SVector<f64, N>) -> [f64; N] {
        use rand_xoshiro::rand_core::Rng;
        let mut y = [0.0; N];
        for (j, yj) in y.iter_mut().enumerate() {
            let unit = (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
            *yj = x[j] + self.bound[j] * (2.0 * unit - 1.0);
        }
        y
    }
}
