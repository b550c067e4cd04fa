//! `hil`: design the bank, compute dwell schedules, run scenarios.
//!
//! Exit codes: 0 success; 1 the command ran and found a failure (`design --check` differs, a
//! process of `hil run` failed); 2 bad input (arguments, configuration files); 3 `hil run`
//! finished but its budget verdict is FAIL (late ticks, latency; `--allow-fail` keeps 0);
//! 130 `hil run` was interrupted (SIGINT/SIGTERM) and stopped cleanly.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use hil::scenario::Scenario;
use hil::sim;
use hil::summary;
use plant_emulator::PlantConfig;
use serde::Deserialize;
use supervisor::design::{self, DesignSettings};
use supervisor::{dwell, Choice};

#[derive(Parser)]
#[command(
    name = "hil",
    version,
    about = "Supervisory fault-tolerant control: design, dwell, simulation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Design the controller bank from a plant file and write bank.toml.
    Design {
        #[arg(long, default_value = "config/plant.toml")]
        plant: PathBuf,
        #[arg(long, default_value = "config/design.toml")]
        settings: PathBuf,
        #[arg(long, default_value = "config/bank.toml")]
        out: PathBuf,
        /// Compare with the existing file instead of writing it (exit 1 if they differ).
        #[arg(long)]
        check: bool,
    },
    /// Dwell schedule of (14)/(17) for candidates tried in a given order.
    Dwell {
        /// M: controllers in the bank.
        #[arg(long, allow_negative_numbers = true)]
        controllers: i64,
        #[arg(long)]
        beta: f64,
        #[arg(long, default_value_t = 1.0)]
        chi: f64,
        /// Growth rates m of the candidates in the order tried, comma separated.
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        rates: Vec<f64>,
        /// Detection time t_fd [s].
        #[arg(long, default_value_t = 0.0)]
        start: f64,
        #[arg(long)]
        json: bool,
    },
    /// Run a scenario through the three processes (plant emulator, controller bank,
    /// supervisor) over iceoryx2; writes the run directory (summary.json with the budget
    /// verdict, trajectory.csv, one .hlog and .json per process).
    Run(RunArgs),
    /// Render a run directory (or several, DIR or DIR=LABEL) as the paper's Fig. 2 (V of the
    /// active controller and the threshold), Fig. 3 (the four states, every run on one set of
    /// axes) and the active controller over time, in SVG and PNG.
    Plot {
        #[arg(required = true)]
        runs: Vec<String>,
        /// Output directory (default: the first run's directory).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run a scenario under Algorithm 1, Algorithm 2 and the standard FI baseline, and plot
    /// the three side by side.
    Compare {
        scenario: PathBuf,
        /// Output directory (default runs/compare-<scenario>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run a campaign grid in the deterministic simulator, in parallel.
    Campaign {
        spec: PathBuf,
        /// Output directory (default runs/campaign-<name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: the machine's cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Run a scenario on a simulated clock; writes summary.json and trajectory.csv.
    Sim {
        scenario: PathBuf,
        /// Override the scenario's strategy: 1 (Algorithm 1), 2 (Algorithm 2) or fi (the
        /// standard fault-isolation baseline).
        #[arg(long, value_parser = ["1", "2", "fi"])]
        algorithm: Option<String>,
        /// Output directory (default runs/<scenario>-<strategy>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Create a key file for the udp drive link (`[runtime.drive] key_file`): 32 random
    /// bytes as 64 hex digits, mode 0600; never overwrites. Copy it to the drive.
    DriveKey { file: PathBuf },
}

/// `hil run`.
#[derive(clap::Args, Debug)]
struct RunArgs {
    scenario: PathBuf,
    /// lockstep (deterministic, no wall clock) or realtime (the scenario's default).
    #[arg(long)]
    mode: Option<String>,
    /// Loop rate [Hz], 100..=20000.
    #[arg(long)]
    rate: Option<f64>,
    /// Output directory (default runs/<scenario>-<mode>-<run id>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// How processes wait for peers: spin, yield, event, hybrid[:ns], window[:lead ns].
    #[arg(long)]
    wait: Option<String>,
    /// Scheduling of the three cyclic threads: fifo (SCHED_FIFO at --priority) or other.
    #[arg(long, value_parser = ["fifo", "other"])]
    sched: Option<String>,
    /// SCHED_FIFO priority of the three cyclic threads (1..=99) with --sched fifo.
    #[arg(long)]
    priority: Option<i32>,
    /// Override the scenario's duration [s].
    #[arg(long)]
    duration: Option<f64>,
    /// Cores of plant, bank and supervisor, e.g. 0,0,0 or 0,1,1.
    #[arg(long, value_delimiter = ',')]
    cores: Option<Vec<usize>>,
    /// Use this run id (the processes' iceoryx2 prefix) instead of a fresh one.
    #[arg(long)]
    run_id: Option<String>,
    /// When a process dies, keep the others running (their own fault handling decides).
    #[arg(long)]
    keep_going: bool,
    /// Exit 0 even when the budget verdict FAILs (exploratory runs); the verdict is still
    /// printed and recorded.
    #[arg(long)]
    allow_fail: bool,
    /// Skip the shadow simulation after a real-time run.
    #[arg(long)]
    no_shadow: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Design {
            plant,
            settings,
            out,
            check,
        } => cmd_design(&plant, &settings, &out, check),
        Command::Dwell {
            controllers,
            beta,
            chi,
            rates,
            start,
            json,
        } => cmd_dwell(controllers, beta, chi, &rates, start, json),
        Command::Sim {
            scenario,
            algorithm,
            out,
        } => cmd_sim(&scenario, algorithm.as_deref(), out),
        Command::Plot { runs, out } => cmd_plot(&runs, out),
        Command::DriveKey { file } => runtime::drive::session::write_key(&file)
            .map(|_| ExitCode::SUCCESS)
            .map_err(|e| format!("{}: {e}", file.display())),
        Command::Compare { scenario, out } => cmd_compare(&scenario, out),
        Command::Campaign { spec, out, threads } => cmd_campaign(&spec, out, threads),
        Command::Run(args) => cmd_run(args),
    };
    match result {
        Ok(code) => code,
        Err(msg) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SettingsFile {
    design: DesignSettings,
}

fn cmd_design(
    plant_path: &Path,
    settings_path: &Path,
    out: &Path,
    check: bool,
) -> Result<ExitCode, String> {
    let (file, src) =
        runtime::config::load::<SettingsFile>(settings_path).map_err(|e| e.to_string())?;
    if let Err((key, msg)) = file.design.validate() {
        return Err(src.error(&format!("design.{key}"), msg).to_string());
    }
    // The plant file names its model; the design is monomorphized per model.
    let label = plant_path.display().to_string();
    let designed = |e: design::DesignError| format!("{}: {e}", settings_path.display());
    match plant_emulator::config::model_of(plant_path).map_err(|e| e.to_string())? {
        plant_emulator::PlantKind::FlexibleJoint => {
            let plant = PlantConfig::load(plant_path).map_err(|e| e.to_string())?;
            let bank = design::design(&plant, &label, &file.design).map_err(designed)?;
            report_design(&bank, out, check)
        }
        plant_emulator::PlantKind::TwoMass => {
            let plant = plant_emulator::two_mass::TwoMassConfig::load(plant_path)
                .map_err(|e| e.to_string())?;
            let bank = design::design(&plant, &label, &file.design).map_err(designed)?;
            report_design(&bank, out, check)
        }
    }
}

/// Prints a designed bank's certificates and writes it to `out` (or checks `out` equals it).
fn report_design<const N: usize>(
    bank: &supervisor::Bank<N>,
    out: &Path,
    check: bool,
) -> Result<ExitCode, String> {
    let text = bank.to_toml();
    println!(
        "{:<4} {:<20} {:>9} {:>9} {:>9} {:>11}",
        "ctrl", "mode", "decay l", "growth m", "prune n", "gamma"
    );
    for c in &bank.controllers {
        let k = &c.certificate;
        println!(
            "{:<4} {:<20} {:>9.4} {:>9.4} {:>9.4} {:>11.3e}",
            c.name, c.mode, k.decay, k.growth, k.prune, k.gamma
        );
    }
    let max_growth = bank
        .controllers
        .iter()
        .map(|c| c.certificate.growth)
        .fold(0.0, f64::max);
    if let Some((tau, s)) = dwell::shortest_dwell(bank.len(), bank.beta, bank.chi, max_growth) {
        println!(
            "beta = {}, chi = {}; shortest dwell {:.6} s (step s = {s}): loop rate >= {:.0} Hz",
            bank.beta,
            bank.chi,
            tau,
            (1.0 / tau).ceil()
        );
    }
    if check {
        let existing =
            std::fs::read_to_string(out).map_err(|e| format!("{}: {e}", out.display()))?;
        if existing == text {
            println!("{} is up to date", out.display());
            return Ok(ExitCode::SUCCESS);
        }
        eprintln!(
            "{} differs from a fresh design; run `hil design` to regenerate it",
            out.display()
        );
        return Ok(ExitCode::from(1));
    }
    std::fs::write(out, &text).map_err(|e| format!("{}: {e}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn cmd_dwell(
    m: i64,
    beta: f64,
    chi: f64,
    rates: &[f64],
    start: f64,
    json: bool,
) -> Result<ExitCode, String> {
    if m <= 0 {
        return Err(format!(
            "--controllers must be a positive number of controllers, got {m}"
        ));
    }
    if !start.is_finite() {
        return Err(format!("--start must be a finite time, got {start}"));
    }
    let plan = dwell::plan(m as usize, beta, chi, rates, start).map_err(|e| e.to_string())?;
    if json {
        let steps: Vec<serde_json::Value> = plan
            .steps
            .iter()
            .map(|s| serde_json::json!({"step": s.step, "rate": s.rate, "budget": s.budget, "dwell_s": s.dwell, "start_s": s.start}))
            .collect();
        let v = serde_json::json!({"controllers": m, "beta": beta, "chi": chi, "steps": steps, "final_start_s": plan.final_start});
        println!("{}", serde_json::to_string_pretty(&v).expect("plain JSON"));
        return Ok(ExitCode::SUCCESS);
    }
    println!("M = {m}, beta = {beta}, chi = {chi}, detection at t = {start} s");
    println!(
        "{:>4} {:>10} {:>12} {:>10} {:>12}",
        "s", "rate m", "bound B_s", "dwell [s]", "applied at"
    );
    for s in &plan.steps {
        let b = s
            .budget
            .map_or("unbounded".to_string(), |b| format!("{b:.4}"));
        let d = s.dwell.map_or("none".to_string(), |d| format!("{d:.4}"));
        println!(
            "{:>4} {:>10.4} {:>12} {:>10} {:>12.4}",
            s.step, s.rate, b, d, s.start
        );
    }
    if plan.steps.last().is_some_and(|s| s.dwell.is_some()) {
        println!("next candidate applied for t >= {:.4} s", plan.final_start);
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_sim(path: &Path, algorithm: Option<&str>, out: Option<PathBuf>) -> Result<ExitCode, String> {
    let scenario = Scenario::load(path).map_err(|e| e.to_string())?;
    let choice = algorithm.map(|a| a.parse::<Choice>()).transpose()?;
    let mut rows = Vec::with_capacity(scenario.ticks() as usize);
    let summary = sim::run(&scenario, choice, &mut rows);
    let dir = out
        .unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}", scenario.name, summary.strategy)));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    summary
        .write(&dir.join("summary.json"))
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    summary::write_csv(
        &dir.join("trajectory.csv"),
        &rows,
        scenario.bank.len(),
        scenario.record_every(),
    )
    .map_err(|e| format!("{}: {e}", dir.display()))?;
    print_summary(&summary);
    let every = scenario.record_every();
    println!(
        "wrote {}/summary.json and trajectory.csv ({} rows{})",
        dir.display(),
        rows.iter()
            .filter(|r| summary::keep_row(r.tick, every))
            .count(),
        if every > 1 {
            format!(", every {every}th of {} ticks", rows.len())
        } else {
            String::new()
        }
    );
    Ok(ExitCode::SUCCESS)
}

fn print_summary(s: &summary::Summary) {
    println!(
        "scenario {} | {} | policy {} | {} Hz, {} ticks",
        s.scenario, s.strategy, s.policy, s.rate_hz, s.ticks
    );
    match &s.fault {
        Some(f) => println!(
            "fault: mode {} ({}) {:?} at {} s",
            f.mode, f.name, f.value, f.onset_s
        ),
        None => println!("fault: none"),
    }
    match s.detection_time_s {
        Some(t) => println!("detected at {t:.4} s ({} detection(s))", s.detections),
        None => println!("no detection"),
    }
    for w in &s.switches {
        let d = w.dwell_s.map_or("-".to_string(), |d| format!("{d:.4} s"));
        println!(
            "  {:>8.4} s  {:<4} {:<15} dwell {d}",
            w.time_s, w.controller, w.why
        );
    }
    let settle = s
        .settle_time_s
        .map_or("never".to_string(), |t| format!("{t:.3} s"));
    println!(
        "final {} (matches fault: {}), max|x| after onset {:.4?}, settled {settle}",
        s.final_controller, s.final_controller_matches_fault, s.max_abs_state
    );
}

fn cmd_run(a: RunArgs) -> Result<ExitCode, String> {
    let cores = match a.cores {
        None => None,
        Some(c) if c.len() == 3 => Some([c[0], c[1], c[2]]),
        Some(c) => {
            return Err(format!(
                "--cores needs three cores (plant, bank, supervisor), got {}",
                c.len()
            ))
        }
    };
    let req = hil::launch::RunRequest {
        scenario: a.scenario,
        mode: a.mode,
        rate: a.rate,
        out: a.out,
        wait: a.wait,
        sched: a.sched,
        priority: a.priority,
        duration: a.duration,
        cores,
        bin_dir: None,
        progress: true,
        run_id: a.run_id,
        keep_going: a.keep_going,
        shadow: !a.no_shadow,
    };
    let outcome = hil::launch::run(&req)?;
    println!("run {} -> {}", outcome.run_id, outcome.dir.display());
    if let Some(v) = &outcome.verdict {
        hil::verdict::print(v);
    }
    if let Ok(text) = std::fs::read_to_string(outcome.dir.join("summary.json")) {
        if let Ok(s) = serde_json::from_str::<summary::Summary>(&text) {
            print_summary(&s);
        }
    }
    if let Some(sh) = &outcome.shadow {
        match (&sh.first_divergence_tick, &sh.cause) {
            (None, _) => println!(
                "shadow simulation: equivalent ({} rows compared)",
                sh.rows_compared
            ),
            (Some(k), Some(c)) => println!(
                "shadow simulation: diverges at tick {k} ({c}); the replay ends on {}",
                sh.replay_final_controller
            ),
            (Some(k), None) => println!("shadow simulation: diverges at tick {k}"),
        }
    }
    if outcome.interrupted {
        eprintln!(
            "hil run: interrupted; the telemetry up to the stop is in {}",
            outcome.dir.display()
        );
        return Ok(ExitCode::from(130));
    }
    if !outcome.ok() {
        return Ok(ExitCode::from(1));
    }
    let failed = outcome
        .verdict
        .as_ref()
        .is_some_and(|v| v.verdict == "FAIL");
    Ok(if failed && !a.allow_fail {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

fn cmd_plot(runs: &[String], out: Option<PathBuf>) -> Result<ExitCode, String> {
    let mut loaded = Vec::new();
    for r in runs {
        let (dir, label) = match r.split_once('=') {
            Some((d, l)) => (d, Some(l)),
            None => (r.as_str(), None),
        };
        let run = plot::Run::load(dir).map_err(|e| e.to_string())?;
        loaded.push(match label {
            Some(l) => run.with_label(l),
            None => run,
        });
    }
    let out = out.unwrap_or_else(|| PathBuf::from(runs[0].split('=').next().unwrap_or(".")));
    let files = plot::all(&loaded, &out).map_err(|e| e.to_string())?;
    for f in &files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_compare(path: &Path, out: Option<PathBuf>) -> Result<ExitCode, String> {
    let scenario = Scenario::load(path).map_err(|e| e.to_string())?;
    let dir = out.unwrap_or_else(|| PathBuf::from(format!("runs/compare-{}", scenario.name)));
    let mut runs = Vec::new();
    println!("| strategy | detection [s] | switching sequence | final | set at [s] | peak abs(x) after onset | settle [s] |");
    println!("|---|---|---|---|---|---|---|");
    for choice in Choice::ALL {
        let mut rows = Vec::with_capacity(scenario.ticks() as usize);
        let s = sim::run(&scenario, Some(choice), &mut rows);
        let sub = dir.join(choice.as_str());
        std::fs::create_dir_all(&sub).map_err(|e| format!("{}: {e}", sub.display()))?;
        s.write(&sub.join("summary.json"))
            .map_err(|e| e.to_string())?;
        summary::write_csv(
            &sub.join("trajectory.csv"),
            &rows,
            scenario.bank.len(),
            scenario.record_every(),
        )
        .map_err(|e| e.to_string())?;
        let seq: Vec<String> = s
            .switches
            .iter()
            .map(|w| {
                let mark = match w.why.as_str() {
                    "pruned" => "✗",
                    "accepted" => "✓",
                    _ => "",
                };
                format!("{}{mark}@{:.3}", w.controller, w.time_s)
            })
            .collect();
        let peak = s
            .max_abs_state
            .iter()
            .map(|v| format!("{v:.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        println!(
            "| {} | {} | {} | {} | {} | {peak} | {} |",
            choice.label(),
            s.detection_time_s
                .map_or("none".into(), |t| format!("{t:.3}")),
            if seq.is_empty() {
                "—".into()
            } else {
                seq.join(" → ")
            },
            s.final_controller,
            s.switches
                .last()
                .map_or("—".into(), |w| format!("{:.3}", w.time_s)),
            s.settle_time_s
                .map_or("never".into(), |t| format!("{t:.2}")),
        );
        runs.push(
            plot::Run::load(&sub)
                .map_err(|e| e.to_string())?
                .with_label(choice.label()),
        );
    }
    let files = plot::all(&runs, &dir).map_err(|e| e.to_string())?;
    println!("wrote {} figure files in {}", files.len(), dir.display());
    Ok(ExitCode::SUCCESS)
}

fn cmd_campaign(
    spec: &Path,
    out: Option<PathBuf>,
    threads: Option<usize>,
) -> Result<ExitCode, String> {
    let c = hil::campaign::Campaign::load(spec).map_err(|e| e.to_string())?;
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let dir = out.unwrap_or_else(|| hil::campaign::default_out(&c));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    eprintln!(
        "campaign {}: {} runs on {threads} threads",
        c.name,
        c.points.len()
    );
    let t0 = std::time::Instant::now();
    let last = std::sync::atomic::AtomicUsize::new(0);
    let outcomes = c.run(threads, &|done, total| {
        use std::io::Write;
        let step = (total / 50).max(1);
        if done == total || done - last.load(std::sync::atomic::Ordering::Relaxed) >= step {
            last.store(done, std::sync::atomic::Ordering::Relaxed);
            let w = 40 * done / total;
            eprint!(
                "\r  [{}{}] {done}/{total}",
                "#".repeat(w),
                " ".repeat(40 - w)
            );
            let _ = std::io::stderr().flush();
        }
    })?;
    eprintln!();
    let wall = t0.elapsed().as_secs_f64();
    hil::campaign::write_csv(&dir.join("runs.csv"), &outcomes).map_err(|e| e.to_string())?;
    let md = hil::campaign::summary_md(&c, &outcomes, wall, threads);
    std::fs::write(dir.join("summary.md"), &md).map_err(|e| e.to_string())?;
    println!("{md}");
    println!("wrote {}/runs.csv and summary.md", dir.display());
    Ok(ExitCode::SUCCESS)
}
