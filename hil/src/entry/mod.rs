//! The one entry point of the three process binaries (`plant-emulator`, `controller-bank`,
//! `supervisor`): [`main`] takes the role, and does for each what they share: the parent-death
//! signal (lifeline), the command line ([`ProcessArgs`]), loading the scenario with the
//! launcher's overrides, real-time setup, the ports, the per-process report
//! (`<process>.json` next to `<process>.hlog` in the run directory), error printing and the
//! exit code. What differs per role is in [`plant`], [`bank`] and [`supervisor`]: which node
//! cycle runs and what its end-of-run line says. The cycles themselves are
//! `executor/src/{plant,bank,supervise}.rs`. The plant model is chosen once, when the
//! scenario is loaded ([`crate::for_plant!`]): everything after runs monomorphized on it.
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

use plant_emulator::PlantFile;

use crate::runconfig::Role;
use crate::scenario::{AnyScenario, Scenario};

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
    #[arg(long, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    #[arg(long)]
    pub wait: Option<String>,
    /// Scheduling of this process's cyclic thread: fifo or other.
    #[arg(long, value_parser = ["fifo", "other"])]
    pub sched: Option<String>,
    /// SCHED_FIFO priority of this process's cyclic thread (implies --sched fifo).
    #[arg(long, allow_negative_numbers = true)]
    pub priority: Option<i32>,
    /// Override the scenario's duration [s].
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Override the core of this process (`[runtime.<role>] core`).
    #[arg(long)]
    pub core: Option<usize>,
    /// Leave this process unpinned whatever the scenario names (`hil run` passes it for a
    /// role it did not pin, as with `--cores none`). Without `--loop-cores`, this process also
    /// takes no other role to be pinned (its view of the placement: the supervisor's window
    /// depends on it); three processes started by hand should all be given it, or none.
    #[arg(long, conflicts_with = "core")]
    pub no_core: bool,
    /// Every core a cyclic thread of the run is pinned to (the launcher passes its
    /// placement: one entry per pinned role, in the order plant, bank, supervisor):
    /// this process's helper threads avoid them (`runtime::rt::helper_cpus`). With one entry
    /// per role it is the run's placement, which the supervisor's window depends on
    /// (`RuntimeSettings::wait_for`).
    #[arg(long, value_delimiter = ',')]
    pub loop_cores: Option<Vec<usize>>,
    /// Override `[runtime] placement` (auto or free). `hil run` passes `free`: it placed the
    /// roles itself (`--core`) or left them to the scheduler, and no child may re-place.
    #[arg(long, value_parser = ["auto", "free"])]
    pub placement: Option<String>,
    /// Show a progress bar on a terminal (the plant does, when launched by `hil run`).
    #[arg(long)]
    pub progress: bool,
    /// Do not write this process's part of run.mcap (`plant.mcap`, `supervisor.mcap`).
    #[arg(long)]
    pub no_mcap: bool,
    /// Make no CPU latency request of this process's own (`[runtime] pm_qos`): `hil run`
    /// passes it, holding the run's request itself; a real-time process started by hand holds
    /// one for its run unless given this.
    #[arg(long)]
    pub no_pm_qos: bool,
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
    match AnyScenario::load(&args.scenario) {
        Ok(any) => crate::for_plant!(any, sc => main_with(role, &args, sc)),
        Err(e) => {
            eprintln!("{}: error: {e}", role.binary());
            ExitCode::from(2)
        }
    }
}

