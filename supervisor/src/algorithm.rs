//! The supervisor: detector (6) plus Algorithm 1 (14) or Algorithm 2 (16)-(17), as a pure
//! state machine fed one sample per tick.
//!
//! Tick semantics: at tick k the supervisor receives `x_k = x(k dt)` and every candidate
//! torque `u_i(x_k)`, and returns the controller that drives the plant over `[t_k, t_k+1)`.
//! A switch decided at tick k is therefore applied at the switching instant itself, as in the
//! paper. A dwell `tau_s` is realized as `floor(tau_s / dt)` ticks (rounding down keeps (14)
//! true); the acceptance test runs on the sample that ends the dwell.
//!
//! After construction, [`Supervisor::step`] allocates nothing, reads no clock and does no I/O.

use nalgebra::{Matrix4, RowVector4, Vector4};

use crate::bank::{Bank, MAX_CONTROLLERS};
use crate::certificate::Certificate;
use crate::detector::{Detector, Reference};
use crate::dwell;
use crate::policy::{self, Policy};

/// Which switching law runs after a detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algorithm {
    /// Algorithm 1: cost-ordered, non-repeated switching with dwell (14).
    One,
    /// Algorithm 2: Algorithm 1 plus pruning of candidates inconsistent with Assumption 3.
    Two,
}

/// Supervisor settings (the scenario's `[supervisor]` table, resolved).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorConfig {
    pub algorithm: Algorithm,
    pub policy: Policy,
    /// Loop rate [Hz]; one tick = 1 / rate_hz.
    pub rate_hz: f64,
    pub reference: Reference,
    /// Weight w of `u_i^2` in `J_i` (the paper: 0.1).
    pub cost_input_weight: f64,
    /// Controller active at start (0-based); normally the healthy one.
    pub initial: usize,
    /// Section 3.4: under possible false alarms, keep the current controller in M*.
    pub keep_current: bool,
}

/// Why a switch (or a non-switch decision) happened; the `why` of the run summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Why {
    /// First candidate, applied at the detection instant t_fd.
    Detected,
    /// The previous candidate failed its acceptance test at the end of its dwell.
    DwellExpired,
    /// Algorithm 2 removed this candidate without trying it.
    Pruned,
    /// The candidate passed its acceptance test; switching stops.
    Accepted,
    /// Only this candidate is left in M*: applied with no dwell limit.
    LastCandidate,
}

impl Why {
    pub fn as_str(self) -> &'static str {
        match self {
            Why::Detected => "detected",
            Why::DwellExpired => "dwell-expired",
            Why::Pruned => "pruned",
            Why::Accepted => "accepted",
            Why::LastCandidate => "last-candidate",
        }
    }
}

/// What happened at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Law (6) fired for the active controller.
    Detected {
        controller: usize,
        v: f64,
        threshold: f64,
    },
    /// A candidate was applied (`dwell_ticks: None` = no dwell limit).
    Switched {
        to: usize,
        why: Why,
        step: usize,
        dwell_ticks: Option<u64>,
    },
    /// The dwell of `controller` ended with V above its own bound (4): it is removed from M*.
    Rejected {
        controller: usize,
        v: f64,
        bound: f64,
    },
    /// Algorithm 2: `controller` removed from M* by (16) without being applied.
    Pruned {
        controller: usize,
        v: f64,
        bound: f64,
    },
    /// The dwell of `controller` ended with V within its bound: it is kept for good.
    Accepted {
        controller: usize,
        v: f64,
        bound: f64,
        held_ticks: u64,
    },
}

/// Most events one tick can produce: a rejection, up to M - 2 prunings and a switch.
pub const MAX_EVENTS: usize = MAX_CONTROLLERS + 2;

/// Construction errors.
#[derive(Debug, Clone, PartialEq)]
pub enum SupervisorError {
    /// The shortest dwell the bank can require is shorter than one tick.
    DwellBelowTick {
        dwell_s: f64,
        step: usize,
        controller: String,
        rate_hz: f64,
        min_rate_hz: f64,
    },
    BadRate(f64),
    InitialOutOfRange {
        initial: usize,
        controllers: usize,
    },
    Parameters(dwell::DwellError),
    BadWeight(f64),
}

