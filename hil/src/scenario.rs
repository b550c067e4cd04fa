//! Scenario files (`config/scenarios/*.toml`): which plant and bank, the fault, the initial
//! state, the loop rate and the supervisor settings. Interface boundary: the schema is the
//! configuration users write.

use std::path::{Path, PathBuf};

use nalgebra::SVector;
use plant_emulator::config::PlantConfig;
use plant_emulator::disturbance::DisturbanceSpec;
use plant_emulator::fault::{FaultSchedule, FaultSpec};
use plant_emulator::two_mass::TwoMassConfig;
use plant_emulator::{PlantFile, PlantKind};
use runtime::config::{self, ConfigError, Source};
use serde::Deserialize;
use supervisor::{Algorithm, Bank, Policy, Reference, SupervisorConfig, MAX_CONTROLLERS};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    #[serde(default)]
    description: String,
    plant: String,
    bank: String,
    rate_hz: f64,
    duration_s: f64,
    /// One entry per state of the plant's model.
    x0: Vec<f64>,
    #[serde(default = "default_settle_band")]
    settle_band: f64,
    /// Record every n-th tick in trajectory.csv (default: every tick up to
    /// `RECORD_ROWS` ticks, then just enough decimation to stay within that many rows).
    record_every: Option<u64>,
    fault: Option<FaultSpec>,
    disturbance: Option<DisturbanceSpec>,
    #[serde(default)]
    supervisor: RawSupervisor,
    #[serde(default)]
    detector: RawDetector,
    /// Section 3.4: only some states measured, an observer feeds the supervisor.
    observer: Option<RawObserver>,
    /// The standard FI baseline's bounds and gains (`[isolation]`).
    isolation: Option<supervisor::isolation::IsolationConfig>,
    #[serde(default)]
    runtime: crate::runconfig::RawRuntime,
    #[serde(default)]
    budget: crate::runconfig::RawBudget,
}