/// [`main`] after the dispatch on the plant model.
fn main_with<const N: usize, M: PlantFile<N>>(
    role: Role,
    args: &ProcessArgs,
    scenario: Scenario<N, M>,
) -> ExitCode {
    let name = role.binary();
    let setup = match setup(role, args, scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{name}: error: {e}");
            return ExitCode::from(2);
        }
    };
    let result = match role {
        Role::Plant => plant::run(&setup, args),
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
pub struct Setup<const N: usize = 4, M: PlantFile<N> = plant_emulator::PlantConfig> {
    pub role: Role,
    pub scenario: Scenario<N, M>,
    pub timing: Timing,
    pub run: RunId,
    pub out: PathBuf,
    /// Whether `out` is this process's own: the default `runs/<run id>` of a process started
    /// by hand, or a directory it created. A run that never connected removes what it wrote
    /// there (under a launcher, which passes its own existing `--out`, the report stays).
    pub own_out: bool,
    /// The directories this process created for `out`, deepest first (`runs/<id>`, `runs`).
    pub created_dirs: Vec<PathBuf>,
    pub rt_warnings: Vec<String>,
    /// This process's own CPU latency request, held until it exits (a real-time process
    /// started by hand; under `hil run` the launcher holds the run's).
    pub cpu_latency: runtime::awake::PollingIdle,
    /// The CPUs the cyclic thread may run on after the real-time settings (its pin, or all).
    pub cpus: Vec<usize>,
    pub start_ns: u64,
    /// Write this process's part of the recording (`--no-mcap`: not).
    pub mcap: bool,
}

/// The loaded scenario with the overrides; applies the real-time settings of `role`.
pub fn setup<const N: usize, M: PlantFile<N>>(
    role: Role,
    args: &ProcessArgs,
    mut scenario: Scenario<N, M>,
) -> Result<Setup<N, M>, String> {
    let run = args
        .run_id
        .parse::<RunId>()
        .map_err(|e| format!("--run-id: {e}"))?;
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
    if args.no_core {
        scenario.runtime.cores[role as usize] = None;
        if args.loop_cores.is_none() {
            scenario.runtime.cores = [None; 3];
        }
    }
    // The launcher's placement of every role, when it pinned all three (this process's own
    // `--core` is one of them).
    if let Some(cores) = args
        .loop_cores
        .as_deref()
        .filter(|c| c.len() == Role::ALL.len())
    {
        if cores[role as usize] == scenario.runtime.cores[role as usize].unwrap_or(usize::MAX) {
            scenario.runtime.cores = [Some(cores[0]), Some(cores[1]), Some(cores[2])];
        }
    }
    if let Some(p) = &args.placement {
        scenario.runtime.placement = crate::runconfig::Placement::parse(p)?;
    }
    // Started by hand, each of the three resolves the same placement from the same file.
    scenario.runtime.place(&runtime::rt::current_affinity());
    let mut timing = scenario.runtime.timing(scenario.rate_hz, scenario.ticks());
    timing.wait = scenario.runtime.wait_for(role, &timing);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(run.as_str()));
    let own_out = args.out.is_none() || !out.exists();
    let created_dirs: Vec<PathBuf> = out
        .ancestors()
        .take_while(|d| !d.as_os_str().is_empty() && !d.exists())
        .map(Path::to_path_buf)
        .collect();
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut rt = scenario.runtime.rt(role);
    rt.loop_cores.extend(args.loop_cores.iter().flatten());
    let warnings = runtime::rt::apply(&rt).map_err(|e| e.to_string())?;
    let mut rt_warnings: Vec<String> = warnings.iter().map(|w| w.to_string()).collect();
    let cpu_latency = runtime::awake::PollingIdle::start(
        scenario.runtime.mode == Mode::Realtime && scenario.runtime.pm_qos && !args.no_pm_qos,
    );
    if let Some(w) = cpu_latency.warning() {
        rt_warnings.push(format!(
            "{w}; run as root or grant the device (README, \"Keeping the loop's CPUs awake\")"
        ));
    }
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
        own_out,
        created_dirs,
        rt_warnings,
        cpu_latency,
        cpus: runtime::rt::current_affinity(),
        start_ns: monotonic_ns(),
        mcap: !args.no_mcap,
    })
}

impl<const N: usize, M: PlantFile<N>> Setup<N, M> {
    /// The first line a process prints: its role, its run and what it waits for (`peers`),
    /// so three processes started by hand say whether they found each other.
    pub fn announce(&self, peers: &str) {
        eprintln!(
            "{}: run {} ({}, {} Hz, {} ticks, scenario {}{}): waiting up to {} s for {peers} with run id {}",
            self.role.binary(),
            self.run,
            self.timing.mode.as_str(),
            self.timing.rate_hz,
            self.timing.ticks,
            self.scenario.name,
            match self.cpus[..] {
                [cpu] => format!(", on CPU {cpu}"),
                [] => String::new(),
                ref cpus => format!(
                    ", unpinned on CPUs {}",
                    cpus.iter().map(usize::to_string).collect::<Vec<_>>().join(",")
                ),
            },
            self.timing.connect_timeout_ns as f64 / 1e9,
            self.run,
        );
    }

