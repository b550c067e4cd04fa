//! The deterministic simulation: plant, bank and supervisor stepped on a simulated clock in
//! one thread, no sleeping. The same tick contract as the real-time runtime: at tick k the
//! plant's sample `x_k` goes to the bank (every candidate torque) and the supervisor, whose
//! decision selects the torque applied over `[t_k, t_k+1)`.

use nalgebra::{RowVector4, Vector4};
use plant_emulator::{Disturbance, Plant};
use supervisor::observer::{eps_from, threshold_margin, Observer, SensorNoise};
use supervisor::{Bank, Choice, Event, Strategy, Supervisor, Why, MAX_CONTROLLERS};

use crate::scenario::Scenario;
use crate::summary::{FaultSummary, Summary, SwitchRecord};

/// One row of `trajectory.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub tick: u64,
    pub time_s: f64,
    pub x: [f64; 4],
    /// Active controller, 0-based.
    pub active: usize,
    /// `V_i(x)` of every controller (first `m` entries).
    pub v: [f64; MAX_CONTROLLERS],
    pub threshold: f64,
    pub torque: f64,
}

/// Where a simulation's per-tick output goes.
pub trait Recorder {
    fn row(&mut self, row: &Row);
}

/// Records nothing (benchmarks, campaigns).
pub struct Discard;

impl Recorder for Discard {
    fn row(&mut self, _: &Row) {}
}

impl Recorder for Vec<Row> {
    fn row(&mut self, row: &Row) {
        self.push(*row);
    }
}

/// Runs `scenario` (optionally with another strategy) and returns its summary.
pub fn run(scenario: &Scenario, choice: Option<Choice>, recorder: &mut dyn Recorder) -> Summary {
    let choice = choice.unwrap_or(scenario.choice);
    let bank = &scenario.bank;
    let m = bank.len();
    let mut sup = scenario
        .strategy(Some(choice), None)
        .expect("validated when the scenario was loaded");
    let disturbance = Disturbance::new(&scenario.disturbance, &scenario.plant.nominal);
    let mut plant = Plant::new(&scenario.plant, scenario.x0, scenario.fault, disturbance);
    let gains: Vec<RowVector4<f64>> = bank.controllers.iter().map(|c| c.gain).collect();
    let dt = sup.dt();
    let ticks = scenario.ticks();
    let onset_tick = onset_tick(scenario);

    let mut candidates = [0.0; MAX_CONTROLLERS];
    let mut tracker = Tracker::new(scenario, dt);
    let mut estimator = scenario
        .observer
        .as_ref()
        .map(|o| Estimator::new(o, scenario));
    let mut u_prev = 0.0;
    let torque_limit = scenario.runtime.drive.torque_limit.unwrap_or(f64::INFINITY);
    for k in 0..ticks {
        let x = plant.state();
        // What the controller side sees: the state, or an observer's estimate (section 3.4).
        let seen = match estimator.as_mut() {
            None => x,
            Some(est) => {
                let t = k as f64 * dt;
                let xh = est.update(&x, u_prev, t);
                if let Strategy::Switching(s) = &mut sup {
                    est.rebase_when_converged(s, bank, t);
                    s.set_margin(est.margin(s, bank, t));
                }
                xh
            }
        };
        supervisor::algorithm::candidate_torques(&gains, &seen, &mut candidates[..m]);
        let decision = sup.tick(&seen, &candidates[..m]);
        let active = decision.active;
        let switched = decision
            .events
            .iter()
            .any(|e| matches!(e, Event::Switched { .. }));
        for e in decision.events {
            tracker.event(k, e);
        }
        if let (Some(est), true) = (estimator.as_mut(), switched || k == 0) {
            est.activated(active, bank, &seen, k as f64 * dt);
        }
        let torque = candidates[active];
        let mut v = [0.0; MAX_CONTROLLERS];
        v[..m].copy_from_slice(sup.lyapunov_values());
        let row = Row {
            tick: k,
            time_s: k as f64 * dt,
            x: x.into(),
            active,
            v,
            threshold: sup.threshold(),
            torque,
        };
        tracker.sample(k >= onset_tick, &x, active, k);
        recorder.row(&row);
        // The actuator limit of the plant side (`[runtime.drive] torque_limit`), as the
        // plant process applies it: the row keeps the commanded torque.
        let applied = torque.clamp(-torque_limit, torque_limit);
        plant.step(applied, dt);
        u_prev = applied;
    }
    tracker.finish(scenario, choice, sup.active(), ticks)
}

