//! The controller side of the tick contract as per-tick state machines without I/O: the
//! [`SupervisorNode`] (the strategy, with the observer of section 3.4 when only some states
//! are measured) and the [`BankNode`] (every candidate torque, the one the command selects).
//!
//! Two executors drive these same nodes: the in-process one (`hil sim`, campaigns, the
//! shadow replay of a real-time run) and the process one (the supervisor and controller-bank
//! processes over iceoryx2, the `executor` crate). Neither writes a tick of its own, so they
//! cannot drift: lockstep over iceoryx2 reproduces `hil sim` bit for bit.
//!
//! Tick k, in both executors:
//! 1. `SupervisorNode::step(k, x_k, prev)`: the observer (if any) turns the measurement into
//!    the state the controllers act on, `x̂_k`; the strategy decides the controller for
//!    `[t_k, t_k+1)`; the costs `J_i` get `u_i(x̂_k)` (Remark 4). Out: the command
//!    `(active, x̂_k)`.
//! 2. `BankNode::select(k, x_k, command)`: `u_active(x̂_k)`, or on a stale command the last
//!    active controller on the raw sample (flagged).
//! 3. The plant's [`Actuator`](plant_emulator::node::Actuator) applies it.
//!
//! Nothing here allocates after construction, reads a clock or does I/O.

use nalgebra::{RowSVector, SVector};
use plant_emulator::{PlantConfig, PlantModel};
use protocol::samples::{FLAG_DEGRADED, FLAG_STALE_COMMAND};
use serde::Serialize;

use crate::algorithm::{candidate_torques, Event, MAX_EVENTS};
use crate::bank::{Bank, MAX_CONTROLLERS};
use crate::observer::{eps_from, threshold_margin, Observer, ObserverConfig, SensorNoise};
use crate::strategy::Strategy;
use crate::Supervisor;

/// Section 3.4: which components are measured, their noise, and the observer's design.
#[derive(Debug, Clone, PartialEq)]
pub struct ObserverSpec<const N: usize = 4> {
    pub measured: [bool; N],
    pub seed: u64,
    pub noise: [f64; N],
    pub design: ObserverConfig,
}

/// What the plant applied over the previous tick, as the state sample's flags say: the
/// observer's input model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PrevTorque {
    /// The torque commanded for the previous tick (through the actuator limit).
    Commanded,
    /// The plant held the torque of the tick before (`FLAG_HELD_TORQUE`).
    Held,
    /// The plant is in its safe state: zero torque (`FLAG_SAFE_STATE`).
    Zero,
}

/// One supervisor tick, as the executors record it (`trajectory.csv`, telemetry).
#[derive(Debug, Clone, Copy)]
pub struct SupervisorTick<const N: usize = 4> {
    pub tick: u64,
    /// The state the controllers act on (the sample, or the observer's estimate).
    pub seen: [f64; N],
    pub active: usize,
    /// `V_i(x̂_k)` of every controller (NaN on a tick without a sample).
    pub v: [f64; MAX_CONTROLLERS],
    pub threshold: f64,
    /// The commanded torque `u_active(x̂_k)` (NaN on a tick without a sample).
    pub torque: f64,
    pub events: [Event; MAX_EVENTS],
    pub n_events: usize,
    /// Ticks since the active controller's activation (the detector's window, for the
    /// timing-suspect label).
    pub window_ticks: u64,
    /// False for a tick without a sample (`skip`).
    pub judged: bool,
}

const NO_EVENT: Event = Event::Detected {
    controller: 0,
    v: 0.0,
    threshold: 0.0,
};

/// The supervisor: strategy, observer, costs.
#[derive(Debug, Clone)]
pub struct SupervisorNode<const N: usize = 4, M: PlantModel<N> = PlantConfig> {
    strategy: Strategy<N, M>,
    estimator: Option<Estimator<N, M>>,
    bank: Bank<N>,
    gains: [RowSVector<f64, N>; MAX_CONTROLLERS],
    m: usize,
    /// The actuator's limit, for the observer's input model.
    torque_limit: f64,
    /// The torque applied over the previous tick (the observer's input).
    u_prev: f64,
    /// The torque this node commanded on the last judged tick.
    u_commanded: f64,
    last: SupervisorTick<N>,
}

