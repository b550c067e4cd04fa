//! `hil campaign SPEC.toml`: a grid of deterministic simulations (every fault case x fault
//! values across its interval x onset times x initial states x strategy and cost policy, plus
//! fault-free runs), in parallel over the machine's cores, with a progress line. Writes
//! `runs.csv` (one row per run, `record::campaign::RunRow`), `summary.md` (per fault case
//! and strategy) and `shard.json` (`record::campaign::ShardRecord`).
//!
//! Every run is the scenario `base` with the grid point's fault, onset, initial state,
//! strategy and policy substituted, simulated by [`sim::run`]: a row equals a single `hil sim`
//! of the same parameters (tested).
//!
//! On a cluster: `--shard I/N` ([`Shard`], 0-based) runs the grid points whose index `i` has
//! `i % N == I` (strided, so the expensive corners of a grid spread over every shard); a run's
//! seed and name come from its grid index alone, so a shard's rows are those of the unsharded
//! run. [`merge`] joins the shards' directories into the `runs.csv` and `summary.md` of one
//! unsharded run, byte for byte (tested), after checking they are every shard of one spec.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use nalgebra::SVector;
use plant_emulator::{FaultSpec, PlantConfig, PlantFile};
use record::campaign::{self, RunRow, ShardRecord};
use runtime::config::{self, ConfigError};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use supervisor::{Choice, Policy};

