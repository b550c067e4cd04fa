//! The in-process executor: the plant, the supervisor node and the bank node stepped on a
//! simulated clock in one thread, no sleeping, no IPC. The nodes are the ones the processes
//! run (see `supervisor::node`): at tick k the supervisor decides on `x_k` (or the observer's
//! estimate), the bank answers `u_active`, the actuator applies it over `[t_k, t_k+1)`.

use nalgebra::SVector;
use plant_emulator::node::{Actuator, TorqueIn};
use plant_emulator::{Plant, PlantConfig, PlantFile};
use protocol::samples::{FLAG_HELD_TORQUE, FLAG_SAFE_STATE};
use supervisor::node::{BankNode, CommandIn, PrevTorque, SupervisorNode, SupervisorTick};
use supervisor::{Choice, Event, Why, MAX_CONTROLLERS};

use crate::scenario::Scenario;
use record::trajectory::{self, Layout};
use record::{FaultSummary, RecordError, Summary, SwitchRecord};

/// One row of `trajectory.csv` of a plant with `N` states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<const N: usize = 4> {
    pub tick: u64,
    pub time_s: f64,
    pub x: [f64; N],
    /// Active controller, 0-based.
    pub active: usize,
    /// `V_i(x)` of every controller (first `m` entries).
    pub v: [f64; MAX_CONTROLLERS],
    pub threshold: f64,
    pub torque: f64,
}

impl<const N: usize> Row<N> {
    /// The row as the record writes it, with the first `m` values of `V`.
    pub fn record(&self, m: usize) -> trajectory::Row<'_> {
        trajectory::Row {
            time_s: self.time_s,
            x: &self.x,
            active: self.active,
            v: &self.v[..m],
            threshold: self.threshold,
            torque: self.torque,
        }
    }
}

/// The columns of a scenario's `trajectory.csv`: the plant's state names and the bank's
/// controllers.
pub fn trajectory_layout<const N: usize, M: PlantFile<N>>(scenario: &Scenario<N, M>) -> Layout {
    Layout::new(&scenario.plant.state_names(), scenario.bank.len())
}

/// Writes `rows` as `trajectory.csv` at `path`, the ticks the scenario records
/// (`record_every`).
pub fn write_trajectory<const N: usize, M: PlantFile<N>>(
    path: &std::path::Path,
    scenario: &Scenario<N, M>,
    rows: &[Row<N>],
) -> Result<(), RecordError> {
    let m = scenario.bank.len();
    let every = scenario.record_every();
    trajectory::write_all(
        path,
        trajectory_layout(scenario),
        rows.iter()
            .filter(|r| trajectory::keep_row(r.tick, every))
            .map(|r| r.record(m)),
    )
}

/// Everything of one simulated tick: the row, the supervisor node's tick, every candidate
/// and what the actuator applied (what `run.mcap` records).
pub struct SimTick<'a, const N: usize = 4> {
    pub row: Row<N>,
    pub node: &'a SupervisorTick<N>,
    pub candidates: &'a [f64; MAX_CONTROLLERS],
    pub applied: f64,
    /// The controller whose torque arrived (0-based).
    pub controller: Option<usize>,
    pub held: bool,
    pub safe_state: bool,
}

/// Where a simulation's per-tick output goes.
pub trait TrajectorySink<const N: usize = 4> {
    fn row(&mut self, row: &Row<N>);
    /// The whole tick; a sink that needs only the row keeps this default.
    fn tick(&mut self, tick: &SimTick<N>) {
        self.row(&tick.row);
    }
}

/// Records nothing (benchmarks, campaigns).
pub struct Discard;

impl<const N: usize> TrajectorySink<N> for Discard {
    fn row(&mut self, _: &Row<N>) {}
}

impl<const N: usize> TrajectorySink<N> for Vec<Row<N>> {
    fn row(&mut self, row: &Row<N>) {
        self.push(*row);
    }
}

/// The in-process executor: runs `scenario` (optionally with another strategy) through the
/// same nodes the processes run (`supervisor::node`, `plant_emulator::node`) on a simulated
/// clock, and returns its summary.
pub fn run<const N: usize, M: PlantFile<N>>(
    scenario: &Scenario<N, M>,
    choice: Option<Choice>,
    sink: &mut dyn TrajectorySink<N>,
) -> Summary {
    let choice = choice.unwrap_or(scenario.choice);
    let mut nodes =
        Nodes::new(scenario, Some(choice), None).expect("validated when the scenario was loaded");
    let dt = 1.0 / scenario.rate_hz;
    let ticks = scenario.ticks();
    let onset_tick = onset_tick(scenario);
    let mut tracker = Tracker::new(scenario, dt);
    for k in 0..ticks {
        let x = nodes.plant.state();
        let out = nodes.supervisor.step(k, &x, PrevTorque::Commanded);
        for e in &out.events[..out.n_events] {
            tracker.event(k, e);
        }
        let row = Row {
            tick: k,
            time_s: k as f64 * dt,
            x: x.into(),
            active: out.active,
            v: out.v,
            threshold: out.threshold,
            torque: out.torque,
        };
        let command = CommandIn {
            active: out.active as u32,
            x: out.seen,
        };
        tracker.sample(k >= onset_tick, &x, out.active, k);
        let sel = nodes.bank.select(k, &x.into(), Some(command));
        let input = match sel.torque {
            Some(torque) => TorqueIn::Arrived {
                torque,
                active: sel.active as u32,
            },
            None => TorqueIn::Missing,
        };
        let applied = nodes.actuator.apply(k, input);
        let flags = nodes.actuator.flags();
        sink.tick(&SimTick {
            row,
            node: out,
            candidates: &sel.candidates,
            applied: applied.torque,
            controller: sel.torque.map(|_| sel.active),
            held: flags & FLAG_HELD_TORQUE != 0,
            safe_state: flags & FLAG_SAFE_STATE != 0,
        });
        nodes.plant.step(applied.torque, dt);
    }
    tracker.finish(scenario, choice, nodes.supervisor.active(), ticks)
}

