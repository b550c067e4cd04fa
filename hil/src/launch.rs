//! `hil run`: the launcher of the three processes. It checks everything before starting
//! (scenario, rate vs the bank's shortest dwell, cores, peer binaries), gives the run its own
//! iceoryx2 prefix, spawns the processes, forwards SIGINT/SIGTERM, reports which process failed
//! and how, cleans the run's shared memory, and merges the telemetry into the run directory:
//! `summary.json` gains a `runtime` section with the budget verdict.

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use protocol::late::{LateKind, LateLog, LateWakeLog, LongSpanLog, OffCpuLog, UnseenLog};
use protocol::timing::Mode;
use runtime::awake::{AwakeReport, CpuLatencyReport, KeepAwake, PollingIdle};
use runtime::clock::QuietPhase;
use runtime::host::{
    HostFacts, HostSampler, HostSeries, LateCause, SamplerConfig, TaskId, DEFAULT_INTERVAL_NS,
};
use runtime::ports::{Ports, RunId};
use runtime::stall::{StallProbe, StallProbeConfig, Stalls};
use runtime::telemetry::Percentiles;
use serde::Serialize;
use serde_json::Value;

use crate::runconfig::{Backend, Role, Sched};
use crate::shadow::{self, Shadow};
use crate::verdict::{self, Cause, LateTicks, Safety, Verdict};
use record::Summary;

/// The drive emulator's binary (started for `[runtime.drive] spawn_emulator = true`).
pub const DRIVE_EMULATOR: &str = "drive-emulator";
/// The EtherCAT SubDevice emulator's binary (the same, for `backend = "ethercat"`).
pub const ETHERCAT_EMULATOR: &str = "ethercat-emulator";

/// The emulator binary `hil run` spawns for the scenario's drive, if any.
fn spawned_emulator<const N: usize, M: PlantFile<N>>(sc: &Scenario<N, M>) -> Option<&'static str> {
    let ds = &sc.runtime.drive;
    match ds.backend {
        _ if !ds.spawn_emulator => None,
        Backend::Udp => Some(DRIVE_EMULATOR),
        Backend::Ethercat => Some(ETHERCAT_EMULATOR),
        Backend::Emulator => None,
    }
}
use crate::scenario::{AnyScenario, Scenario};
use plant_emulator::PlantFile;

/// What `hil run` was asked for.
#[derive(Debug, Clone, Default)]
pub struct RunRequest {
    pub scenario: PathBuf,
    pub mode: Option<String>,
    pub rate: Option<f64>,
    pub out: Option<PathBuf>,
    pub wait: Option<String>,
    /// `fifo` or `other` (`--sched`), and the SCHED_FIFO priority (`--priority`).
    pub sched: Option<String>,
    pub priority: Option<i32>,
    pub duration: Option<f64>,
    /// Cores of plant, bank, supervisor (`--cores a,b,c`).
    pub cores: Option<[usize; 3]>,
    /// Leave the roles to the scheduler (`--cores none`: `[runtime] placement = "free"`, the
    /// scenario's own cores ignored).
    pub unpinned: bool,
    /// Directory of the process binaries (default: next to the running executable).
    pub bin_dir: Option<PathBuf>,
    /// Show the plant's progress bar (drawn only when stderr is a terminal).
    pub progress: bool,
    pub run_id: Option<String>,
    /// Keep the other processes running when one dies (crash drills: each side's own
    /// fault handling decides), instead of stopping the run.
    pub keep_going: bool,
    /// Replay a real-time run through the in-process executor and compare (`runtime.shadow`).
    pub shadow: bool,
    /// Record run.mcap (docs/recording.md); false passes `--no-mcap` to the processes.
    pub mcap: bool,
    /// Realtime: run the stall probe (`runtime::stall`) in the launcher beside the loop.
    pub stall_probe: bool,
    /// Realtime: keep the loop's CPUs awake (`runtime::awake`); `None`: the scenario's
    /// `[runtime] keep_awake`.
    pub keep_awake: Option<bool>,
    /// Realtime: hold a CPU latency request of 0 us for the run (`runtime::awake::
    /// CpuLatency`); `None`: the scenario's `[runtime] pm_qos`.
    pub pm_qos: Option<bool>,
}

/// How one process ended.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessOutcome {
    pub process: &'static str,
    pub pid: u32,
    pub exit_code: Option<i32>,
    pub signal: Option<i32>,
    pub ok: bool,
}

impl ProcessOutcome {
    fn describe(&self) -> String {
        match (self.exit_code, self.signal) {
            (Some(0), _) => format!("{} exited cleanly", self.process),
            (Some(c), _) => format!("{} failed with exit code {c}", self.process),
            (None, Some(s)) => format!(
                "{} was killed by signal {s} ({})",
                self.process,
                signal_name(s)
            ),
            _ => format!("{} ended in an unknown way", self.process),
        }
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGILL => "SIGILL",
        libc::SIGHUP => "SIGHUP",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGUSR1 => "SIGUSR1",
        libc::SIGUSR2 => "SIGUSR2",
        _ => "other",
    }
}

/// The result of a run.
#[derive(Debug)]
pub struct RunOutcome {
    pub run_id: RunId,
    pub dir: PathBuf,
    pub processes: Vec<ProcessOutcome>,
    pub verdict: Option<Verdict>,
    pub shadow: Option<Shadow>,
    pub interrupted: bool,
}

impl RunOutcome {
    pub fn ok(&self) -> bool {
        self.processes.iter().all(|p| p.ok)
    }
}

/// Loads the scenario with the plant model its plant file names.
pub fn load(req: &RunRequest) -> Result<AnyScenario, String> {
    if !req.scenario.exists() {
        return Err(format!("{}: no such scenario file", req.scenario.display()));
    }
    AnyScenario::load(&req.scenario).map_err(|e| e.to_string())
}

/// Checks the scenario with the request's overrides (everything that can be wrong is
/// reported here, before any process starts).
pub fn prepare<const N: usize, M: PlantFile<N>>(
    req: &RunRequest,
    mut sc: Scenario<N, M>,
) -> Result<(Scenario<N, M>, PathBuf), String> {
    if let Some(rate) = req.rate {
        sc = sc.with_rate(rate)?;
    }
    if let Some(m) = &req.mode {
        sc.runtime.mode = m.parse::<Mode>().map_err(|e| format!("--mode: {e}"))?;
    }
    if let Some(w) = &req.wait {
        sc.runtime.wait = w
            .parse()
            .map_err(|e: runtime::wait::ParseWaitError| format!("--wait: {e}"))?;
    }
    if req.sched.is_some() || req.priority.is_some() {
        let name = req.sched.as_deref().unwrap_or(if req.priority.is_some() {
            "fifo"
        } else {
            "other"
        });
        let sched =
            Sched::parse(name, req.priority).map_err(|e| format!("--sched/--priority: {e}"))?;
        sc.runtime.set_sched(sched);
    }
    if let Some(d) = req.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(format!("--duration must be positive, got {d}"));
        }
        sc.duration_s = d;
    }
    if let Some(cores) = req.cores {
        let n = runtime::rt::core_count();
        for (role, c) in Role::ALL.iter().zip(cores) {
            if c >= n {
                return Err(format!(
                    "--cores: core {c} for {} does not exist: this machine has cores 0..{}",
                    role.binary(),
                    n - 1
                ));
            }
        }
        for (i, c) in cores.iter().enumerate() {
            sc.runtime.cores[i] = Some(*c);
        }
    }
    if req.unpinned {
        sc.runtime.placement = crate::runconfig::Placement::Free;
        sc.runtime.cores = [None; 3];
    }
    // After every override: the children get explicit cores (`--core`), so all three and
    // the launcher's probe and helpers agree on them.
    sc.runtime.place(&runtime::rt::current_affinity());
    let bin_dir = match &req.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()
            .map_err(|e| format!("cannot locate the hil binary: {e}"))?
            .parent()
            .map(Path::to_path_buf)
            .ok_or("cannot locate the hil binary's directory")?,
    };
    let binaries = Role::ALL
        .iter()
        .map(|r| r.binary())
        .chain(spawned_emulator(&sc));
    for binary in binaries {
        let p = bin_dir.join(binary);
        if !p.is_file() {
            return Err(format!(
                "peer binary missing: {} (build it with `cargo build --release -p hil`)",
                p.display()
            ));
        }
    }
    Ok((sc, bin_dir))
}

/// Runs the three processes to completion (the scenario's plant model picked once, here).
pub fn run(req: &RunRequest) -> Result<RunOutcome, String> {
    crate::for_plant!(load(req)?, sc => run_scenario(req, sc))
}

