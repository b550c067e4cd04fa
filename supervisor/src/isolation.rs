//! The "standard FI" baseline the paper compares against (section 5, notes section 9): fault
//! detection and isolation with adaptive thresholds after Zhang, Polycarpou and Parisini,
//! "Fault detection and isolation of uncertain nonlinear systems", Automatica 2008. The nominal
//! controller runs until exactly one fault class is left; then that class's controller is
//! applied for good.
//!
//! # Estimators
//!
//! One estimator per fault class s (and one, the fault detection estimator, for the healthy
//! mode), all of the form
//!
//! ```text
//! x̂_s' = -λ (x̂_s - y) + f(y, u; θ̂_s),        ε_s = y - x̂_s,
//! θ̂_s' = P_Θs{ Γ Ω_s' ε_s },   Ω_s' = -λ Ω_s + ∂f/∂θ (y, u)     (filtered regressor)
//! ```
//!
//! with f the known nonlinear model (the plant interface's [`PlantModel::derivative`],
//! regressors [`PlantModel::regressor`]) and θ the model's uncertain parameters (for the
//! flexible joint θ = (b, k, c)):
//! a class adapts the parameters its box (`[[modes]]` of the plant file) leaves uncertain
//! (b in F1, k in F2 and F3, c in F4), projected onto the box, starting from the box center;
//! parameters fixed by the box keep their value. The FD estimator uses the healthy box (the
//! nominal parameters, nothing to adapt).
//!
//! Tick-grid realization (dt = 1 / rate_hz, torque held over the tick): from the samples
//! `y_k`, `y_{k+1}` and the applied torque `u_k`,
//!
//! ```text
//! x̂_{k+1} = Φ(y_k, u_k; θ̂_k) - a (y_k - x̂_k),   a = e^{-λ dt}
//! ε_{k+1} = a ε_k + (y_{k+1} - Φ(y_k, u_k; θ̂_k))
//! ```
//!
//! where Φ is one RK4 step of the model with the torque held (ZOH) and `d = 0`: the correction
//! term of the continuous estimator is integrated exactly, its model term along the model flow
//! from the sample. `Ω_{k+1} = a Ω_k + dt ∂f/∂θ(y_k, u_k)`, `θ̂_{k+1} = clamp(θ̂_k + Γ dt
//! Ω_{k+1}' ε_{k+1})`.
//!
//! # Adaptive thresholds
//!
//! With `y = x + n`, `|n_j| <= n̄_j`, split `ε = n + e`. If class s is the true one (θ in its
//! box, so `|θ_p - θ̂_p| <= κ_p`, the box width) and `|d| <= d̄`, then componentwise
//!
//! ```text
//! |e_{k+1}| <= a |e_k| + w_k,
//! w_k = S (e4 d̄ + |J| n̄ + Σ_p κ_p ĝ_p) + (1 - a) n̄ + ι 1
//! ```
//!
//! * `|J|`: an entrywise bound of `∂f/∂x` over every mode's box and every `theta_l`;
//! * `S = ∫_0^dt e^{|J| s} ds` (series, at construction): the one-tick gain of a bounded input
//!   through the flow (comparison lemma for `|δ|' <= |J| |δ| + input`);
//! * `e4 d̄`: the model error on the link equation (`model_error_bound`, default the plant's dbar);
//! * `|J| n̄`: the model evaluated at `y_k` instead of `x_k`; `(1 - a) n̄`: the correction
//!   `λ (y - x̂)` fed with noisy samples;
//! * `ĝ_p`: a bound of `|∂f/∂θ_p|` over the tick, `|∂f/∂θ_p(y_k, u_k)| + |G_p| (n̄ + E_k)`, `G_p`
//!   the (constant) Jacobian of `∂f/∂θ_p` in x and `E_k = 2 |Φ(y_k) - y_k| + dt |J| (dt |f(y_k)|
//!   + n̄)` a generous bound of the state's excursion over one tick (twice the predicted step
//!   plus a curvature term; not a proof, a margin that is ample while `dt |J| << 1`);
//! * `ι` (`integration_error_bound`): RK4's local error against the true flow per tick.
//!
//! Threshold of component j: `n̄_j + ē_j(k)`, `ē(k+1) = a ē(k) + w_k`, `ē(0) = n̄ +
//! initial_error_bound` (the estimators start at `x̂ = y`). This is the discrete form of
//! `threshold_j(t) = n̄_j + e^{-λ t} ē_j(0) + ∫_0^t e^{-λ(t-s)} w_j(s) ds`. The FD threshold is
//! the healthy class's (κ = 0). A class is excluded at the first tick where any component of
//! its residual exceeds its threshold; it can never be the true class then (given the bounds).
//!
//! The isolation delay depends on every one of these bounds: the paper's 2.82 s comes from
//! uncertainty bounds it does not state, so it is not a number this module can reproduce.
//!
//! Limitation: classes whose boxes touch (F2 and F3 share k = 22.72) cannot exclude each other
//! for a parameter at the shared end, whatever the gains.
//!
//! # Per-tick API (the same as [`crate::Supervisor`])
//!
//! `step(y_k)` processes the transition `k-1 -> k` (it needs the torque learnt at tick k-1 by
//! [`IsolationSupervisor::add_cost_sample`]) and returns the controller for `[t_k, t_k+1)`.
//! Events:
//! * [`Event::Detected`] `{ controller: nominal, v: |ε_j|, threshold: n̄_j + ē_j }` when the FD
//!   estimator fires (component j the first one over its threshold);
//! * [`Event::Rejected`] `{ controller: the class's controller, v: |ε_j|, bound: threshold }`
//!   for each class excluded (the run summary ignores it);
//! * [`Event::Switched`] `{ to, why: Why::Detected, step: 0, dwell_ticks: None }` when exactly one
//!   class is left: its controller is applied for good.
//!
//! If every class is excluded (a fault outside every box), the nominal controller stays and
//! [`IsolationSupervisor::unidentified`] is true. Nothing allocates after construction.