use crate::scenario::{parse_policy, AnyScenario, Scenario};
use crate::sim::{self, Row, TrajectorySink};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpec {
    name: String,
    /// The scenario every run starts from (relative to the spec file).
    base: String,
    duration_s: Option<f64>,
    /// Fault cases, paper numbering (1..M-1).
    modes: Vec<usize>,
    /// Fault values per mode: a count (evenly across each mode's interval, ends included) or
    /// the explicit values of the parameter the modes change (each must lie in every listed
    /// mode's interval).
    values: Values,
    onsets: Vec<f64>,
    /// One entry per state of the base scenario's plant model each.
    initial_states: Vec<Vec<f64>>,
    strategies: Vec<String>,
    /// Cost policies of the switching strategies (the baseline has none).
    #[serde(default = "default_policies")]
    policies: Vec<String>,
    #[serde(default)]
    seed: u64,
    /// Add one fault-free run per initial state and strategy (false alarms).
    #[serde(default = "default_true")]
    fault_free: bool,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Values {
    Count(usize),
    List(Vec<f64>),
}

fn default_policies() -> Vec<String> {
    vec!["pessimistic".into()]
}
fn default_true() -> bool {
    true
}

/// A fault of the grid: mode (None = fault-free), parameter values, onset.
type FaultPoint = (Option<usize>, Vec<(&'static str, f64)>, f64);

/// One grid point.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    pub index: usize,
    /// Paper mode number, `None` = fault-free.
    pub mode: Option<usize>,
    /// The fault's parameter values (those the mode changes): (name, value).
    pub value: Vec<(&'static str, f64)>,
    pub onset_s: f64,
    pub x0: Vec<f64>,
    pub choice: Choice,
    pub policy: String,
    /// The (fault, onset, initial state) combination: runs of one group differ only in
    /// strategy and policy, and share the random policy's seed.
    pub group: usize,
}

/// A loaded, validated campaign over a plant model `M` with `N` states.
#[derive(Debug, Clone)]
pub struct Campaign<const N: usize = 4, M: PlantFile<N> = PlantConfig> {
    pub name: String,
    pub base: Scenario<N, M>,
    pub points: Vec<Point>,
    seed: u64,
    /// SHA-256 (hex) of the spec and the files it loads ([`spec_hash`]).
    pub spec_hash: String,
}

/// One of `count` deterministic slices of a grid, 0-based (`--shard I/N`, as Slurm's
/// `SLURM_ARRAY_TASK_ID` and Kubernetes' `JOB_COMPLETION_INDEX` count): the points whose grid
/// index `i` has `i % count == index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole grid: shard 0 of 1.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Whether grid point `grid_index` belongs to this shard.
    pub fn holds(self, grid_index: usize) -> bool {
        grid_index % self.count == self.index
    }

    /// How many of a grid of `grid_size` points this shard holds.
    pub fn len(self, grid_size: usize) -> usize {
        grid_size / self.count + usize::from(grid_size % self.count > self.index)
    }

    pub fn is_empty(self, grid_size: usize) -> bool {
        self.len(grid_size) == 0
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Shard, String> {
        let usage = "expected I/N with 0 <= I < N, shards numbered from 0 (e.g. 0/4 .. 3/4)";
        let (i, n) = s.split_once('/').ok_or_else(|| format!("`{s}`: {usage}"))?;
        let parse = |v: &str, what: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{s}`: the {what} `{v}` is not a whole number; {usage}"))
        };
        let (index, count) = (parse(i, "shard index")?, parse(n, "shard count")?);
        if count == 0 {
            return Err(format!("`{s}`: the shard count must be at least 1"));
        }
        if index >= count {
            return Err(format!(
                "`{s}`: shard {index} does not exist: shards are numbered from 0, so {count} shards are 0/{count} .. {}/{count}",
                count - 1
            ));
        }
        Ok(Shard { index, count })
    }
}

/// SHA-256 (hex) of the spec file and every file it loads (the base scenario, its plant and
/// its bank), as written, each preceded by its length: shards of one campaign agree on it, a
/// changed file or spec gives another.
pub fn spec_hash<const N: usize, M: PlantFile<N>>(
    spec: &Path,
    base: &Scenario<N, M>,
) -> Result<String, String> {
    let mut h = Sha256::new();
    for path in [spec, &base.path, &base.plant_path, &base.bank_path] {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// A campaign over whichever plant model its base scenario's plant file names.
#[derive(Debug, Clone)]
pub enum AnyCampaign {
    FlexibleJoint(Campaign<4, PlantConfig>),
    TwoMass(Campaign<3, plant_emulator::two_mass::TwoMassConfig>),
}

impl AnyCampaign {
    pub fn load(path: &Path) -> Result<AnyCampaign, ConfigError> {
        let (raw, src) = config::load::<RawSpec>(path)?;
        Ok(match AnyScenario::load(&src.resolve(&raw.base))? {
            AnyScenario::FlexibleJoint(base) => {
                AnyCampaign::FlexibleJoint(Campaign::from_raw(raw, &src, base)?)
            }
            AnyScenario::TwoMass(base) => {
                AnyCampaign::TwoMass(Campaign::from_raw(raw, &src, base)?)
            }
        })
    }
}

/// What one run gave.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub point: Point,
    pub detection_time_s: Option<f64>,
    pub switches: usize,
    pub final_controller: String,
    pub correct_final: bool,
    /// When the last supervisor decision was made (switch or acceptance); setting delay =
    /// this minus the detection time.
    pub setting_time_s: Option<f64>,
    /// max |x|_inf between detection and setting.
    pub peak_during_setting: f64,
    /// |x|_inf at the first tick the correct controller was applied (Corollary 1).
    pub x_at_correct: Option<f64>,
    /// max |x_j| after the onset.
    pub peak_after_onset: f64,
    /// int_0^T |x|^2 + 0.1 u^2 dt with the applied torque.
    pub cost: f64,
    pub settle_time_s: Option<f64>,
}

impl<const N: usize, M: PlantFile<N>> Campaign<N, M> {
    /// Loads a campaign whose base scenario has the plant model `M` ([`AnyCampaign::load`]:
    /// whichever model it names).
    pub fn load(path: &Path) -> Result<Campaign<N, M>, ConfigError> {
        let (raw, src) = config::load::<RawSpec>(path)?;
        let base = Scenario::load(&src.resolve(&raw.base))?;
        Self::from_raw(raw, &src, base)
    }

    fn from_raw(
        raw: RawSpec,
        src: &config::Source,
        mut base: Scenario<N, M>,
    ) -> Result<Campaign<N, M>, ConfigError> {
        if let Some(d) = raw.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err(src.error("duration_s", format!("must be positive, got {d}")));
            }
            base.duration_s = d;
        }
        let m = base.plant.mode_count();
        let healthy = base.plant.healthy_mode() + 1;
        if raw.modes.is_empty() && !raw.fault_free {
            return Err(src.error(
                "modes",
                "the grid is empty: no fault case and no fault-free run",
            ));
        }
        for (i, &mode) in raw.modes.iter().enumerate() {
            if mode < 1 || mode > m || mode == healthy {
                return Err(src.error(
                    &format!("modes[{i}]"),
                    format!(
                        "{mode} is not a fault case (1..={} except the fault-free {healthy})",
                        m
                    ),
                ));
            }
        }
        let no_values = match &raw.values {
            Values::Count(n) => *n == 0,
            Values::List(v) => v.is_empty(),
        };
        if no_values && !raw.modes.is_empty() {
            return Err(src.error(
                "values",
                "the grid is empty: needs at least one fault value per mode",
            ));
        }
        if raw.onsets.is_empty() {
            return Err(src.error("onsets", "the grid is empty: give at least one onset time"));
        }
        for (i, &t) in raw.onsets.iter().enumerate() {
            if !(t.is_finite() && t >= 0.0 && t < base.duration_s) {
                return Err(src.error(
                    &format!("onsets[{i}]"),
                    format!("{t} s is outside the run [0, {}) s", base.duration_s),
                ));
            }
        }
        if raw.initial_states.is_empty() {
            return Err(src.error(
                "initial_states",
                "the grid is empty: give at least one initial state",
            ));
        }
        if let Some(i) = raw.initial_states.iter().position(|x| x.len() != N) {
            return Err(src.error(
                &format!("initial_states[{i}]"),
                format!(
                    "has {} entries; the {} model has {N} states ({})",
                    raw.initial_states[i].len(),
                    base.plant.model_name(),
                    base.plant.state_names().join(", ")
                ),
            ));
        }
        if raw.initial_states.iter().flatten().any(|v| !v.is_finite()) {
            return Err(src.error("initial_states", "every component must be finite"));
        }
        if raw.strategies.is_empty() {
            return Err(src.error(
                "strategies",
                "the grid is empty: give at least one strategy",
            ));
        }
        let mut choices = Vec::new();
        for (i, s) in raw.strategies.iter().enumerate() {
            let choice = s
                .parse::<Choice>()
                .map_err(|e| src.error(&format!("strategies[{i}]"), e))?;
            base.check_choice(choice)
                .map_err(|e| src.error(&format!("strategies[{i}]"), e))?;
            choices.push(choice);
        }
        for (i, p) in raw.policies.iter().enumerate() {
            parse_policy(p, raw.seed, base_priors(&base).as_deref(), base.bank.len())
                .map_err(|(_, e)| src.error(&format!("policies[{i}]"), e))?;
        }
        if raw.policies.is_empty() {
            return Err(src.error("policies", "give at least one cost policy"));
        }
        let mut points = Vec::new();
        let mut faults: Vec<FaultPoint> = Vec::new();
        for (mi, &mode) in raw.modes.iter().enumerate() {
            let mode_name = base.plant.mode_name(mode - 1).to_string();
            // The parameters this mode changes, with their intervals.
            let changed = base.plant.mode_changes(mode - 1);
            let grid: Vec<Vec<(&'static str, f64)>> = match &raw.values {
                Values::Count(count) => (0..*count)
                    .map(|v| {
                        let frac = if *count == 1 {
                            0.5
                        } else {
                            v as f64 / (*count - 1) as f64
                        };
                        changed
                            .iter()
                            .map(|(name, iv)| (*name, iv[0] + (iv[1] - iv[0]) * frac))
                            .collect()
                    })
                    .collect(),
                Values::List(list) => {
                    let mut g = Vec::new();
                    for (vi, &value) in list.iter().enumerate() {
                        for (name, iv) in &changed {
                            if !(value.is_finite()
                                && value >= iv[0] * (1.0 - 1e-12)
                                && value <= iv[1] * (1.0 + 1e-12))
                            {
                                return Err(src.error(
                                    &format!("values[{vi}]"),
                                    format!("{value} is outside mode {mode} (`{mode_name}`, modes[{mi}]): {name} in [{}, {}]", iv[0], iv[1]),
                                ));
                            }
                        }
                        g.push(changed.iter().map(|(name, _)| (*name, value)).collect());
                    }
                    g
                }
            };
            for value in grid {
                for &onset in &raw.onsets {
                    faults.push((Some(mode), value.clone(), onset));
                }
            }
        }
        if raw.fault_free {
            faults.push((None, Vec::new(), 0.0));
        }
        let mut group = 0;
        for (mode, value, onset) in faults {
            for x0 in &raw.initial_states {
                group += 1;
                for &choice in &choices {
                    let policies: Vec<String> = if choice == Choice::StandardFi {
                        vec!["none".into()]
                    } else {
                        raw.policies.clone()
                    };
                    for policy in policies {
                        points.push(Point {
                            index: points.len(),
                            mode,
                            value: value.clone(),
                            onset_s: onset,
                            x0: x0.clone(),
                            choice,
                            policy,
                            group,
                        });
                    }
                }
            }
        }
        let spec_hash = spec_hash(&src.path, &base).map_err(|e| src.error("base", e))?;
        Ok(Campaign {
            name: raw.name,
            base,
            points,
            seed: raw.seed,
            spec_hash,
        })
    }

    /// The scenario of one grid point.
    pub fn scenario(&self, p: &Point) -> Result<Scenario<N, M>, String> {
        let mut sc = self.base.clone();
        sc.x0 = SVector::from_column_slice(&p.x0);
        sc.fault = match p.mode {
            None => None,
            Some(mode) => {
                let mut spec = FaultSpec {
                    mode,
                    onset_s: p.onset_s,
                    ..Default::default()
                };
                for &(name, v) in &p.value {
                    spec.set(name, v);
                }
                Some(spec.resolve(&sc.plant)?)
            }
        };
        sc.choice = p.choice;
        if p.choice != Choice::StandardFi {
            // The random policy draws from `seed + group`: one seed for every run would try the
            // same order everywhere; one per group lets Algorithms 1 and 2 start from the same
            // draws (Corollary 1 compares them on the same order).
            let seed = self.seed.wrapping_add(p.group as u64);
            sc.supervisor.policy =
                parse_policy(&p.policy, seed, base_priors(&sc).as_deref(), sc.bank.len())
                    .map_err(|(_, e)| e)?;
            sc.policy_name = p.policy.clone();
        }
        Ok(sc)
    }

    /// The points of one shard, in grid order.
    pub fn shard_points(&self, shard: Shard) -> Vec<&Point> {
        self.points
            .iter()
            .filter(|p| shard.holds(p.index))
            .collect()
    }

    /// Runs `points` on `threads` workers, outcomes in the order given; `progress(done,
    /// total)` is called as runs end.
    pub fn run(
        &self,
        points: &[&Point],
        threads: usize,
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<Vec<Outcome>, String> {
        let next = AtomicUsize::new(0);
        let done = AtomicUsize::new(0);
        let results: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; points.len()]);
        let error: Mutex<Option<String>> = Mutex::new(None);
        std::thread::scope(|s| {
            for _ in 0..threads.max(1) {
                s.spawn(|| loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= points.len() {
                        return;
                    }
                    match self.run_point(points[i]) {
                        Ok(o) => results.lock().expect("no panics")[i] = Some(o),
                        Err(e) => *error.lock().expect("no panics") = Some(e),
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, points.len());
                });
            }
        });
        if let Some(e) = error.into_inner().expect("no panics") {
            return Err(e);
        }
        Ok(results
            .into_inner()
            .expect("no panics")
            .into_iter()
            .flatten()
            .collect())
    }

    /// One run.
    pub fn run_point(&self, p: &Point) -> Result<Outcome, String> {
        let sc = self.scenario(p)?;
        let mut rec = Stats {
            dt: 1.0 / sc.rate_hz,
            samples: Vec::with_capacity(sc.ticks() as usize),
            cost: 0.0,
        };
        let s = sim::run(&sc, None, &mut rec);
        let expected = sc.fault.map(|f| f.mode).unwrap_or(sc.bank.healthy);
        let expected_name = &sc.bank.controllers[expected].name;
        let setting_time_s = s.switches.last().map(|w| w.time_s);
        let (t_det, t_set) = (s.detection_time_s, setting_time_s);
        let peak_during_setting = match (t_det, t_set) {
            (Some(a), Some(b)) => rec
                .samples
                .iter()
                .filter(|(t, _, _)| *t >= a - 1e-12 && *t <= b + 1e-12)
                .map(|(_, x, _)| *x)
                .fold(0.0, f64::max),
            _ => 0.0,
        };
        let x_at_correct = s
            .switches
            .iter()
            .find(|w| &w.controller == expected_name && w.why != "pruned")
            .and_then(|w| rec.samples.get(w.tick as usize).map(|(_, x, _)| *x));
        Ok(Outcome {
            point: p.clone(),
            detection_time_s: s.detection_time_s,
            switches: s
                .switches
                .iter()
                .filter(|w| {
                    matches!(
                        w.why.as_str(),
                        "detected" | "dwell-expired" | "last-candidate"
                    )
                })
                .count(),
            final_controller: s.final_controller.clone(),
            correct_final: s.final_controller_matches_fault,
            setting_time_s,
            peak_during_setting,
            x_at_correct,
            peak_after_onset: s.max_abs_state.iter().copied().fold(0.0, f64::max),
            cost: rec.cost,
            settle_time_s: s.settle_time_s,
        })
    }
}

fn base_priors<const N: usize, M: PlantFile<N>>(sc: &Scenario<N, M>) -> Option<Vec<f64>> {
    match sc.supervisor.policy {
        Policy::Probability { priors } => Some(priors[..sc.bank.len()].to_vec()),
        _ => None,
    }
}

/// Per-tick statistics a campaign needs beyond the summary.
struct Stats {
    dt: f64,
    /// (t, |x|_inf, active)
    samples: Vec<(f64, f64, usize)>,
    cost: f64,
}

impl<const N: usize> TrajectorySink<N> for Stats {
    fn row(&mut self, row: &Row<N>) {
        let x = SVector::<f64, N>::from(row.x);
        self.cost += self.dt * (x.norm_squared() + 0.1 * row.torque * row.torque);
        self.samples.push((row.time_s, x.amax(), row.active));
    }
}

/// The `runs.csv` row of one outcome (`record::campaign::RunRow`).
pub fn run_row(o: &Outcome) -> RunRow {
    let p = &o.point;
    let value: Vec<String> = p.value.iter().map(|(n, v)| format!("{n}={v}")).collect();
    RunRow {
        index: p.index,
        mode: p
            .mode
            .map(|m| m.to_string())
            .unwrap_or_else(|| "none".into()),
        fault_value: value.join(" "),
        onset_s: p.onset_s,
        x0: campaign::join_state(&p.x0),
        strategy: p.choice.as_str().to_string(),
        policy: p.policy.clone(),
        detected: o.detection_time_s.is_some(),
        detection_time_s: o.detection_time_s,
        detection_delay_s: o.detection_time_s.map(|t| t - p.onset_s),
        switches: o.switches,
        final_controller: o.final_controller.clone(),
        correct_final: o.correct_final,
        setting_time_s: o.setting_time_s,
        setting_delay_s: match (o.detection_time_s, o.setting_time_s) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        },
        peak_during_setting: o.peak_during_setting,
        x_at_correct: o.x_at_correct,
        peak_after_onset: o.peak_after_onset,
        cost: o.cost,
        settle_time_s: o.settle_time_s,
    }
}

/// The `shard.json` of `shard` of this campaign, holding `runs` rows run in `wall_s` on
/// `threads` workers.
pub fn shard_record<const N: usize, M: PlantFile<N>>(
    c: &Campaign<N, M>,
    shard: Shard,
    runs: usize,
    wall_s: f64,
    threads: usize,
) -> ShardRecord {
    ShardRecord {
        campaign: c.name.clone(),
        spec_hash: c.spec_hash.clone(),
        shard: shard.index,
        shards: shard.count,
        grid_size: c.points.len(),
        runs,
        base: c.base.name.clone(),
        duration_s: c.base.duration_s,
        rate_hz: c.base.rate_hz,
        mode_names: (0..c.base.plant.mode_count())
            .map(|m| c.base.plant.mode_name(m).to_string())
            .collect(),
        wall_s,
        threads,
        merged_from: 0,
        hil_version: env!("CARGO_PKG_VERSION").to_string(),
    }
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, sum) = v.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x));
    (n > 0).then(|| sum / n as f64)
}

