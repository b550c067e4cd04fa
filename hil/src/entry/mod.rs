//! The one entry point of the three process binaries (`plant-emulator`, `controller-bank`,
//! `supervisor`): [`main`] takes the role, and does for each what they share: the parent-death
//! signal (lifeline), the command line ([`ProcessArgs`]), loading the scenario with the
//! launcher's overrides, real-time setup, the ports, the per-process report
//! (`<process>.json` next to `<process>.hlog` in the run directory), error printing and the
//! exit code. What differs per role is in [`plant`], [`bank`] and [`supervisor`]: which node
//! cycle runs and what its end-of-run line says. The cycles themselves are
//! `plant-emulator/src/process.rs`, `supervisor/src/process/{bank,supervise}.rs`.
//!
//! Exit codes of the process binaries: 0 the loop ended normally; 1 it failed (a peer gone,
//! an I/O error: the message says which, and `<process>.json` keeps the counters); 2 bad
//! input (arguments, the scenario and its files) before anything started.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use protocol::timing::{Mode, Timing};
use runtime::clock::monotonic_ns;
use runtime::ports::{Ports, RunId};
use runtime::telemetry::{HlogWriter, LatencyHistogram, Percentiles};
use runtime::wait::Wait;
use serde::Serialize;

use crate::runconfig::Role;
use crate::scenario::Scenario;

/// The command line of every process; `hil run` passes all of it, by hand the run id and the
/// scenario suffice (the three terminals must use the same run id).
#[derive(Parser, Debug, Clone)]
pub struct ProcessArgs {
    /// The run's id: processes with the same id form one loop; other runs are invisible.
    #[arg(long)]
    pub run_id: String,
    #[arg(long)]
    pub scenario: PathBuf,
    /// Where telemetry goes (default runs/<run id>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub mode: Option<String>,
    #[arg(long)]
    pub rate: Option<f64>,
    #[arg(long)]
    pub wait: Option<String>,
    /// Scheduling of this process's cyclic thread: fifo or other.
    #[arg(long, value_parser = ["fifo", "other"])]
    pub sched: Option<String>,
    /// SCHED_FIFO priority of this process's cyclic thread (implies --sched fifo).
    #[arg(long)]
    pub priority: Option<i32>,
    /// Override the scenario's duration [s].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Override the core of this process (`[runtime.<role>] core`).
    #[arg(long)]
    pub core: Option<usize>,
    /// Show a progress bar on a terminal (the plant does, when launched by `hil run`).
    #[arg(long)]
    pub progress: bool,
}

pub mod bank;
pub mod plant;
pub mod status;
pub mod supervisor;

/// The `main` of the process binary of `role`: parses the command line, sets up, runs the
/// role's cycle, and returns the documented exit code (the error printed once, prefixed by
/// the binary's name).
pub fn main(role: Role) -> ExitCode {
    // First: a process whose launcher died must not run on (and keep its shared memory).
    runtime::lifeline::die_with_parent();
    let args = ProcessArgs::parse();
    let name = role.binary();
    let setup = match setup(role, &args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{name}: error: {e}");
            return ExitCode::from(2);
        }
    };
    let result = match role {
        Role::Plant => plant::run(&setup, &args),
        Role::Bank => bank::run(&setup),
        Role::Supervisor => supervisor::run(&setup),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: error: {e}");
            ExitCode::from(1)
        }
    }
}

/// A process, ready to open its ports and run.
pub struct Setup {
    pub role: Role,
    pub scenario: Scenario,
    pub timing: Timing,
    pub run: RunId,
    pub out: PathBuf,
    pub rt_warnings: Vec<String>,
    pub start_ns: u64,
}

/// Loads the scenario with the overrides and applies the real-time settings of `role`.
pub fn setup(role: Role, args: &ProcessArgs) -> Result<Setup, String> {
    let run = args
        .run_id
        .parse::<RunId>()
        .map_err(|e| format!("--run-id: {e}"))?;
    let mut scenario = Scenario::load(&args.scenario).map_err(|e| e.to_string())?;
    if let Some(rate) = args.rate {
        scenario = scenario.with_rate(rate)?;
    }
    if let Some(mode) = &args.mode {
        scenario.runtime.mode = mode.parse::<Mode>().map_err(|e| format!("--mode: {e}"))?;
    }
    if let Some(wait) = &args.wait {
        scenario.runtime.wait = wait.parse::<Wait>().map_err(|e| format!("--wait: {e}"))?;
    }
    if args.sched.is_some() || args.priority.is_some() {
        let name = args.sched.as_deref().unwrap_or(if args.priority.is_some() {
            "fifo"
        } else {
            "other"
        });
        let sched = crate::runconfig::Sched::parse(name, args.priority)
            .map_err(|e| format!("--sched/--priority: {e}"))?;
        scenario.runtime.set_sched(sched);
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!("--duration must be positive, got {d}"));
        }
        scenario.duration_s = d;
    }
    if let Some(core) = args.core {
        scenario.runtime.cores[role as usize] = Some(core);
    }
    let timing = scenario.runtime.timing(scenario.rate_hz, scenario.ticks());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(run.as_str()));
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let warnings = runtime::rt::apply(&scenario.runtime.rt(role)).map_err(|e| e.to_string())?;
    let rt_warnings: Vec<String> = warnings.iter().map(|w| w.to_string()).collect();
    for w in &rt_warnings {
        eprintln!("{}: warning: {w}", role.binary());
    }
    runtime::signals::install();
    Ok(Setup {
        role,
        scenario,
        timing,
        run,
        out,
        rt_warnings,
        start_ns: monotonic_ns(),
    })
}

