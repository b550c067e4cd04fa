//! `hil run`: a scenario through the three processes (the launcher is `hil::launch`).

use std::path::PathBuf;
use std::process::ExitCode;

/// `hil run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    scenario: PathBuf,
    /// lockstep (deterministic, no wall clock) or realtime (the scenario's default).
    #[arg(long)]
    mode: Option<String>,
    /// Loop rate [Hz], 100..=20000.
    #[arg(long, allow_negative_numbers = true)]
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
    #[arg(long, allow_negative_numbers = true)]
    priority: Option<i32>,
    /// Override the scenario's duration [s].
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Cores of plant, bank and supervisor, e.g. 0,0,1 or 0,0,0; `none`: left to the
    /// scheduler (default in realtime: `[runtime] placement`, auto = plant and bank on the
    /// first CPU, the supervisor on the second).
    #[arg(long)]
    cores: Option<String>,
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
    /// Do not record run.mcap (docs/recording.md).
    #[arg(long)]
    no_mcap: bool,
    /// Do not run the stall probe beside a real-time run (its late ticks are then attributed
    /// from /proc/stat and schedstat only; for measuring what the probe costs).
    #[arg(long)]
    no_stall_probe: bool,
    /// Keep the loop's CPUs out of the idle loop for the run: one busy nice-19 thread per
    /// loop CPU (every CPU unless --cores pins the roles), even without a cpuidle driver.
    /// Overrides `[runtime] keep_awake`; README, "Keeping the loop's CPUs awake".
    #[arg(long, conflicts_with = "no_keep_awake")]
    keep_awake: bool,
    /// Let the loop's CPUs idle between ticks (overrides `[runtime] keep_awake`).
    #[arg(long)]
    no_keep_awake: bool,
    /// Hold a CPU latency request of 0 us for a real-time run, so that an idle CPU polls
    /// instead of halting (as root; the default, `[runtime] pm_qos`).
    #[arg(long, conflicts_with = "no_pm_qos")]
    pm_qos: bool,
    /// Make no CPU latency request: idle CPUs halt between ticks (overrides `[runtime]
    /// pm_qos`; README, "Keeping the loop's CPUs awake").
    #[arg(long)]
    no_pm_qos: bool,
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    let unpinned = a.cores.as_deref() == Some("none");
    let cores = match a.cores.as_deref() {
        None | Some("none") => None,
        Some(s) => Some(parse_cores(s)?),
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
        unpinned,
        bin_dir: None,
        progress: true,
        run_id: a.run_id,
        keep_going: a.keep_going,
        shadow: !a.no_shadow,
        mcap: !a.no_mcap,
        stall_probe: !a.no_stall_probe,
        keep_awake: match (a.keep_awake, a.no_keep_awake) {
            (true, _) => Some(true),
            (_, true) => Some(false),
            _ => None,
        },
        pm_qos: match (a.pm_qos, a.no_pm_qos) {
            (true, _) => Some(true),
            (_, true) => Some(false),
            _ => None,
        },
    };
    let outcome = hil::launch::run(&req)?;
    println!("run {} -> {}", outcome.run_id, outcome.dir.display());
    if let Some(v) = &outcome.verdict {
        hil::verdict::print(v);
    }
    let summary = outcome.dir.join("summary.json");
    if let Ok(s) = record::Summary::read(&summary) {
        super::print_summary(&s);
    }
    // The udp link's counters (summary.json has them under runtime.plant.counters.drive and
    // runtime.drive_emulator).
    if let Some(runtime) = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .map(|mut v| v["runtime"].take())
    {
        for line in hil::drivelink::link_lines(&runtime) {
            println!("{line}");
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

/// `--cores a,b,c`: three core numbers (plant, bank, supervisor).
fn parse_cores(s: &str) -> Result<[usize; 3], String> {
    let c = s
        .split(',')
        .map(|c| {
            c.trim().parse::<usize>().map_err(|_| {
                format!("--cores: `{c}` is not a core number (expected e.g. 0,0,1, or none)")
            })
        })
        .collect::<Result<Vec<usize>, String>>()?;
    match c[..] {
        [p, b, s] => Ok([p, b, s]),
        _ => Err(format!(
            "--cores needs three cores (plant, bank, supervisor), got {}",
            c.len()
        )),
    }
}