fn fmt(v: Option<f64>, unit: &str) -> String {
    v.map(|x| format!("{x:.3}{unit}"))
        .unwrap_or_else(|| "–".into())
}

/// A row's paper mode number, `None` for a fault-free run.
fn row_mode(r: &RunRow) -> Option<usize> {
    r.mode.parse().ok()
}

/// `summary.md`, per fault case and strategy (and policy), and the paper's claims checked,
/// from the rows of `runs.csv` alone (so a merge of shards writes the unsharded run's file);
/// `rows` in grid order. Nothing in it depends on how or where the runs ran.
pub fn summary_md(header: &ShardRecord, rows: &[RunRow]) -> Result<String, String> {
    let choice = |r: &RunRow| {
        r.strategy
            .parse::<Choice>()
            .map_err(|e| format!("run {}: {e}", r.index))
    };
    let mut s = String::new();
    let _ = writeln!(s, "# Campaign `{}`\n", header.campaign);
    let _ = writeln!(
        s,
        "{} runs of `{}` ({} s each at {} Hz).\n",
        rows.len(),
        header.base,
        header.duration_s,
        header.rate_hz,
    );
    let _ = writeln!(s, "Rates are over the runs of the row; delays and peaks are means over the runs where they exist. Setting delay = detection to the last supervisor decision; peak = max |x|_inf over that interval.\n");
    let _ = writeln!(s, "| fault case | strategy | policy | runs | detection rate | false alarms | detection delay | setting delay | switches | correct final | peak during setting | peak after onset | cost |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    // An alarm before the onset is a false alarm, not a detection.
    let early = |r: &RunRow| {
        row_mode(r).is_some() && r.detection_time_s.is_some_and(|t| t < r.onset_s - 1e-12)
    };
    let real = |r: &RunRow| {
        r.detection_time_s
            .filter(|t| row_mode(r).is_none() || *t >= r.onset_s - 1e-12)
    };
    // Rows grouped by (fault case, fault-free last; strategy; policy), grid order kept inside.
    // (mode or usize::MAX, strategy, policy) -> (mode, strategy, the rows).
    type Group<'a> = (Option<usize>, Choice, Vec<&'a RunRow>);
    let mut groups: BTreeMap<(usize, u8, &str), Group> = BTreeMap::new();
    for r in rows {
        let (mode, ch) = (row_mode(r), choice(r)?);
        groups
            .entry((mode.unwrap_or(usize::MAX), ch as u8, r.policy.as_str()))
            .or_insert_with(|| (mode, ch, Vec::new()))
            .2
            .push(r);
    }
    for ((_, _, policy), (mode, ch, rows)) in &groups {
        let n = rows.len() as f64;
        let detected = rows.iter().filter(|r| real(r).is_some()).count() as f64;
        let early_n = rows.iter().filter(|r| early(r)).count();
        let case = match mode {
            Some(m) => format!(
                "{m} ({})",
                header.mode_names.get(m - 1).map_or("?", |n| n.as_str())
            ),
            None => "fault-free".into(),
        };
        let (det_rate, false_alarms) = if mode.is_some() {
            (
                format!("{:.0} %", 100.0 * detected / n),
                if early_n > 0 {
                    format!("{early_n} before onset")
                } else {
                    "–".to_string()
                },
            )
        } else {
            ("–".to_string(), format!("{:.0} %", 100.0 * detected / n))
        };
        let _ = writeln!(
            s,
            "| {case} | {} | {policy} | {} | {det_rate} | {false_alarms} | {} | {} | {:.2} | {:.0} % | {} | {:.3} | {:.3} |",
            ch.label(),
            rows.len(),
            fmt(mean(rows.iter().filter_map(|r| real(r).map(|t| t - r.onset_s))), " s"),
            fmt(mean(rows.iter().filter_map(|r| match (r.detection_time_s, r.setting_time_s) { (Some(a), Some(b)) => Some(b - a), _ => None })), " s"),
            mean(rows.iter().map(|r| r.switches as f64)).unwrap_or(0.0),
            100.0 * rows.iter().filter(|r| r.correct_final).count() as f64 / n,
            fmt(mean(rows.iter().filter(|r| r.detection_time_s.is_some()).map(|r| r.peak_during_setting)), ""),
            mean(rows.iter().map(|r| r.peak_after_onset)).unwrap_or(0.0),
            mean(rows.iter().map(|r| r.cost)).unwrap_or(0.0),
        );
    }
    // Corollary 1: on the same grid point, Algorithm 2 reaches the correct controller no later
    // and with |x| no larger than Algorithm 1. The pair of a run: the first Algorithm 1 run of
    // the same fault, value, onset, initial state and policy (a map, not a search: a cluster's
    // grid has millions of rows).
    fn key(r: &RunRow) -> (&str, &str, u64, &str, &str) {
        let onset = r.onset_s.to_bits();
        (&r.mode, &r.fault_value, onset, &r.x0, &r.policy)
    }
    let mut algorithm1: HashMap<_, &RunRow> = HashMap::new();
    for r in rows {
        if choice(r)? == Choice::Algorithm1 {
            algorithm1.entry(key(r)).or_insert(r);
        }
    }
    let mut pairs = 0;
    let mut later: Vec<(usize, usize)> = Vec::new();
    let mut larger = Vec::new();
    let mut by_policy: BTreeMap<String, (usize, usize, usize)> = Default::default();
    for a2 in rows {
        if choice(a2)? != Choice::Algorithm2 {
            continue;
        }
        let Some(a1) = algorithm1.get(&key(a2)) else {
            continue;
        };
        let (Some(x1), Some(x2)) = (a1.x_at_correct, a2.x_at_correct) else {
            continue;
        };
        let t_correct = |r: &RunRow| r.setting_time_s.unwrap_or(f64::INFINITY);
        pairs += 1;
        let entry = by_policy.entry(a2.policy.clone()).or_default();
        entry.0 += 1;
        if t_correct(a2) > t_correct(a1) + 1e-9 {
            later.push((a2.index, a1.index));
            entry.1 += 1;
        }
        if x2 > x1 + 1e-9 {
            larger.push((a2.index, a1.index, x2, x1));
            entry.2 += 1;
        }
    }
    let _ = writeln!(
        s,
        "\n## Corollary 1 (Algorithm 2 vs Algorithm 1 on the same grid point)\n"
    );
    let _ = writeln!(s, "{pairs} pairs where both reached the correct controller. Algorithm 2 set its last controller later in {} of them; |x| at the instant the correct controller was applied was larger under Algorithm 2 in {}.", later.len(), larger.len());
    let _ = writeln!(
        s,
        "\n| policy | pairs | Algorithm 2 later | Algorithm 2 larger abs(x) |\n|---|---|---|---|"
    );
    for (policy, (n, l, x)) in &by_policy {
        let _ = writeln!(s, "| {policy} | {n} | {l} | {x} |");
    }
    let _ = writeln!(s);
    for (i2, i1, x2, x1) in larger.iter().take(10) {
        let _ = writeln!(
            s,
            "- run {i2} (Algorithm 2) |x| = {x2:.4} vs run {i1} (Algorithm 1) |x| = {x1:.4}"
        );
    }
    Ok(s)
}