use std::sync::Arc;

use nalgebra::{SMatrix, SVector};
use plant_emulator::{rk4, PlantConfig, PlantModel, MAX_THETA};
use serde::{Deserialize, Serialize};

use crate::algorithm::{Decision, Event, Why, MAX_EVENTS};
use crate::bank::{Bank, MAX_CONTROLLERS};

/// Most fault classes (one per faulty plant mode).
pub const MAX_CLASSES: usize = MAX_CONTROLLERS;

/// Every bound and gain of the FDI scheme (a scenario table, once wired).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IsolationConfig {
    /// λ (1/s) of `Λ = λ I`: estimator pole and threshold filter (default 10).
    pub lambda: f64,
    /// Adaptation gain Γ (`Γ = gamma I`, per unit of each parameter; default 1000).
    pub gamma: f64,
    /// Measurement-noise bound `|y_j - x_j| <= noise_bound[j]` (default 0: the emulator
    /// publishes the exact state; empty: 0 for every component, else one entry per state).
    pub noise_bound: Vec<f64>,
    /// `d̄` of `|d| <= d̄` on the omega_l equation; `None` (default): the plant file's dbar.
    pub model_error_bound: Option<f64>,
    /// Extra bound on `|x_j(0) - x̂_j(0)|` beyond the noise (default 0: `x̂(0) = y(0)`).
    pub initial_error_bound: f64,
    /// ι: bound of RK4's local error per tick and component (default 1e-8; one 1 kHz RK4
    /// step differs from 16 substeps by at most 7.6e-11 for |x| <= 3, |u| <= 10, b up to 15).
    pub integration_error_bound: f64,
}

impl Default for IsolationConfig {
    fn default() -> Self {
        IsolationConfig {
            lambda: 10.0,
            gamma: 1000.0,
            noise_bound: Vec::new(),
            model_error_bound: None,
            initial_error_bound: 0.0,
            integration_error_bound: 1e-8,
        }
    }
}

