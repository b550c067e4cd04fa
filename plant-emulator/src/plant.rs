//! The emulated plant: fixed-step RK4 integration of the model under a zero-order-hold torque,
//! with an optional fault and a disturbance.

use nalgebra::{SVector, Vector4};

use crate::config::PlantConfig;
use crate::disturbance::Disturbance;
use crate::fault::FaultSchedule;
use crate::model::{derivative, Params, PlantModel, SpringSign};

/// Slack on the onset comparison `t >= onset_s - ONSET_EPS`, so that an onset at a tick time
/// takes effect at that tick despite rounding of `t`.
pub const ONSET_EPS: f64 = 1e-12;

/// One classical RK4 step of any model's `x' = f(p, x, u) + b_d d(t, x)` from time `t` over
/// `dt`, `u` held constant; `d` is evaluated at each of the four stages.
#[inline]
pub fn rk4<const N: usize, M: PlantModel<N>>(
    model: &M,
    p: &M::Params,
    x: &SVector<f64, N>,
    u: f64,
    dt: f64,
    mut d: impl FnMut(f64, &SVector<f64, N>) -> f64,
    t: f64,
) -> SVector<f64, N> {
    let h2 = 0.5 * dt;
    let k1 = model.derivative(p, x, u, d(t, x));
    let x2 = x + k1 * h2;
    let k2 = model.derivative(p, &x2, u, d(t + h2, &x2));
    let x3 = x + k2 * h2;
    let k3 = model.derivative(p, &x3, u, d(t + h2, &x3));
    let x4 = x + k3 * dt;
    let k4 = model.derivative(p, &x4, u, d(t + dt, &x4));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (dt / 6.0)
}

/// One classical RK4 step of the flexible joint's `x' = f(x, u) + e4 d(t, x)` from time `t`
/// over `dt`, `u` held constant; `d` is evaluated at each of the four stages (the same
/// arithmetic as [`rk4`] on [`PlantConfig`]).
#[inline]
pub fn rk4_step(
    p: &Params,
    sign: SpringSign,
    x: &Vector4<f64>,
    u: f64,
    dt: f64,
    mut d: impl FnMut(f64, &Vector4<f64>) -> f64,
    t: f64,
) -> Vector4<f64> {
    let h2 = 0.5 * dt;
    let k1 = derivative(p, sign, x, u, d(t, x));
    let x2 = x + k1 * h2;
    let k2 = derivative(p, sign, &x2, u, d(t + h2, &x2));
    let x3 = x + k2 * h2;
    let k3 = derivative(p, sign, &x3, u, d(t + h2, &x3));
    let x4 = x + k3 * dt;
    let k4 = derivative(p, sign, &x4, u, d(t + dt, &x4));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (dt / 6.0)
}

/// What the emulator knows and the supervisor must not: the active mode and parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth<P = Params> {
    /// 0-based index of the active fault mode; `None` while healthy.
    pub mode: Option<usize>,
    /// The parameters in force.
    pub params: P,
}

/// A plant model under emulation (by default the flexible-joint manipulator).
///
/// Time is `base_time + ticks * dt` while `dt` stays the same, so a constant-rate loop has no
/// accumulated rounding drift (`time()` after `n` steps is exactly `n as f64 * dt`).
#[derive(Debug, Clone)]
pub struct Plant<const N: usize = 4, M: PlantModel<N> = PlantConfig> {
    model: M,
    nominal: M::Params,
    substeps: u32,
    x: SVector<f64, N>,
    fault: Option<FaultSchedule<M::Params>>,
    disturbance: Disturbance,
    base_time: f64,
    dt: f64,
    ticks: u64,
}

impl<const N: usize, M: PlantModel<N>> Plant<N, M> {
    /// A plant at `t = 0` in state `x0`, healthy until `fault`'s onset.
    pub fn new(
        cfg: &M,
        x0: SVector<f64, N>,
        fault: Option<FaultSchedule<M::Params>>,
        disturbance: Disturbance,
    ) -> Plant<N, M> {
        Plant {
            model: cfg.clone(),
            nominal: cfg.nominal(),
            substeps: cfg.substeps().max(1),
            x: x0,
            fault,
            disturbance,
            base_time: 0.0,
            dt: 0.0,
            ticks: 0,
        }
    }

    /// The state (for the flexible joint `[theta_m, omega_m, theta_l, omega_l]`).
    pub fn state(&self) -> SVector<f64, N> {
        self.x
    }

    /// The plant time (s).
    pub fn time(&self) -> f64 {
        self.base_time + self.ticks as f64 * self.dt
    }

    /// Advances by `dt` under the zero-order-hold torque `u`: `substeps` RK4 steps of `dt /
    /// substeps`. Each substep uses the parameters in force at its start, so the fault takes
    /// effect from the first substep boundary at or after its onset (with substeps = 1: from
    /// the first tick at or after onset). Does not allocate.
    pub fn step(&mut self, u: f64, dt: f64) {
        let t0 = self.time();
        let h = dt / f64::from(self.substeps);
        for s in 0..self.substeps {
            let t = t0 + f64::from(s) * h;
            let p = self.params_at(t);
            let dist = &mut self.disturbance;
            self.x = rk4(&self.model, &p, &self.x, u, h, |t, x| dist.value(t, x), t);
        }
        if dt.to_bits() == self.dt.to_bits() {
            self.ticks += 1;
        } else {
            self.base_time = t0;
            self.dt = dt;
            self.ticks = 1;
        }
    }

    /// Telemetry only: the supervisor side must never read this. Reports the mode and
    /// parameters in force at [`Plant::time`], i.e. those the next step starts with.
    pub fn truth(&self) -> GroundTruth<M::Params> {
        let t = self.time();
        match self.active_fault(t) {
            Some(f) => GroundTruth {
                mode: Some(f.mode),
                params: f.params,
            },
            None => GroundTruth {
                mode: None,
                params: self.nominal,
            },
        }
    }

    /// The model the plant integrates.
    pub fn model(&self) -> &M {
        &self.model
    }

    fn active_fault(&self, t: f64) -> Option<&FaultSchedule<M::Params>> {
        self.fault.as_ref().filter(|f| t >= f.onset_s - ONSET_EPS)
    }

    fn params_at(&self, t: f64) -> M::Params {
        self.active_fault(t).map_or(self.nominal, |f| f.params)
    }
}