/// A campaign directory written: `runs.csv` (in grid order), then `summary.md` (the whole
/// grid only: a shard's summary would describe a slice), then `shard.json` last, so a
/// directory with `shard.json` is complete.
pub fn write_dir(dir: &Path, record: &ShardRecord, rows: &[RunRow]) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let shard_json = dir.join("shard.json");
    // A directory re-used for another run is incomplete until the new shard.json lands.
    let _ = std::fs::remove_file(&shard_json);
    campaign::write_runs(&dir.join("runs.csv"), rows).map_err(|e| e.to_string())?;
    let summary = dir.join("summary.md");
    if record.shards == 1 {
        std::fs::write(&summary, summary_md(record, rows)?)
            .map_err(|e| format!("{}: {e}", summary.display()))?;
    } else {
        let _ = std::fs::remove_file(&summary);
    }
    record.write(&shard_json).map_err(|e| e.to_string())
}

/// The shards in `dirs` joined into one campaign: the merged record (shard 0 of 1) and every
/// row in grid order. Refuses (naming the directories) a directory that is not a finished
/// campaign output, shards of different specs, shard counts or grids, duplicate and missing
/// shards, a run in a shard that does not hold it, and a run present twice or absent.
pub fn merge(dirs: &[PathBuf]) -> Result<(ShardRecord, Vec<RunRow>), String> {
    if dirs.is_empty() {
        return Err("merge: give the shards' directories".into());
    }
    let mut shards = Vec::new();
    for d in dirs {
        let path = d.join("shard.json");
        if !path.exists() {
            return Err(format!(
                "{}: no shard.json: not a campaign directory, or its shard did not finish",
                d.display()
            ));
        }
        shards.push((d, ShardRecord::read(&path).map_err(|e| e.to_string())?));
    }
    let (first_dir, first) = (&shards[0].0, shards[0].1.clone());
    for (d, r) in &shards[1..] {
        if r.spec_hash != first.spec_hash {
            return Err(format!(
                "{} is a shard of another spec (`{}`, spec hash {}) than {} (`{}`, spec hash {}): shards of one campaign share the spec and every file it loads",
                d.display(), r.campaign, r.spec_hash, first_dir.display(), first.campaign, first.spec_hash
            ));
        }
        if (r.shards, r.grid_size) != (first.shards, first.grid_size) {
            return Err(format!(
                "{} is shard {}/{} of a grid of {} runs, {} is {}/{} of {}: shards of one merge are cut the same way",
                d.display(), r.shard, r.shards, r.grid_size, first_dir.display(), first.shard, first.shards, first.grid_size
            ));
        }
    }
    let n = first.shards;
    let mut by_index: BTreeMap<usize, Vec<&PathBuf>> = BTreeMap::new();
    for (d, r) in &shards {
        by_index.entry(r.shard).or_default().push(d);
    }
    let duplicates: Vec<String> = by_index
        .iter()
        .filter(|(_, ds)| ds.len() > 1)
        .map(|(i, ds)| {
            let names: Vec<String> = ds.iter().map(|d| d.display().to_string()).collect();
            format!("shard {i}/{n} in {}", names.join(" and "))
        })
        .collect();
    if !duplicates.is_empty() {
        return Err(format!("duplicate shards: {}", duplicates.join("; ")));
    }
    let missing: Vec<String> = (0..n)
        .filter(|i| !by_index.contains_key(i))
        .map(|i| format!("{i}/{n}"))
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "missing shards: {} (of {n}; given {})",
            missing.join(", "),
            by_index
                .keys()
                .map(|i| format!("{i}/{n}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let mut rows: Vec<Option<(RunRow, &PathBuf)>> = vec![None; first.grid_size];
    let (mut wall_s, mut threads) = (0.0, 0);
    for (d, r) in &shards {
        let shard = Shard {
            index: r.shard,
            count: r.shards,
        };
        let path = d.join("runs.csv");
        let read = campaign::read_runs(&path).map_err(|e| e.to_string())?;
        if read.len() != r.runs || read.len() != shard.len(first.grid_size) {
            return Err(format!(
                "{}: {} runs, but shard.json says {} and shard {shard} of a grid of {} holds {}",
                path.display(),
                read.len(),
                r.runs,
                first.grid_size,
                shard.len(first.grid_size)
            ));
        }
        for row in read {
            let i = row.index;
            if i >= first.grid_size || !shard.holds(i) {
                return Err(format!(
                    "{}: run {i} does not belong to shard {shard} of a grid of {} runs",
                    path.display(),
                    first.grid_size
                ));
            }
            if let Some((_, other)) = &rows[i] {
                return Err(format!(
                    "run {i} is in {} and in {}: overlapping shards",
                    other.display(),
                    d.display()
                ));
            }
            rows[i] = Some((row, d));
        }
        wall_s += r.wall_s;
        threads = threads.max(r.threads);
    }
    let absent: Vec<usize> = (0..first.grid_size)
        .filter(|&i| rows[i].is_none())
        .collect();
    if let Some(&i) = absent.first() {
        return Err(format!(
            "{} of {} runs missing, the first run {i} (shard {}/{n})",
            absent.len(),
            first.grid_size,
            i % n
        ));
    }
    let rows: Vec<RunRow> = rows.into_iter().flatten().map(|(r, _)| r).collect();
    let record = ShardRecord {
        shard: 0,
        shards: 1,
        runs: rows.len(),
        wall_s,
        threads,
        merged_from: n,
        ..first
    };
    Ok((record, rows))
}

/// Default output directory of a campaign.
pub fn default_out<const N: usize, M: PlantFile<N>>(c: &Campaign<N, M>) -> PathBuf {
    PathBuf::from("runs").join(format!("campaign-{}", c.name))
}

#[cfg(test)]
mod tests {
    use super::Shard;

    #[test]
    fn shards_partition_every_grid() {
        for grid in [0usize, 1, 7, 50, 1708] {
            for count in 1..=9 {
                let shards: Vec<Shard> = (0..count).map(|index| Shard { index, count }).collect();
                let total: usize = shards.iter().map(|s| s.len(grid)).sum();
                assert_eq!(total, grid, "{grid} runs in {count} shards");
                for i in 0..grid {
                    assert_eq!(shards.iter().filter(|s| s.holds(i)).count(), 1);
                }
                for s in &shards {
                    assert_eq!(s.len(grid), (0..grid).filter(|&i| s.holds(i)).count());
                }
            }
        }
    }

    #[test]
    fn shard_parses_zero_based_and_refuses_the_rest() {
        assert_eq!("0/4".parse::<Shard>(), Ok(Shard { index: 0, count: 4 }));
        assert_eq!("3/4".parse::<Shard>(), Ok(Shard { index: 3, count: 4 }));
        assert_eq!(Shard { index: 3, count: 4 }.to_string(), "3/4");
        for (bad, why) in [
            ("4/4", "numbered from 0"),
            ("0/0", "at least 1"),
            ("4", "expected I/N"),
            ("a/4", "not a whole number"),
            ("-1/4", "not a whole number"),
            ("1/4/2", "not a whole number"),
        ] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains(why) && e.contains(bad), "{bad}: {e}");
        }
    }
}