impl<const N: usize, M: PlantModel<N>> SupervisorNode<N, M> {
    pub fn new(
        strategy: Strategy<N, M>,
        bank: &Bank<N>,
        plant: &M,
        observer: Option<&ObserverSpec<N>>,
        torque_limit: f64,
    ) -> Result<SupervisorNode<N, M>, String> {
        let m = bank.len().min(MAX_CONTROLLERS);
        let mut gains = [RowSVector::<f64, N>::zeros(); MAX_CONTROLLERS];
        for (g, c) in gains.iter_mut().zip(&bank.controllers) {
            *g = c.gain;
        }
        let estimator = observer
            .map(|o| Estimator::new(o, plant, bank))
            .transpose()?;
        let last = SupervisorTick {
            tick: 0,
            seen: [0.0; N],
            active: strategy.active(),
            v: [f64::NAN; MAX_CONTROLLERS],
            threshold: f64::NAN,
            torque: f64::NAN,
            events: [NO_EVENT; MAX_EVENTS],
            n_events: 0,
            window_ticks: 0,
            judged: false,
        };
        Ok(SupervisorNode {
            strategy,
            estimator,
            bank: bank.clone(),
            gains,
            m,
            torque_limit,
            u_prev: 0.0,
            u_commanded: 0.0,
            last,
        })
    }

    pub fn strategy(&self) -> &Strategy<N, M> {
        &self.strategy
    }

    pub fn active(&self) -> usize {
        self.strategy.active()
    }

    /// Every candidate torque `u_i(x̂_k)` of the last judged tick.
    pub fn m(&self) -> usize {
        self.m
    }

    /// Tick `k` on the measured sample `x`; `prev` is what the plant applied over the
    /// previous tick. Returns the command (active controller and the state acted on).
    pub fn step(&mut self, k: u64, x: &SVector<f64, N>, prev: PrevTorque) -> &SupervisorTick<N> {
        let dt = self.strategy.dt();
        let t = k as f64 * dt;
        match prev {
            PrevTorque::Commanded => {
                self.u_prev = self
                    .u_commanded
                    .clamp(-self.torque_limit, self.torque_limit)
            }
            PrevTorque::Held => {}
            PrevTorque::Zero => self.u_prev = 0.0,
        }
        // What the controller side sees: the state, or an observer's estimate (section 3.4).
        let seen = match self.estimator.as_mut() {
            None => *x,
            Some(est) => {
                let xh = est.update(x, self.u_prev);
                if let Strategy::Switching(s) = &mut self.strategy {
                    est.rebase_when_converged(s, &self.bank, t);
                    s.set_margin(est.margin(s, &self.bank, t));
                }
                xh
            }
        };
        let mut candidates = [0.0; MAX_CONTROLLERS];
        candidate_torques(&self.gains[..self.m], &seen, &mut candidates[..self.m]);
        let d = self.strategy.step(&seen);
        let active = d.active;
        let n_events = d.events.len();
        self.last.events[..n_events].copy_from_slice(d.events);
        self.last.n_events = n_events;
        // J_i covers the samples up to t_k once the decision is taken (Remark 4).
        self.strategy
            .add_cost_sample(seen.norm_squared(), &candidates[..self.m]);
        let switched = self.last.events[..n_events]
            .iter()
            .any(|e| matches!(e, Event::Switched { .. }));
        if let (Some(est), true) = (self.estimator.as_mut(), switched || k == 0) {
            est.activated(active, &self.bank, &seen, t);
        }
        self.u_commanded = candidates[active];
        self.last.tick = k;
        self.last.seen = seen.into();
        self.last.active = active;
        self.last.v = [0.0; MAX_CONTROLLERS];
        self.last.v[..self.m].copy_from_slice(self.strategy.lyapunov_values());
        self.last.threshold = self.strategy.threshold();
        self.last.torque = candidates[active];
        self.last.window_ticks = self.window_ticks();
        self.last.judged = true;
        &self.last
    }

    /// A tick whose sample never arrived (or was rejected): time advances in the state
    /// machine, nothing is judged (`Supervisor::skip_tick`); the row repeats the last state
    /// acted on, with NaN where nothing was measured.
    pub fn skip(&mut self, k: u64) -> &SupervisorTick<N> {
        let d = self.strategy.skip_tick();
        let n_events = d.events.len();
        let active = d.active;
        self.last.events[..n_events].copy_from_slice(d.events);
        self.last.n_events = n_events;
        self.last.tick = k;
        self.last.active = active;
        self.last.v = [f64::NAN; MAX_CONTROLLERS];
        self.last.threshold = f64::NAN;
        self.last.torque = f64::NAN;
        self.last.window_ticks = self.window_ticks();
        self.last.judged = false;
        &self.last
    }