fn default_settle_band() -> f64 {
    0.01
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSupervisor {
    #[serde(default = "default_algorithm")]
    algorithm: u8,
    /// `algorithm-1`, `algorithm-2` or `standard-fi`; overrides `algorithm` when given.
    strategy: Option<String>,
    #[serde(default = "default_policy")]
    policy: String,
    #[serde(default)]
    seed: u64,
    priors: Option<Vec<f64>>,
    #[serde(default = "default_weight")]
    cost_input_weight: f64,
    initial: Option<String>,
    #[serde(default)]
    keep_current: bool,
    /// beta of Theorem 1 for this run (default: the bank's).
    beta: Option<f64>,
    /// Quiet time [s] that closes a fault episode after its held candidate passed its test.
    #[serde(default = "default_quiet")]
    quiet_s: f64,
}

fn default_quiet() -> f64 {
    SupervisorConfig::DEFAULT_QUIET_S
}

impl Default for RawSupervisor {
    fn default() -> Self {
        RawSupervisor {
            algorithm: default_algorithm(),
            strategy: None,
            policy: default_policy(),
            seed: 0,
            priors: None,
            cost_input_weight: default_weight(),
            initial: None,
            keep_current: false,
            beta: None,
            quiet_s: default_quiet(),
        }
    }
}

fn default_algorithm() -> u8 {
    1
}
fn default_policy() -> String {
    "pessimistic".into()
}
fn default_weight() -> f64 {
    0.1
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDetector {
    #[serde(default = "default_reference")]
    reference: String,
    window_s: Option<f64>,
}

impl Default for RawDetector {
    fn default() -> Self {
        RawDetector {
            reference: default_reference(),
            window_s: None,
        }
    }
}

fn default_reference() -> String {
    "activation".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObserver {
    /// Which states are measured (one entry per state, e.g. theta_m, omega_m, theta_l,
    /// omega_l for the flexible joint).
    measured: Vec<bool>,
    /// Seed of the measurement noise.
    #[serde(default)]
    seed: u64,
    /// Bound of the injected uniform noise per component (default: the design's noise bound).
    noise: Option<Vec<f64>>,
    /// The observer's design and certified bounds (`supervisor::observer::ObserverConfig`).
    #[serde(default)]
    design: supervisor::observer::ObserverConfig,
}

/// The observer variant of a scenario (section 3.4), resolved.
pub use supervisor::node::ObserverSpec;

/// A loaded, validated scenario with its plant and bank, for a plant model `M` with `N`
/// states (by default the flexible joint). [`AnyScenario`] is a scenario of whichever model
/// its plant file names.
#[derive(Debug, Clone)]
pub struct Scenario<const N: usize = 4, M: PlantFile<N> = PlantConfig> {
    pub name: String,
    pub description: String,
    pub path: PathBuf,
    pub plant_path: PathBuf,
    pub bank_path: PathBuf,
    pub plant: M,
    pub bank: Bank<N>,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub x0: SVector<f64, N>,
    pub settle_band: f64,
    pub fault: Option<FaultSchedule<M::Params>>,
    pub disturbance: DisturbanceSpec,
    pub supervisor: SupervisorConfig,
    /// The policy as written (`pessimistic`, ...), for reports.
    pub policy_name: String,
    /// The reference policy as written, for reports.
    pub reference_name: String,
    /// Section 3.4: the supervisor sees an observer's estimate from the measured components.
    pub observer: Option<ObserverSpec<N>>,
    /// The supervision strategy (Algorithm 1, 2 or the standard FI baseline).
    pub choice: supervisor::Choice,
    /// The baseline's configuration (`[isolation]`), used when `choice` is standard FI.
    pub isolation: supervisor::isolation::IsolationConfig,
    /// Why the standard FI baseline cannot run this scenario (its default bounds do not hold
    /// for this plant at this rate); `None`: it can. Set only when the scenario neither
    /// chooses the baseline nor configures `[isolation]` (then the error is the load's).
    pub isolation_unavailable: Option<String>,
    /// How the three-process runtime runs this scenario (`[runtime]`).
    pub runtime: crate::runconfig::RuntimeSettings,
    /// The budget of the run summary's verdict (`[budget]`).
    pub budget: crate::runconfig::Budget,
    /// trajectory.csv keeps the ticks that are multiples of this (`record_every`; 0: auto).
    pub record_every: u64,
}

/// A scenario of whichever plant model its plant file names (`model = ".."`): the one place
/// the executors dispatch on the model, then run monomorphized ([`for_plant!`]).
#[derive(Debug, Clone)]
pub enum AnyScenario {
    FlexibleJoint(Scenario<4, PlantConfig>),
    TwoMass(Scenario<3, TwoMassConfig>),
}

/// Runs `$body` with `$sc` bound to the typed scenario inside an [`AnyScenario`] (a
/// `Scenario<N, M>` of the plant file's model): the dispatch at the top of every executor.
#[macro_export]
macro_rules! for_plant {
    ($any:expr, $sc:ident => $body:expr) => {
        match $any {
            $crate::scenario::AnyScenario::FlexibleJoint($sc) => $body,
            $crate::scenario::AnyScenario::TwoMass($sc) => $body,
        }
    };
}

/// The file the scenario's `key` names (relative to the scenario's directory), refused at the
/// key when blank or not a readable file.
fn named_file(src: &Source, key: &str, value: &str) -> Result<PathBuf, ConfigError> {
    if value.trim().is_empty() {
        return Err(src.error(key, format!("is empty: give the {key} file's path")));
    }
    let path = src.resolve(value);
    readable(src, key, &path)?;
    Ok(path)
}

/// A file the scenario names at `key` that cannot be opened: the error is the scenario's, at
/// that key's line (the path is resolved against the scenario's directory).
fn readable(src: &Source, key: &str, path: &Path) -> Result<(), ConfigError> {
    // Opening a directory succeeds (`plant = "."`): refuse it here, not in the loader; and a
    // file that is no configuration text (`plant = "/bin/ls"`) too, where the key is known.
    let invalid = |what: String| std::io::Error::new(std::io::ErrorKind::InvalidData, what);
    let file = std::fs::File::open(path).and_then(|f| {
        let meta = f.metadata()?;
        if meta.is_dir() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::IsADirectory,
                "a directory, not a file",
            ));
        }
        if meta.len() > config::MAX_FILE_BYTES {
            return Err(invalid(format!(
                "{} bytes; a configuration file may have at most {}",
                meta.len(),
                config::MAX_FILE_BYTES
            )));
        }
        let mut text = String::new();
        // Bounded: a device such as /dev/zero has no length to check above.
        let mut bounded =
            std::io::Read::take(std::io::BufReader::new(f), config::MAX_FILE_BYTES + 1);
        std::io::Read::read_to_string(&mut bounded, &mut text).map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData => invalid("not a text file (not valid UTF-8)".into()),
            _ => e,
        })?;
        if text.len() as u64 > config::MAX_FILE_BYTES {
            return Err(invalid(format!(
                "more than {} bytes; a configuration file may have at most that",
                config::MAX_FILE_BYTES
            )));
        }
        Ok(())
    });
    file.map_err(|e| {
        src.error(
            key,
            format!(
                "names {}, which cannot be read: {e} (a relative path is taken from the scenario's directory)",
                path.display()
            ),
        )
    })
}