/// Construction errors.
#[derive(Debug, Clone, PartialEq)]
pub enum IsolationError {
    BadRate(f64),
    /// A configuration value out of range: (field, message).
    BadConfig(&'static str, String),
    /// No bank controller is designed for this plant mode.
    NoController(String),
    /// The plant file has no fault mode, or more than [`MAX_CLASSES`].
    Classes(usize),
    /// `dt |J|` too large for the one-tick bounds (the loop is too slow for the model).
    TickTooLong {
        dt_j: f64,
    },
}

impl std::fmt::Display for IsolationError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            IsolationError::BadRate(r) => {
                write!(f, "loop rate must be a positive finite number, got {r}")
            }
            IsolationError::BadConfig(field, m) => write!(f, "isolation.{field}: {m}"),
            IsolationError::NoController(m) => {
                write!(f, "no controller of the bank is designed for mode `{m}`")
            }
            IsolationError::Classes(n) => write!(
                f,
                "{n} fault classes: expected between 1 and {MAX_CLASSES} faulty modes"
            ),
            IsolationError::TickTooLong { dt_j } => write!(
                f,
                "dt |J| = {dt_j:.3} >= 0.5: the loop rate is too slow for the one-tick threshold bounds"
            ),
        }
    }
}

impl std::error::Error for IsolationError {}

/// What the estimators know of the plant: the model and the bounds, fixed at construction.
/// The model is shared (`Arc`): a per-tick copy of this struct costs a reference count, no
/// allocation.
#[derive(Debug, Clone)]
struct Model<const N: usize, M: PlantModel<N>> {
    plant: Arc<M>,
    dt: f64,
    /// `a = e^{-λ dt}`.
    a: f64,
    gamma: f64,
    nbar: SVector<f64, N>,
    dbar: f64,
    iota: f64,
    jabs: SMatrix<f64, N, N>,
    s: SMatrix<f64, N, N>,
    /// `|b_d|`: where the disturbance enters.
    bd: SVector<f64, N>,
}

impl<const N: usize, M: PlantModel<N>> Model<N, M> {
    fn params(&self, theta: &[f64; MAX_THETA]) -> M::Params {
        self.plant.with_theta(theta)
    }

    /// `∂f/∂θ_p (x, u)`.
    #[inline]
    fn regressor(&self, p: usize, x: &SVector<f64, N>, u: f64) -> SVector<f64, N> {
        self.plant.regressor(p, x, u)
    }

    /// `|G_p| v`, G_p the Jacobian of `∂f/∂θ_p` in x.
    #[inline]
    fn regressor_growth(&self, p: usize, v: &SVector<f64, N>) -> SVector<f64, N> {
        self.plant.regressor_growth(p, v)
    }
}

/// One estimator (FD or isolation) with its adaptive threshold.
#[derive(Debug, Clone, Copy)]
struct Estimator<const N: usize> {
    lo: [f64; MAX_THETA],
    hi: [f64; MAX_THETA],
    /// κ_p: box widths (0 for a fixed parameter).
    width: [f64; MAX_THETA],
    theta: [f64; MAX_THETA],
    omega: [SVector<f64, N>; MAX_THETA],
    xhat: SVector<f64, N>,
    resid: SVector<f64, N>,
    /// ē: the bound of |e| (threshold = n̄ + ē).
    bound: SVector<f64, N>,
}

impl<const N: usize> Estimator<N> {
    /// Over a mode's box of θ (entries past the model's θ are `[0, 0]`: fixed).
    fn new(bx: [[f64; 2]; MAX_THETA]) -> Estimator<N> {
        let lo = bx.map(|iv| iv[0]);
        let hi = bx.map(|iv| iv[1]);
        Estimator {
            lo,
            hi,
            width: std::array::from_fn(|q| hi[q] - lo[q]),
            theta: std::array::from_fn(|q| 0.5 * (lo[q] + hi[q])),
            omega: [SVector::<f64, N>::zeros(); MAX_THETA],
            xhat: SVector::<f64, N>::zeros(),
            resid: SVector::<f64, N>::zeros(),
            bound: SVector::<f64, N>::zeros(),
        }
    }