/// Section 3.4 in the simulator: measured components with seeded noise, an observer, and the
/// eps margin of the detection threshold.
struct Estimator {
    observer: Observer,
    noise: SensorNoise,
    measured: [bool; 4],
    /// `c_H` of every controller (precomputed).
    c_h: [f64; MAX_CONTROLLERS],
    /// eps at the active controller's activation (or the detector's last rebase).
    eps_ref: f64,
    /// The detector's reference was moved to the end of the observer's transient.
    rebased: bool,
    first: bool,
}

impl Estimator {
    fn new(o: &crate::scenario::ObserverSpec, sc: &Scenario) -> Estimator {
        let observer = Observer::new(&sc.plant, o.measured, o.design)
            .expect("validated when the scenario was loaded");
        let mut c_h = [0.0; MAX_CONTROLLERS];
        for (c, ctrl) in c_h.iter_mut().zip(&sc.bank.controllers) {
            *c = observer.h_gain(&ctrl.h);
        }
        Estimator {
            observer,
            noise: SensorNoise::new(o.noise, o.seed),
            measured: o.measured,
            c_h,
            eps_ref: 0.0,
            rebased: false,
            first: true,
        }
    }

    fn update(&mut self, x: &Vector4<f64>, u_prev: f64, _t: f64) -> Vector4<f64> {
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
            self.observer.set_initial(Vector4::from(y));
        }
        let dt = self.observer.dt();
        self.observer.update(&y, u_prev, dt)
    }

    /// Once the observer's certified error is within twice its asymptote, restart law (6)'s
    /// reference there: the margin from the activation instant (the transient's huge eps)
    /// would otherwise blind the detector for seconds.
    fn rebase_when_converged(&mut self, sup: &mut Supervisor, bank: &Bank, t: f64) {
        if self.rebased || self.observer.x_norm_bound(t) > 2.0 * self.observer.x_norm_bound(1e6) {
            return;
        }
        if sup.rebase_detector() {
            self.rebased = true;
            let xh = self.observer.estimate();
            self.eps_ref = self.eps(sup.active(), bank, &xh, t);
        }
    }

    fn eps(&self, i: usize, bank: &Bank, xh: &Vector4<f64>, t: f64) -> f64 {
        let v_hat = bank.controllers[i].lyapunov(xh);
        eps_from(self.c_h[i], self.observer.x_norm_bound(t), v_hat)
    }

    /// eps(t) + e^{-l tau} eps(t_ik) for the active controller, before the tick's decision.
    fn margin(&self, sup: &Supervisor, bank: &Bank, t: f64) -> f64 {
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

    fn activated(&mut self, i: usize, bank: &Bank, xh: &Vector4<f64>, t: f64) {
        self.eps_ref = self.eps(i, bank, xh, t);
    }
}

/// The first tick at or after the fault onset (0 without a fault).
pub fn onset_tick(scenario: &Scenario) -> u64 {
    scenario
        .fault
        .map(|f| (f.onset_s * scenario.rate_hz - 1e-9).ceil().max(0.0) as u64)
        .unwrap_or(0)
}