fn run_scenario<const N: usize, M: PlantFile<N>>(
    req: &RunRequest,
    sc: Scenario<N, M>,
) -> Result<RunOutcome, String> {
    let (sc, bin_dir) = prepare(req, sc)?;
    runtime::lifeline::sweep_dead_runs();
    let run_id = match &req.run_id {
        Some(id) => id.parse::<RunId>().map_err(|e| format!("--run-id: {e}"))?,
        None => RunId::generate(),
    };
    // A reused run id may carry what a killed run left (dead nodes still registered as the
    // topics' publishers): clean it first. Refused while a node of the run is alive.
    if req.run_id.is_some() {
        Ports::cleanup_run(&run_id).map_err(|e| format!("--run-id: {e}"))?;
    }
    let dir = req.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "{}-{}-{}",
            sc.name,
            sc.runtime.mode.as_str(),
            run_id.as_str()
        ))
    });
    crate::drivelink::preflight(&sc)?;
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    crate::drivelink::make_run_key(&sc, &dir)?;
    let scenario_path = std::fs::canonicalize(&req.scenario).map_err(|e| e.to_string())?;
    runtime::signals::install();
    // The machine's facts, read once before the run (off every cyclic path).
    let facts = HostFacts::read();
    if let Some(p) = sc.runtime.priorities.iter().flatten().max() {
        if let Some(w) = facts.fifo.warning(*p) {
            eprintln!("hil run: warning: {w}");
            eprintln!("hil run: warning: {}", facts.fifo.consequence());
        }
    }
    // Realtime: the run's CPU latency request (runtime::awake), held before any child starts;
    // it covers them all, so they get `--no-pm-qos`.
    let polling = PollingIdle::start(
        sc.runtime.mode == Mode::Realtime && req.pm_qos.unwrap_or(sc.runtime.pm_qos),
    );
    if let Some(w) = polling.warning() {
        eprintln!(
            "hil run: warning: {w}; run as root or grant the device (README, \"Keeping the \
             loop's CPUs awake\")"
        );
    }
    if let Some(n) = polling.note() {
        eprintln!("hil run: note: {n}; `--keep-awake` keeps the CPUs busy instead");
    }

    let mut children: Vec<(&'static str, Child)> = Vec::new();
    let ds = &sc.runtime.drive;
    if let Some(emulator) = spawned_emulator(&sc) {
        // The drive first: the plant's power-up handshake (udp) or bus scan (ethercat)
        // retries until it answers.
        let bin = bin_dir.join(emulator);
        let mut cmd = match &ds.emulator_netns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns.as_str()]).arg(&bin);
                c
            }
            None => Command::new(&bin),
        };
        cmd.arg("--run-id")
            .arg(run_id.as_str())
            .arg("--scenario")
            .arg(&scenario_path)
            .arg("--out")
            .arg(&dir)
            .arg("--mode")
            .arg(sc.runtime.mode.as_str())
            .arg("--rate")
            .arg(sc.rate_hz.to_string())
            .arg("--duration")
            .arg(sc.duration_s.to_string());
        if let Some(i) = ds
            .ethercat
            .as_ref()
            .and_then(|e| e.emulator_interface.as_ref())
        {
            cmd.arg("--interface").arg(i);
        }
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start {emulator}: {e}"))?;
        children.push((emulator, child));
    }
    // Bank and supervisor first: the plant waits for them to connect.
    for role in [Role::Bank, Role::Supervisor, Role::Plant] {
        let mut cmd = Command::new(bin_dir.join(role.binary()));
        cmd.arg("--run-id")
            .arg(run_id.as_str())
            .arg("--scenario")
            .arg(&scenario_path)
            .arg("--out")
            .arg(&dir);
        cmd.arg("--mode").arg(sc.runtime.mode.as_str());
        cmd.arg("--rate").arg(sc.rate_hz.to_string());
        cmd.arg("--wait").arg(sc.runtime.wait.to_string());
        match sc.runtime.priorities[role as usize] {
            Some(p) => cmd.arg("--priority").arg(p.to_string()),
            None => cmd.arg("--sched").arg("other"),
        };
        cmd.arg("--duration").arg(sc.duration_s.to_string());
        // Explicit either way: a child reads the scenario's cores too, which the launcher may
        // have overridden (`--cores none`).
        match sc.runtime.cores[role as usize] {
            Some(c) => cmd.arg("--core").arg(c.to_string()),
            None => cmd.arg("--no-core"),
        };
        cmd.arg("--placement").arg("free");
        cmd.arg("--no-pm-qos");
        let loop_cores: Vec<String> = sc
            .runtime
            .cores
            .iter()
            .flatten()
            .map(usize::to_string)
            .collect();
        if !loop_cores.is_empty() {
            cmd.arg("--loop-cores").arg(loop_cores.join(","));
        }
        if role == Role::Plant && req.progress {
            cmd.arg("--progress");
        }
        if !req.mcap {
            cmd.arg("--no-mcap");
        }
        let child = cmd.spawn().map_err(|e| {
            kill_all(&mut children, libc::SIGKILL);
            format!("cannot start {}: {e}", role.binary())
        })?;
        children.push((role.binary(), child));
    }

    if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        eprintln!("hil run: run {run_id} started (watch it live: hil top {run_id})");
    }
    // This launcher's own threads (this one, which polls the children, and the host sampler)
    // off the roles' pinned cores when another is left, as the roles' helpers are: a /proc
    // read or a wait4 in the kernel on a loop core holds the loop under `preempt=none`. The
    // stall probe and the keep-awake spinners pin themselves per CPU; this thread moves once
    // they are started (keep-awake reads its CPU set) and moves back when the run ends,
    // whichever way (`bench loop` calls this function many times in one process).
    let helper_cpus = helpers_off_loop_cores(&sc.runtime.cores);
    // Steal time and the run-queue wait of the three cyclic threads, sampled by a SCHED_OTHER
    // thread of this (non-real-time) launcher while the run lasts.
    // In `Role` order: the attribution indexes the tasks by role.
    let tasks = Role::ALL
        .iter()
        .filter_map(|r| children.iter().find(|(b, _)| *b == r.binary()))
        .map(|(b, c)| TaskId::process(b, c.id() as i32))
        .collect();
    // Both sample in the quiet phase of the plant's aligned grid (`runtime::clock::QuietPhase`):
    // a /proc read in the kernel, or the probe's preemption, between ticks.
    let period_ns = (1e9 / sc.rate_hz).round() as u64;
    let grid_phase_ns = sc.runtime.timing(sc.rate_hz, sc.ticks()).grid_phase_ns;
    // Busy before each tick: the window's lead, or the plant clock's spin if longer.
    let lead_ns = sc
        .runtime
        .wait
        .clamped_to_period(period_ns)
        .lead_ns()
        .max(sc.runtime.clock_spin_ns);
    let sampler = HostSampler::start(SamplerConfig {
        tasks,
        cpus: helper_cpus.clone(),
        phase: Some(
            QuietPhase::new(period_ns, lead_ns, DEFAULT_INTERVAL_NS).at_grid_phase(grid_phase_ns),
        ),
        ..SamplerConfig::default()
    })
    .map_err(|e| eprintln!("hil run: warning: no host sampling: {e}"))
    .ok();
    // Realtime: a probe thread per CPU that sees the vCPU stop (runtime::stall), since
    // /proc/stat's 10 ms steal resolution misses the host's shorter stalls; above the loop,
    // waking half as often beside loops faster than 2 kHz.
    let probe = (sc.runtime.mode == Mode::Realtime && req.stall_probe)
        .then(|| {
            let mut cfg = StallProbeConfig::for_loop(period_ns, lead_ns);
            cfg.phase = cfg.phase.map(|q| q.at_grid_phase(grid_phase_ns));
            StallProbe::start(cfg)
        })
        .and_then(|p| {
            p.map_err(|e| eprintln!("hil run: warning: no stall probe: {e}"))
                .ok()
        });
    // Realtime: the loop's CPUs do not idle between ticks (runtime::awake). Every CPU this
    // launcher may use when a role is not pinned.
    let wants_awake = req.keep_awake.unwrap_or(sc.runtime.keep_awake);
    if wants_awake && sc.runtime.mode != Mode::Realtime {
        eprintln!("hil run: warning: keep-awake applies to real-time runs only; ignored");
    }
    let keep_awake = (wants_awake && sc.runtime.mode == Mode::Realtime)
        .then(|| {
            let cpus = awake_cpus(&sc.runtime.cores);
            // One write: the roles, already running, share this stderr, and `{:?}` of a Vec
            // is written in pieces that another process's line can split (seen in CI).
            let line = format!(
                "hil run: keeping CPUs {cpus:?} awake: one nice-19 spinner each for the run \
                 (README, \"Keeping the loop's CPUs awake\")\n"
            );
            eprint!("{line}");
            KeepAwake::start(&cpus)
        })
        .and_then(|k| {
            k.map_err(|e| eprintln!("hil run: warning: cannot keep the loop's CPUs awake: {e}"))
                .ok()
        });
    let _pinned = helper_cpus.as_deref().map(PinnedFor::run);
    let mut outcomes: Vec<Option<ProcessOutcome>> = vec![None; children.len()];
    let mut interrupted = false;
    let mut term_sent_at: Option<Instant> = None;
    loop {
        for (i, (binary, child)) in children.iter_mut().enumerate() {
            if outcomes[i].is_none() {
                if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
                    outcomes[i] = Some(outcome(binary, child.id(), status));
                }
            }
        }
        if outcomes.iter().all(Option::is_some) {
            break;
        }
        let failed = !req.keep_going && outcomes.iter().flatten().any(|o| !o.ok);
        if (runtime::signals::stop_requested() || failed) && term_sent_at.is_none() {
            interrupted |= runtime::signals::stop_requested();
            for (i, (_, child)) in children.iter().enumerate() {
                if outcomes[i].is_none() {
                    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
                }
            }
            term_sent_at = Some(Instant::now());
        }
        if term_sent_at.is_some_and(|t| t.elapsed() > Duration::from_secs(5)) {
            for (i, (_, child)) in children.iter_mut().enumerate() {
                if outcomes[i].is_none() {
                    let _ = child.kill();
                }
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // Ctrl-C in a terminal signals the whole process group: the children may have stopped
    // before this loop saw the flag.
    interrupted |= runtime::signals::stop_requested();
    let processes: Vec<ProcessOutcome> = outcomes.into_iter().flatten().collect();
    for p in &processes {
        if !p.ok {
            eprintln!("hil run: {}", p.describe());
        }
    }
    match cleanup_after_observers(&run_id) {
        Ok(r) if r.failed_nodes > 0 => eprintln!(
            "hil run: warning: could not clean {} dead node(s)",
            r.failed_nodes
        ),
        Ok(_) => {}
        Err(e) => eprintln!(
            "hil run: warning: cleanup of run {run_id}: {e} (an observer such as `hil top` that \
             is still attached cleans the run when it detaches)"
        ),
    }
    let series = sampler.map(HostSampler::stop);
    let stalls = probe.map(StallProbe::stop);
    let awake = keep_awake.map(KeepAwake::stop);
    let cpu_latency = polling.finish();
    if let Some(a) = &awake {
        if !a.all_spinning() {
            eprintln!(
                "hil run: warning: no spinner ran on CPUs {:?} (outside this process's allowed \
                 CPUs, or the priority could not be lowered); those CPUs idled as usual",
                a.idle_cpus()
            );
        }
    }
    let host = Host {
        facts: &facts,
        series: series.as_ref(),
        stalls: stalls.as_ref(),
        awake: awake.as_ref(),
        cpu_latency: Some(&cpu_latency),
    };
    let (verdict, shadow) = match merge(&dir, &sc, &run_id, &processes, req.shadow, &host) {
        Ok((v, s)) => (Some(v), s),
        Err(e) => {
            eprintln!("hil run: warning: {e}");
            (None, None)
        }
    };
    if req.mcap {
        let late = joined_late(&process_reports(&dir));
        if let Err(e) = crate::recording::finish_run(&dir, &sc, &late) {
            eprintln!("hil run: warning: run.mcap: {e}");
        }
    }
    Ok(RunOutcome {
        run_id,
        dir,
        processes,
        verdict,
        shadow,
        interrupted,
    })
}

/// [`Ports::cleanup_run`] once the run's processes are gone: an observer (`hil top`) may still
/// be attached for a moment (it detaches when it sees the processes' last status samples), so
/// a run still in use is retried for up to two seconds.
fn cleanup_after_observers(run: &RunId) -> Result<runtime::ports::CleanupReport, String> {
    let give_up = Instant::now() + Duration::from_secs(2);
    loop {
        match Ports::cleanup_run(run) {
            Err(runtime::ports::PortError::RunInUse { .. }) if Instant::now() < give_up => {
                std::thread::sleep(Duration::from_millis(50))
            }
            r => return r.map_err(|e| e.to_string()),
        }
    }
}

fn kill_all(children: &mut [(&'static str, Child)], _sig: i32) {
    for (_, c) in children.iter_mut() {
        let _ = c.kill();
        let _ = c.wait();
    }
}

fn outcome(process: &'static str, pid: u32, status: ExitStatus) -> ProcessOutcome {
    ProcessOutcome {
        process,
        pid,
        exit_code: status.code(),
        signal: status.signal(),
        ok: status.success(),
    }
}

fn read_json(path: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

fn percentiles(report: &Value, stream: &str) -> Percentiles {
    report
        .get("latency")
        .and_then(|l| l.get(stream))
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .unwrap_or_default()
}

/// The three process reports (`<process>.json`: plant, bank, supervisor; `null` if missing).
fn process_reports(dir: &Path) -> [Value; 3] {
    [Role::Plant, Role::Bank, Role::Supervisor]
        .map(|r| read_json(&dir.join(format!("{}.json", r.binary()))).unwrap_or(Value::Null))
}

/// Every process's late ticks, joined (a tick late in two ways is one late tick).
fn joined_late(reports: &[Value; 3]) -> LateLog {
    let mut late = LateLog::default();
    for report in reports {
        if let Some(log) = report
            .get("counters")
            .and_then(|c| c.get("late"))
            .and_then(|l| serde_json::from_value::<LateLog>(l.clone()).ok())
        {
            late.merge(&log);
        }
    }
    late
}

/// Merges the process reports into `summary.json`, computes the verdict and (realtime) runs
/// the shadow simulation.
fn merge<const N: usize, M: PlantFile<N>>(
    dir: &Path,
    sc: &Scenario<N, M>,
    run_id: &RunId,
    processes: &[ProcessOutcome],
    shadow: bool,
    host: &Host,
) -> Result<(Verdict, Option<Shadow>), String> {
    let [plant, bank, sup] = process_reports(dir);
    let emulator_report = match sc.runtime.drive.backend {
        Backend::Ethercat => ETHERCAT_EMULATOR,
        _ => DRIVE_EMULATOR,
    };
    let drive_emulator =
        read_json(&dir.join(format!("{emulator_report}.json"))).unwrap_or(Value::Null);
    // The supervisor's text is kept as written: serde_json (without `float_roundtrip`) may
    // parse a float one ULP off, so a parse-and-rewrite would change the record.
    let summary_text = std::fs::read_to_string(dir.join("summary.json")).ok();
    let mut summary = summary_text
        .as_deref()
        .and_then(|t| serde_json::from_str::<Value>(t).ok())
        .unwrap_or_else(|| serde_json::json!({"scenario": sc.name}));
    let run_summary: Option<Summary> = summary_text
        .as_deref()
        .and_then(|t| serde_json::from_str(t).ok());

    let period_us = 1e6 / sc.rate_hz;
    let round_trip = percentiles(&plant, "round_trip");
    let supervisor_compute = percentiles(&sup, "supervisor_compute");
    let counters = |v: &Value, k: &str| {
        v.get("counters")
            .and_then(|c| c.get(k))
            .and_then(Value::as_u64)
            .unwrap_or(0)
    };
    let deadline_misses = counters(&plant, "deadline_misses");
    let ticks = counters(&plant, "states_published") + counters(&plant, "clock_skipped");
    let late = joined_late(&[plant.clone(), bank.clone(), sup.clone()]);
    let grid_t0_ns = plant
        .get("counters")
        .and_then(|c| c.get("grid_t0_ns"))
        .and_then(Value::as_u64);
    let off_cpu = off_cpu_logs(&plant, &bank, &sup);
    let late_wakes = late_wake_logs(&plant, &bank, &sup);
    let long_spans: [Option<LongSpanLog>; 3] =
        role_logs([&plant, &bank, &sup], "long_spans", |l: &LongSpanLog| {
            l.spans > 0
        });
    let unseen = role_logs([&plant, &bank, &sup], "unseen", |l: &UnseenLog| {
        l.pickups > 0
    })[Role::Supervisor as usize]
        .take();
    let loops = Loops {
        off_cpu: &off_cpu,
        late_wakes: &late_wakes,
        unseen: unseen.as_ref(),
    };
    let (late_ticks, named) = attribute(&late, ticks, sc, grid_t0_ns, host, &loops);
    if sc.runtime.mode == Mode::Realtime {
        write_late_records(dir, &late, &named, sc.rate_hz, grid_t0_ns, host.stalls)?;
        write_off_cpu(dir, &off_cpu, sc.rate_hz)?;
        write_late_wakes(dir, &late_wakes, grid_t0_ns)?;
        write_long_spans(dir, &long_spans, sc.rate_hz)?;
        write_unseen(dir, unseen.as_ref(), sc.rate_hz)?;
        if let (Some(series), Some(t0)) = (host.series, grid_t0_ns) {
            let path = dir.join("host.csv");
            std::fs::write(&path, series.to_csv(t0))
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
    }
    let shortest_dwell_s = summary
        .get("switches")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .filter(|s| {
            matches!(
                s.get("why").and_then(Value::as_str),
                Some("detected" | "dwell-expired")
            )
        })
        .filter_map(|s| s.get("dwell_s").and_then(Value::as_f64))
        .reduce(f64::min);
    let limits = sc.budget.resolve(period_us);
    let plant_tick = |k: &str| {
        plant
            .get("counters")
            .and_then(|c| c.get(k))
            .and_then(Value::as_u64)
    };
    let safety = Safety {
        safe_state_at: plant_tick("safe_state_at"),
        drive_fault_at: plant_tick("drive_fault_at"),
        drive_watchdog_trips: counters(&drive_emulator, "watchdog_trips"),
    };
    let checks = verdict::checks(
        &limits,
        &round_trip,
        &supervisor_compute,
        &late_ticks,
        &safety,
    );
    let mut reasons = match sc.runtime.mode {
        Mode::Realtime => verdict::reasons(&checks),
        // Lockstep waits for every sample: its latencies are not a budget's business.
        Mode::Lockstep => {
            let judged: Vec<verdict::Check> = checks
                .iter()
                .filter(|c| !verdict::judges_timing(c))
                .cloned()
                .collect();
            verdict::reasons(&judged)
        }
    };
    for p in processes.iter().filter(|p| !p.ok) {
        reasons.push(p.describe());
    }
    let verdict = match sc.runtime.mode {
        Mode::Lockstep => "n/a (lockstep)".to_string(),
        Mode::Realtime if reasons.is_empty() => "PASS".to_string(),
        Mode::Realtime => "FAIL".to_string(),
    };
    let v = Verdict {
        mode: sc.runtime.mode.as_str(),
        period_us,
        round_trip,
        supervisor_compute,
        late_ticks,
        safety,
        deadline_misses,
        ticks,
        shortest_dwell_s,
        shortest_dwell_periods: shortest_dwell_s.map(|d| d * sc.rate_hz),
        budget: sc.budget,
        limits,
        checks,
        verdict,
        reasons,
    };
    // The shadow: the same scenario through the in-process executor, tick by tick.
    let (shadow, detections) = match (&run_summary, sc.runtime.mode, shadow) {
        (Some(run), Mode::Realtime, true) => (
            shadow::compare(sc, dir, &late, run).ok(),
            shadow::label_detections(sc, run, &late),
        ),
        (Some(run), _, _) => (None, shadow::label_detections(sc, run, &late)),
        _ => (None, Vec::new()),
    };
    let runtime_section = serde_json::json!({
        "run_id": run_id.as_str(),
        "mode": sc.runtime.mode.as_str(),
        "wait": sc.runtime.wait.to_string(),
        // What each process waited with: the supervisor's window may open earlier
        // (`RuntimeSettings::wait_for`).
        "waits": role_waits(sc),
        "command_deadline": sc.runtime.command_deadline_at(1e9 / sc.rate_hz),
        "grid_phase": sc.runtime.grid_phase_at(1e9 / sc.rate_hz),
        "torque_deadline": sc.runtime.torque_deadline,
        "sched": sc.runtime.sched.as_str(),
        "priorities": sc.runtime.priorities,
        "cores": sc.runtime.cores,
        "placement": sc.runtime.placement.as_str(),
        "processes": processes,
        "plant": plant,
        "controller_bank": bank,
        "supervisor": sup,
        "drive_backend": sc.runtime.drive.backend.as_str(),
        "drive_emulator": drive_emulator,
        "verdict": v,
        "host": {
            "facts": host.facts,
            "sampled": host.series.map(|s| s.summary()),
            "stalls": host.stalls.map(|s| s.summary()),
            "keep_awake": host.awake,
            "cpu_latency": host.cpu_latency,
            "off_cpu": off_cpu_summary(&off_cpu),
            "late_wakes": late_wakes_summary(&late_wakes),
            "unseen": unseen.as_ref().map(|l| serde_json::json!({
                "fifo": l.fifo,
                "alone": l.alone,
                "pickups": l.pickups,
                "max_lost_us": l.max_ns as f64 / 1e3,
                "threshold_us": l.threshold_ns as f64 / 1e3,
                "over_threshold": l.held.len() as u64 + l.dropped,
                "dropped": l.dropped,
            })),
            "long_spans": per_role(&long_spans, |l| serde_json::json!({
                "spans": l.spans,
                "threshold_us": l.threshold_ns as f64 / 1e3,
                "long": l.long.len() as u64 + l.dropped,
                "dropped": l.dropped,
            })),
        },
        "shadow": shadow,
        "detections": detections,
    });
    let spliced = summary_text
        .filter(|_| summary.is_object() && summary.get("runtime").is_none())
        .and_then(|t| append_key(&t, "runtime", &runtime_section));
    let path = dir.join("summary.json");
    match spliced {
        Some(text) => {
            std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?
        }
        None => {
            if let Value::Object(map) = &mut summary {
                map.insert("runtime".into(), runtime_section);
            }
            crate::entry::write_json(&path, &summary)?;
        }
    }
    Ok((v, shadow))
}

/// What the machine tells about a run.
struct Host<'a> {
    facts: &'a HostFacts,
    series: Option<&'a HostSeries>,
    /// vCPU stalls seen by the probe (realtime runs).
    stalls: Option<&'a Stalls>,
    /// What kept the loop's CPUs awake (realtime runs with `keep_awake`).
    awake: Option<&'a AwakeReport>,
    /// The run's CPU latency request and what the idle loop did.
    cpu_latency: Option<&'a CpuLatencyReport>,
}

/// `runtime.waits` of `summary.json`: the wait each process used, by binary.
fn role_waits<const N: usize, M: PlantFile<N>>(sc: &Scenario<N, M>) -> Value {
    let timing = sc.runtime.timing(sc.rate_hz, sc.ticks());
    Role::ALL
        .iter()
        .map(|&r| {
            let wait = sc.runtime.wait_for(r, &timing).to_string();
            (r.binary().to_string(), Value::from(wait))
        })
        .collect::<serde_json::Map<String, Value>>()
        .into()
}

/// The CPUs for the launcher's own threads: those this thread may use but the roles' pinned
/// cores when another is left ([`runtime::rt::helper_cpus`]); `None` when no role is pinned.
fn helpers_off_loop_cores(cores: &[Option<usize>; 3]) -> Option<Vec<usize>> {
    let loop_cores: Vec<usize> = cores.iter().flatten().copied().collect();
    (!loop_cores.is_empty())
        .then(|| runtime::rt::helper_cpus(&runtime::rt::current_affinity(), &loop_cores))
}

/// The calling thread moved to some CPUs for a run, and back to where it was when dropped.
struct PinnedFor {
    before: Vec<usize>,
}

impl PinnedFor {
    fn run(cpus: &[usize]) -> PinnedFor {
        let before = runtime::rt::current_affinity();
        runtime::rt::set_current_affinity(cpus);
        PinnedFor { before }
    }
}

impl Drop for PinnedFor {
    fn drop(&mut self) {
        runtime::rt::set_current_affinity(&self.before);
    }
}

/// The CPUs to keep awake: the roles' cores, or every CPU this process may use when a role
/// is not pinned (the scheduler may put it on any of them).
fn awake_cpus(cores: &[Option<usize>; 3]) -> Vec<usize> {
    let mut cpus = match cores.iter().copied().collect::<Option<Vec<usize>>>() {
        Some(pinned) => pinned,
        None => runtime::rt::current_affinity(),
    };
    cpus.sort_unstable();
    cpus.dedup();
    cpus
}

/// Each role's `counters.<key>` log of its report, by [`Role`] index; `None` where the report
/// has none or `keep` refuses it (lockstep, an older binary, a process that died).
fn role_logs<T: serde::de::DeserializeOwned>(
    [plant, bank, sup]: [&Value; 3],
    key: &str,
    keep: fn(&T) -> bool,
) -> [Option<T>; 3] {
    let of = |v: &Value| {
        v.get("counters")
            .and_then(|c| c.get(key))
            .and_then(|l| serde_json::from_value::<T>(l.clone()).ok())
            .filter(keep)
    };
    let mut logs = [None, None, None];
    logs[Role::Plant as usize] = of(plant);
    logs[Role::Bank as usize] = of(bank);
    logs[Role::Supervisor as usize] = of(sup);
    logs
}

/// Each role's off-CPU log (`counters.off_cpu`); `None` where it measured no span.
fn off_cpu_logs(plant: &Value, bank: &Value, sup: &Value) -> [Option<OffCpuLog>; 3] {
    role_logs([plant, bank, sup], "off_cpu", |l: &OffCpuLog| l.spans > 0)
}

/// Each role's late wake-ups (`counters.late_wakes`); `None` where its loop never slept on a
/// timer.
fn late_wake_logs(plant: &Value, bank: &Value, sup: &Value) -> [Option<LateWakeLog>; 3] {
    role_logs([plant, bank, sup], "late_wakes", |l: &LateWakeLog| {
        l.sleeps > 0
    })
}

/// `runtime.host.late_wakes` of `summary.json`: per role, its loop thread's timed sleeps and
/// the ones that returned late (those are in `late_wakes.csv`).
fn late_wakes_summary(logs: &[Option<LateWakeLog>; 3]) -> Value {
    per_role(logs, |l| {
        serde_json::json!({
            "fifo": l.fifo,
            "sleeps": l.sleeps,
            "max_us": l.max_ns as f64 / 1e3,
            "threshold_us": l.threshold_ns as f64 / 1e3,
            "late": l.wakes.len() as u64 + l.dropped,
            "dropped": l.dropped,
            "not_only_sleep": l.not_only_sleep,
        })
    })
}

/// `{binary: f(log)}` for every role that has a log.
fn per_role<T>(logs: &[Option<T>; 3], f: impl Fn(&T) -> Value) -> Value {
    let mut out = serde_json::Map::new();
    for role in Role::ALL {
        if let Some(l) = &logs[role as usize] {
            out.insert(role.binary().into(), f(l));
        }
    }
    Value::Object(out)
}

/// `late_wakes.csv`: every timed sleep of a loop thread that returned at least its threshold
/// late, by role; times in s from the grid's t_0.
fn write_late_wakes(
    dir: &Path,
    logs: &[Option<LateWakeLog>; 3],
    grid_t0_ns: Option<u64>,
) -> Result<(), String> {
    use std::fmt::Write as _;
    let Some(t0) = grid_t0_ns else {
        return Ok(());
    };
    let mut text = String::from("process,tick,due_s,late_us\n");
    for role in Role::ALL {
        for &[k, due, late] in logs[role as usize].iter().flat_map(|l| &l.wakes) {
            let _ = writeln!(
                text,
                "{},{k},{},{}",
                role.binary(),
                (due as i128 - t0 as i128) as f64 / 1e9,
                late as f64 / 1e3
            );
        }
    }
    let path = dir.join("late_wakes.csv");
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
}

/// `unseen.csv`: every tick the supervisor lost at least the log's threshold off the CPU
/// while its state waited for its poll loop or after the pickup, with how late that tick's
/// command left (0: on time).
fn write_unseen(dir: &Path, log: Option<&UnseenLog>, rate_hz: f64) -> Result<(), String> {
    use std::fmt::Write as _;
    let mut text = String::from("tick,time_s,unseen_us,off_after_us,command_late_us\n");
    for &[k, unseen, off_after, late] in log.iter().flat_map(|l| &l.held) {
        let _ = writeln!(
            text,
            "{k},{},{},{},{}",
            k as f64 / rate_hz,
            unseen as f64 / 1e3,
            off_after as f64 / 1e3,
            late as f64 / 1e3
        );
    }
    let path = dir.join("unseen.csv");
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
}

/// `long_spans.csv`: every span (wake-up to next sleep) of a loop thread of at least a
/// period, by role, with what it ran and blocked on.
fn write_long_spans(
    dir: &Path,
    logs: &[Option<LongSpanLog>; 3],
    rate_hz: f64,
) -> Result<(), String> {
    use std::fmt::Write as _;
    let mut text = String::from("process,tick,time_s,wall_us,ran_us,blocked_us\n");
    for role in Role::ALL {
        for &[k, wall, ran, blocked] in logs[role as usize].iter().flat_map(|l| &l.long) {
            let _ = writeln!(
                text,
                "{},{k},{},{},{},{}",
                role.binary(),
                k as f64 / rate_hz,
                wall as f64 / 1e3,
                ran as f64 / 1e3,
                blocked as f64 / 1e3
            );
        }
    }
    let path = dir.join("long_spans.csv");
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
}

/// What the loop threads measured of themselves, by [`Role`] index.
struct Loops<'a> {
    off_cpu: &'a [Option<OffCpuLog>; 3],
    late_wakes: &'a [Option<LateWakeLog>; 3],
    /// The supervisor's states that waited while its poll loop did not run.
    unseen: Option<&'a UnseenLog>,
}

/// `runtime.host.off_cpu` of `summary.json`: per role, the time its loop thread wanted the
/// CPU and did not have it (the ticks themselves are in `off_cpu.csv`).
fn off_cpu_summary(logs: &[Option<OffCpuLog>; 3]) -> Value {
    per_role(logs, |l| {
        serde_json::json!({
            "fifo": l.fifo,
            "spans": l.spans,
            "total_ms": l.total_ns as f64 / 1e6,
            "max_us": l.max_ns as f64 / 1e3,
            "threshold_us": l.threshold_ns as f64 / 1e3,
            "ticks_over_threshold": l.ticks.len() as u64 + l.dropped,
            "dropped": l.dropped,
        })
    })
}

/// `off_cpu.csv`: every tick a loop thread lost at least its threshold of CPU, by role.
fn write_off_cpu(dir: &Path, logs: &[Option<OffCpuLog>; 3], rate_hz: f64) -> Result<(), String> {
    use std::fmt::Write as _;
    let mut text = String::from("process,tick,time_s,off_cpu_us\n");
    for role in Role::ALL {
        for &[k, ns] in logs[role as usize].iter().flat_map(|l| &l.ticks) {
            let _ = writeln!(
                text,
                "{},{k},{},{}",
                role.binary(),
                k as f64 / rate_hz,
                ns as f64 / 1e3
            );
        }
    }
    let path = dir.join("off_cpu.csv");
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
}

/// Counts the late ticks and attributes each burst of consecutive late ticks (one stall)
/// with the host's counters: steal, RT throttling, or preemption by another task, which at
/// SCHED_FIFO only the kernel's non-preemptible sections can do (the machine's preemption
/// model) and at SCHED_OTHER is the loop's own exposure to load (unexplained).
fn attribute<const N: usize, M: PlantFile<N>>(
    late: &LateLog,
    ticks: u64,
    sc: &Scenario<N, M>,
    grid_t0_ns: Option<u64>,
    host: &Host,
    loops: &Loops,
) -> (LateTicks, Vec<(u64, Cause)>) {
    let off_cpu = loops.off_cpu;
    let period = (1e9 / sc.rate_hz).round() as u64;
    let (Some(series), Some(t0)) = (host.series, grid_t0_ns) else {
        let named = late
            .distinct_ticks()
            .into_iter()
            .map(|k| (k, Cause::Unexplained));
        return (
            LateTicks::of(late, ticks, |_| Cause::Unexplained),
            named.collect(),
        );
    };
    let fifo = |role: Role| sc.runtime.priorities[role as usize].is_some();
    // Another role at a higher SCHED_FIFO priority preempts this one without a yield: its
    // run would read as this role's off-CPU time.
    let outranked = |role: Role| {
        let p = sc.runtime.priorities[role as usize];
        Role::ALL
            .iter()
            .any(|&o| o != role && sc.runtime.priorities[o as usize] > p)
    };
    // The deadline a role's own lateness misses, counted from the tick's grid instant (the
    // real one runs from the plant's wake-up or the state's publication, a few us later): the
    // supervisor's command misses the bank's command deadline (`command_stale`), the bank's
    // torque the plant's torque deadline (`torque_deadline`).
    let timing = sc.runtime.timing(sc.rate_hz, sc.ticks());
    let missed_by = |role: Role, kinds: &[LateKind]| -> Option<u64> {
        match role {
            Role::Supervisor if kinds.contains(&LateKind::CommandStale) => {
                Some(timing.command_deadline_ns)
            }
            Role::Bank if kinds.contains(&LateKind::TorqueDeadline) => {
                Some(timing.torque_deadline_ns)
            }
            _ => None,
        }
    };
    // The part of a role's window lead beyond the run's (the supervisor's on a CPU of its
    // own, `RuntimeSettings::wait_for`): a stop or an unwoken sleep inside it ends before the
    // run's own window would have opened, so the weights below take it as slack, not as
    // lateness (0 for every other role).
    let extra_lead = |role: Role| {
        let own = sc.runtime.wait_for(role, &timing).lead_ns();
        own.saturating_sub(timing.wait.lead_ns())
    };
    let steal_margin = 1_000_000_000 / runtime::host::clock_ticks_per_s();
    // The bursts: runs of consecutive late ticks, attributed once each.
    let distinct = late.distinct_ticks();
    let mut causes = std::collections::BTreeMap::new();
    let mut i = 0;
    while i < distinct.len() {
        let mut j = i;
        while j + 1 < distinct.len() && distinct[j + 1] == distinct[j] + 1 {
            j += 1;
        }
        let (a, b) = (distinct[i], distinct[j]);
        // Which processes could have made it late: the plant for its own wake-up; the chain
        // (plant, supervisor, bank) for a torque or a command that came late.
        let kinds = late.kinds_of(a);
        let mut suspects = Vec::with_capacity(3);
        if kinds.contains(&LateKind::GridSkipped) {
            suspects.push(Role::Plant);
        }
        if kinds.contains(&LateKind::TorqueDeadline) || kinds.contains(&LateKind::CommandStale) {
            // The plant too: a state published late (a wake-up late by less than a period,
            // so no grid point skipped) starts the whole chain late.
            suspects.extend([Role::Plant, Role::Supervisor, Role::Bank]);
        }
        if kinds.contains(&LateKind::StateMissed) {
            suspects.extend([Role::Plant, Role::Supervisor]);
        }
        // The CPUs the suspects run on (`None`: any, when one of them is not pinned): the
        // chain waits while any of them is stopped, so a stop of the supervisor's CPU makes
        // the bank's command stale on the other one.
        let chain_cpus: Option<Vec<usize>> = suspects
            .iter()
            .map(|&r| sc.runtime.cores[r as usize])
            .collect();
        let due = t0 + a * period;
        let ran = t0 + (b + 1) * period;

        // A short stop makes a burst of a few ticks (the skipped grid point, the missed
        // state, the catch-up): a stop of `stop_ns` at the burst's first tick explains a burst
        // no longer than itself and three periods, never a longer one.
        let short_after = |stop_ns: u64| ran - due <= stop_ns + 3 * period;
        let cause = suspects
            .iter()
            .map(|&role| {
                let c = series.attribute(
                    due,
                    ran,
                    Some(role as usize),
                    fifo(role),
                    &host.facts.rt_throttle,
                );
                // A throttled thread is runnable and off the CPU too: throttling first.
                if matches!(c, LateCause::Throttling { .. }) {
                    return Cause::Throttling;
                }
                // The role's own thread, at SCHED_FIFO as the kernel had it (a refused
                // SCHED_FIFO runs on at SCHED_OTHER, where the load shares its CPU), with no
                // other role above its priority (that one may have had its CPU), wanted the
                // CPU and did not have it (its off-CPU time, exact to the microsecond) for at
                // least half the burst, or for half a period at its first tick of a short
                // burst: the host held the vCPU.
                if let (true, Some(log)) = (fifo(role), &off_cpu[role as usize]) {
                    let from = a.saturating_sub(1);
                    let first = log.between(from, a).saturating_sub(extra_lead(role));
                    let whole = log.between(from, b).saturating_sub(extra_lead(role));
                    if log.fifo
                        && !outranked(role)
                        && (2 * whole >= ran - due || (2 * first >= period && short_after(first)))
                    {
                        return Cause::Steal;
                    }
                }
                // The role's own timed sleeps (the clock's, a window's), at SCHED_FIFO as the
                // kernel had it (no timer slack), that did nothing but sleep (no stop, no page
                // read from disk: one voluntary switch) and returned late while the thread
                // waited on the run queue for at most the wait the host's counters bound
                // around each: the rest of each lateness the thread was not woken, its timer's
                // interrupt not delivered (the host held the vCPU; or the guest's kernel held
                // interrupts off, which the guest cannot tell apart, as for the probe). Only a
                // part of at least `LateWakeLog::FLOOR_NS` counts, whatever the rate: ordinary
                // wake-ups are late by less. Weighed as the off-CPU time is: at least half the
                // burst, or half a period at the first tick of a short burst.
                if let (true, Some(log)) = (fifo(role), &loops.late_wakes[role as usize]) {
                    let unwoken_one = |&[_, due_ns, late_ns]: &[u64; 3]| -> u64 {
                        series
                            .runqueue_wait_bound(role as usize, due_ns, due_ns + late_ns)
                            .map_or(0, |w| late_ns.saturating_sub(w))
                    };
                    let unwoken = |wakes: &[[u64; 3]]| -> u64 {
                        wakes
                            .iter()
                            .map(unwoken_one)
                            .filter(|&u| u >= LateWakeLog::FLOOR_NS)
                            .sum()
                    };
                    let from = a.saturating_sub(1);
                    let first = unwoken(log.between(from, a)).saturating_sub(extra_lead(role));
                    // Or the sleep for the burst's first tick, unwoken until after the deadline
                    // this role had to meet for that tick (`missed_by`): it could not have been
                    // on time, however short its slack. Half a period is only a weight; with a
                    // command deadline of 0.15 T the supervisor's slack (the window's lead and
                    // the deadline, 350 us at 1 kHz) is shorter than that.
                    let past_deadline = missed_by(role, &kinds).is_some_and(|deadline_ns| {
                        log.between(a, a).iter().any(|w| {
                            let u = unwoken_one(w);
                            u >= LateWakeLog::FLOOR_NS
                                && w[1] + u >= t0 + a * period + deadline_ns
                                && short_after(u)
                        })
                    });
                    if log.fifo
                        && (2 * unwoken(log.between(from, b)).saturating_sub(extra_lead(role))
                            >= ran - due
                            || (2 * first >= period && short_after(first))
                            || past_deadline)
                    {
                        return Cause::Steal;
                    }
                }
                // The supervisor, alone on its CPU at SCHED_FIFO, was off it while the burst's
                // first state waited for its poll loop and from the pickup to the send
                // (`UnseenLog`), for at least as long as that tick's command came after its
                // deadline: without those stops the command would have been on time. Placed
                // to the microsecond, where the span's off-CPU total above cannot say
                // whether a stop fell before the state came.
                if let (Role::Supervisor, true, Some(log)) = (role, fifo(role), loops.unseen) {
                    // Each part counts from the log's threshold: a look's microsecond, the
                    // probe's preemption, are not a stop.
                    let part = |ns: u64| if ns >= log.threshold_ns { ns } else { 0 };
                    let held = log.of(a).is_some_and(|[_, unseen, off_after, late]| {
                        let lost = part(unseen) + part(off_after);
                        late > 0 && lost >= late && short_after(lost)
                    });
                    if log.fifo
                        && log.alone
                        && !outranked(role)
                        && kinds.contains(&LateKind::CommandStale)
                        && held
                    {
                        return Cause::Steal;
                    }
                }
                // The vCPUs the burst's chain runs on (`chain_cpus`) stopped for at least
                // half the burst (from the period before it, when the work that came late
                // began; the stall as seen, a lower bound of the stop), or, for a short burst,
                // for at least half a period around its first tick, allowing the probe's
                // interval there (a stop began up to one interval before the probe saw it):
                // the machine.
                let cpus = chain_cpus.as_deref();
                let probe_saw = |seen: &dyn Fn(&Stalls, u64, u64) -> u64| {
                    host.stalls.is_some_and(|s| {
                        let from = due.saturating_sub(period);
                        let whole = seen(s, from, ran);
                        let first = seen(s, from, due + period);
                        let first_max = first + s.interval_ns;
                        s.fifo
                            && ((whole > 0 && 2 * whole >= ran - due)
                                || (first > 0 && 2 * first_max >= period && short_after(first_max)))
                    })
                };
                if probe_saw(&|s, t0, t1| s.stalled_on(t0, t1, cpus)) {
                    return Cause::Steal;
                }
                // A late timed sleep of the role at the burst's first tick (as above: at
                // SCHED_FIFO, nothing but a sleep) inside which the probe saw the vCPU stopped:
                // the probe (on the role's CPU, any CPU for a role not pinned, as above),
                // waking once a millisecond beside fast loops, may see only a stop's
                // end (at 10 kHz, 0.45 ms of a 1.1 ms stop that held the plant's and the bank's
                // timers together, 2026-12-24), but the stop held the role's timer too, so the
                // host's counters' bound on the run-queue wait (5 ms samples) is not needed.
                // Weighed as a sleep's part is: half a period, the burst no longer than the
                // sleep's lateness and three periods.
                if let (true, Some(log), Some(stalls)) =
                    (fifo(role), &loops.late_wakes[role as usize], host.stalls)
                {
                    let cpu = sc.runtime.cores[role as usize];
                    let held =
                        log.between(a.saturating_sub(1), a)
                            .iter()
                            .any(|&[_, due_ns, late_ns]| {
                                late_ns >= LateWakeLog::FLOOR_NS
                                    && 2 * late_ns.saturating_sub(extra_lead(role)) >= period
                                    && short_after(late_ns.saturating_sub(extra_lead(role)))
                                    && stalls.stalled_between(due_ns, due_ns + late_ns, cpu) > 0
                            });
                    if log.fifo && stalls.fifo && held {
                        return Cause::Steal;
                    }
                }
                match c {
                    LateCause::Throttling { .. } => Cause::Throttling,
                    LateCause::Steal { .. } => Cause::Steal,
                    // The kernel counts steal in USER_HZ ticks: a stall of a few ms shows in
                    // the counter up to one tick later, so steal is looked for at the
                    // counter's resolution around the stall, and may be up to a tick more
                    // than counted; but not more: one tick of steal does not explain a burst of
                    // a second.
                    _ if {
                        let stolen = series
                            .steal_between(due.saturating_sub(steal_margin), ran + steal_margin)
                            .total_ns;
                        stolen > 0 && 2 * (stolen + steal_margin) >= ran - due
                    } =>
                    {
                        Cause::Steal
                    }
                    LateCause::Preempted { .. } if fifo(role) => Cause::Preempted,
                    // The probe on the chain's CPUs, at SCHED_FIFO 99, woken but held off
                    // its CPU as the stall rule weighs a stop (`runtime::stall`: a
                    // non-preemptible kernel path of another task, or the host stopping the
                    // vCPU after the wake-up): what held a thread above the loop held the
                    // loop's too. The role at SCHED_FIFO: at SCHED_OTHER load is the loop's
                    // own exposure.
                    _ if fifo(role) && probe_saw(&|s, t0, t1| s.delayed_on(t0, t1, cpus)) => {
                        Cause::Preempted
                    }
                    _ => Cause::Unexplained,
                }
            })
            .min_by_key(|c| match c {
                Cause::Throttling => 0,
                Cause::Steal => 1,
                Cause::Preempted => 2,
                Cause::Unexplained => 3,
            })
            .unwrap_or(Cause::Unexplained);
        for &k in &distinct[i..=j] {
            causes.insert(k, cause);
        }
        i = j + 1;
    }
    let mut named = Vec::with_capacity(distinct.len());
    let counts = LateTicks::of(late, ticks, |k| {
        let c = causes.get(&k).copied().unwrap_or(Cause::Unexplained);
        named.push((k, c));
        c
    });
    (counts, named)
}

/// `late.csv`: every late tick of the run with its kinds and the cause it was given, and
/// `stalls.csv`: every vCPU stall the probe saw (`stall`) and every wake-up of it held off its
/// CPU (`delay`); times in s from the grid's t_0.
fn write_late_records(
    dir: &Path,
    late: &LateLog,
    named: &[(u64, Cause)],
    rate_hz: f64,
    grid_t0_ns: Option<u64>,
    stalls: Option<&Stalls>,
) -> Result<(), String> {
    use std::fmt::Write as _;
    let mut text = String::from("tick,time_s,kinds,cause\n");
    for &(k, c) in named {
        let kinds: Vec<&str> = late.kinds_of(k).iter().map(|k| k.as_str()).collect();
        let _ = writeln!(
            text,
            "{k},{},{},{}",
            k as f64 / rate_hz,
            kinds.join("+"),
            c.as_str()
        );
    }
    let path = dir.join("late.csv");
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    let (Some(stalls), Some(t0)) = (stalls, grid_t0_ns) else {
        return Ok(());
    };
    let mut text = String::from("kind,cpu,due_s,woke_s,len_us\n");
    let s = |t: u64| (t as i128 - t0 as i128) as f64 / 1e9;
    let kinds = [("stall", &stalls.stalls), ("delay", &stalls.delays)];
    for (kind, list) in kinds {
        for st in list {
            let _ = writeln!(
                text,
                "{kind},{},{},{},{}",
                st.cpu,
                s(st.due_ns),
                s(st.woke_ns),
                st.len_ns() as f64 / 1e3
            );
        }
    }
    let path = dir.join("stalls.csv");
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
}

/// `text` (a pretty-printed JSON object) with `"key": value` appended as its last member,
/// every other byte unchanged; `None` if `text` does not end like an object.
fn append_key(text: &str, key: &str, value: &Value) -> Option<String> {
    let body = text.trim_end().strip_suffix('}')?.trim_end();
    let value = serde_json::to_string_pretty(value)
        .ok()?
        .replace('\n', "\n  ");
    let sep = if body.ends_with('{') { "" } else { "," };
    Some(format!("{body}{sep}\n  \"{key}\": {value}\n}}\n"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::late::LateKind;
    use runtime::stall::Stall;

    const NONE: [Option<OffCpuLog>; 3] = [None, None, None];
    const NO_WAKES: [Option<LateWakeLog>; 3] = [None, None, None];

    /// The loops' own measures: off-CPU time only.
    fn loops(off_cpu: &[Option<OffCpuLog>; 3]) -> Loops<'_> {
        Loops {
            off_cpu,
            late_wakes: &NO_WAKES,
            unseen: None,
        }
    }

    fn scenario() -> Scenario {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/paper-case1.toml");
        Scenario::load(&path).unwrap()
    }

    /// The launcher leaves the roles' pinned cores for a run and comes back after it, even
    /// when it returns early: `bench loop` runs many cells in one process, and hogs or
    /// references it starts later inherit this thread's CPU set.
    #[test]
    fn the_launcher_leaves_the_loop_cores_for_a_run_only() {
        let before = runtime::rt::current_affinity();
        assert_eq!(helpers_off_loop_cores(&[None, None, None]), None);
        let first = before[0];
        let helpers = helpers_off_loop_cores(&[Some(first), Some(first), None]).unwrap();
        if before.len() > 1 {
            assert!(!helpers.contains(&first), "{helpers:?}");
        } else {
            assert_eq!(helpers, before);
        }
        let on_error = || -> Result<(), String> {
            let _pinned = PinnedFor::run(&helpers);
            assert_eq!(runtime::rt::current_affinity(), helpers);
            Err("a run that failed".into())
        };
        assert!(on_error().is_err());
        assert_eq!(runtime::rt::current_affinity(), before);
    }

    /// A burst the probe saw the vCPU stop through is the machine's (steal); a late tick with
    /// no stall and no counter behind it stays unexplained; a probe that was not SCHED_FIFO
    /// explains nothing.
    #[test]
    fn stalls_seen_by_the_probe_explain_late_ticks() {
        let sc = scenario();
        let (t0, ms) = (1_000_000_000u64, 1_000_000u64);
        let mut late = LateLog::with_capacity(16);
        for k in 100..=104 {
            late.record(LateKind::GridSkipped, k);
        }
        late.record(LateKind::TorqueDeadline, 200);
        let stalls = Stalls {
            fifo: true,
            interval_ns: 500_000,
            stalls: vec![Stall {
                cpu: 0,
                due_ns: t0 + 100 * ms + 400_000,
                woke_ns: t0 + 105 * ms + 100_000,
            }],
            ..Stalls::default()
        };
        let facts = HostFacts::read();
        let series = HostSeries::empty();
        let host = Host {
            facts: &facts,
            series: Some(&series),
            stalls: Some(&stalls),
            awake: None,
            cpu_latency: None,
        };
        let (counts, named) = attribute(&late, 1000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained, counts.total), (5, 1, 6));
        assert_eq!(named.len(), 6);
        assert_eq!(named[5], (200, Cause::Unexplained));
        assert!(named[..5].iter().all(|&(_, c)| c == Cause::Steal));

        let not_fifo = Stalls {
            fifo: false,
            ..stalls.clone()
        };
        let host = Host {
            stalls: Some(&not_fifo),
            ..host
        };
        let (counts, _) = attribute(&late, 1000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained), (0, 6));
    }

    /// Roles pinned plant and bank on CPU 0, the supervisor on CPU 1 (the default placement):
    /// a burst of stale commands while the two vCPUs stopped by turns (2026-12-25, a `bench
    /// loop` cell) is the host's, since the chain plant -> supervisor -> bank waits while
    /// either is stopped, though neither CPU alone was stopped for half the burst. A burst of
    /// the plant's own skipped grid points looks at the plant's CPU only.
    #[test]
    fn stops_of_any_cpu_of_the_chain_explain_its_burst() {
        let mut sc = scenario();
        sc.runtime.cores = [Some(0), Some(0), Some(1)];
        let (t0, ms, us) = (1_000_000_000u64, 1_000_000u64, 1_000u64);
        let at = |k: u64, from_us: u64, to_us: u64, cpu: u16| Stall {
            cpu,
            due_ns: t0 + k * ms + from_us * us,
            woke_ns: t0 + k * ms + to_us * us,
        };
        let stalls = Stalls {
            fifo: true,
            interval_ns: 500_000,
            stalls: vec![
                at(500, 200, 500, 1),
                at(501, 200, 800, 0),
                at(502, 200, 1500, 1),
                at(503, 700, 1400, 0),
                at(503, 700, 1400, 1),
            ],
            ..Stalls::default()
        };
        let facts = HostFacts::read();
        let series = HostSeries::empty();
        let host = Host {
            facts: &facts,
            series: Some(&series),
            stalls: Some(&stalls),
            awake: None,
            cpu_latency: None,
        };
        let mut stale = LateLog::with_capacity(16);
        for k in 500..=503 {
            stale.record(LateKind::CommandStale, k);
        }
        stale.record(LateKind::StateMissed, 501);
        let (counts, _) = attribute(&stale, 1000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained), (4, 0));

        let mut skipped = LateLog::with_capacity(16);
        for k in 500..=503 {
            skipped.record(LateKind::GridSkipped, k);
        }
        let (counts, _) = attribute(&skipped, 1000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained), (0, 4));
    }

    /// Beside two hogs at 1 kHz (2026-12-25): two skipped grid points, the plant's and the
    /// bank's sleeps ~2.9 ms late on CPU 0, no stall seen, but the probe on CPU 0 woken and
    /// held off its CPU for 2.8 ms. Neither load at SCHED_OTHER nor the loop holds a thread at
    /// SCHED_FIFO 99 so: the burst is the machine's preemption (the kernel or a stop after the
    /// wake-up), not unexplained. The same delay on the supervisor's CPU does not name the
    /// plant's own skipped ticks, nor does it name anything for a plant at SCHED_OTHER.
    #[test]
    fn a_probe_held_off_the_chains_cpu_names_its_burst_preempted() {
        let mut sc = scenario();
        sc.runtime.cores = [Some(0), Some(0), Some(1)];
        let (t0, ms, us) = (1_000_000_000u64, 1_000_000u64, 1_000u64);
        let delayed_on = |cpu: u16| Stalls {
            fifo: true,
            interval_ns: 500_000,
            delays: vec![Stall {
                cpu,
                due_ns: t0 + 31_706 * ms - 300 * us,
                woke_ns: t0 + 31_708 * ms + 500 * us,
            }],
            ..Stalls::default()
        };
        let facts = HostFacts::read();
        let series = HostSeries::empty();
        let mut late = LateLog::with_capacity(16);
        late.record(LateKind::GridSkipped, 31_706);
        late.record(LateKind::GridSkipped, 31_707);
        let counts = |stalls: &Stalls, sc: &Scenario| {
            let host = Host {
                facts: &facts,
                series: Some(&series),
                stalls: Some(stalls),
                awake: None,
                cpu_latency: None,
            };
            let c = attribute(&late, 60_000, sc, Some(t0), &host, &loops(&NONE)).0;
            (c.preempted, c.unexplained)
        };
        assert_eq!(counts(&delayed_on(0), &sc), (2, 0));
        assert_eq!(counts(&delayed_on(1), &sc), (0, 2));
        assert_eq!(counts(&Stalls::default(), &sc), (0, 2));
        let mut other = sc.clone();
        other.runtime.priorities[Role::Plant as usize] = None;
        assert_eq!(counts(&delayed_on(0), &other), (0, 2));
    }

    /// A 0.7 ms stop of the vCPU at a burst's first tick names the whole 3-tick burst it
    /// started (skipped grid point, missed state, catch-up), though it is far less than half
    /// of the burst; the same stop 10 ms before the burst names nothing.
    #[test]
    fn a_short_stall_at_the_first_tick_explains_its_burst() {
        let sc = scenario();
        let (t0, ms) = (1_000_000_000u64, 1_000_000u64);
        let mut late = LateLog::with_capacity(16);
        late.record(LateKind::GridSkipped, 300);
        late.record(LateKind::StateMissed, 300);
        late.record(LateKind::TorqueDeadline, 301);
        late.record(LateKind::TorqueDeadline, 302);
        let stall_at = |due_ns: u64| Stalls {
            fifo: true,
            interval_ns: 500_000,
            stalls: vec![Stall {
                cpu: 1,
                due_ns,
                woke_ns: due_ns + 700_000,
            }],
            ..Stalls::default()
        };
        let facts = HostFacts::read();
        let series = HostSeries::empty();
        let at_first = stall_at(t0 + 300 * ms - 200_000);
        let host = Host {
            facts: &facts,
            series: Some(&series),
            stalls: Some(&at_first),
            awake: None,
            cpu_latency: None,
        };
        let (counts, _) = attribute(&late, 1000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained, counts.total), (3, 0, 3));

        // The same stop at the first tick of a 40-tick burst: not the whole of it.
        let mut long = LateLog::with_capacity(64);
        for k in 300..340 {
            long.record(LateKind::GridSkipped, k);
        }
        let (counts, _) = attribute(&long, 1000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained), (0, 40));

        let before = stall_at(t0 + 290 * ms);
        let host = Host {
            stalls: Some(&before),
            ..host
        };
        let (counts, _) = attribute(&late, 1000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained), (0, 3));
    }

    /// A role's own off-CPU time names a burst steal: at least half a period at its first tick,
    /// or half the burst over it; less explains nothing, and neither does the off-CPU time of
    /// a role at SCHED_OTHER (the load shares its CPU).
    #[test]
    fn off_cpu_time_of_a_fifo_role_explains_its_burst() {
        let sc = scenario();
        assert!(
            sc.runtime.priorities.iter().all(Option::is_some),
            "shipped: SCHED_FIFO"
        );
        let t0 = 1_000_000_000u64;
        let mut late = LateLog::with_capacity(16);
        late.record(LateKind::CommandStale, 100);
        late.record(LateKind::TorqueDeadline, 100);
        late.record(LateKind::GridSkipped, 400);
        late.record(LateKind::GridSkipped, 401);
        late.record(LateKind::TorqueDeadline, 402);
        let facts = HostFacts::read();
        let series = HostSeries::empty();
        let host = Host {
            facts: &facts,
            series: Some(&series),
            stalls: None,
            awake: None,
            cpu_latency: None,
        };
        let log = |ticks: &[[u64; 2]]| {
            let mut l = OffCpuLog::with_capacity(8, 100_000);
            l.fifo = true;
            for &[k, ns] in ticks {
                l.record(k, ns);
            }
            Some(l)
        };
        let mut off = [None, None, None];
        // The bank lost 0.6 ms in tick 100; the plant 1.6 ms in tick 399, before its burst.
        off[Role::Bank as usize] = log(&[[100, 600_000], [250, 900_000]]);
        off[Role::Plant as usize] = log(&[[399, 1_600_000]]);
        let (counts, named) = attribute(&late, 1000, &sc, Some(t0), &host, &loops(&off));
        assert_eq!((counts.steal, counts.unexplained), (4, 0), "{named:?}");

        // Less than half a period, and less than half the burst: not the host's.
        off[Role::Bank as usize] = log(&[[100, 400_000]]);
        off[Role::Plant as usize] = log(&[[399, 400_000], [401, 300_000]]);
        let (counts, named) = attribute(&late, 1000, &sc, Some(t0), &host, &loops(&off));
        assert_eq!((counts.steal, counts.unexplained), (0, 4), "{named:?}");

        // 0.6 ms at the first tick of a 40-tick burst: not the whole of it.
        off[Role::Bank as usize] = None;
        off[Role::Plant as usize] = log(&[[400, 600_000]]);
        let mut long = LateLog::with_capacity(64);
        for k in 400..440 {
            long.record(LateKind::GridSkipped, k);
        }
        let (counts, _) = attribute(&long, 1000, &sc, Some(t0), &host, &loops(&off));
        assert_eq!((counts.steal, counts.unexplained), (0, 40));

        // A bank below the other roles' priority: they may have had its CPU (the plant, at
        // the top, keeps its steal).
        off[Role::Bank as usize] = log(&[[100, 600_000], [250, 900_000]]);
        off[Role::Plant as usize] = log(&[[399, 1_600_000]]);
        let mut ranked = sc.clone();
        ranked.runtime.priorities[Role::Bank as usize] = Some(70);
        let (counts, named) = attribute(&late, 1000, &ranked, Some(t0), &host, &loops(&off));
        assert_eq!((counts.steal, counts.unexplained), (3, 1), "{named:?}");
        off[Role::Plant as usize] = log(&[[399, 400_000], [401, 300_000]]);

        // A thread the kernel ran at SCHED_OTHER though FIFO was asked for: nothing either.
        off[Role::Bank as usize] = log(&[[100, 600_000]]);
        if let Some(l) = off[Role::Bank as usize].as_mut() {
            l.fifo = false;
        }
        let (counts, _) = attribute(&late, 1000, &sc, Some(t0), &host, &loops(&off));
        assert_eq!(counts.unexplained, 4);

        // The same 0.6 ms of a bank at SCHED_OTHER: the load may have had its CPU.
        let mut other = sc.clone();
        other.runtime.priorities[Role::Bank as usize] = None;
        off[Role::Bank as usize] = log(&[[100, 600_000]]);
        let (counts, _) = attribute(&late, 1000, &other, Some(t0), &host, &loops(&off));
        assert_eq!(counts.unexplained, 4);
    }

    /// At 10 kHz, a burst whose first tick a role's own timed sleep came ~1.2 ms late for, the
    /// role hardly waiting on the run queue meanwhile (the host's counters bound it), is the
    /// machine's: the timer's interrupt came late. The same lateness spent waiting on the run
    /// queue (even in a sample after the one the sleep was due in), a sleep of a thread not at
    /// SCHED_FIFO, a sleep before or after the burst, one the counters do not cover, or one
    /// below the floor explain nothing; sleeps across a longer burst explain it only together.
    #[test]
    fn a_late_timed_sleep_that_did_not_wait_explains_its_burst() {
        let mut sc = scenario();
        sc.rate_hz = 10_000.0;
        let (t0, us) = (1_000_000_000u64, 1_000u64);
        let grid = |k: u64| t0 + k * 100 * us;
        // The host's counters every 5 ms, each read in 50 us; the bank waited `bank_wait` on
        // the run queue between the samples at 2.055 and 2.060 s (the burst's sleep was due
        // before 2.055 s and returned after it).
        let series_with = |bank_wait: u64| {
            samples_every_5_ms(t0, |t_ns| {
                if t_ns >= t0 + 2_060_000 * us {
                    bank_wait
                } else {
                    0
                }
            })
        };
        let facts = HostFacts::read();
        let ticks = |from: u64, to: u64| {
            let mut l = LateLog::with_capacity(64);
            for k in from..=to {
                l.record(LateKind::TorqueDeadline, k);
            }
            l
        };
        let wakes = |fifo: bool, sleeps: &[[u64; 2]]| {
            let mut l = LateWakeLog::with_capacity(8, LateWakeLog::FLOOR_NS);
            l.fifo = fifo;
            for &[k, late] in sleeps {
                // The bank's window for tick k opens a quarter period before it.
                let due = grid(k) - 25 * us;
                l.record(k, due, due + late, true);
            }
            Some(l)
        };
        let attribute_seen =
            |late: &LateLog, sc: &Scenario, bank_wait: u64, log, stalls: Option<&Stalls>| {
                let series = series_with(bank_wait);
                let host = Host {
                    facts: &facts,
                    series: Some(&series),
                    stalls,
                    awake: None,
                    cpu_latency: None,
                };
                let mut late_wakes = NO_WAKES;
                late_wakes[Role::Bank as usize] = log;
                let loops = Loops {
                    off_cpu: &NONE,
                    late_wakes: &late_wakes,
                    unseen: None,
                };
                attribute(late, 60_000, sc, Some(t0), &host, &loops).0
            };
        let attribute_with = |late: &LateLog, sc: &Scenario, bank_wait: u64, log| {
            attribute_seen(late, sc, bank_wait, log, None)
        };
        // Ticks 20539..=20550: 1.2 ms. The bank's window for 20539, due at 2.053875 s,
        // opened at 2.055075 s.
        let burst = ticks(20539, 20550);
        let late_1_2_ms = || wakes(true, &[[20539, 1_200 * us]]);
        let c = attribute_with(&burst, &sc, 30 * us, late_1_2_ms());
        assert_eq!((c.steal, c.unexplained), (12, 0));
        // 0.8 ms of it on the run queue, counted after the sample the sleep was due in: 0.4
        // ms unwoken is neither half the burst nor a short burst's start (the wait names it
        // preempted).
        let c = attribute_with(&burst, &sc, 800 * us, late_1_2_ms());
        assert_eq!((c.steal, c.preempted), (0, 12));
        // The same 0.8 ms bound, but the stall probe (waking once a millisecond) saw the
        // vCPU stopped for the last 0.45 ms of the sleep: the stop held the bank's timer, the
        // run-queue bound does not matter. A stop seen after the sleep returned, or beside a
        // sleep at SCHED_OTHER, names nothing.
        let due = grid(20539) - 25 * us;
        let seen = |from: u64, to: u64| Stalls {
            fifo: true,
            interval_ns: 1_000_000,
            stalls: vec![Stall {
                cpu: 1,
                due_ns: from,
                woke_ns: to,
            }],
            ..Stalls::default()
        };
        let with_stall =
            |stalls: &Stalls, log| attribute_seen(&burst, &sc, 800 * us, log, Some(stalls));
        let inside = seen(due + 750 * us, due + 1_200 * us);
        let c = with_stall(&inside, late_1_2_ms());
        assert_eq!((c.steal, c.preempted), (12, 0));
        let after = seen(due + 1_300 * us, due + 1_500 * us);
        assert_eq!(with_stall(&after, late_1_2_ms()).preempted, 12);
        let other = wakes(false, &[[20539, 1_200 * us]]);
        assert_eq!(with_stall(&inside, other).steal, 0);
        // The kernel ran the bank at SCHED_OTHER, or the config did not ask for SCHED_FIFO.
        let c = attribute_with(&burst, &sc, 30 * us, wakes(false, &[[20539, 1_200 * us]]));
        assert_eq!(c.unexplained, 12);
        let mut other = sc.clone();
        other.runtime.priorities[Role::Bank as usize] = None;
        let c = attribute_with(&burst, &other, 30 * us, late_1_2_ms());
        assert_eq!(c.unexplained, 12);
        // A late sleep before or after the burst is not its cause.
        for k in [20537, 20552] {
            let c = attribute_with(&burst, &sc, 0, wakes(true, &[[k, 1_200 * us]]));
            assert_eq!(c.unexplained, 12, "a sleep for tick {k}");
        }
        // A burst past the host's counters: no bound on the wait, no cause.
        let c = attribute_with(
            &ticks(40000, 40010),
            &sc,
            0,
            wakes(true, &[[40000, 1_200 * us]]),
        );
        assert_eq!(c.unexplained, 11);
        // 3 ms: two sleeps 0.8 ms late, one at its start and one inside, explain it together
        // (half of it), neither alone.
        let long = ticks(20539, 20568);
        let both = wakes(true, &[[20539, 800 * us], [20552, 800 * us]]);
        assert_eq!(attribute_with(&long, &sc, 0, both).steal, 30);
        let c = attribute_with(&long, &sc, 0, wakes(true, &[[20539, 800 * us]]));
        assert_eq!(c.unexplained, 30);
        // A short burst of three ticks: a sleep 250 us late at its start explains it; one
        // 150 us late (over half a period, under the floor) does not, nor does one 250 us late
        // at its last tick (not its start, and less than half of it).
        let short = ticks(20539, 20541);
        let c = attribute_with(&short, &sc, 0, wakes(true, &[[20539, 250 * us]]));
        assert_eq!(c.steal, 3);
        let c = attribute_with(&short, &sc, 0, wakes(true, &[[20539, 150 * us]]));
        assert_eq!(c.unexplained, 3);
        let five = ticks(20539, 20543);
        let c = attribute_with(&five, &sc, 0, wakes(true, &[[20542, 240 * us]]));
        assert_eq!(c.unexplained, 5);
        // The sleep for the tick before the burst's first counts toward its start.
        let c = attribute_with(&short, &sc, 0, wakes(true, &[[20538, 250 * us]]));
        assert_eq!(c.steal, 3);
        // 250 us late, 100 us of it on the run queue (the sleep, for tick 20549, ends after
        // the 2.055 s sample): 150 us unwoken is under the floor.
        let c = attribute_with(
            &ticks(20549, 20551),
            &sc,
            100 * us,
            wakes(true, &[[20549, 250 * us]]),
        );
        assert_eq!(c.steal, 0);
        // At 1 kHz a short burst needs half a period at its start: 0.4 ms does not explain
        // three ticks (3 ms), 0.6 ms does.
        let khz = scenario();
        let at_1khz = |late: u64| {
            let mut l = LateWakeLog::with_capacity(8, LateWakeLog::FLOOR_NS);
            l.fifo = true;
            let due = t0 + 2053 * 1_000 * us - 200 * us;
            l.record(2053, due, due + late, true);
            Some(l)
        };
        let c = attribute_with(&ticks(2053, 2055), &khz, 0, at_1khz(400 * us));
        assert_eq!(c.unexplained, 3);
        let c = attribute_with(&ticks(2053, 2055), &khz, 0, at_1khz(600 * us));
        assert_eq!(c.steal, 3);
        // Or the sleep for the burst's first tick returned after the deadline the role had
        // to meet: the bank's window (200 us lead) for a torque due 0.2 T after the tick.
        // 0.45 ms (past it, under half a period) names the tick; 0.35 ms (inside the slack)
        // does not, nor does 0.45 ms for a kind the bank's torque does not make (a stale
        // command).
        let mut tight = khz.clone();
        tight.runtime.torque_deadline = 0.2;
        let c = attribute_with(&ticks(2053, 2053), &tight, 0, at_1khz(450 * us));
        assert_eq!(c.steal, 1);
        let c = attribute_with(&ticks(2053, 2053), &khz, 0, at_1khz(450 * us));
        assert_eq!(c.unexplained, 1);
        let c = attribute_with(&ticks(2053, 2053), &tight, 0, at_1khz(350 * us));
        assert_eq!(c.unexplained, 1);
        let mut stale = LateLog::with_capacity(8);
        stale.record(LateKind::CommandStale, 2053);
        let c = attribute_with(&stale, &tight, 0, at_1khz(450 * us));
        assert_eq!(c.unexplained, 1);
    }

    /// What the launcher saw of the host: its facts and counters, no probe, no keep-awake.
    fn sampled_only<'a>(facts: &'a HostFacts, series: &'a HostSeries) -> Host<'a> {
        Host {
            facts,
            series: Some(series),
            stalls: None,
            awake: None,
            cpu_latency: None,
        }
    }

    /// The host's counters every 5 ms from `t0` for 3.5 s, each read in 50 us: no role ran,
    /// the bank waited `bank_wait(t_ns)` on the run queue up to each sample (the others none).
    fn samples_every_5_ms(t0: u64, bank_wait: impl Fn(u64) -> u64) -> HostSeries {
        use runtime::host::{HostSample, TaskCounters, TaskId};
        let us = 1_000u64;
        let samples = (0..700u64)
            .map(|i| {
                let t_ns = t0 + i * 5_000 * us;
                let mut s = HostSample {
                    t_ns,
                    read_end_ns: t_ns + 50 * us,
                    ..Default::default()
                };
                for (task, wait_ns) in [(0, 0), (1, bank_wait(t_ns)), (2, 0)] {
                    s.tasks[task] = TaskCounters {
                        run_ns: 0,
                        wait_ns,
                        valid: true,
                    };
                }
                s
            })
            .collect();
        let tasks = Role::ALL
            .iter()
            .map(|r| TaskId::process(r.binary(), 1))
            .collect();
        HostSeries::from_samples(samples, 2, tasks, 10_000 * us)
    }

    /// A supervisor whose window sleep was not woken until after the bank's command deadline
    /// explains the stale command, whatever the deadline: at 0.15 T its slack (the window's
    /// 200 us lead and the 150 us deadline) is below the half period that otherwise weighs a
    /// sleep. Seen 2026-12-25: stale commands after window sleeps 370-410 us late.
    #[test]
    fn a_sleep_past_its_deadline_explains_a_stale_command() {
        let mut sc = scenario();
        sc.runtime.command_deadline = Some(0.15);
        let (t0, us) = (1_000_000_000u64, 1_000u64);
        let series = samples_every_5_ms(t0, |_| 0);
        let facts = HostFacts::read();
        let host = sampled_only(&facts, &series);
        let k = 1759u64;
        let stale = |kinds: &[LateKind]| {
            let mut l = LateLog::with_capacity(8);
            for &kind in kinds {
                l.record(kind, k);
            }
            l
        };
        let named = |sc: &Scenario, late: &LateLog, late_us: u64, fifo: bool| {
            let mut log = LateWakeLog::with_capacity(8, LateWakeLog::FLOOR_NS);
            log.fifo = fifo;
            // The supervisor's window opens its lead before the tick.
            let timing = sc.runtime.timing(sc.rate_hz, sc.ticks());
            let lead = sc.runtime.wait_for(Role::Supervisor, &timing).lead_ns();
            let due = t0 + k * 1_000 * us - lead;
            log.record(k, due, due + late_us * us, true);
            let mut late_wakes = NO_WAKES;
            late_wakes[Role::Supervisor as usize] = Some(log);
            let loops = Loops {
                off_cpu: &NONE,
                late_wakes: &late_wakes,
                unseen: None,
            };
            attribute(late, 60_000, sc, Some(t0), &host, &loops).0
        };
        let one = stale(&[LateKind::CommandStale]);
        assert_eq!(named(&sc, &one, 407, true).steal, 1);
        // Woken inside the slack (200 + 150 us): something else made it late.
        assert_eq!(named(&sc, &one, 300, true).unexplained, 1);
        // At 0.4 T the same 407 us is inside the slack (600 us) and under half a period.
        let mut wide = sc.clone();
        wide.runtime.command_deadline = Some(0.4);
        assert_eq!(named(&wide, &one, 407, true).unexplained, 1);
        // A sleep at SCHED_OTHER (timer slack) is no evidence; a supervisor's sleep does not
        // explain a late torque alone (the bank's deadline is not the supervisor's).
        assert_eq!(named(&sc, &one, 407, false).unexplained, 1);
        let torque = stale(&[LateKind::TorqueDeadline]);
        assert_eq!(named(&sc, &torque, 407, true).unexplained, 1);
        // On a CPU of its own its window opens 450 us before the tick: 550 us unwoken leaves
        // it 100 us after the tick, inside the deadline, and the 250 us it opened earlier than
        // the run's window are slack, not lateness (no half period); 620 us passes the deadline.
        let mut own = sc.clone();
        own.runtime.cores = [Some(0), Some(0), Some(1)];
        assert_eq!(named(&own, &one, 550, true).unexplained, 1);
        assert_eq!(named(&own, &one, 620, true).steal, 1);
        // The run's 200 us window, 550 us unwoken: half a period, as before.
        assert_eq!(named(&sc, &one, 550, true).steal, 1);
    }

    /// A stale command whose state waited unseen (the supervisor's poll loop, alone on its
    /// CPU, did not run) at least as long as the command was late is the machine's; a shorter
    /// wait, a loop on a shared CPU or one at SCHED_OTHER explains nothing. Seen 2026-12-25
    /// (run i): 8 stale commands with 125-356 us of the supervisor's off-CPU time in the span,
    /// which the span's total could not place before or after the state came.
    #[test]
    fn a_state_that_waited_unseen_explains_a_stale_command() {
        let mut sc = scenario();
        sc.runtime.command_deadline = Some(0.15);
        sc.runtime.cores = [Some(0), Some(0), Some(1)];
        let t0 = 1_000_000_000u64;
        let series = samples_every_5_ms(t0, |_| 0);
        let facts = HostFacts::read();
        let host = sampled_only(&facts, &series);
        let k = 4242u64;
        let late_of = |kinds: &[LateKind]| {
            let mut l = LateLog::with_capacity(8);
            for &kind in kinds {
                l.record(kind, k);
            }
            l
        };
        let named = |sc: &Scenario, late: &LateLog, row: [u64; 3], fifo: bool, alone: bool| {
            let mut log = UnseenLog::with_capacity(8, UnseenLog::THRESHOLD_NS);
            (log.fifo, log.alone) = (fifo, alone);
            log.record(k - 1, 300_000, 0, 250_000);
            log.record(k, row[0], row[2], row[1]);
            let loops = Loops {
                off_cpu: &NONE,
                late_wakes: &NO_WAKES,
                unseen: Some(&log),
            };
            attribute(late, 60_000, sc, Some(t0), &host, &loops).0
        };
        let stale = late_of(&[LateKind::CommandStale]);
        assert_eq!(
            named(&sc, &stale, [250_000, 120_000, 0], true, true).steal,
            1
        );
        assert_eq!(
            named(&sc, &stale, [120_000, 120_000, 0], true, true).steal,
            1
        );
        // Or lost after the pickup (in the node's step or the send), or both together.
        assert_eq!(
            named(&sc, &stale, [0, 120_000, 130_000], true, true).steal,
            1
        );
        assert_eq!(
            named(&sc, &stale, [60_000, 120_000, 60_000], true, true).steal,
            1
        );
        assert_eq!(
            named(&sc, &stale, [50_000, 120_000, 60_000], true, true).unexplained,
            1
        );
        // Microseconds (a look, the probe's preemption) are no stop, however late by little.
        assert_eq!(
            named(&sc, &stale, [3_000, 2_000, 1_000], true, true).unexplained,
            1
        );
        assert_eq!(
            named(&sc, &stale, [19_000, 19_000, 19_000], true, true).unexplained,
            1
        );
        // Waited less than the command was late: the rest is someone else's.
        assert_eq!(
            named(&sc, &stale, [100_000, 120_000, 0], true, true).unexplained,
            1
        );
        // A command on time by the supervisor's clock names nothing.
        assert_eq!(
            named(&sc, &stale, [250_000, 0, 0], true, true).unexplained,
            1
        );
        // SCHED_OTHER, or a loop that shares its CPU: no evidence.
        assert_eq!(
            named(&sc, &stale, [250_000, 120_000, 0], false, true).unexplained,
            1
        );
        assert_eq!(
            named(&sc, &stale, [250_000, 120_000, 0], true, false).unexplained,
            1
        );
        // A late torque alone is the bank's deadline, not the supervisor's.
        let torque = late_of(&[LateKind::TorqueDeadline]);
        assert_eq!(
            named(&sc, &torque, [250_000, 120_000, 0], true, true).unexplained,
            1
        );
        // A burst far longer than the wait and three periods: not this gap's.
        let mut long = LateLog::with_capacity(64);
        for j in k..k + 20 {
            long.record(LateKind::CommandStale, j);
        }
        assert_eq!(
            named(&sc, &long, [250_000, 120_000, 0], true, true).unexplained,
            20
        );
    }

    /// One jiffy (10 ms) of `/proc/stat` steal around a burst names a burst of a few ms, allowing
    /// the counter's resolution, but not a burst of a second: that stays unexplained.
    #[test]
    fn a_little_steal_does_not_explain_a_long_burst() {
        use runtime::host::{HostSample, TaskId};
        let sc = scenario();
        let (t0, ms) = (1_000_000_000u64, 1_000_000u64);
        let jiffy = 1_000_000_000 / runtime::host::clock_ticks_per_s();
        let sample = |t_ns: u64, steal: u64| {
            let mut s = HostSample {
                t_ns,
                ..Default::default()
            };
            s.cpus[0].steal = steal;
            s
        };
        // Steal: one tick on cpu0 between 1.500 and 1.505 s.
        let series = HostSeries::from_samples(
            (0..2000u64)
                .map(|i| sample(t0 + i * 5 * ms, u64::from(i >= 101)))
                .collect(),
            2,
            vec![TaskId::process("plant", 1)],
            jiffy,
        );
        let facts = HostFacts::read();
        let host = Host {
            facts: &facts,
            series: Some(&series),
            stalls: None,
            awake: None,
            cpu_latency: None,
        };
        // 30 ticks: more than twice the 10 ms counted, within twice it and one counter tick.
        let mut short = LateLog::with_capacity(64);
        for k in 500..530 {
            short.record(LateKind::GridSkipped, k);
        }
        let (counts, _) = attribute(&short, 10_000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained), (30, 0));
        let mut long = LateLog::with_capacity(2000);
        for k in 500..1500 {
            long.record(LateKind::GridSkipped, k);
        }
        let (counts, _) = attribute(&long, 10_000, &sc, Some(t0), &host, &loops(&NONE));
        assert_eq!((counts.steal, counts.unexplained), (0, 1000));
    }
}