    /// Starts at `x̂ = y` with `ē = n̄ + extra`, θ̂ at the box center.
    fn start<M: PlantModel<N>>(&mut self, m: &Model<N, M>, y: &SVector<f64, N>, extra: f64) {
        for p in 0..MAX_THETA {
            self.theta[p] = 0.5 * (self.lo[p] + self.hi[p]);
            self.omega[p] = SVector::<f64, N>::zeros();
        }
        self.xhat = *y;
        self.resid = SVector::<f64, N>::zeros();
        self.bound = m.nbar.add_scalar(extra);
    }

    /// The transition `y_prev -> y` under torque `u`.
    #[inline]
    fn advance<M: PlantModel<N>>(
        &mut self,
        m: &Model<N, M>,
        y_prev: &SVector<f64, N>,
        u: f64,
        y: &SVector<f64, N>,
    ) {
        let p = m.params(&self.theta);
        let pred = rk4(&*m.plant, &p, y_prev, u, m.dt, |_, _| 0.0, 0.0);
        self.xhat = pred - (y_prev - self.xhat) * m.a;
        self.resid = y - self.xhat;

        let f0 = m.plant.derivative(&p, y_prev, u, 0.0).abs();
        let excursion = (pred - y_prev).abs() * 2.0 + m.jabs * (f0 * m.dt + m.nbar) * m.dt;
        let slack = m.nbar + excursion;
        let mut forcing = m.jabs * m.nbar;
        forcing += m.bd * m.dbar;
        for q in 0..MAX_THETA {
            if self.width[q] > 0.0 {
                let g = m.regressor(q, y_prev, u).abs() + m.regressor_growth(q, &slack);
                forcing += g * self.width[q];
            }
        }
        let w = m.s * forcing + m.nbar * (1.0 - m.a) + SVector::<f64, N>::repeat(m.iota);
        self.bound = self.bound * m.a + w;

        for q in 0..MAX_THETA {
            if self.width[q] > 0.0 {
                self.omega[q] = self.omega[q] * m.a + m.regressor(q, y_prev, u) * m.dt;
                let next = self.theta[q] + m.gamma * m.dt * self.omega[q].dot(&self.resid);
                self.theta[q] = next.clamp(self.lo[q], self.hi[q]);
            }
        }
    }

    fn threshold<M: PlantModel<N>>(&self, m: &Model<N, M>) -> SVector<f64, N> {
        m.nbar + self.bound
    }

