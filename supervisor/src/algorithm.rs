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
//!
//! # Fault episodes (departure from the paper's restart, marked)
//! The paper's Algorithms stop at the first candidate that passes its acceptance test. On a
//! real plant an accepted candidate can be caught again by (6) later (an end-of-dwell test is
//! not an isolation). Rebuilding M* as "all but the current" at each new detection would bring
//! sigma(t_f) back and restart the sum of (14): the switches would be unbounded and beta would
//! no longer bound the delay. Here a *fault episode* runs from a detection until a candidate
//! holds:
//! * it remembers sigma(t_f) and every candidate rejected, pruned, or accepted and then caught
//!   again by (6); a detection inside the episode continues over the untried candidates with
//!   s and `S_{s-1}` of (14) continuing (the caught candidate's dwell counts with the gain
//!   budgeted for it: after its acceptance (6) kept V under `phi1(V(t_s), .) + gamma`, a gain
//!   of at most 1 up to gamma). So no candidate is tried twice and at most M - 1 candidates
//!   (M with `keep_current`) are applied per episode, as Theorem 1 assumes;
//! * when no candidate is left ([`Event::Exhausted`]), the candidate of smallest `J_i` (the
//!   cheapest control cost, Remark 4; sigma(t_f) excluded unless `keep_current` made it a
//!   candidate) is held with no dwell limit. This is one switch outside the search (the
//!   search itself made at most M - 1). Alarms of (6) while it is held neither switch nor
//!   repeat the report; they restart the quiet time;
//! * the episode closes, and a later detection opens a new one, once the held candidate passed
//!   its acceptance test (the last candidate and the exhausted fallback have none: their test
//!   is the quiet time itself) and then `quiet_s` of no alarm.
//!
//! # Regional certificates with a monitored premise (departure, marked)
//! With a bank whose certificates hold on `|theta_l| <= theta_max` ([`Premise`]), the
//! supervisor checks the premise on every sample. Leaving the region is an event
//! ([`Event::Premise`]) and from that sample on the global certificates of the same `V_i` are
//! in force: law (6) restarts its reference there, and a running dwell continues with the
//! remaining budget of (14) under the global growth rate, its acceptance and pruning bounds
//! chained (the regional bound at the exit instant is the global bound's start value). Back
//! inside the region while monitoring, the regional certificates return with a fresh reference.

use nalgebra::{RowSVector, SMatrix, SVector};

use crate::bank::{Bank, Premise, MAX_CONTROLLERS};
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
    /// Section 3.4: under possible false alarms, keep the current controller in M*. M* then
    /// starts with all M controllers and beta must satisfy Theorem 1 for M candidates
    /// ([`dwell::check_parameters_for`]).
    pub keep_current: bool,
    /// beta of Theorem 1 for this run; `None`: the bank's.
    pub beta: Option<f64>,
    /// Quiet time (s): an episode closes after its held candidate passed its acceptance test
    /// and then this long without an alarm of (6).
    pub quiet_s: f64,
}

impl SupervisorConfig {
    /// The default quiet time (s).
    pub const DEFAULT_QUIET_S: f64 = 2.0;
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
    /// Every candidate of the episode was tried: the one of smallest J is held.
    Exhausted,
}