impl Setup {
    pub fn ports(&self) -> Result<Ports, String> {
        // A process restarted into a running loop (after a crash): its dead predecessor holds
        // the topic's publisher slot until its stale resources are removed. A fresh run has
        // no dead node and this does nothing.
        match Ports::cleanup_dead_nodes(&self.run) {
            Ok(r) if r.dead_nodes > 0 => eprintln!(
                "{}: cleaned {} dead node(s) of run {}",
                self.role.binary(),
                r.dead_nodes,
                self.run
            ),
            Ok(r) if r.failed_nodes > 0 => eprintln!(
                "{}: warning: could not clean {} dead node(s) of run {}",
                self.role.binary(),
                r.failed_nodes,
                self.run
            ),
            Ok(_) => {}
            Err(e) => eprintln!("{}: warning: {e}", self.role.binary()),
        }
        Ports::open(&self.run, self.role.binary())
            .map_err(|e| format!("{}: {e}", self.role.binary()))
    }

    /// The `.hlog` writer and one recorder per stream.
    pub fn telemetry<const N: usize>(
        &self,
        streams: [&str; N],
    ) -> Result<(HlogWriter, [LatencyHistogram; N]), String> {
        let path = self.out.join(format!("{}.hlog", self.role.binary()));
        let (writer, recorders) = HlogWriter::start(&path, &streams, self.start_ns)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let recorders: [LatencyHistogram; N] = recorders
            .try_into()
            .map_err(|_| "one recorder per stream".to_string())?;
        Ok((writer, recorders))
    }
}

/// `<process>.json`: counters, latency percentiles, warnings, and how the loop ended.
#[derive(Debug, Serialize)]
pub struct ProcessReport<R: Serialize> {
    pub process: &'static str,
    pub run_id: String,
    pub mode: &'static str,
    pub rate_hz: f64,
    pub wait: String,
    pub ok: bool,
    pub error: Option<String>,
    pub counters: Option<R>,
    pub latency: std::collections::BTreeMap<String, Percentiles>,
    pub rt_warnings: Vec<String>,
}

/// Flushes the recorders and the writer and writes `<process>.json`.
pub fn finish<R: Serialize, const N: usize>(
    setup: &Setup,
    writer: HlogWriter,
    recorders: [LatencyHistogram; N],
    result: Result<R, String>,
) -> Result<(), String> {
    match result {
        Ok(r) => finish_with(setup, writer, recorders, Some(r), None),
        Err(e) => finish_with::<R, N>(setup, writer, recorders, None, Some(e)),
    }
}

/// [`finish`] with the counters kept when the loop ended in an error that carries them (a
/// peer gone: what was counted up to then is part of the record).
pub fn finish_with<R: Serialize, const N: usize>(
    setup: &Setup,
    writer: HlogWriter,
    recorders: [LatencyHistogram; N],
    counters: Option<R>,
    error: Option<String>,
) -> Result<(), String> {
    let now = monotonic_ns();
    for r in recorders {
        r.finish(now);
    }
    let totals = writer.finish().map_err(|e| format!("hlog: {e}"))?;
    let latency = totals
        .iter()
        .map(|(tag, h)| (tag.clone(), Percentiles::of(h)))
        .collect();
    let ok = error.is_none();
    let report = ProcessReport {
        process: setup.role.binary(),
        run_id: setup.run.as_str().to_string(),
        mode: setup.timing.mode.as_str(),
        rate_hz: setup.timing.rate_hz,
        wait: setup.timing.wait.to_string(),
        ok,
        error: error.clone(),
        counters,
        latency,
        rt_warnings: setup.rt_warnings.clone(),
    };
    write_json(
        &setup.out.join(format!("{}.json", setup.role.binary())),
        &report,
    )?;
    match error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// A process's own end-of-run line (for hand-started processes: the launcher's verdict joins
/// all three): what it counted, its late ticks by kind, and its verdict on them.
pub fn print_end(setup: &Setup, what: &str, late: &protocol::late::LateLog) {
    let limits = setup.scenario.budget.resolve(1e6 / setup.timing.rate_hz);
    let verdict = match setup.timing.mode {
        Mode::Lockstep => "n/a (lockstep)".to_string(),
        Mode::Realtime if late.total() <= limits.max_late_ticks => "PASS".to_string(),
        Mode::Realtime => format!(
            "FAIL ({} late ticks > budget {})",
            late.total(),
            limits.max_late_ticks
        ),
    };
    eprintln!(
        "{}: run {}: {what}; {}; verdict {verdict}",
        setup.role.binary(),
        setup.run,
        crate::verdict::late_line(late)
    );
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), String> {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))
}