    /// The first component over its threshold: `(j, |ε_j|, threshold_j)`.
    fn exceeded<M: PlantModel<N>>(&self, m: &Model<N, M>) -> Option<(usize, f64, f64)> {
        let thr = self.threshold(m);
        (0..N)
            .find(|&j| self.resid[j].abs() > thr[j])
            .map(|j| (j, self.resid[j].abs(), thr[j]))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Monitoring,
    Isolating,
    Isolated(usize),
    Unidentified,
}

/// Fault detection, then isolation by adaptive estimators, then the matching controller.
#[derive(Debug, Clone)]
pub struct IsolationSupervisor<const N: usize = 4, M: PlantModel<N> = PlantConfig> {
    model: Model<N, M>,
    extra0: f64,
    m: usize,
    h: [SMatrix<f64, N, N>; MAX_CONTROLLERS],
    v: [f64; MAX_CONTROLLERS],
    nominal: usize,
    active: usize,
    fd: Estimator<N>,
    classes: [Estimator<N>; MAX_CLASSES],
    n_classes: usize,
    /// Plant mode index (0-based) of each class.
    class_mode: [usize; MAX_CLASSES],
    /// Bank controller of each class.
    class_controller: [usize; MAX_CLASSES],
    excluded: u32,
    phase: Phase,
    tick: u64,
    y_prev: SVector<f64, N>,
    u_prev: f64,
    detection_tick: Option<u64>,
    isolation_tick: Option<u64>,
    events: [Event; MAX_EVENTS],
    n_events: usize,
    /// A tick passed without a sample: restart the estimators at the next one.
    resync: bool,
}

impl<const N: usize, M: PlantModel<N>> IsolationSupervisor<N, M> {
    /// Builds the scheme for the plant file's model and modes, with `bank`'s controllers
    /// (matched to modes by name; the nominal controller is `bank.healthy`).
    pub fn new(
        plant: &M,
        bank: &Bank<N>,
        cfg: IsolationConfig,
        rate_hz: f64,
    ) -> Result<IsolationSupervisor<N, M>, IsolationError> {
        if !(rate_hz > 0.0 && rate_hz.is_finite()) {
            return Err(IsolationError::BadRate(rate_hz));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !positive(cfg.lambda) {
            return Err(IsolationError::BadConfig(
                "lambda",
                format!("is {}; expected > 0", cfg.lambda),
            ));
        }
        for (field, v) in [
            ("gamma", cfg.gamma),
            ("initial_error_bound", cfg.initial_error_bound),
            ("integration_error_bound", cfg.integration_error_bound),
            ("model_error_bound", cfg.model_error_bound.unwrap_or(0.0)),
        ] {
            if !nonneg(v) {
                return Err(IsolationError::BadConfig(
                    field,
                    format!("is {v}; expected a finite value >= 0"),
                ));
            }
        }
        if !cfg.noise_bound.iter().all(|&v| nonneg(v)) {
            return Err(IsolationError::BadConfig(
                "noise_bound",
                format!("{:?}: expected finite values >= 0", cfg.noise_bound),
            ));
        }
        if !(cfg.noise_bound.is_empty() || cfg.noise_bound.len() == N) {
            return Err(IsolationError::BadConfig(
                "noise_bound",
                format!(
                    "has {} entries; expected one per state ({N}) or none",
                    cfg.noise_bound.len()
                ),
            ));
        }
        let dt = 1.0 / rate_hz;
        let jabs = plant.jacobian_abs_bound();
        let dt_j = dt * jabs.abs().row_sum().max();
        if dt_j >= 0.5 {
            return Err(IsolationError::TickTooLong { dt_j });
        }
        // S = sum_{n>=1} dt^n / n! |J|^{n-1}.
        let mut s = SMatrix::<f64, N, N>::zeros();
        let mut term = SMatrix::<f64, N, N>::identity() * dt;
        for i in 1..=12 {
            s += term;
            term = jabs * term * (dt / (i as f64 + 1.0));
        }
        let nbar =
            SVector::<f64, N>::from_fn(|j, _| cfg.noise_bound.get(j).copied().unwrap_or(0.0));
        let model = Model {
            plant: Arc::new(plant.clone()),
            dt,
            a: (-cfg.lambda * dt).exp(),
            gamma: cfg.gamma,
            nbar,
            dbar: cfg.model_error_bound.unwrap_or(plant.dbar()),
            iota: cfg.integration_error_bound,
            jabs,
            s,
            bd: plant.disturbance_input().abs(),
        };

        let healthy = plant.healthy_mode();
        let fd = Estimator::new(plant.mode_box(healthy));
        let faulty: Vec<usize> = (0..plant.mode_count()).filter(|&i| i != healthy).collect();
        if faulty.is_empty() || faulty.len() > MAX_CLASSES {
            return Err(IsolationError::Classes(faulty.len()));
        }
        let mut classes = [fd; MAX_CLASSES];
        let mut class_mode = [0; MAX_CLASSES];
        let mut class_controller = [0; MAX_CLASSES];
        for (s, &i) in faulty.iter().enumerate() {
            let name = plant.mode_name(i);
            classes[s] = Estimator::new(plant.mode_box(i));
            class_mode[s] = i;
            class_controller[s] = bank
                .controllers
                .iter()
                .position(|c| c.mode == name)
                .ok_or_else(|| IsolationError::NoController(name.to_string()))?;
        }
        let m = bank.len();
        let mut h = [SMatrix::<f64, N, N>::zeros(); MAX_CONTROLLERS];
        for (hi, c) in h.iter_mut().zip(&bank.controllers) {
            *hi = c.h;
        }
        Ok(IsolationSupervisor {
            model,
            extra0: cfg.initial_error_bound,
            m,
            h,
            v: [0.0; MAX_CONTROLLERS],
            nominal: bank.healthy,
            active: bank.healthy,
            fd,
            classes,
            n_classes: faulty.len(),
            class_mode,
            class_controller,
            excluded: 0,
            phase: Phase::Monitoring,
            tick: 0,
            y_prev: SVector::<f64, N>::zeros(),
            u_prev: 0.0,
            detection_tick: None,
            isolation_tick: None,
            events: [Event::Detected {
                controller: 0,
                v: 0.0,
                threshold: 0.0,
            }; MAX_EVENTS],
            n_events: 0,
            resync: false,
        })
    }

    /// A tick without a sample (a realtime gap): nothing is integrated on data that does not
    /// exist; at the next sample the running estimators restart from it (exclusions made so
    /// far stand).
    pub fn hold(&mut self) -> Decision<'_> {
        self.tick += 1;
        self.n_events = 0;
        self.resync = true;
        self.decision()
    }