impl AnyScenario {
    /// Loads a scenario with the plant model its plant file names.
    pub fn load(path: &Path) -> Result<AnyScenario, ConfigError> {
        let (raw, src) = config::load::<RawScenario>(path)?;
        Self::from_raw(raw, &src)
    }

    pub fn parse(path: &Path, text: &str) -> Result<AnyScenario, ConfigError> {
        let (raw, src) = config::parse::<RawScenario>(path, text)?;
        Self::from_raw(raw, &src)
    }

    fn from_raw(raw: RawScenario, src: &Source) -> Result<AnyScenario, ConfigError> {
        // The plant file's `model` key picks the model.
        let plant_path = named_file(src, "plant", &raw.plant)?;
        Ok(match plant_emulator::model_of(&plant_path)? {
            PlantKind::FlexibleJoint => AnyScenario::FlexibleJoint(Scenario::from_raw(raw, src)?),
            PlantKind::TwoMass => AnyScenario::TwoMass(Scenario::from_raw(raw, src)?),
        })
    }

    /// The scenario's name (for messages before the dispatch).
    pub fn name(&self) -> &str {
        for_plant!(self, sc => &sc.name)
    }
}

impl<const N: usize, M: PlantFile<N>> Scenario<N, M> {
    /// Loads a scenario of the plant model `M` and the plant and bank files it names
    /// (relative to the scenario file); a plant file of another model is refused by `M`'s
    /// schema. [`AnyScenario::load`] takes whichever model the file names.
    pub fn load(path: &Path) -> Result<Scenario<N, M>, ConfigError> {
        let (raw, src) = config::load::<RawScenario>(path)?;
        Self::from_raw(raw, &src)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Scenario<N, M>, ConfigError> {
        let (raw, src) = config::parse::<RawScenario>(path, text)?;
        Self::from_raw(raw, &src)
    }

    fn from_raw(raw: RawScenario, src: &Source) -> Result<Scenario<N, M>, ConfigError> {
        check_name(&raw.name).map_err(|m| src.error("name", m))?;
        let plant_path = named_file(src, "plant", &raw.plant)?;
        let bank_path = named_file(src, "bank", &raw.bank)?;
        let plant = M::load(&plant_path)?;
        let bank = Bank::<N>::load(&bank_path)?;
        if bank.len() != plant.mode_count() {
            return Err(src.error(
                "bank",
                format!(
                    "the bank has {} controllers but the plant file {} has {} modes; regenerate it with `hil design`",
                    bank.len(),
                    plant_path.display(),
                    plant.mode_count()
                ),
            ));
        }
        // Controller i is mode i's: the supervisor, the detector and the summary's
        // `final_controller_matches_fault` all index them so, and a bank written in another
        // order would run wrong silently.
        for (i, c) in bank.controllers.iter().enumerate() {
            if !(0..plant.mode_count()).any(|m| plant.mode_name(m) == c.mode) {
                return Err(src.error(
                    "bank",
                    format!(
                        "controller {} is designed for mode `{}`, which the plant file {} does not have",
                        c.name,
                        c.mode,
                        plant_path.display()
                    ),
                ));
            }
            if c.mode != plant.mode_name(i) {
                return Err(src.error(
                    "bank",
                    format!(
                        "controller {} (number {}) is designed for mode `{}`, but mode {} of the plant file {} is `{}`: the bank must list one controller per mode in the plant file's order; regenerate it with `hil design`",
                        c.name,
                        i + 1,
                        c.mode,
                        i + 1,
                        plant_path.display(),
                        plant.mode_name(i)
                    ),
                ));
            }
        }
        if raw.x0.len() != N {
            return Err(src.error(
                "x0",
                format!(
                    "has {} entries; the {} model of {} has {N} states ({})",
                    raw.x0.len(),
                    plant.model_name(),
                    plant_path.display(),
                    plant.state_names().join(", ")
                ),
            ));
        }
        if !(raw.rate_hz.is_finite() && (100.0..=20_000.0).contains(&raw.rate_hz)) {
            return Err(src.error(
                "rate_hz",
                format!("must be within 100..=20000 Hz, got {}", raw.rate_hz),
            ));
        }
        if !(raw.duration_s.is_finite() && raw.duration_s > 0.0) {
            return Err(src.error(
                "duration_s",
                format!("must be a positive time, got {}", raw.duration_s),
            ));
        }
        let ticks = (raw.duration_s * raw.rate_hz).round();
        if ticks > MAX_TICKS as f64 {
            return Err(src.error(
                "duration_s",
                format!(
                    "{} s at {} Hz is {ticks} ticks; at most {MAX_TICKS} ticks per run",
                    raw.duration_s, raw.rate_hz
                ),
            ));
        }
        if raw.x0.iter().any(|v| !v.is_finite()) {
            return Err(src.error("x0", "every component must be finite"));
        }
        if let Some(n) = raw.record_every {
            if !(1..=1_000_000).contains(&n) {
                return Err(src.error(
                    "record_every",
                    format!("record every 1 to 1000000 ticks, got {n}"),
                ));
            }
        }
        let bounds = plant.state_limits();
        if let Some(i) = (0..N).find(|&i| raw.x0[i].abs() > bounds[i]) {
            return Err(src.error(
                "x0",
                format!(
                    "x0[{i}] = {} is beyond the plant's state bound {} (`[limits] state` in {})",
                    raw.x0[i],
                    bounds[i],
                    plant_path.display()
                ),
            ));
        }
        if !(raw.settle_band.is_finite() && raw.settle_band > 0.0) {
            return Err(src.error(
                "settle_band",
                format!("must be positive, got {}", raw.settle_band),
            ));
        }
        let fault = match &raw.fault {
            Some(spec) => Some(
                spec.resolve(&plant)
                    .map_err(|msg| src.error(fault_key(&msg), msg))?,
            ),
            None => None,
        };
        if let Some(f) = &fault {
            if f.onset_s >= raw.duration_s {
                return Err(src.error(
                    "fault.onset_s",
                    format!(
                        "the fault's onset {} s is not before the end of the run ({} s): it would never act",
                        f.onset_s, raw.duration_s
                    ),
                ));
            }
        }
        let disturbance = raw.disturbance.unwrap_or(plant.default_disturbance());
        if let Err((key, msg)) = disturbance.validate() {
            return Err(src.error(&format!("disturbance.{key}"), msg));
        }
        plant
            .disturbance(&disturbance)
            .map_err(|msg| src.error("disturbance.kind", msg))?;
        let sup = &raw.supervisor;
        let algorithm = match sup.algorithm {
            1 => Algorithm::One,
            2 => Algorithm::Two,
            other => {
                return Err(src.error(
                    "supervisor.algorithm",
                    format!("must be 1 or 2, got {other}"),
                ))
            }
        };
        let choice = match &sup.strategy {
            None => match algorithm {
                Algorithm::One => supervisor::Choice::Algorithm1,
                Algorithm::Two => supervisor::Choice::Algorithm2,
            },
            Some(name) => name
                .parse::<supervisor::Choice>()
                .map_err(|e| src.error("supervisor.strategy", e))?,
        };
        let policy = parse_policy(&sup.policy, sup.seed, sup.priors.as_deref(), bank.len())
            .map_err(|(key, msg)| src.error(&format!("supervisor.{key}"), msg))?;
        let initial = match &sup.initial {
            None => bank.healthy,
            Some(name) => bank
                .controllers
                .iter()
                .position(|c| &c.name == name)
                .ok_or_else(|| {
                    src.error(
                        "supervisor.initial",
                        format!("no controller named `{name}` in the bank"),
                    )
                })?,
        };
        if !(sup.cost_input_weight.is_finite() && sup.cost_input_weight >= 0.0) {
            return Err(src.error("supervisor.cost_input_weight", "must be >= 0"));
        }
        let reference = match (raw.detector.reference.as_str(), raw.detector.window_s) {
            ("activation", None) => Reference::Activation,
            ("activation", Some(_)) => {
                return Err(src.error(
                    "detector.window_s",
                    "only meaningful with reference = \"sliding\"",
                ))
            }
            ("sliding", Some(w)) => {
                let ticks = (w * raw.rate_hz).round();
                if !(w.is_finite() && ticks >= 1.0) {
                    return Err(src.error(
                        "detector.window_s",
                        format!("must cover at least one tick, got {w} s"),
                    ));
                }
                // The window's ring is allocated up front: bounded by the run itself.
                if w > raw.duration_s.max(0.0) {
                    return Err(src.error(
                        "detector.window_s",
                        format!("{w} s is longer than the run ({} s)", raw.duration_s),
                    ));
                }
                Reference::Sliding {
                    window_ticks: ticks as usize,
                }
            }
            ("sliding", None) => {
                return Err(src.error("detector.window_s", "required with reference = \"sliding\""))
            }
            (other, _) => {
                return Err(src.error(
                    "detector.reference",
                    format!("unknown reference `{other}`; expected \"activation\" or \"sliding\""),
                ))
            }
        };
        let supervisor = SupervisorConfig {
            algorithm,
            policy,
            rate_hz: raw.rate_hz,
            reference,
            cost_input_weight: sup.cost_input_weight,
            initial,
            keep_current: sup.keep_current,
            beta: sup.beta,
            quiet_s: sup.quiet_s,
        };
        // The dwell check (a dwell shorter than one tick) and Theorem 1's admissibility of
        // beta (with the size of M*) run here, before anything starts.
        let check = |supervisor: SupervisorConfig| {
            supervisor::Supervisor::new(&bank, supervisor).map_err(|e| {
                let key = match e {
                    supervisor::algorithm::SupervisorError::Parameters(_) => "supervisor.beta",
                    supervisor::algorithm::SupervisorError::BadQuiet(_) => "supervisor.quiet_s",
                    _ => "rate_hz",
                };
                src.error(key, e.to_string())
            })
        };
        check(supervisor)?;
        let mut runtime = crate::runconfig::resolve_runtime(&raw.runtime)
            .map_err(|(key, msg)| src.error(key, msg))?;
        // Limits by default: the plant's actuator limit unless the scenario sets a lower one.
        let limit = plant.torque_limit();
        match runtime.drive.torque_limit {
            Some(l) if l > limit => {
                return Err(src.error(
                    "runtime.drive.torque_limit",
                    format!(
                        "{l} is above the actuator's limit {limit} (`[limits] torque` in {})",
                        plant_path.display()
                    ),
                ))
            }
            Some(_) => {}
            None => runtime.drive.torque_limit = Some(limit),
        }
        crate::drivelink::check_key_present(&runtime.drive)
            .map_err(|(key, msg)| src.error(key, msg))?;
        crate::ecatlink::check_integer_layout(&runtime.drive, &plant.state_names())
            .map_err(|(key, msg)| src.error(key, msg))?;
        if let Some(k) = &runtime.drive.key_file {
            runtime.drive.key_file = Some(src.resolve(&k.to_string_lossy()));
        }
        let budget = crate::runconfig::resolve_budget(&raw.budget)
            .map_err(|(key, msg)| src.error(key, msg))?;
        let mut supervisor = supervisor;
        let observer = match &raw.observer {
            None => None,
            Some(o) => {
                let measured: [bool; N] = o.measured.as_slice().try_into().map_err(|_| {
                    src.error(
                        "observer.measured",
                        format!(
                            "has {} entries; the plant model has {N} states",
                            o.measured.len()
                        ),
                    )
                })?;
                if !measured.iter().any(|m| *m) {
                    return Err(src.error(
                        "observer.measured",
                        "at least one component must be measured",
                    ));
                }
                if supervisor.reference != Reference::Activation {
                    return Err(src.error(
                        "detector.reference",
                        "the observer variant takes its 2 eps margin from the activation: use reference = \"activation\"",
                    ));
                }
                if choice == supervisor::Choice::StandardFi {
                    return Err(src.error("supervisor.strategy", "the observer variant runs with Algorithm 1 or 2, not the standard FI baseline"));
                }
                let mut design = o.design.clone();
                design.rate_hz = raw.rate_hz;
                let bound: [f64; N] = design.noise_bound.as_slice().try_into().map_err(|_| {
                    src.error(
                        "observer.design.noise_bound",
                        format!(
                            "has {} entries; the plant model has {N} states",
                            design.noise_bound.len()
                        ),
                    )
                })?;
                let noise: [f64; N] = match &o.noise {
                    None => bound,
                    Some(v) => v.as_slice().try_into().map_err(|_| {
                        src.error(
                            "observer.noise",
                            format!("has {} entries; the plant model has {N} states", v.len()),
                        )
                    })?,
                };
                if noise
                    .iter()
                    .zip(bound)
                    .any(|(n, b)| !(n.is_finite() && *n >= 0.0 && *n <= b))
                {
                    return Err(src.error(
                        "observer.noise",
                        format!(
                            "must be within the design's noise bound {:?}",
                            design.noise_bound
                        ),
                    ));
                }
                supervisor::observer::Observer::new(&plant, measured, design.clone())
                    .map_err(|e| src.error("observer.design", e.to_string()))?;
                // Section 3.4: under possible false alarms the current mode stays in M*.
                supervisor.keep_current = true;
                check(supervisor)?;
                Some(ObserverSpec {
                    measured,
                    seed: o.seed,
                    noise,
                    design,
                })
            }
        };
        let isolation = raw.isolation.clone().unwrap_or_default();
        let isolation_unavailable = match supervisor::Strategy::new(
            supervisor::Choice::StandardFi,
            &plant,
            &bank,
            supervisor,
            &isolation,
        ) {
            Ok(_) => None,
            Err(e) if raw.isolation.is_some() || choice == supervisor::Choice::StandardFi => {
                return Err(src.error("isolation", e))
            }
            Err(e) => Some(e),
        };
        Ok(Scenario {
            record_every: raw.record_every.unwrap_or(0),
            observer,
            choice,
            isolation,
            isolation_unavailable,
            runtime,
            budget,
            name: raw.name,
            description: raw.description,
            path: src.path.clone(),
            plant_path,
            bank_path,
            plant,
            bank,
            rate_hz: raw.rate_hz,
            duration_s: raw.duration_s,
            x0: SVector::from_column_slice(&raw.x0),
            settle_band: raw.settle_band,
            fault,
            disturbance,
            supervisor,
            policy_name: sup.policy.clone(),
            reference_name: raw.detector.reference.clone(),
        })
    }

    /// The same scenario at another loop rate, re-checked (a dwell must still be at least one
    /// tick); the error names the rate.
    pub fn with_rate(&self, rate_hz: f64) -> Result<Scenario<N, M>, String> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(format!(
                "--rate {rate_hz}: a loop rate is a positive frequency in Hz, within 100..=20000"
            ));
        }
        if !(100.0..=20_000.0).contains(&rate_hz) {
            return Err(format!(
                "--rate must be within 100..=20000 Hz, got {rate_hz}"
            ));
        }
        let mut s = self.clone();
        s.rate_hz = rate_hz;
        s.supervisor.rate_hz = rate_hz;
        if let Reference::Sliding { window_ticks } = self.supervisor.reference {
            let w = window_ticks as f64 / self.rate_hz;
            s.supervisor.reference = Reference::Sliding {
                window_ticks: ((w * rate_hz).round() as usize).max(1),
            };
        }
        supervisor::Supervisor::new(&s.bank, s.supervisor)
            .map_err(|e| format!("--rate {rate_hz}: {e}"))?;
        Ok(s)
    }

    /// Whether `choice` can run this scenario: the standard FI baseline may not (see
    /// [`Scenario::isolation_unavailable`]); the switching strategies always can.
    pub fn check_choice(&self, choice: supervisor::Choice) -> Result<(), String> {
        match (&self.isolation_unavailable, choice) {
            (Some(why), supervisor::Choice::StandardFi) => Err(format!(
                "{}: the standard FI baseline cannot run it: {why}",
                self.path.display()
            )),
            _ => Ok(()),
        }
    }

    /// The scenario's strategy, built (validated when the scenario was loaded).
    pub fn strategy(
        &self,
        choice: Option<supervisor::Choice>,
        initial: Option<usize>,
    ) -> Result<supervisor::Strategy<N, M>, String> {
        let mut cfg = self.supervisor;
        if let Some(i) = initial {
            cfg.initial = i;
        }
        supervisor::Strategy::new(
            choice.unwrap_or(self.choice),
            &self.plant,
            &self.bank,
            cfg,
            &self.isolation,
        )
    }

    /// The state guards of the bank and the supervisor: the plant's largest physical state
    /// bound (`[limits] state`), gaps up to the peer timeout.
    pub fn guards(&self, timing: &protocol::timing::Timing) -> executor::guard::Guards {
        let mut g = executor::guard::Guards::for_timing(timing);
        g.state_bound = self
            .plant
            .state_limits()
            .iter()
            .copied()
            .fold(0.0, f64::max);
        g
    }

    /// trajectory.csv keeps tick k when `k % n == 0` for this n: `record_every`, else 1 up to
    /// [`RECORD_ROWS`] ticks and the smallest n that keeps the file within that many rows.
    pub fn record_every(&self) -> u64 {
        match self.record_every {
            0 => self.ticks().div_ceil(RECORD_ROWS).max(1),
            n => n,
        }
    }

    /// The actuator's torque limit (`f64::INFINITY`: none), as the plant side applies it.
    pub fn torque_limit(&self) -> f64 {
        self.runtime.drive.torque_limit.unwrap_or(f64::INFINITY)
    }

    /// Number of ticks the scenario runs.
    pub fn ticks(&self) -> u64 {
        (self.duration_s * self.rate_hz).round() as u64
    }
}

