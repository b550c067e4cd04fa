//! `bench sim`: what one simulated tick costs.
//!
//! * Throughput: whole ticks (plant RK4, every candidate torque, supervisor step) through
//!   `hil::sim::run(.., &mut Discard)`; each scenario runs repeatedly for its share of the wall
//!   budget, in 5 repetitions, and the median ticks/s is reported.
//! * `Supervisor::step` alone, replayed on the trajectory the simulation recorded (states `x_k`
//!   and candidate torques `-K_i x_k`; a fresh supervisor per replay takes the same decisions):
//!   - every call timed with its own `Instant::now()` pair into a histogram, split into
//!     detector-only ticks (no event) and ticks with a switching decision (events non-empty);
//!   - batches of 1000 consecutive steps for a mean free of timer overhead;
//!   - for the split of the mean: batches of 1000 `(clone the supervisor just before tick k,
//!     step it)` minus batches of 1000 clones alone, over the event ticks and over sampled
//!     detector-only ticks;
//!   - empty `Instant::now()` pairs timed the same way, so the reader can subtract.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use hil::scenario::Scenario;
use hil::sim::{Discard, Row};
use nalgebra::{RowVector4, Vector4};
use supervisor::{Supervisor, MAX_CONTROLLERS};

use crate::machine::{self, Machine};
use crate::stats::{self, fmt_rate, median, Summary};
use crate::Opts;

/// Steps per timed batch.
const BATCH: usize = 1000;
/// Repetitions of the throughput measurement (the median is reported).
const REPS: usize = 5;
/// Detector-only ticks sampled for the by-difference mean.
const DETECTOR_SAMPLES: usize = 8;

/// Wall-time shares of the run [s], all scenarios together.
struct Budget {
    throughput: f64,
    individual: f64,
    batch: f64,
    by_difference: f64,
    timer: f64,
}

impl Budget {
    fn new(quick: bool) -> Budget {
        if quick {
            Budget {
                throughput: 0.1,
                individual: 0.04,
                batch: 0.03,
                by_difference: 0.02,
                timer: 0.01,
            }
        } else {
            Budget {
                throughput: 2.0,
                individual: 1.0,
                batch: 0.5,
                by_difference: 0.4,
                timer: 0.2,
            }
        }
    }
}

/// The scenarios measured when none is given.
fn default_scenarios() -> Result<Vec<PathBuf>, String> {
    let dir = [
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/scenarios")),
        Path::new("config/scenarios"),
    ]
    .into_iter()
    .find(|d| d.is_dir())
    .ok_or("no config/scenarios directory found (give --scenario FILE)")?;
    let wanted: Vec<PathBuf> = ["paper-case1.toml", "demo-case2-switching.toml"]
        .iter()
        .map(|f| dir.join(f))
        .collect();
    if wanted.iter().all(|p| p.is_file()) {
        return Ok(wanted);
    }
    let mut all: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    all.sort();
    if all.is_empty() {
        return Err(format!("no *.toml in {}", dir.display()));
    }
    Ok(all)
}

/// Simulated ticks per second: median of [`REPS`] repetitions within `budget`.
struct Throughput {
    runs_per_rep: u64,
    reps: Vec<f64>,
    median: f64,
}

fn throughput(scenario: &Scenario, budget: f64) -> Throughput {
    let ticks = scenario.ticks();
    let t = Instant::now();
    black_box(hil::sim::run(scenario, None, &mut Discard));
    let one = t.elapsed().as_secs_f64().max(1e-9);
    let runs_per_rep = ((budget / REPS as f64) / one).floor().max(1.0) as u64;
    let reps: Vec<f64> = (0..REPS)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..runs_per_rep {
                black_box(hil::sim::run(black_box(scenario), None, &mut Discard));
            }
            (runs_per_rep * ticks) as f64 / t.elapsed().as_secs_f64()
        })
        .collect();
    let median = median(&reps);
    Throughput {
        runs_per_rep,
        reps,
        median,
    }
}

/// The recorded inputs of every tick.
struct Replay {
    m: usize,
    xs: Vec<Vector4<f64>>,
    candidates: Vec<[f64; MAX_CONTROLLERS]>,
    /// Active controller after each tick, as the simulation decided.
    active: Vec<usize>,
}