impl Why {
    pub fn as_str(self) -> &'static str {
        match self {
            Why::Detected => "detected",
            Why::DwellExpired => "dwell-expired",
            Why::Pruned => "pruned",
            Why::Accepted => "accepted",
            Why::LastCandidate => "last-candidate",
            Why::Exhausted => "exhausted",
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
    /// The premise of the regional certificates changed on this sample: `inside = false`, the
    /// sample left `|theta_l| <= limit` and the global certificates are in force; `inside =
    /// true`, the regional ones again.
    Premise {
        inside: bool,
        theta_l: f64,
        limit: f64,
    },
    /// The episode ran out of candidates (all tried since `sigma_f`); `held` (smallest J) is
    /// held with no dwell limit until the episode closes.
    Exhausted {
        sigma_f: usize,
        held: usize,
        cost: f64,
    },
}

/// Most events one tick can produce: a premise change, a detection, a rejection, up to M - 2
/// prunings, a switch, and an exhaustion with its switch.
pub const MAX_EVENTS: usize = MAX_CONTROLLERS + 5;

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
    BadQuiet(f64),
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
            SupervisorError::BadQuiet(q) => write!(f, "quiet time must be >= 0 s and finite, got {q}"),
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

/// The memory of a fault episode (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Episode {
    /// sigma(t_f): the controller active at the episode's first detection.
    sigma_f: usize,
    /// Candidates rejected, pruned, or accepted and caught again (and sigma_f unless kept).
    tried: u32,
    /// |M*| at the start of the search: M - 1, or M with `keep_current`.
    candidates: usize,
    /// Candidates applied in this episode (the exhausted fallback not counted).
    applied: usize,
    /// The search ran out of candidates; the fallback is held.
    exhausted: bool,
    /// From this tick on the quiet time runs (set by an acceptance, the last candidate's or the
    /// fallback's activation; reset by an alarm).
    quiet_from: Option<u64>,
    /// ln of the gain budgeted for the accepted candidate's dwell (it counts when it fails).
    accepted_log_gain: f64,
}

/// The supervisor state machine.
#[derive(Debug, Clone)]
pub struct Supervisor<const N: usize = 4> {
    cfg: SupervisorConfig,
    m: usize,
    dt: f64,
    beta: f64,
    chi: f64,
    h: [SMatrix<f64, N, N>; MAX_CONTROLLERS],
    /// Regional certificates (valid on the premise), or the only ones without a premise.
    certs: [Certificate; MAX_CONTROLLERS],
    /// Global certificates of the same V_i.
    certs_global: [Certificate; MAX_CONTROLLERS],
    premise: Option<Premise>,
    /// The regional certificates are in force (always true without a premise).
    regional: bool,
    quiet_ticks: u64,
    /// Ticks seen so far; the current sample is tick `tick - 1` after `step`.
    tick: u64,
    active: usize,
    phase: Phase,
    detector: Detector,
    /// `V_i(x_k)` at the current tick.
    v: [f64; MAX_CONTROLLERS],
    /// Start values of the acceptance test (index `active`) and of (16) (the others) for the
    /// current certificate segment: `V_i(x(t_s))` at the activation, or the regional bound at
    /// the premise exit (chained bounds).
    v_start: [f64; MAX_CONTROLLERS],
    cost: [f64; MAX_CONTROLLERS],
    /// Extra margin on the thresholds of (6) and of the acceptance test (section 3.4).
    margin: f64,
    /// The candidate set M* as a bit mask.
    mstar: u32,
    /// s: candidates tried (rejected, or accepted and failed) in this episode.
    s: usize,
    /// `S_{s-1}` of (14) realized on the tick grid.
    sum: f64,
    activated_at: u64,
    /// Tick at which the current certificate segment of the dwell began.
    segment_start: u64,
    /// ln of the growth gain of the earlier segments of the current dwell.
    dwell_log_gain: f64,
    /// The budget `B_s / (1 + S_{s-1})` of the current dwell (ln), for a re-plan mid-dwell.
    dwell_log_budget: f64,
    episode: Option<Episode>,
    /// The random policy's stream (`policy::generator`): untouched by the other policies.
    rng: rand_xoshiro::Xoshiro256PlusPlus,
    events: [Event; MAX_EVENTS],
    n_events: usize,
}