    fn window_ticks(&self) -> u64 {
        match &self.strategy {
            Strategy::Switching(s) => Supervisor::<N>::activation(s).1,
            Strategy::Isolation(_) => self.last.tick + 1,
        }
    }
}

/// Section 3.4 on the controller side: measured components with seeded noise, an observer,
/// and the eps margin of the detection threshold.
#[derive(Debug, Clone)]
struct Estimator<const N: usize, M: PlantModel<N>> {
    observer: Observer<N, M>,
    noise: SensorNoise<N>,
    measured: [bool; N],
    /// `c_H` of every controller (precomputed).
    c_h: [f64; MAX_CONTROLLERS],
    /// eps at the active controller's activation (or the detector's last rebase).
    eps_ref: f64,
    /// The detector's reference was moved to the end of the observer's transient.
    rebased: bool,
    first: bool,
}

impl<const N: usize, M: PlantModel<N>> Estimator<N, M> {
    fn new(o: &ObserverSpec<N>, plant: &M, bank: &Bank<N>) -> Result<Estimator<N, M>, String> {
        let observer =
            Observer::new(plant, o.measured, o.design.clone()).map_err(|e| e.to_string())?;
        let mut c_h = [0.0; MAX_CONTROLLERS];
        for (c, ctrl) in c_h.iter_mut().zip(&bank.controllers) {
            *c = observer.h_gain(&ctrl.h);
        }
        Ok(Estimator {
            observer,
            noise: SensorNoise::new(o.noise, o.seed),
            measured: o.measured,
            c_h,
            eps_ref: 0.0,
            rebased: false,
            first: true,
        })
    }

    fn update(&mut self, x: &SVector<f64, N>, u_prev: f64) -> SVector<f64, N> {
        let mut y = self.noise.apply(x);
        for (yj, m) in y.iter_mut().zip(self.measured) {
            if !m {
                *yj = 0.0;
            }
        }
        if self.first {
            // Start from the measured components (unmeasured ones at 0): the design's
            // initial_error_bound covers the rest.
            self.first = false;
            self.observer.set_initial(SVector::<f64, N>::from(y));
        }
        let dt = self.observer.dt();
        self.observer.update(&y, u_prev, dt)
    }

    /// Once the observer's certified error is within twice its asymptote, restart law (6)'s
    /// reference there: the margin from the activation instant (the transient's huge eps)
    /// would otherwise blind the detector for seconds.
    fn rebase_when_converged(&mut self, sup: &mut Supervisor<N>, bank: &Bank<N>, t: f64) {
        if self.rebased || self.observer.x_norm_bound(t) > 2.0 * self.observer.x_norm_bound(1e6) {
            return;
        }
        if sup.rebase_detector() {
            self.rebased = true;
            let xh = self.observer.estimate();
            self.eps_ref = self.eps(sup.active(), bank, &xh, t);
        }
    }

    fn eps(&self, i: usize, bank: &Bank<N>, xh: &SVector<f64, N>, t: f64) -> f64 {
        let v_hat = bank.controllers[i].lyapunov(xh);
        eps_from(self.c_h[i], self.observer.x_norm_bound(t), v_hat)
    }

    /// eps(t) + e^{-l tau} eps(t_ik) for the active controller, before the tick's decision.
    fn margin(&self, sup: &Supervisor<N>, bank: &Bank<N>, t: f64) -> f64 {
        let i = sup.active();
        let (_, age) = sup.activation();
        let xh = self.observer.estimate();
        let eps_now = self.eps(i, bank, &xh, t);
        threshold_margin(
            eps_now,
            self.eps_ref,
            bank.controllers[i].certificate.decay,
            age as f64 * sup.dt(),
        )
    }

    fn activated(&mut self, i: usize, bank: &Bank<N>, xh: &SVector<f64, N>, t: f64) {
        self.eps_ref = self.eps(i, bank, xh, t);
    }
}