fn record(scenario: &Scenario) -> Replay {
    let mut rows: Vec<Row> = Vec::new();
    hil::sim::run(scenario, None, &mut rows);
    let m = scenario.bank.len();
    let gains: Vec<RowVector4<f64>> = scenario.bank.controllers.iter().map(|c| c.gain).collect();
    let xs: Vec<Vector4<f64>> = rows.iter().map(|r| Vector4::from(r.x)).collect();
    let candidates = xs
        .iter()
        .map(|x| {
            let mut c = [0.0; MAX_CONTROLLERS];
            supervisor::algorithm::candidate_torques(&gains, x, &mut c[..m]);
            c
        })
        .collect();
    Replay {
        m,
        xs,
        candidates,
        active: rows.iter().map(|r| r.active).collect(),
    }
}

fn new_supervisor(scenario: &Scenario) -> Supervisor {
    Supervisor::new(&scenario.bank, scenario.supervisor)
        .expect("validated when the scenario was loaded")
}

/// Per-step means [ns] of batches of [`BATCH`] consecutive steps.
struct BatchMean {
    /// Median over the batches: robust to a preemption landing in one of them.
    median: f64,
    /// Total time over total steps, every batch included.
    overall: f64,
    batches: usize,
}

fn batch_mean(scenario: &Scenario, r: &Replay, budget: f64) -> BatchMean {
    let deadline = Instant::now() + Duration::from_secs_f64(budget);
    let (mut ns, mut steps) = (0u128, 0usize);
    let mut means = Vec::new();
    loop {
        let mut sup = new_supervisor(scenario);
        for start in (0..r.xs.len()).step_by(BATCH) {
            let end = (start + BATCH).min(r.xs.len());
            let t = Instant::now();
            for k in start..end {
                let d = sup.tick(black_box(&r.xs[k]), black_box(&r.candidates[k][..r.m]));
                black_box((d.active, d.events.len()));
            }
            let batch = t.elapsed().as_nanos();
            ns += batch;
            steps += end - start;
            if end - start == BATCH {
                means.push(batch as f64 / BATCH as f64);
            }
        }
        if Instant::now() >= deadline {
            let overall = ns as f64 / steps as f64;
            let median = if means.is_empty() {
                overall
            } else {
                median(&means)
            };
            return BatchMean {
                median,
                overall,
                batches: means.len(),
            };
        }
    }
}

/// Individually timed steps.
struct Individual {
    all: Histogram<u64>,
    detector: Histogram<u64>,
    switching: Histogram<u64>,
    /// Ticks whose decision carried events.
    event_ticks: Vec<usize>,
    replays: u64,
}

fn individual(scenario: &Scenario, r: &Replay, budget: f64) -> Result<Individual, String> {
    let mut out = Individual {
        all: stats::histogram(),
        detector: stats::histogram(),
        switching: stats::histogram(),
        event_ticks: Vec::new(),
        replays: 0,
    };
    let deadline = Instant::now() + Duration::from_secs_f64(budget);
    loop {
        let mut sup = new_supervisor(scenario);
        let first = out.replays == 0;
        for k in 0..r.xs.len() {
            let t0 = Instant::now();
            let d = sup.tick(black_box(&r.xs[k]), black_box(&r.candidates[k][..r.m]));
            let (active, events) = black_box((d.active, d.events.len()));
            let ns = t0.elapsed().as_nanos() as u64;
            out.all.saturating_record(ns);
            if events == 0 {
                out.detector.saturating_record(ns);
            } else {
                out.switching.saturating_record(ns);
            }
            if first {
                if active != r.active[k] {
                    return Err(format!(
                        "{}: the replay chose u{} at tick {k} where the simulation chose u{}",
                        scenario.name,
                        active + 1,
                        r.active[k] + 1
                    ));
                }
                if events > 0 {
                    out.event_ticks.push(k);
                }
            }
        }
        out.replays += 1;
        if Instant::now() >= deadline {
            return Ok(out);
        }
    }
}

/// Mean [ns] of the step at `ticks`, by difference: batches of (clone + step) minus batches of
/// clones of the supervisor state just before that tick; the median over (tick, round) pairs.
fn by_difference(scenario: &Scenario, r: &Replay, ticks: &[usize], budget: f64) -> Option<f64> {
    if ticks.is_empty() {
        return None;
    }
    let mut snapshots = Vec::with_capacity(ticks.len());
    let mut sup = new_supervisor(scenario);
    for k in 0..=*ticks.iter().max().unwrap() {
        if ticks.contains(&k) {
            snapshots.push((k, sup.clone()));
        }
        sup.tick(&r.xs[k], &r.candidates[k][..r.m]);
    }
    let deadline = Instant::now() + Duration::from_secs_f64(budget);
    let mut diffs = Vec::new();
    loop {
        for (k, snap) in &snapshots {
            let (x, c) = (&r.xs[*k], &r.candidates[*k][..r.m]);
            let t = Instant::now();
            for _ in 0..BATCH {
                let mut s = black_box(snap).clone();
                let d = s.tick(black_box(x), black_box(c));
                black_box((d.active, d.events.len()));
            }
            let with_step = t.elapsed().as_nanos() as f64;
            let t = Instant::now();
            for _ in 0..BATCH {
                let s = black_box(snap).clone();
                black_box(&s);
            }
            let clone_only = t.elapsed().as_nanos() as f64;
            diffs.push((with_step - clone_only) / BATCH as f64);
        }
        if Instant::now() >= deadline {
            return Some(median(&diffs));
        }
    }
}