impl<const N: usize> Supervisor<N> {
    /// Builds the supervisor for `bank`; fails when beta is not admissible for the search
    /// (Theorem 1, with the size of M*) or a dwell cannot be realized at `cfg.rate_hz`.
    pub fn new(bank: &Bank<N>, cfg: SupervisorConfig) -> Result<Supervisor<N>, SupervisorError> {
        let m = bank.len();
        let beta = cfg.beta.unwrap_or(bank.beta);
        let candidates = if cfg.keep_current { m } else { m - 1 };
        dwell::check_parameters_for(m, candidates, beta, bank.chi)
            .map_err(SupervisorError::Parameters)?;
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
        if !(cfg.quiet_s >= 0.0 && cfg.quiet_s.is_finite()) {
            return Err(SupervisorError::BadQuiet(cfg.quiet_s));
        }
        let dt = 1.0 / cfg.rate_hz;
        // The fastest growth rate of either certificate set bounds the shortest dwell.
        let (fastest, max_growth) = bank
            .controllers
            .iter()
            .enumerate()
            .map(|(i, c)| (i, c.certificate.growth.max(c.global.certificate.growth)))
            .fold(
                (0, f64::NEG_INFINITY),
                |acc, (i, g)| if g > acc.1 { (i, g) } else { acc },
            );
        if let Some((tau, step)) = dwell::shortest_dwell_for(candidates, beta, bank.chi, max_growth)
        {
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
        let mut h = [SMatrix::<f64, N, N>::zeros(); MAX_CONTROLLERS];
        let zero = Certificate {
            decay: 1.0,
            growth: 1.0,
            prune: 1.0,
            gamma: 0.0,
            gamma_growth: 0.0,
            gamma_prune: 0.0,
        };
        let mut certs = [zero; MAX_CONTROLLERS];
        let mut certs_global = [zero; MAX_CONTROLLERS];
        for (i, c) in bank.controllers.iter().enumerate() {
            h[i] = c.h;
            certs[i] = c.certificate;
            certs_global[i] = c.global.certificate;
        }
        let rng = policy::generator(&cfg.policy);
        Ok(Supervisor {
            cfg,
            m,
            dt,
            beta,
            chi: bank.chi,
            h,
            certs,
            certs_global,
            premise: bank.premise,
            regional: true,
            quiet_ticks: (cfg.quiet_s / dt).ceil() as u64,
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
            segment_start: 0,
            dwell_log_gain: 0.0,
            dwell_log_budget: 0.0,
            episode: None,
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

    /// beta in force (the configuration's override or the bank's).
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// Whether the regional certificates are in force (their premise held on the samples).
    pub fn regional(&self) -> bool {
        self.regional
    }

    /// Whether a fault episode is open.
    pub fn in_episode(&self) -> bool {
        self.episode.is_some()
    }

    /// The open episode: (sigma(t_f), the tried candidates as a bit mask, candidates applied).
    pub fn episode(&self) -> Option<(usize, u32, usize)> {
        self.episode.map(|e| (e.sigma_f, e.tried, e.applied))
    }

    /// The certificate of controller `i` in force at the last tick.
    pub fn certificate(&self, i: usize) -> &Certificate {
        if self.regional {
            &self.certs[i]
        } else {
            &self.certs_global[i]
        }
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
    /// The premise of the regional certificates is checked on `x_k`'s theta_l.
    ///
    /// The cost `J_i(t_k)` used by the policies covers the samples before this one (see
    /// [`Supervisor::add_cost_sample`]), so a decision at `t_k` needs only `x_k`.
    pub fn step(&mut self, x: &SVector<f64, N>) -> Decision<'_> {
        let mut v = [0.0; MAX_CONTROLLERS];
        for (vi, h) in v.iter_mut().zip(&self.h).take(self.m) {
            *vi = x.dot(&(h * x));
        }
        // The premise's state (theta_l for the flexible joint); without a premise nothing
        // is checked.
        let theta_l = self.premise.map_or(0.0, |p: Premise| x[p.state_index]);
        self.step_inner(&v[..self.m], Some(theta_l));
        self.decision()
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
    pub fn tick(&mut self, x: &SVector<f64, N>, candidates: &[f64]) -> Decision<'_> {
        self.step(x);
        self.add_cost_sample(x.norm_squared(), candidates);
        self.decision()
    }

    /// [`Supervisor::tick`] from precomputed `V_i(x_k)` and `|x_k|^2` (the premise is not
    /// re-checked: no theta_l).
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
                let bound = self.accept_bound(k);
                self.push(Event::Rejected {
                    controller: sigma,
                    v: f64::NAN,
                    bound,
                });
                self.fail_candidate(sigma, self.dwell_gain_log(k));
                self.next_candidate(k, Why::DwellExpired, f64::NAN);
            }
        }
        self.decision()
    }

    /// One tick from precomputed `V_i(x_k)`: the core of [`Supervisor::step`], public so the
    /// algorithms can be driven by scripted V sequences (the premise keeps its last state).
    pub fn step_values(&mut self, values: &[f64]) -> Decision<'_> {
        self.step_inner(values, None);
        self.decision()
    }

