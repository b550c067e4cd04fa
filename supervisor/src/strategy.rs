//! The supervision strategy, selectable wherever Algorithms 1 and 2 run (the simulator and the
//! supervisor process): the paper's switching supervisor, or the "standard FI" baseline that
//! keeps the nominal controller until a bank of isolation estimators isolates the fault
//! (`isolation`). Both take one sample per tick and return a [`Decision`]; both allocate
//! nothing per tick.

use nalgebra::SVector;
use plant_emulator::{PlantConfig, PlantModel};

use crate::algorithm::{Algorithm, Decision, Supervisor, SupervisorConfig};
use crate::bank::Bank;
use crate::isolation::{IsolationConfig, IsolationSupervisor};

/// Which strategy, as a scenario or a command line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    Algorithm1,
    Algorithm2,
    StandardFi,
}

impl Choice {
    pub const ALL: [Choice; 3] = [Choice::Algorithm1, Choice::Algorithm2, Choice::StandardFi];

    pub fn as_str(self) -> &'static str {
        match self {
            Choice::Algorithm1 => "algorithm-1",
            Choice::Algorithm2 => "algorithm-2",
            Choice::StandardFi => "standard-fi",
        }
    }

    /// The paper's algorithm number, `None` for the baseline.
    pub fn algorithm(self) -> Option<u8> {
        match self {
            Choice::Algorithm1 => Some(1),
            Choice::Algorithm2 => Some(2),
            Choice::StandardFi => None,
        }
    }

    /// A label for figures and tables.
    pub fn label(self) -> &'static str {
        match self {
            Choice::Algorithm1 => "Algorithm 1",
            Choice::Algorithm2 => "Algorithm 2",
            Choice::StandardFi => "standard FI",
        }
    }
}

impl std::str::FromStr for Choice {
    type Err = String;
    fn from_str(s: &str) -> Result<Choice, String> {
        match s {
            "1" | "algorithm-1" => Ok(Choice::Algorithm1),
            "2" | "algorithm-2" => Ok(Choice::Algorithm2),
            "fi" | "standard-fi" => Ok(Choice::StandardFi),
            other => Err(format!("unknown strategy `{other}`; expected 1, 2 or fi (algorithm-1, algorithm-2, standard-fi)")),
        }
    }
}

/// A running strategy.
#[derive(Debug, Clone)]
pub enum Strategy<const N: usize = 4, M: PlantModel<N> = PlantConfig> {
    Switching(Box<Supervisor<N>>),
    Isolation(Box<IsolationSupervisor<N, M>>),
}

impl<const N: usize, M: PlantModel<N>> Strategy<N, M> {
    /// Builds `choice`; `cfg` carries the rate, the initial controller and the policy (the
    /// algorithm field is overridden by `choice`), `isolation` the baseline's bounds.
    pub fn new(
        choice: Choice,
        plant: &M,
        bank: &Bank<N>,
        cfg: SupervisorConfig,
        isolation: &IsolationConfig,
    ) -> Result<Strategy<N, M>, String> {
        match choice {
            Choice::Algorithm1 | Choice::Algorithm2 => {
                let algorithm = if choice == Choice::Algorithm1 {
                    Algorithm::One
                } else {
                    Algorithm::Two
                };
                Supervisor::new(bank, SupervisorConfig { algorithm, ..cfg })
                    .map(|s| Strategy::Switching(Box::new(s)))
                    .map_err(|e| e.to_string())
            }
            Choice::StandardFi => {
                IsolationSupervisor::new(plant, bank, isolation.clone(), cfg.rate_hz)
                    .map(|s| Strategy::Isolation(Box::new(s)))
                    .map_err(|e| e.to_string())
            }
        }
    }

    pub fn step(&mut self, x: &SVector<f64, N>) -> Decision<'_> {
        match self {
            Strategy::Switching(s) => s.step(x),
            Strategy::Isolation(s) => s.step(x),
        }
    }

    /// A tick without a sample. The baseline's estimators hold (nothing is integrated on a
    /// sample that does not exist); the switching supervisor advances its clock.
    pub fn skip_tick(&mut self) -> Decision<'_> {
        match self {
            Strategy::Switching(s) => s.skip_tick(),
            Strategy::Isolation(s) => s.hold(),
        }
    }

    pub fn add_cost_sample(&mut self, x_norm2: f64, candidates: &[f64]) {
        match self {
            Strategy::Switching(s) => s.add_cost_sample(x_norm2, candidates),
            Strategy::Isolation(s) => s.add_cost_sample(x_norm2, candidates),
        }
    }

    pub fn tick(&mut self, x: &SVector<f64, N>, candidates: &[f64]) -> Decision<'_> {
        match self {
            Strategy::Switching(s) => s.tick(x, candidates),
            Strategy::Isolation(s) => s.tick(x, candidates),
        }
    }

    pub fn active(&self) -> usize {
        match self {
            Strategy::Switching(s) => s.active(),
            Strategy::Isolation(s) => s.active(),
        }
    }

    pub fn dt(&self) -> f64 {
        match self {
            Strategy::Switching(s) => s.dt(),
            Strategy::Isolation(s) => s.dt(),
        }
    }

    pub fn lyapunov_values(&self) -> &[f64] {
        match self {
            Strategy::Switching(s) => s.lyapunov_values(),
            Strategy::Isolation(s) => s.lyapunov_values(),
        }
    }

    /// Whether a fault episode is open (the switching supervisor; the baseline has none).
    pub fn in_episode(&self) -> bool {
        match self {
            Strategy::Switching(s) => s.in_episode(),
            Strategy::Isolation(_) => false,
        }
    }

    /// The detection threshold of the last tick (law (6) or the FD estimator's).
    pub fn threshold(&self) -> f64 {
        match self {
            Strategy::Switching(s) => s.threshold(),
            Strategy::Isolation(s) => s.threshold(),
        }
    }
}