impl std::fmt::Display for SupervisorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SupervisorError::DwellBelowTick { dwell_s, step, controller, rate_hz, min_rate_hz } => write!(
                f,
                "the bank's shortest dwell is {:.6} s ({controller} at step s = {step}), shorter than one tick at {rate_hz} Hz: \
                 the loop rate must be at least {:.0} Hz",
                dwell_s,
                min_rate_hz.ceil()
            ),
            SupervisorError::BadRate(r) => write!(f, "loop rate must be a positive finite number, got {r}"),
            SupervisorError::InitialOutOfRange { initial, controllers } => {
                write!(f, "initial controller u{} does not exist (bank has {controllers})", initial + 1)
            }
            SupervisorError::Parameters(e) => write!(f, "{e}"),
            SupervisorError::BadWeight(w) => write!(f, "cost input weight must be >= 0, got {w}"),
        }
    }
}

impl std::error::Error for SupervisorError {}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Law (6) watches the active controller.
    Monitoring,
    /// A candidate holds for `ticks` ticks from its activation.
    Dwell { ticks: u64 },
}

/// One tick's decision.
#[derive(Debug, Clone, Copy)]
pub struct Decision<'a> {
    /// The controller that drives the plant until the next tick (0-based).
    pub active: usize,
    pub events: &'a [Event],
}

/// The supervisor state machine.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    m: usize,
    dt: f64,
    beta: f64,
    chi: f64,
    h: [Matrix4<f64>; MAX_CONTROLLERS],
    certs: [Certificate; MAX_CONTROLLERS],
    /// Ticks seen so far; the current sample is tick `tick - 1` after `step`.
    tick: u64,
    active: usize,
    phase: Phase,
    detector: Detector,
    /// `V_i(x_k)` at the current tick.
    v: [f64; MAX_CONTROLLERS],
    /// `V_i(x(t_s))` at the last activation (for the acceptance test and (16)).
    v_start: [f64; MAX_CONTROLLERS],
    cost: [f64; MAX_CONTROLLERS],
    /// Extra margin on the thresholds of (6) and of the acceptance test (section 3.4).
    margin: f64,
    /// The candidate set M* as a bit mask.
    mstar: u32,
    /// s: candidates tried in this round.
    s: usize,
    /// `S_{s-1}` of (14) realized on the tick grid.
    sum: f64,
    activated_at: u64,
    rng: u64,
    events: [Event; MAX_EVENTS],
    n_events: usize,
}