    /// The error of a loop that ended before its `peers` connected: what was looked for and
    /// the run ids that are visible in /dev/shm (a mistyped `--run-id` shows there).
    pub fn not_connected(&self, error: &str, peers: &str) -> String {
        let others: Vec<String> = runtime::ports::runs_in(Path::new(runtime::ports::SHM_DIR))
            .into_iter()
            .filter(|r| *r != self.run)
            .map(|r| format!("`{r}`"))
            .collect();
        let seen = if others.is_empty() {
            format!(
                "no other run is visible in {}: are the other processes started (same user)?",
                runtime::ports::SHM_DIR
            )
        } else {
            format!(
                "runs visible in {}: {} (start every process of a run with the same --run-id)",
                runtime::ports::SHM_DIR,
                others.join(", ")
            )
        };
        format!(
            "{error}: no {peers} with run id `{}` within {} s; {seen}",
            self.run,
            self.timing.connect_timeout_ns as f64 / 1e9
        )
    }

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
    pub fn telemetry<const S: usize>(
        &self,
        streams: [&str; S],
    ) -> Result<(HlogWriter, [LatencyHistogram; S]), String> {
        let path = self.out.join(format!("{}.hlog", self.role.binary()));
        let (writer, recorders) = HlogWriter::start(&path, &streams, self.start_ns)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let recorders: [LatencyHistogram; S] = recorders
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
    /// This process held a CPU latency request of its own (started by hand; under `hil
    /// run`, `runtime.host.cpu_latency` of summary.json is the run's).
    pub cpu_latency_held: bool,
    /// The CPUs the cyclic thread was allowed (`[runtime] placement`, `--cores`).
    pub cpus: Vec<usize>,
}

/// Flushes the recorders and the writer and writes `<process>.json`.
pub fn finish<R: Serialize, const S: usize, const N: usize, M: PlantFile<N>>(
    setup: &Setup<N, M>,
    writer: HlogWriter,
    recorders: [LatencyHistogram; S],
    result: Result<R, String>,
) -> Result<(), String> {
    match result {
        Ok(r) => finish_with(setup, writer, recorders, Some(r), None),
        Err(e) => finish_with::<R, S, N, M>(setup, writer, recorders, None, Some(e)),
    }
}

/// [`finish`] with the counters kept when the loop ended in an error that carries them (a
/// peer gone: what was counted up to then is part of the record).
pub fn finish_with<R: Serialize, const S: usize, const N: usize, M: PlantFile<N>>(
    setup: &Setup<N, M>,
    writer: HlogWriter,
    recorders: [LatencyHistogram; S],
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
        cpu_latency_held: setup.cpu_latency.held(),
        cpus: setup.cpus.clone(),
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

/// [`finish`] for a loop whose `peers` never connected (`error` its message, made
/// [`Setup::not_connected`]). Nothing ran, so a process in its own run directory
/// ([`Setup::own_out`]) removes what it wrote (its `.hlog` and `files`) and the directory if
/// nothing else is in it; under a launcher the report is written as for any error.
pub fn finish_unconnected<R: Serialize, const S: usize, const N: usize, M: PlantFile<N>>(
    setup: &Setup<N, M>,
    writer: HlogWriter,
    recorders: [LatencyHistogram; S],
    error: &str,
    peers: &str,
    files: &[&str],
) -> Result<(), String> {
    let message = setup.not_connected(error, peers);
    if !setup.own_out {
        return finish_with::<R, S, N, M>(setup, writer, recorders, None, Some(message));
    }
    let now = monotonic_ns();
    for r in recorders {
        r.finish(now);
    }
    let _ = writer.finish();
    let hlog = format!("{}.hlog", setup.role.binary());
    for f in files.iter().copied().chain([hlog.as_str()]) {
        let _ = std::fs::remove_file(setup.out.join(f));
    }
    // Only if empty: a peer of the same run may still write into it (and remove it last);
    // then the parents this process created (`runs`), if nothing else is in them.
    if std::fs::remove_dir(&setup.out).is_ok() {
        for d in setup.created_dirs.iter().filter(|d| **d != setup.out) {
            if std::fs::remove_dir(d).is_err() {
                break;
            }
        }
    }
    Err(message)
}

/// A process's own end-of-run line (for hand-started processes: the launcher's verdict joins
/// all three): what it counted, its late ticks by kind, and its verdict on them.
pub fn print_end<const N: usize, M: PlantFile<N>>(
    setup: &Setup<N, M>,
    what: &str,
    late: &protocol::late::LateLog,
) {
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