/// Rows of trajectory.csv a long run is decimated to by default: at most 57.6 MB with the
/// longest rows (`summary::max_line_len`, 303 bytes for 5 controllers), ~47 MB for the paper's
/// (~260 bytes); 3 minutes at 10 kHz keep every 10th tick.
pub const RECORD_ROWS: u64 = 190_000;

/// The most ticks a run may have (about 17 minutes at 10 kHz): every tick is a row of the
/// trajectory, and `hil sim` keeps them in memory.
pub const MAX_TICKS: u64 = 10_000_000;

/// Scenario names become directory names (`runs/<name>-...`): letters, digits, `-`, `_` and
/// `.` only, 1 to 64 of them, not starting with `.` or `-`.
pub fn check_name(name: &str) -> Result<(), String> {
    let ok_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
    if name.is_empty() || name.len() > 64 {
        return Err(format!("must be 1 to 64 characters, got {}", name.len()));
    }
    if let Some(c) = name.chars().find(|c| !ok_char(*c)) {
        return Err(format!(
            "`{}` contains {c:?}; a name may use only letters, digits, `-`, `_` and `.` (it names the run directory)",
            name.escape_default()
        ));
    }
    if name.starts_with(['.', '-']) {
        return Err(format!("`{name}` must not start with `.` or `-`"));
    }
    Ok(())
}