    /// One tick: `y` is the sample `y_k`; returns the controller for `[t_k, t_k+1)`.
    pub fn step(&mut self, y: &SVector<f64, N>) -> Decision<'_> {
        let k = self.tick;
        self.tick += 1;
        self.n_events = 0;
        for (vi, h) in self.v.iter_mut().zip(&self.h).take(self.m) {
            *vi = y.dot(&(h * y));
        }
        let model = self.model.clone();
        if k == 0 {
            self.fd.start(&model, y, self.extra0);
        } else if self.resync {
            self.resync = false;
            match self.phase {
                Phase::Monitoring => self.fd.start(&model, y, self.extra0),
                Phase::Isolating => {
                    for s in 0..self.n_classes {
                        if self.excluded & (1 << s) == 0 {
                            self.classes[s].start(&model, y, 0.0);
                        }
                    }
                }
                Phase::Isolated(_) | Phase::Unidentified => {}
            }
        } else {
            let (y_prev, u) = (self.y_prev, self.u_prev);
            match self.phase {
                Phase::Monitoring => {
                    self.fd.advance(&model, &y_prev, u, y);
                    if let Some((_, e, thr)) = self.fd.exceeded(&model) {
                        self.push(Event::Detected {
                            controller: self.nominal,
                            v: e,
                            threshold: thr,
                        });
                        self.detection_tick = Some(k);
                        self.phase = Phase::Isolating;
                        for c in &mut self.classes[..self.n_classes] {
                            c.start(&model, y, 0.0);
                        }
                    }
                }
                Phase::Isolating => self.isolate(k, &y_prev, u, y),
                Phase::Isolated(_) | Phase::Unidentified => {}
            }
        }
        self.y_prev = *y;
        self.decision()
    }

    fn isolate(&mut self, k: u64, y_prev: &SVector<f64, N>, u: f64, y: &SVector<f64, N>) {
        let model = self.model.clone();
        for s in 0..self.n_classes {
            if self.excluded & (1 << s) != 0 {
                continue;
            }
            self.classes[s].advance(&model, y_prev, u, y);
            if let Some((_, e, thr)) = self.classes[s].exceeded(&model) {
                self.excluded |= 1 << s;
                self.push(Event::Rejected {
                    controller: self.class_controller[s],
                    v: e,
                    bound: thr,
                });
            }
        }
        let left = self.remaining();
        if left.count_ones() == 1 {
            let s = left.trailing_zeros() as usize;
            self.active = self.class_controller[s];
            self.isolation_tick = Some(k);
            self.phase = Phase::Isolated(s);
            self.push(Event::Switched {
                to: self.active,
                why: Why::Detected,
                step: 0,
                dwell_ticks: None,
            });
        } else if left == 0 {
            self.phase = Phase::Unidentified;
        }
    }

