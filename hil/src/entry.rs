//! What the three process binaries share: their command line, loading the scenario with the
//! launcher's overrides, real-time setup, and the per-process report (`<process>.json` next to
//! `<process>.hlog` in the run directory).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;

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
    /// Print a progress line (the plant does, when launched by `hil run`).
    #[arg(long)]
    pub progress: bool,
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

/// A progress line on stderr, from a thread that only reads an atomic.
pub fn progress_thread(total: u64, progress: &'static AtomicU64) -> std::thread::JoinHandle<()> {
    runtime::rt::spawn_other("progress", move || {
        use std::io::Write;
        use std::sync::atomic::Ordering;
        let t0 = std::time::Instant::now();
        loop {
            let k = progress.load(Ordering::Relaxed);
            let pct = if total > 0 {
                100.0 * k as f64 / total as f64
            } else {
                100.0
            };
            eprint!(
                "\r  tick {k:>9} / {total} ({pct:5.1} %)  {:6.1} s",
                t0.elapsed().as_secs_f64()
            );
            let _ = std::io::stderr().flush();
            if k >= total || runtime::signals::stop_requested() {
                eprintln!();
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(250));
        }
    })
    .expect("spawn the progress thread")
}