    /// [`Supervisor::step_values`] with the sample's theta_l for the premise check.
    pub fn step_values_at(&mut self, values: &[f64], theta_l: f64) -> Decision<'_> {
        self.step_inner(values, Some(theta_l));
        self.decision()
    }

    fn step_inner(&mut self, values: &[f64], theta_l: Option<f64>) {
        debug_assert_eq!(values.len(), self.m);
        let k = self.tick;
        self.tick += 1;
        self.n_events = 0;
        self.v[..self.m].copy_from_slice(&values[..self.m]);
        if k == 0 {
            self.v_start = self.v;
            self.activated_at = 0;
            self.segment_start = 0;
            if let (Some(p), Some(th)) = (self.premise, theta_l) {
                if !p.holds(th) {
                    self.regional = false;
                    self.push(Event::Premise {
                        inside: false,
                        theta_l: th,
                        limit: p.limit(),
                    });
                }
            }
            self.detector.restart(self.v[self.active]);
            return;
        }
        if self.premise_changed(k, theta_l) {
            // The reference of (6) restarted on this sample: nothing to judge yet.
            if let Phase::Dwell { ticks } = self.phase {
                if k - self.activated_at >= ticks {
                    self.end_of_dwell(k);
                }
            }
            return;
        }
        let cert = *self.certificate(self.active);
        let alarm = self
            .detector
            .check_with_margin(self.v[self.active], &cert, self.margin);
        match self.phase {
            Phase::Monitoring => {
                if let Some(a) = alarm {
                    if self.episode.is_some_and(|e| e.exhausted) {
                        // The defined outcome holds: no switch, no new report; the quiet
                        // time restarts with a fresh reference.
                        self.detector.restart(self.v[self.active]);
                        if let Some(e) = self.episode.as_mut() {
                            e.quiet_from = Some(k);
                        }
                    } else {
                        self.push(Event::Detected {
                            controller: self.active,
                            v: a.v,
                            threshold: a.threshold,
                        });
                        self.on_alarm(k);
                    }
                } else {
                    self.maybe_close_episode(k);
                }
            }
            Phase::Dwell { ticks } => {
                if k - self.activated_at >= ticks {
                    self.end_of_dwell(k);
                }
            }
        }
    }

    /// Checks the premise on this sample; on a change, switches the certificate set. Returns
    /// whether the detector's reference restarted.
    fn premise_changed(&mut self, k: u64, theta_l: Option<f64>) -> bool {
        let (Some(p), Some(th)) = (self.premise, theta_l) else {
            return false;
        };
        let inside = p.holds(th);
        if self.regional && !inside {
            self.push(Event::Premise {
                inside: false,
                theta_l: th,
                limit: p.limit(),
            });
            if let Phase::Dwell { .. } = self.phase {
                // Chain the bounds: the regional bounds at this instant start the global ones.
                let sigma = self.active;
                let t1 = (k - self.segment_start) as f64 * self.dt;
                for i in 0..self.m {
                    self.v_start[i] = if i == sigma {
                        self.certs[i].matched_bound(self.v_start[i], t1)
                    } else {
                        self.certs[i].prune_bound(self.v_start[i], t1)
                    };
                }
                self.dwell_log_gain += self.certs[sigma].growth * t1;
                self.segment_start = k;
                self.regional = false;
                // Re-plan the rest of the dwell under the global growth rate.
                let rest =
                    (self.dwell_log_budget - self.dwell_log_gain) / self.certs_global[sigma].growth;
                let rest_ticks = (rest / self.dt).floor().max(0.0) as u64;
                self.phase = Phase::Dwell {
                    ticks: (k - self.activated_at) + rest_ticks,
                };
            } else {
                self.regional = false;
            }
            self.detector.restart(self.v[self.active]);
            return true;
        }
        if !self.regional && inside && self.phase == Phase::Monitoring {
            self.regional = true;
            self.push(Event::Premise {
                inside: true,
                theta_l: th,
                limit: p.limit(),
            });
            self.detector.restart(self.v[self.active]);
            return true;
        }
        false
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

    /// Law (6) fired while monitoring: open an episode, or continue the open one over the
    /// candidates not yet tried.
    fn on_alarm(&mut self, k: u64) {
        match self.episode {
            None => {
                let sigma_f = self.active;
                let tried = if self.cfg.keep_current {
                    0
                } else {
                    1 << sigma_f
                };
                let candidates = (self.all() & !tried).count_ones() as usize;
                self.episode = Some(Episode {
                    sigma_f,
                    tried,
                    candidates,
                    applied: 0,
                    exhausted: false,
                    quiet_from: None,
                    accepted_log_gain: 0.0,
                });
                self.mstar = self.all() & !tried;
                self.s = 0;
                self.sum = 0.0;
                self.next_candidate(k, Why::Detected, 0.0);
            }
            Some(ep) => {
                // The held candidate (accepted, or the last one) failed after all.
                let sigma = self.active;
                self.fail_candidate(sigma, ep.accepted_log_gain);
                self.next_candidate(k, Why::Detected, 0.0);
            }
        }
    }

    /// Marks `sigma` tried and advances (14) with the gain `e^{log_gain}` of its dwell.
    fn fail_candidate(&mut self, sigma: usize, log_gain: f64) {
        self.mstar &= !(1 << sigma);
        if let Some(e) = self.episode.as_mut() {
            e.tried |= 1 << sigma;
            e.quiet_from = None;
        }
        // S_s = g_s (1 + S_{s-1}) with the realized gain of the dwell just ended.
        self.sum = log_gain.exp() * (1.0 + self.sum);
        self.s += 1;
    }

    /// The episode closes after the quiet time with no alarm.
    fn maybe_close_episode(&mut self, k: u64) {
        if let Some(ep) = self.episode {
            if let Some(q) = ep.quiet_from {
                if k - q >= self.quiet_ticks {
                    self.episode = None;
                    self.mstar = 0;
                }
            }
        }
    }

    /// ln of the growth gain of the current dwell up to tick `k` (all its segments).
    fn dwell_gain_log(&self, k: u64) -> f64 {
        let t = (k - self.segment_start) as f64 * self.dt;
        self.dwell_log_gain + self.certificate(self.active).growth * t
    }

    /// Right side of the acceptance test at tick `k`: `phi1(V(t_s), t - t_s) + gamma`, over the
    /// current certificate segment.
    fn accept_bound(&self, k: u64) -> f64 {
        let t = (k - self.segment_start) as f64 * self.dt;
        self.certificate(self.active)
            .matched_bound(self.v_start[self.active], t)
            + self.margin
    }

    /// Step 2 of Algorithms 1 and 2: acceptance test at `t_{1+s}`.
    fn end_of_dwell(&mut self, k: u64) {
        let sigma = self.active;
        let bound = self.accept_bound(k);
        let v = self.v[sigma];
        let held_ticks = k - self.activated_at;
        let log_gain = self.dwell_gain_log(k);
        if v <= bound {
            self.push(Event::Accepted {
                controller: sigma,
                v,
                bound,
                held_ticks,
            });
            self.phase = Phase::Monitoring;
            if let Some(e) = self.episode.as_mut() {
                e.quiet_from = Some(k);
                e.accepted_log_gain = log_gain;
            }
            return;
        }
        self.push(Event::Rejected {
            controller: sigma,
            v,
            bound,
        });
        self.fail_candidate(sigma, log_gain);
        let since = (k - self.segment_start) as f64 * self.dt;
        self.next_candidate(k, Why::DwellExpired, since);
    }

    /// Step 3: choose i* by the policy (13)/(15); Algorithm 2 prunes by (16) first.
    fn next_candidate(&mut self, k: u64, why: Why, since_last: f64) {
        loop {
            let Some(i) = policy::choose(&self.cfg.policy, self.mstar, &self.cost, &mut self.rng)
            else {
                self.exhaust(k);
                return;
            };
            let last = self.mstar.count_ones() == 1;
            // since_last is NaN when the sample is missing: no pruning on stale data.
            if self.cfg.algorithm == Algorithm::Two
                && why == Why::DwellExpired
                && !last
                && since_last.is_finite()
            {
                let bound = self.certificate(i).prune_bound(self.v_start[i], since_last);
                if self.v[i] > bound {
                    self.push(Event::Pruned {
                        controller: i,
                        v: self.v[i],
                        bound,
                    });
                    self.mstar &= !(1 << i);
                    if let Some(e) = self.episode.as_mut() {
                        e.tried |= 1 << i;
                    }
                    continue;
                }
            }
            self.activate(k, i, if last { Why::LastCandidate } else { why });
            return;
        }
    }

    /// No candidate left in the episode: hold the one of smallest J (the defined outcome),
    /// sigma(t_f) excluded unless it was itself a candidate (`keep_current`).
    fn exhaust(&mut self, k: u64) {
        let sigma_f = self.episode.map_or(self.active, |e| e.sigma_f);
        let excluded = if self.cfg.keep_current {
            usize::MAX
        } else {
            sigma_f
        };
        let mut held = usize::MAX;
        for i in (0..self.m).filter(|i| *i != excluded) {
            if held == usize::MAX || self.cost[i] < self.cost[held] {
                held = i;
            }
        }
        self.push(Event::Exhausted {
            sigma_f,
            held,
            cost: self.cost[held],
        });
        if let Some(e) = self.episode.as_mut() {
            e.exhausted = true;
            e.quiet_from = Some(k);
        }
        self.phase = Phase::Monitoring;
        if held != self.active {
            self.push(Event::Switched {
                to: held,
                why: Why::Exhausted,
                step: self.s,
                dwell_ticks: None,
            });
        }
        self.active = held;
        self.activated_at = k;
        self.segment_start = k;
        self.v_start = self.v;
        self.detector.restart(self.v[held]);
    }

    fn activate(&mut self, k: u64, i: usize, why: Why) {
        self.active = i;
        self.activated_at = k;
        self.segment_start = k;
        self.dwell_log_gain = 0.0;
        self.v_start = self.v;
        self.detector.restart(self.v[i]);
        let candidates = self.episode.map_or(self.m - 1, |e| e.candidates);
        let budget = if why == Why::LastCandidate {
            None
        } else {
            dwell::budget_for(candidates, self.beta, self.chi, self.s)
        };
        let growth = self.certificate(i).growth;
        let dwell_ticks = budget.map(|b| {
            self.dwell_log_budget = (b / (1.0 + self.sum)).ln();
            let tau = dwell::longest_dwell(b, self.sum, growth);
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
        if let Some(e) = self.episode.as_mut() {
            e.applied += 1;
            // The last candidate has no acceptance test: its quiet time starts now.
            e.quiet_from = dwell_ticks.is_none().then_some(k);
        }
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
pub fn candidate_torques<const N: usize>(
    gains: &[RowSVector<f64, N>],
    x: &SVector<f64, N>,
    out: &mut [f64],
) {
    for (u, k) in out.iter_mut().zip(gains) {
        *u = -(k * x)[0];
    }
}