    /// Learns the torque applied over this tick, `u_k = candidates[active]` (the cost sample
    /// itself is not used: this scheme has no cost policy).
    pub fn add_cost_sample(&mut self, _x_norm2: f64, candidates: &[f64]) {
        debug_assert_eq!(candidates.len(), self.m);
        self.u_prev = candidates[self.active];
    }

    /// [`IsolationSupervisor::step`] then [`IsolationSupervisor::add_cost_sample`].
    pub fn tick(&mut self, y: &SVector<f64, N>, candidates: &[f64]) -> Decision<'_> {
        self.step(y);
        self.add_cost_sample(y.norm_squared(), candidates);
        self.decision()
    }

    fn decision(&self) -> Decision<'_> {
        Decision {
            active: self.active,
            events: &self.events[..self.n_events],
        }
    }

    fn push(&mut self, e: Event) {
        if self.n_events < MAX_EVENTS {
            self.events[self.n_events] = e;
            self.n_events += 1;
        }
    }

    fn remaining(&self) -> u32 {
        ((1u32 << self.n_classes) - 1) & !self.excluded
    }

    /// The controller driving the plant (0-based bank index).
    pub fn active(&self) -> usize {
        self.active
    }

    pub fn dt(&self) -> f64 {
        self.model.dt
    }

    /// `V_i(y_k) = y_k' H_i y_k` of every controller at the last tick.
    pub fn lyapunov_values(&self) -> &[f64] {
        &self.v[..self.m]
    }

    /// Euclidean norm of the FD threshold vector while monitoring; NaN after the detection.
    pub fn threshold(&self) -> f64 {
        match self.phase {
            Phase::Monitoring => self.fd.threshold(&self.model).norm(),
            _ => f64::NAN,
        }
    }

    /// The FD residual ε_0 and its threshold, componentwise, at the last tick.
    pub fn detection_residual(&self) -> (SVector<f64, N>, SVector<f64, N>) {
        (self.fd.resid, self.fd.threshold(&self.model))
    }

    /// Number of fault classes (the plant's faulty modes, in plant order).
    pub fn classes(&self) -> usize {
        self.n_classes
    }

    /// Plant mode index (0-based) of class `s`.
    pub fn class_mode(&self, s: usize) -> usize {
        self.class_mode[s]
    }

    /// Bank controller of class `s`.
    pub fn class_controller(&self, s: usize) -> usize {
        self.class_controller[s]
    }

    /// Bit s set: class s has been excluded.
    pub fn excluded(&self) -> u32 {
        self.excluded
    }

    /// Residual and threshold of class `s` at the last tick it was updated.
    pub fn class_residual(&self, s: usize) -> (SVector<f64, N>, SVector<f64, N>) {
        let c = &self.classes[s];
        (c.resid, c.threshold(&self.model))
    }

    /// θ̂_s of class `s` (the model's θ in order, for the flexible joint (b, k, c); entries
    /// past the model's θ are 0).
    pub fn class_estimate(&self, s: usize) -> [f64; MAX_THETA] {
        self.classes[s].theta
    }

    /// The isolated class, once exactly one is left.
    pub fn isolated(&self) -> Option<usize> {
        match self.phase {
            Phase::Isolated(s) => Some(s),
            _ => None,
        }
    }

    /// True when every class was excluded (the fault matches no box): the nominal controller stays.
    pub fn unidentified(&self) -> bool {
        self.phase == Phase::Unidentified
    }

    pub fn detection_tick(&self) -> Option<u64> {
        self.detection_tick
    }

    pub fn isolation_tick(&self) -> Option<u64> {
        self.isolation_tick
    }
}