impl Supervisor {
    /// Builds the supervisor for `bank`; fails when a dwell cannot be realized at `cfg.rate_hz`.
    pub fn new(bank: &Bank, cfg: SupervisorConfig) -> Result<Supervisor, SupervisorError> {
        let m = bank.len();
        dwell::check_parameters(m, bank.beta, bank.chi).map_err(SupervisorError::Parameters)?;
        if !(cfg.rate_hz > 0.0 && cfg.rate_hz.is_finite()) {
            return Err(SupervisorError::BadRate(cfg.rate_hz));
        }
        if cfg.initial >= m {
            return Err(SupervisorError::InitialOutOfRange {
                initial: cfg.initial,
                controllers: m,
            });
        }
        if !(cfg.cost_input_weight >= 0.0 && cfg.cost_input_weight.is_finite()) {
            return Err(SupervisorError::BadWeight(cfg.cost_input_weight));
        }
        let dt = 1.0 / cfg.rate_hz;
        let (fastest, max_growth) = bank
            .controllers
            .iter()
            .enumerate()
            .map(|(i, c)| (i, c.certificate.growth))
            .fold(
                (0, f64::NEG_INFINITY),
                |acc, (i, g)| if g > acc.1 { (i, g) } else { acc },
            );
        if let Some((tau, step)) = dwell::shortest_dwell(m, bank.beta, bank.chi, max_growth) {
            if (tau / dt).floor() < 1.0 {
                return Err(SupervisorError::DwellBelowTick {
                    dwell_s: tau,
                    step,
                    controller: bank.controllers[fastest].name.clone(),
                    rate_hz: cfg.rate_hz,
                    min_rate_hz: 1.0 / tau,
                });
            }
        }
        let mut h = [Matrix4::zeros(); MAX_CONTROLLERS];
        let zero = Certificate {
            decay: 1.0,
            growth: 1.0,
            prune: 1.0,
            gamma: 0.0,
            gamma_growth: 0.0,
            gamma_prune: 0.0,
        };
        let mut certs = [zero; MAX_CONTROLLERS];
        for (i, c) in bank.controllers.iter().enumerate() {
            h[i] = c.h;
            certs[i] = c.certificate;
        }
        let rng = match cfg.policy {
            Policy::Random { seed } => seed,
            _ => 0,
        };
        Ok(Supervisor {
            cfg,
            m,
            dt,
            beta: bank.beta,
            chi: bank.chi,
            h,
            certs,
            tick: 0,
            active: cfg.initial,
            phase: Phase::Monitoring,
            detector: Detector::new(cfg.reference, dt),
            v: [0.0; MAX_CONTROLLERS],
            v_start: [0.0; MAX_CONTROLLERS],
            cost: [0.0; MAX_CONTROLLERS],
            margin: 0.0,
            mstar: 0,
            s: 0,
            sum: 0.0,
            activated_at: 0,
            rng,
            events: [Event::Detected {
                controller: 0,
                v: 0.0,
                threshold: 0.0,
            }; MAX_EVENTS],
            n_events: 0,
        })
    }

    pub fn active(&self) -> usize {
        self.active
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Section 3.4: with V evaluated on an observer's estimate, the thresholds of (6) and of
    /// the acceptance test get this margin (`2 eps`, or the tighter eps(t) + e^{-l tau}
    /// eps(t_ik)); set it before each `step`. 0 with full state.
    pub fn set_margin(&mut self, margin: f64) {
        self.margin = margin.max(0.0);
    }

    /// Restarts the reference point of law (6) at the last sample, while monitoring (a
    /// windowed reference, as the detector's sliding policy; section 3.4 uses it once the
    /// observer has converged). Returns whether it restarted.
    pub fn rebase_detector(&mut self) -> bool {
        if self.phase == Phase::Monitoring && self.tick > 0 {
            self.detector.restart(self.v[self.active]);
            self.activated_at = self.tick - 1;
            true
        } else {
            false
        }
    }

    /// The controller's activation tick and the ticks since, for a margin that depends on them.
    pub fn activation(&self) -> (u64, u64) {
        (
            self.activated_at,
            self.tick.saturating_sub(self.activated_at),
        )
    }

    /// `V_i(x_k)` of every controller at the last tick.
    pub fn lyapunov_values(&self) -> &[f64] {
        &self.v[..self.m]
    }

    /// The detection threshold of (6) at the last tick (`+inf` on an activation tick).
    pub fn threshold(&self) -> f64 {
        self.detector.threshold()
    }

    /// `J_i` of every controller at the last tick.
    pub fn costs(&self) -> &[f64] {
        &self.cost[..self.m]
    }

    /// True while a candidate is held for its dwell.
    pub fn is_dwelling(&self) -> bool {
        matches!(self.phase, Phase::Dwell { .. })
    }

    /// One tick: `x` is the state sample `x_k`; returns the controller for `[t_k, t_k+1)`.
    ///
    /// The cost `J_i(t_k)` used by the policies covers the samples before this one (see
    /// [`Supervisor::add_cost_sample`]), so a decision at `t_k` needs only `x_k`.
    pub fn step(&mut self, x: &Vector4<f64>) -> Decision<'_> {
        let mut v = [0.0; MAX_CONTROLLERS];
        for (vi, h) in v.iter_mut().zip(&self.h).take(self.m) {
            *vi = x.dot(&(h * x));
        }
        self.step_values(&v[..self.m])
    }