/// Empty `Instant::now()` pairs, timed like a step: the floor under every individual sample.
fn timer_overhead(budget: f64) -> Summary {
    let mut h = stats::histogram();
    let deadline = Instant::now() + Duration::from_secs_f64(budget);
    loop {
        for _ in 0..BATCH {
            let t0 = Instant::now();
            let ns = black_box(t0).elapsed().as_nanos() as u64;
            h.saturating_record(ns);
        }
        if Instant::now() >= deadline {
            return Summary::of(&h).expect("samples were recorded");
        }
    }
}

/// Everything measured for one scenario.
struct Measured {
    name: String,
    path: PathBuf,
    ticks: u64,
    event_ticks: usize,
    replays: u64,
    sim: Throughput,
    all: Summary,
    all_mean: BatchMean,
    detector: Option<Summary>,
    detector_mean: Option<f64>,
    switching: Option<Summary>,
    switching_mean: Option<f64>,
}

fn measure(scenario: &Scenario, path: &Path, b: &Budget, n: f64) -> Result<Measured, String> {
    let sim = throughput(scenario, b.throughput / n);
    let replay = record(scenario);
    let ind = individual(scenario, &replay, b.individual / n)?;
    let all_mean = batch_mean(scenario, &replay, b.batch / n);
    let detector_ticks: Vec<usize> = {
        let len = replay.xs.len();
        (0..DETECTOR_SAMPLES)
            .map(|j| (1 + j * len / DETECTOR_SAMPLES).min(len - 1))
            .filter(|k| !ind.event_ticks.contains(k))
            .collect()
    };
    let detector_mean = by_difference(
        scenario,
        &replay,
        &detector_ticks,
        b.by_difference / (2.0 * n),
    );
    let switching_mean = by_difference(
        scenario,
        &replay,
        &ind.event_ticks,
        b.by_difference / (2.0 * n),
    );
    Ok(Measured {
        name: scenario.name.clone(),
        path: path.to_path_buf(),
        ticks: scenario.ticks(),
        event_ticks: ind.event_ticks.len(),
        replays: ind.replays,
        sim,
        all: Summary::of(&ind.all).ok_or("empty trajectory")?,
        all_mean,
        detector: Summary::of(&ind.detector),
        detector_mean,
        switching: Summary::of(&ind.switching),
        switching_mean,
    })
}

pub fn main(opts: &Opts) -> Result<(), String> {
    // Detected before pinning, so `available` counts the CPUs of the process, not the pin.
    let machine = Machine::detect(opts.core);
    if let Some(core) = opts.core {
        machine::pin(core)?;
    }
    let paths = if opts.scenarios.is_empty() {
        default_scenarios()?
    } else {
        opts.scenarios.clone()
    };
    let scenarios = paths
        .iter()
        .map(|p| Scenario::load(p).map_err(|e| e.to_string()))
        .collect::<Result<Vec<Scenario>, String>>()?;
    let budget = Budget::new(opts.quick);
    let started = Instant::now();
    let n = scenarios.len() as f64;
    let measured = scenarios
        .iter()
        .zip(&paths)
        .map(|(s, p)| measure(s, p, &budget, n))
        .collect::<Result<Vec<Measured>, String>>()?;
    let timer = timer_overhead(budget.timer);
    let wall = started.elapsed().as_secs_f64();

    print!("{}", table(&machine, &measured, &timer, opts.quick, wall));
    let json = json(&machine, &measured, &timer, opts.quick, wall);
    std::fs::create_dir_all(&opts.out).map_err(|e| format!("{}: {e}", opts.out.display()))?;
    let file = opts.out.join("sim.json");
    let text = serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?;
    std::fs::write(&file, text + "\n").map_err(|e| format!("{}: {e}", file.display()))?;
    println!("\nfigures written to {}", file.display());
    Ok(())
}