/// Running statistics for the summary, fed tick by tick (the simulator and the supervisor
/// process use the same one, so their summaries agree).
pub struct Tracker {
    dt: f64,
    band: f64,
    names: Vec<String>,
    detection_tick: Option<u64>,
    detections: u32,
    switches: Vec<SwitchRecord>,
    max_abs: [f64; 4],
    /// First tick of the current run of samples inside the settle band.
    settled_since: Option<u64>,
    last_switch_tick: u64,
}

impl Tracker {
    pub fn new(scenario: &Scenario, dt: f64) -> Tracker {
        Tracker {
            dt,
            band: scenario.settle_band,
            names: scenario
                .bank
                .controllers
                .iter()
                .map(|c| c.name.clone())
                .collect(),
            detection_tick: None,
            detections: 0,
            switches: Vec::new(),
            max_abs: [0.0; 4],
            settled_since: None,
            last_switch_tick: 0,
        }
    }

    pub fn event(&mut self, k: u64, e: &Event) {
        let t = k as f64 * self.dt;
        let record = |controller: usize, why: Why, dwell: Option<u64>| SwitchRecord {
            time_s: t,
            tick: k,
            controller: self.names[controller].clone(),
            dwell_s: dwell.map(|n| n as f64 * self.dt),
            dwell_ticks: dwell,
            why: why.as_str().to_string(),
        };
        match *e {
            Event::Detected { .. } => {
                self.detections += 1;
                self.detection_tick.get_or_insert(k);
            }
            Event::Switched {
                to,
                why,
                dwell_ticks,
                ..
            } => {
                self.switches.push(record(to, why, dwell_ticks));
                self.last_switch_tick = k;
            }
            Event::Pruned { controller, .. } => {
                self.switches.push(record(controller, Why::Pruned, None))
            }
            Event::Accepted {
                controller,
                held_ticks,
                ..
            } => self
                .switches
                .push(record(controller, Why::Accepted, Some(held_ticks))),
            Event::Rejected { .. } | Event::Premise { .. } | Event::Exhausted { .. } => {}
        }
    }

    pub fn sample(&mut self, after_onset: bool, x: &Vector4<f64>, _active: usize, k: u64) {
        if after_onset {
            for (m, v) in self.max_abs.iter_mut().zip(x.iter()) {
                *m = m.max(v.abs());
            }
        }
        if x.amax() <= self.band {
            self.settled_since.get_or_insert(k);
        } else {
            self.settled_since = None;
        }
    }

    pub fn finish(
        self,
        scenario: &Scenario,
        choice: Choice,
        final_active: usize,
        ticks: u64,
    ) -> Summary {
        let fault = scenario.fault.map(|f| {
            let mode = &scenario.plant.modes[f.mode];
            let n = &scenario.plant.nominal;
            let mut value = serde_json::Map::new();
            for (name, faulty, nominal) in [
                ("b", f.params.b, n.b),
                ("k", f.params.k, n.k),
                ("c", f.params.c, n.c),
            ] {
                if faulty != nominal {
                    value.insert(name.into(), faulty.into());
                }
            }
            FaultSummary {
                mode: f.mode + 1,
                name: mode.name.clone(),
                value,
                onset_s: f.onset_s,
            }
        });
        let expected = scenario
            .fault
            .map(|f| f.mode)
            .unwrap_or(scenario.bank.healthy);
        Summary {
            scenario: scenario.name.clone(),
            algorithm: choice.algorithm(),
            strategy: choice.as_str().to_string(),
            policy: scenario.policy_name.clone(),
            detector_reference: scenario.reference_name.clone(),
            rate_hz: scenario.rate_hz,
            duration_s: ticks as f64 * self.dt,
            ticks,
            fault,
            detection_time_s: self.detection_tick.map(|k| k as f64 * self.dt),
            detections: self.detections,
            switches: self.switches,
            final_controller: self.names[final_active].clone(),
            final_controller_matches_fault: final_active == expected,
            max_abs_state: self.max_abs,
            settle_time_s: self.settled_since.map(|k| k as f64 * self.dt),
        }
    }
}