    /// Adds sample k's contribution `dt (|x_k|^2 + w u_i(x_k)^2)` to every `J_i` (Remark 4),
    /// once the candidate torques `u_i(x_k)` are known: `J_i(t_k+1) = int_0^{t_k+1}` on the
    /// tick grid (rectangle rule with the sample held over its tick).
    pub fn add_cost_sample(&mut self, x_norm2: f64, candidates: &[f64]) {
        debug_assert_eq!(candidates.len(), self.m);
        for (j, u) in self.cost.iter_mut().zip(candidates) {
            *j += self.dt * (x_norm2 + self.cfg.cost_input_weight * u * u);
        }
    }

    /// [`Supervisor::step`] then [`Supervisor::add_cost_sample`] for the same sample: one whole
    /// tick when the candidate torques `u_i(x_k)` are at hand (the simulator, benchmarks).
    pub fn tick(&mut self, x: &Vector4<f64>, candidates: &[f64]) -> Decision<'_> {
        self.step(x);
        self.add_cost_sample(x.norm_squared(), candidates);
        self.decision()
    }

    /// [`Supervisor::tick`] from precomputed `V_i(x_k)` and `|x_k|^2`.
    pub fn tick_values(
        &mut self,
        values: &[f64],
        x_norm2: f64,
        candidates: &[f64],
    ) -> Decision<'_> {
        self.step_values(values);
        self.add_cost_sample(x_norm2, candidates);
        self.decision()
    }

    /// A tick whose state sample never arrived (a realtime gap): time advances, nothing is
    /// judged on stale data. Law (6) is not evaluated (the detector's reference ages, see
    /// `Detector::skip`). A dwell ending on this tick cannot pass its acceptance test without
    /// a sample: the candidate is rejected and the next one applied on time, so (14) holds;
    /// pruning (16) is skipped for lack of data, and the new candidate's reference values are
    /// those of the last sample (one or a few ticks old).
    pub fn skip_tick(&mut self) -> Decision<'_> {
        let k = self.tick;
        self.tick += 1;
        self.n_events = 0;
        if k == 0 {
            return self.decision();
        }
        self.detector.skip();
        if let Phase::Dwell { ticks } = self.phase {
            if k - self.activated_at >= ticks {
                let sigma = self.active;
                let held = ticks as f64 * self.dt;
                let bound = self.certs[sigma].matched_bound(self.v_start[sigma], held);
                self.push(Event::Rejected {
                    controller: sigma,
                    v: f64::NAN,
                    bound,
                });
                self.mstar &= !(1 << sigma);
                self.sum = self.certs[sigma].growth_gain(held) * (1.0 + self.sum);
                self.s += 1;
                self.next_candidate(k, Why::DwellExpired, f64::NAN);
            }
        }
        self.decision()
    }

    /// One tick from precomputed `V_i(x_k)`: the core of [`Supervisor::step`], public so the
    /// algorithms can be driven by scripted V sequences.
    pub fn step_values(&mut self, values: &[f64]) -> Decision<'_> {
        debug_assert_eq!(values.len(), self.m);
        let k = self.tick;
        self.tick += 1;
        self.n_events = 0;
        self.v[..self.m].copy_from_slice(&values[..self.m]);
        if k == 0 {
            self.v_start = self.v;
            self.activated_at = 0;
            self.detector.restart(self.v[self.active]);
            return self.decision();
        }
        let alarm = self.detector.check_with_margin(
            self.v[self.active],
            &self.certs[self.active],
            self.margin,
        );
        match self.phase {
            Phase::Monitoring => {
                if let Some(a) = alarm {
                    self.push(Event::Detected {
                        controller: self.active,
                        v: a.v,
                        threshold: a.threshold,
                    });
                    self.mstar = self.all()
                        & !if self.cfg.keep_current {
                            0
                        } else {
                            1 << self.active
                        };
                    self.s = 0;
                    self.sum = 0.0;
                    self.next_candidate(k, Why::Detected, 0.0);
                }
            }
            Phase::Dwell { ticks } => {
                if k - self.activated_at >= ticks {
                    self.end_of_dwell(k, ticks);
                }
            }
        }
        self.decision()
    }

    fn decision(&self) -> Decision<'_> {
        Decision {
            active: self.active,
            events: &self.events[..self.n_events],
        }
    }

    fn all(&self) -> u32 {
        (1u32 << self.m) - 1
    }

    fn push(&mut self, e: Event) {
        if self.n_events < MAX_EVENTS {
            self.events[self.n_events] = e;
            self.n_events += 1;
        }
    }

    /// Step 2 of Algorithms 1 and 2: acceptance test at `t_{1+s}`.
    fn end_of_dwell(&mut self, k: u64, ticks: u64) {
        let sigma = self.active;
        let held = ticks as f64 * self.dt;
        let bound = self.certs[sigma].matched_bound(self.v_start[sigma], held) + self.margin;
        let v = self.v[sigma];
        if v <= bound {
            self.push(Event::Accepted {
                controller: sigma,
                v,
                bound,
                held_ticks: ticks,
            });
            self.phase = Phase::Monitoring;
            return;
        }
        self.push(Event::Rejected {
            controller: sigma,
            v,
            bound,
        });
        self.mstar &= !(1 << sigma);
        // S_s = g_s (1 + S_{s-1}) with the realized gain of the dwell just ended.
        self.sum = self.certs[sigma].growth_gain(held) * (1.0 + self.sum);
        self.s += 1;
        self.next_candidate(k, Why::DwellExpired, held);
    }

    /// Step 3: choose i* by the policy (13)/(15); Algorithm 2 prunes by (16) first.
    fn next_candidate(&mut self, k: u64, why: Why, since_last: f64) {
        loop {
            let Some(i) = policy::choose(&self.cfg.policy, self.mstar, &self.cost, &mut self.rng)
            else {
                // M* empty (only possible with keep_current off and M* exhausted by pruning
                // guards below): keep the current controller.
                self.phase = Phase::Monitoring;
                return;
            };
            let last = self.mstar.count_ones() == 1;
            // since_last is NaN when the sample is missing: no pruning on stale data.
            if self.cfg.algorithm == Algorithm::Two
                && why == Why::DwellExpired
                && !last
                && since_last.is_finite()
            {
                let bound = self.certs[i].prune_bound(self.v_start[i], since_last);
                if self.v[i] > bound {
                    self.push(Event::Pruned {
                        controller: i,
                        v: self.v[i],
                        bound,
                    });
                    self.mstar &= !(1 << i);
                    continue;
                }
            }
            self.activate(k, i, if last { Why::LastCandidate } else { why });
            return;
        }
    }

    fn activate(&mut self, k: u64, i: usize, why: Why) {
        self.active = i;
        self.activated_at = k;
        self.v_start = self.v;
        self.detector.restart(self.v[i]);
        let budget = if why == Why::LastCandidate {
            None
        } else {
            dwell::budget(self.m, self.beta, self.chi, self.s)
        };
        let dwell_ticks = budget.map(|b| {
            let tau = dwell::longest_dwell(b, self.sum, self.certs[i].growth);
            let ticks = (tau / self.dt).floor();
            debug_assert!(
                ticks >= 1.0,
                "construction guarantees a dwell of at least one tick"
            );
            (ticks as u64).max(1)
        });
        let why = if dwell_ticks.is_none() {
            Why::LastCandidate
        } else {
            why
        };
        self.push(Event::Switched {
            to: i,
            why,
            step: self.s,
            dwell_ticks,
        });
        self.phase = match dwell_ticks {
            Some(ticks) => Phase::Dwell { ticks },
            None => Phase::Monitoring,
        };
    }
}

/// Every candidate torque `u_i(x) = -K_i x` of a bank, into a preallocated slice.
#[inline]
pub fn candidate_torques(gains: &[RowVector4<f64>], x: &Vector4<f64>, out: &mut [f64]) {
    for (u, k) in out.iter_mut().zip(gains) {
        *u = -(k * x)[0];
    }
}