fn cells(s: Option<&Summary>, mean: Option<f64>) -> String {
    let mean = mean
        .map(|m| format!("{m:.1}"))
        .unwrap_or_else(|| "–".into());
    match s {
        Some(s) => format!(
            "{} | {} | {} | {} | {} | {} | {mean}",
            s.samples, s.p50, s.p90, s.p99, s.p999, s.max
        ),
        None => format!("0 | – | – | – | – | – | {mean}"),
    }
}

fn table(
    machine: &Machine,
    measured: &[Measured],
    timer: &Summary,
    quick: bool,
    wall: f64,
) -> String {
    let mut t = String::new();
    t += &format!("## bench sim{}\n\n", if quick { " (--quick)" } else { "" });
    t += &format!("Machine: {}.\n\n", machine.describe());
    t += "| scenario | ticks/run | sim ticks/s (median of 5) | Supervisor::step ticks | samples | p50 ns | p90 ns | p99 ns | p99.9 ns | max ns | mean ns (batch) |\n";
    t += "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|\n";
    for m in measured {
        t += &format!(
            "| {} | {} | {} | all | {} |\n",
            m.name,
            m.ticks,
            fmt_rate(m.sim.median),
            cells(Some(&m.all), Some(m.all_mean.median))
        );
        t += &format!(
            "| | | | detector only | {} |\n",
            cells(m.detector.as_ref(), m.detector_mean)
        );
        t += &format!(
            "| | {} event ticks | | switching decision | {} |\n",
            m.event_ticks,
            cells(m.switching.as_ref(), m.switching_mean)
        );
    }
    t += &format!(
        "| `Instant::now()` pair | | | (timer overhead) | {} |\n",
        cells(Some(timer), Some(timer.mean))
    );
    t += &format!(
        "\nsim ticks/s: whole ticks (plant RK4 + all candidate torques + supervisor) through `hil::sim::run`, \
         {REPS} repetitions of back-to-back runs. Percentiles: each `step` timed with its own `Instant::now()` pair \
         (includes the timer overhead of the last row; subtract it). mean (batch): `all` the median over batches of \
         {BATCH} consecutive steps of their mean; `detector only` and `switching decision` the median of [batch of {BATCH} \
         (clone of the state just before such a tick + step) minus batch of {BATCH} clones alone] / {BATCH}; timer row: \
         mean of the pairs. Wall time {wall:.2} s.\n"
    );
    t
}

fn json(
    machine: &Machine,
    measured: &[Measured],
    timer: &Summary,
    quick: bool,
    wall: f64,
) -> serde_json::Value {
    let with_mean = |s: Option<&Summary>, mean: Option<f64>| {
        let mut v = s
            .map(Summary::json)
            .unwrap_or_else(|| serde_json::json!({ "samples": 0 }));
        v["mean_batch_ns"] = serde_json::json!(mean);
        v
    };
    let scenarios: Vec<serde_json::Value> = measured
        .iter()
        .map(|m| {
            let mut all = with_mean(Some(&m.all), Some(m.all_mean.median));
            all["mean_batch_overall_ns"] = serde_json::json!(m.all_mean.overall);
            all["batches"] = serde_json::json!(m.all_mean.batches);
            serde_json::json!({
                "name": m.name,
                "path": m.path.display().to_string(),
                "ticks_per_run": m.ticks,
                "event_ticks_per_run": m.event_ticks,
                "sim": {
                    "ticks_per_s_median": m.sim.median,
                    "ns_per_tick_median": 1e9 / m.sim.median,
                    "ticks_per_s_repetitions": m.sim.reps,
                    "runs_per_repetition": m.sim.runs_per_rep,
                },
                "supervisor_step": {
                    "replays": m.replays,
                    "all": all,
                    "detector_only": with_mean(m.detector.as_ref(), m.detector_mean),
                    "switching_decision": with_mean(m.switching.as_ref(), m.switching_mean),
                },
            })
        })
        .collect();
    serde_json::json!({
        "bench": "sim",
        "quick": quick,
        "machine": machine.json(),
        "batch_size": BATCH,
        "wall_s": wall,
        "timer_overhead_instant_pair": timer.json(),
        "scenarios": scenarios,
        "notes": "percentiles include the Instant::now() pair overhead (timer_overhead_instant_pair); \
                  mean_batch_ns of `all` is the median of the per-step means of batches of consecutive steps \
                  (mean_batch_overall_ns: total time / total steps); of detector_only and switching_decision \
                  the median of (batch of clone + step minus batch of clones) / batch_size",
    })
}