/// The nodes of one run, built from a scenario: what both executors drive.
pub struct Nodes<const N: usize = 4, M: PlantFile<N> = PlantConfig> {
    pub plant: Plant<N, M>,
    pub supervisor: SupervisorNode<N, M>,
    pub bank: BankNode<N>,
    pub actuator: Actuator,
}

impl<const N: usize, M: PlantFile<N>> Nodes<N, M> {
    /// `initial` overrides the scenario's initial controller (a re-attached supervisor).
    pub fn new(
        scenario: &Scenario<N, M>,
        choice: Option<Choice>,
        initial: Option<usize>,
    ) -> Result<Nodes<N, M>, String> {
        let strategy = scenario.strategy(choice, initial)?;
        let supervisor = SupervisorNode::new(
            strategy,
            &scenario.bank,
            &scenario.plant,
            scenario.observer.as_ref(),
            scenario.torque_limit(),
        )?;
        let plant = new_plant(scenario)?;
        let initial = initial.unwrap_or(scenario.supervisor.initial);
        let timing = scenario.runtime.timing(scenario.rate_hz, scenario.ticks());
        Ok(Nodes {
            plant,
            supervisor,
            bank: BankNode::new(&scenario.bank, initial, timing.degraded_after),
            // The simulated clock is never late: the safe state cannot latch.
            actuator: Actuator::new(scenario.torque_limit(), u32::MAX),
        })
    }
}

/// The scenario's plant at t = 0: its initial state, fault and disturbance (what the
/// simulator, the plant process, the drive emulator and the shadow replay all step).
pub fn new_plant<const N: usize, M: PlantFile<N>>(
    scenario: &Scenario<N, M>,
) -> Result<Plant<N, M>, String> {
    let disturbance = scenario.plant.disturbance(&scenario.disturbance)?;
    Ok(Plant::new(
        &scenario.plant,
        scenario.x0,
        scenario.fault,
        disturbance,
    ))
}

/// The first tick at or after the fault onset (0 without a fault).
pub fn onset_tick<const N: usize, M: PlantFile<N>>(scenario: &Scenario<N, M>) -> u64 {
    scenario
        .fault
        .map(|f| (f.onset_s * scenario.rate_hz - 1e-9).ceil().max(0.0) as u64)
        .unwrap_or(0)
}

/// Running statistics for the summary, fed tick by tick (the simulator and the supervisor
/// process use the same one, so their summaries agree).
pub struct Tracker<const N: usize = 4> {
    dt: f64,
    band: f64,
    names: Vec<String>,
    detection_tick: Option<u64>,
    detections: u32,
    detection_ticks: Vec<u64>,
    switches: Vec<SwitchRecord>,
    max_abs: [f64; N],
    /// First tick of the current run of samples inside the settle band.
    settled_since: Option<u64>,
    last_switch_tick: u64,
}

impl<const N: usize> Tracker<N> {
    pub fn new<M: PlantFile<N>>(scenario: &Scenario<N, M>, dt: f64) -> Tracker<N> {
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
            detection_ticks: Vec::new(),
            switches: Vec::new(),
            max_abs: [0.0; N],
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
                self.detection_ticks.push(k);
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

    /// Forgets the events seen so far (a writer that saw only some rows), so that the
    /// complete list can be given again with [`event`](Self::event).
    pub fn forget_events(&mut self) {
        self.detection_tick = None;
        self.detections = 0;
        self.detection_ticks.clear();
        self.switches.clear();
        self.last_switch_tick = 0;
    }

    pub fn sample(&mut self, after_onset: bool, x: &SVector<f64, N>, _active: usize, k: u64) {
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

    pub fn finish<M: PlantFile<N>>(
        self,
        scenario: &Scenario<N, M>,
        choice: Choice,
        final_active: usize,
        ticks: u64,
    ) -> Summary {
        let fault = scenario.fault.map(|f| {
            let mut value = serde_json::Map::new();
            for (name, faulty) in scenario.plant.changed_theta(&f.params) {
                value.insert(name.into(), faulty.into());
            }
            FaultSummary {
                mode: f.mode + 1,
                name: scenario.plant.mode_name(f.mode).to_string(),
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
            detection_ticks: self.detection_ticks,
            switches: self.switches,
            final_controller: self.names[final_active].clone(),
            final_controller_matches_fault: final_active == expected,
            max_abs_state: self.max_abs.to_vec(),
            settle_time_s: self.settled_since.map(|k| k as f64 * self.dt),
            rows_dropped: 0,
        }
    }
}