/// The key a fault resolution message is about (its first word, e.g. `b = 9: ...`).
fn fault_key(msg: &str) -> &'static str {
    for key in [
        "mode", "onset_s", "b_scale", "bm_scale", "k_scale", "c_scale", "b", "bm", "k", "c",
    ] {
        if msg.starts_with(key) && msg[key.len()..].starts_with([' ', ':', '=']) {
            return match key {
                "mode" => "fault.mode",
                "onset_s" => "fault.onset_s",
                "b_scale" => "fault.b_scale",
                "bm_scale" => "fault.bm_scale",
                "k_scale" => "fault.k_scale",
                "c_scale" => "fault.c_scale",
                "b" => "fault.b",
                "bm" => "fault.bm",
                "k" => "fault.k",
                _ => "fault.c",
            };
        }
    }
    "fault"
}

/// Parses a policy name; errors carry the key (`policy`, `priors`).
pub fn parse_policy(
    name: &str,
    seed: u64,
    priors: Option<&[f64]>,
    m: usize,
) -> Result<Policy, (&'static str, String)> {
    match name {
        "pessimistic" => Ok(Policy::Pessimistic),
        "optimistic" => Ok(Policy::Optimistic),
        "random" => Ok(Policy::Random { seed }),
        "probability" => {
            let p = priors.ok_or((
                "priors",
                "the probability policy needs `priors`, one per controller".to_string(),
            ))?;
            if p.len() != m {
                return Err((
                    "priors",
                    format!("needs {m} entries (one per controller), found {}", p.len()),
                ));
            }
            if p.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(("priors", "every prior must be a finite number >= 0".into()));
            }
            let mut priors = [0.0; MAX_CONTROLLERS];
            priors[..m].copy_from_slice(p);
            Ok(Policy::Probability { priors })
        }
        other => Err((
            "policy",
            format!(
                "unknown policy `{other}`; expected pessimistic, optimistic, probability or random"
            ),
        )),
    }
}