/// What the bank's selection counted.
#[derive(Debug, Clone, Default, Serialize)]
pub struct BankCounters {
    /// Ticks served with the last command because this tick's was late.
    pub commands_late: u64,
    /// Commands naming a controller the bank does not have, rejected.
    pub commands_rejected: u64,
    /// Torques that came out non-finite: never published.
    pub torques_nonfinite: u64,
    /// First tick served degraded: `degraded_after` consecutive late commands.
    pub degraded_at: Option<u64>,
    pub degraded_ticks: u64,
    /// First tick with a command again after being degraded (a supervisor re-attached).
    pub recovered_at: Option<u64>,
}

/// The command of one tick, as the bank received it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandIn<const N: usize = 4> {
    pub active: u32,
    /// The state the controllers act on (`Command::x`).
    pub x: [f64; N],
}

/// The bank's answer for one tick.
#[derive(Debug, Clone, Copy)]
pub struct Selection {
    /// `u_active`, `None` when it is not finite (never published).
    pub torque: Option<f64>,
    pub active: usize,
    pub candidates: [f64; MAX_CONTROLLERS],
    /// `FLAG_STALE_COMMAND`, `FLAG_DEGRADED`.
    pub flags: u32,
    /// A degraded episode started on this tick.
    pub degraded_now: bool,
    /// Recovered from a degraded episode on this tick.
    pub recovered_now: bool,
}

/// The controller bank: `u_i(x) = -K_i x` for every controller, and the one the command
/// selects.
#[derive(Debug, Clone)]
pub struct BankNode<const N: usize = 4> {
    gains: [RowSVector<f64, N>; MAX_CONTROLLERS],
    m: usize,
    active: usize,
    late_in_a_row: u32,
    degraded_after: u32,
    pub counters: BankCounters,
}

impl<const N: usize> BankNode<N> {
    pub fn new(bank: &Bank<N>, initial: usize, degraded_after: u32) -> BankNode<N> {
        let m = bank.len().min(MAX_CONTROLLERS);
        let mut gains = [RowSVector::<f64, N>::zeros(); MAX_CONTROLLERS];
        for (g, c) in gains.iter_mut().zip(&bank.controllers) {
            *g = c.gain;
        }
        BankNode {
            gains,
            m,
            active: initial.min(m.saturating_sub(1)),
            late_in_a_row: 0,
            degraded_after: degraded_after.max(1),
            counters: BankCounters::default(),
        }
    }

    pub fn m(&self) -> usize {
        self.m
    }

    /// True while the supervisor is late or gone (`degraded_after` late commands in a row).
    pub fn degraded(&self) -> bool {
        self.late_in_a_row >= self.degraded_after
    }

    /// Tick `k`: `x` is the raw sample, `command` the supervisor's answer for it (`None`:
    /// late). A sound command selects `u_active(x̂_k)`; a late or unknown one keeps the last
    /// active controller on the raw sample, flagged stale.
    pub fn select(&mut self, k: u64, x: &[f64; N], command: Option<CommandIn<N>>) -> Selection {
        let mut flags = 0;
        let mut degraded_now = false;
        let mut recovered_now = false;
        let acted_on = match command {
            Some(c) if (c.active as usize) < self.m => {
                self.active = c.active as usize;
                if self.degraded() {
                    self.counters.recovered_at.get_or_insert(k);
                    recovered_now = true;
                }
                self.late_in_a_row = 0;
                c.x
            }
            other => {
                if other.is_some() {
                    self.counters.commands_rejected += 1;
                }
                self.counters.commands_late += 1;
                flags |= FLAG_STALE_COMMAND;
                self.late_in_a_row = self.late_in_a_row.saturating_add(1);
                if self.degraded() {
                    flags |= FLAG_DEGRADED;
                    self.counters.degraded_ticks += 1;
                    self.counters.degraded_at.get_or_insert(k);
                    degraded_now = self.late_in_a_row == self.degraded_after;
                }
                *x
            }
        };
        let mut candidates = [0.0; MAX_CONTROLLERS];
        candidate_torques(
            &self.gains[..self.m],
            &SVector::<f64, N>::from(acted_on),
            &mut candidates[..self.m],
        );
        let u = candidates[self.active];
        let torque = if u.is_finite() {
            Some(u)
        } else {
            self.counters.torques_nonfinite += 1;
            None
        };
        Selection {
            torque,
            active: self.active,
            candidates,
            flags,
            degraded_now,
            recovered_now,
        }
    }
}
