//! `bench`: measurements of this workspace on the machine it runs on.
//!
//! ```text
//! bench [sim] [--quick] [--core N] [--out DIR] [--scenario FILE]...
//! bench loop [--quick] [LOOP OPTIONS]        (bench loop --help)
//! bench soak [SOAK OPTIONS]                  (bench soak --help)
//! ```
//!
//! * `sim` (default): simulated-tick throughput of `hil::sim::run` and the per-tick cost of
//!   `Supervisor::step` replayed on a recorded trajectory; a Markdown table on stdout and the
//!   same figures in `DIR/sim.json`.
//! * `loop`: the three-process closed loop over placements x waits x rates beside the
//!   references (`matrix.rs`, `refloop.rs`).
//! * `soak`: one long real-time run with supervisor restarts (`soak.rs`).
//!
//! The command line is clap's (like `hil`): every subcommand prints its own `--help`. Two
//! hidden subcommands are the bench re-executing itself: `hog` (a CPU hog of `--load hogs`)
//! and `ref-role` (a role of a reference loop).

mod load;
mod machine;
mod matrix;
mod refloop;
mod report;
mod sched;
mod sim;
mod soak;
mod stats;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "bench",
    about = "Measurements of this workspace on this machine: simulation throughput, the closed loop, a soak run",
    args_conflicts_with_subcommands = false
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Options of `sim`, the default subcommand.
    #[command(flatten)]
    common: Common,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulated ticks per second and Supervisor::step cost per tick (the default).
    Sim {
        #[command(flatten)]
        common: Common,
    },
    /// The three-process closed loop over placements x waits x rates, side by side with the
    /// iceoryx2 floor, UDP on loopback and threads (report.md, report.json, .hlog files and
    /// percentile plots in DIR, default target/bench/loop). FIFO variants of the real loop
    /// need `hil run --sched`; without it those cells are skipped (listed in the report).
    Loop {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        args: LoopArgs,
    },
    /// One long real-time run with supervisor SIGKILL + restarts: RSS at start and end,
    /// deadline misses, every counter (soak.md, soak.json in DIR, default target/bench/soak).
    Soak(soak::Args),
    /// A CPU hog of `--load hogs`, started by `bench loop` itself.
    #[command(hide = true)]
    Hog {
        #[arg(allow_hyphen_values = true)]
        tag: Vec<String>,
    },
    /// A role of a reference loop, started by `bench loop` itself.
    #[command(hide = true)]
    RefRole(refloop::RoleCli),
}

/// Options every measuring subcommand understands.
#[derive(clap::Args, Debug, Clone, Default)]
struct Common {
    /// About 0.2 s in total (CI smoke) instead of a few seconds.
    #[arg(long)]
    quick: bool,
    /// Pin the benchmark thread to this core.
    #[arg(long, value_name = "N")]
    core: Option<usize>,
    /// Where the JSON figures go (default target/bench).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Scenario to measure (repeatable; default: paper-case1 and demo-case2-switching from
    /// config/scenarios, or every *.toml there when one of them is missing; `loop` uses the
    /// first, default bench-switching, whose fault switches twice in the first 0.55 s).
    #[arg(long = "scenario", value_name = "FILE")]
    scenarios: Vec<PathBuf>,
}

/// A value parser of a comma-separated list (one clap value, parsed as a whole).
fn list<T: 'static>(
    parse: fn(&str) -> Result<T, String>,
) -> impl Fn(&str) -> Result<Vec<T>, String> + Clone + Send + Sync + 'static {
    move |s: &str| s.split(',').map(|x| parse(x.trim())).collect()
}

/// Options of `bench loop`.
#[derive(clap::Args, Debug, Clone, Default)]
struct LoopArgs {
    /// Loop rates in Hz (default 1000,5000,10000).
    #[arg(long, value_name = "R,R,...", value_parser = list(|r| r.parse::<f64>().map_err(|_| format!("not a rate: `{r}`"))))]
    rates: Option<std::vec::Vec<f64>>,
    /// Core placements plant,bank,supervisor (default 0,0,0;0,1,1;0,0,1;0,1,0).
    #[arg(long, value_name = "P;P;...", value_parser = parse_placements)]
    placements: Option<std::vec::Vec<[usize; 3]>>,
    /// spin, yield, event, hybrid[:ns], window[:lead ns] (default all).
    #[arg(long, value_name = "W,W,...", value_parser = list(|w| w.parse::<runtime::wait::Wait>().map_err(|e| e.to_string())))]
    waits: Option<std::vec::Vec<runtime::wait::Wait>>,
    /// Seconds per cell (default 3; 10 at 1 kHz = 10 000 ticks).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Skip the reference loops of the real-loop cells.
    #[arg(long)]
    no_refs: bool,
    /// Skip the real `hil run` cells (references and bare matrix only).
    #[arg(long)]
    no_real: bool,
    /// quiet, hogs (two CPU-bound processes at nice 0 that the bench starts and kills
    /// itself), hogs:<n> (default quiet).
    #[arg(long = "load", value_name = "L,L,...", value_parser = list(load::Load::parse))]
    loads: Option<std::vec::Vec<load::Load>>,
    /// Scheduling variants <other|fifo>+<wait>, e.g. other+yield, fifo+event, fifo+window,
    /// fifo+window:150000 (default: --waits at SCHED_OTHER for the real loop; the three above
    /// for the bare loop).
    #[arg(long, value_name = "V,V,...", value_parser = list(sched::Variant::parse))]
    variants: Option<std::vec::Vec<sched::Variant>>,
    /// SCHED_FIFO priority of the fifo variants (default 80).
    #[arg(long, value_name = "N")]
    priority: Option<i32>,
    /// Critical paths of the bare loop: 3 (plant -> supervisor -> bank -> plant), 2 (plant ->
    /// {supervisor, bank} -> plant) (default 3,2).
    #[arg(long, value_name = "H,H,...", value_parser = list(refloop::Hops::parse_arg))]
    hops: Option<std::vec::Vec<refloop::Hops>>,
    /// Also run the bare-loop scheduling matrix (loads x variants x hops at each rate and
    /// placement); implied by --load, --variants, --hops.
    #[arg(long)]
    bare: bool,
    /// Seconds per bare-loop cell (default --duration).
    #[arg(long, value_name = "S")]
    bare_duration: Option<f64>,
    /// Run each real cell and its references N times in a row, and report every round and
    /// the median ratios (default 1): on a noisy host one cell does not settle a p99 ratio.
    #[arg(long, value_name = "N")]
    rounds: Option<usize>,
    /// Keep each cell's CPUs out of the idle loop (`hil run --keep-awake`), in the real cells
    /// and around their references alike (not in the bare-loop matrix).
    #[arg(long)]
    keep_awake: bool,
    /// Make no CPU latency request (by default `bench loop` holds one of 0 us for its whole
    /// run, covering every cell and reference alike, as `hil run` does for its runs).
    #[arg(long)]
    no_pm_qos: bool,
}

fn parse_placements(v: &str) -> Result<Vec<[usize; 3]>, String> {
    let mut ps = Vec::new();
    for p in v.split(';') {
        let cores: Vec<usize> = p
            .split(',')
            .map(|c| {
                c.trim()
                    .parse::<usize>()
                    .map_err(|_| format!("not a core: `{c}`"))
            })
            .collect::<Result<_, _>>()?;
        let cores: [usize; 3] = cores
            .try_into()
            .map_err(|_| format!("`{p}` needs three cores (plant,bank,supervisor)"))?;
        ps.push(cores);
    }
    Ok(ps)
}

/// What `sim` and `loop` run on.
#[derive(Debug, Clone)]
pub struct Opts {
    pub quick: bool,
    pub core: Option<usize>,
    pub out: PathBuf,
    pub scenarios: Vec<PathBuf>,
    pub rates: Option<Vec<f64>>,
    pub placements: Option<Vec<[usize; 3]>>,
    pub waits: Option<Vec<runtime::wait::Wait>>,
    pub duration: Option<f64>,
    pub no_refs: bool,
    pub no_real: bool,
    pub loads: Option<Vec<load::Load>>,
    pub variants: Option<Vec<sched::Variant>>,
    pub priority: Option<i32>,
    pub hops: Option<Vec<refloop::Hops>>,
    pub bare: bool,
    pub bare_duration: Option<f64>,
    pub rounds: Option<usize>,
    pub keep_awake: bool,
    pub no_pm_qos: bool,
    /// The command line, for the report.
    pub command: String,
    /// `bench soak`'s own options.
    soak: Option<soak::Args>,
    /// `bench ref-role`'s arguments.
    role: Option<refloop::RoleCli>,
}

impl Opts {
    /// The options of one subcommand: its own `common` over the top level's (`bench --quick`
    /// and `bench sim --quick` mean the same).
    fn new(top: &Common, own: &Common, l: LoopArgs, command: String) -> Opts {
        let mut scenarios = top.scenarios.clone();
        scenarios.extend(own.scenarios.iter().cloned());
        Opts {
            quick: top.quick || own.quick,
            core: own.core.or(top.core),
            out: own
                .out
                .clone()
                .or_else(|| top.out.clone())
                .unwrap_or_else(|| PathBuf::from("target/bench")),
            scenarios,
            rates: l.rates,
            placements: l.placements,
            waits: l.waits,
            duration: l.duration,
            no_refs: l.no_refs,
            no_real: l.no_real,
            loads: l.loads,
            variants: l.variants,
            priority: l.priority,
            hops: l.hops,
            bare: l.bare,
            bare_duration: l.bare_duration,
            rounds: l.rounds,
            keep_awake: l.keep_awake,
            no_pm_qos: l.no_pm_qos,
            command,
            soak: None,
            role: None,
        }
    }
}

/// The subcommand and its options from the command line (`args` without the program name).
fn parse(args: &[String]) -> Result<(String, Opts), clap::Error> {
    let cli =
        Cli::try_parse_from(std::iter::once("bench".to_string()).chain(args.iter().cloned()))?;
    let command = std::iter::once("bench".to_string())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    Ok(match cli.command {
        None => (
            "sim".into(),
            Opts::new(
                &cli.common,
                &Common::default(),
                LoopArgs::default(),
                command,
            ),
        ),
        Some(Command::Sim { common }) => (
            "sim".into(),
            Opts::new(&cli.common, &common, LoopArgs::default(), command),
        ),
        Some(Command::Loop { common, args }) => (
            "loop".into(),
            Opts::new(&cli.common, &common, args, command),
        ),
        Some(Command::Soak(a)) => ("soak".into(), {
            let mut o = Opts::new(
                &cli.common,
                &Common::default(),
                LoopArgs::default(),
                command,
            );
            o.soak = Some(a);
            o
        }),
        Some(Command::Hog { .. }) => (
            "hog".into(),
            Opts::new(
                &cli.common,
                &Common::default(),
                LoopArgs::default(),
                command,
            ),
        ),
        Some(Command::RefRole(r)) => ("ref-role".into(), {
            let mut o = Opts::new(
                &cli.common,
                &Common::default(),
                LoopArgs::default(),
                command,
            );
            o.role = Some(r);
            o
        }),
    })
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (cmd, opts) = match parse(&args) {
        Ok(p) => p,
        // clap prints the help (exit 0) or the error with a usage line (exit 2).
        Err(e) => e.exit(),
    };
    let result = match cmd.as_str() {
        "hog" => load::hog_main(),
        "ref-role" => refloop::RoleArgs::try_from(opts.role.expect("parsed"))
            .and_then(|a| refloop::role_main(&a))
            .map_err(|e| format!("ref-role: {e}")),
        "soak" => soak::main(opts.soak.expect("parsed")),
        "sim" => sim::main(&opts),
        _ => loop_main(&opts),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench {cmd}: {e}");
            ExitCode::FAILURE
        }
    }
}

fn loop_main(opts: &Opts) -> Result<(), String> {
    let scenario = opts
        .scenarios
        .first()
        .cloned()
        .unwrap_or_else(|| PathBuf::from("config/scenarios/bench-switching.toml"));
    let out = if opts.out.as_path() == std::path::Path::new("target/bench") {
        opts.out.join("loop")
    } else {
        opts.out.clone()
    };
    let mut spec = if opts.quick {
        matrix::Spec::quick(scenario, out.clone())
    } else {
        matrix::Spec::full(scenario, out.clone())
    };
    if let Some(r) = &opts.rates {
        spec.rates = r.clone();
    }
    if let Some(p) = &opts.placements {
        spec.placements = p.clone();
    }
    if let Some(w) = &opts.waits {
        spec.waits = w.clone();
    }
    if let Some(d) = opts.duration {
        spec.duration_s = d;
    }
    spec.references = !opts.no_refs;
    spec.real = !opts.no_real;
    spec.keep_awake = opts.keep_awake;
    spec.pm_qos = !opts.no_pm_qos;
    if let Some(n) = opts.rounds {
        spec.rounds = n;
    }
    if let Some(l) = &opts.loads {
        spec.loads = l.clone();
    }
    if let Some(p) = opts.priority {
        spec.priority = p;
    }
    spec.variants = opts.variants.clone().or(spec.variants.take());
    let wants_bare = opts.bare
        || opts.loads.is_some()
        || opts.variants.is_some()
        || opts.hops.is_some()
        || opts.bare_duration.is_some();
    if wants_bare {
        let base = spec.bare.take();
        spec.bare = Some(matrix::BareSpec {
            variants: opts
                .variants
                .clone()
                .unwrap_or_else(sched::Variant::defaults),
            hops: opts
                .hops
                .clone()
                .unwrap_or_else(|| vec![refloop::Hops::Three, refloop::Hops::Two]),
            duration_s: opts
                .bare_duration
                .or(opts.duration)
                .or(base.as_ref().and_then(|b| b.duration_s)),
            placements: if opts.placements.is_some() {
                None
            } else {
                base.and_then(|b| b.placements)
            },
        });
    }
    spec.validate()?;
    let perm = runtime::rt::fifo_permission();
    let any_fifo = spec.real_variants().iter().any(|v| v.fifo)
        || spec
            .bare
            .as_ref()
            .is_some_and(|b| b.variants.iter().any(|v| v.fifo));
    if any_fifo {
        if let Some(w) = perm.warning(spec.priority) {
            eprintln!("bench loop: warning: {w}");
        }
    }
    // A bar on a terminal (time left once a cell is done, never NaN); off a terminal one
    // plain line per cell, for logs.
    let mut bar: Option<indicatif::ProgressBar> = None;
    let report = matrix::run(&spec, |i, n, label| {
        let b = bar.get_or_insert_with(|| hil::progress::bar(n as u64, "cells"));
        b.set_position(i as u64);
        hil::progress::eta_message(b, i as u64, label);
        if b.is_hidden() {
            eprintln!("[{:>3}/{n}] {label}", i + 1);
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let report = report?;
    let md = report::markdown(&report, &opts.command);
    std::fs::write(out.join("report.md"), &md).map_err(|e| e.to_string())?;
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    let plots = report::plots(&report, &out.join("plots"));
    println!("{md}");
    println!(
        "wrote {}/report.md, report.json, {} plot files, cells/*/ (.hlog, summary.json)",
        out.display(),
        plots.len()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn sim_is_the_default_and_options_parse() {
        let (cmd, o) = parse(&args(
            "--quick --core 3 --out /tmp/x --scenario a.toml --scenario b.toml",
        ))
        .unwrap();
        assert_eq!(cmd, "sim");
        assert!(o.quick);
        assert_eq!(o.core, Some(3));
        assert_eq!(o.out, PathBuf::from("/tmp/x"));
        assert_eq!(
            o.scenarios,
            [PathBuf::from("a.toml"), PathBuf::from("b.toml")]
        );
        let (cmd, o) = parse(&args("sim")).unwrap();
        assert_eq!(cmd, "sim");
        assert!(!o.quick && o.core.is_none());
        let (cmd, o) = parse(&args("sim --quick --core 1")).unwrap();
        assert_eq!((cmd.as_str(), o.quick, o.core), ("sim", true, Some(1)));
    }

    #[test]
    fn loop_options_parse() {
        let (cmd, o) = parse(&args(
            "loop --quick --rates 1000,5000 --placements 0,0,0;0,1,1 --waits yield,window:150000 --load quiet,hogs:3 --variants fifo+event --hops 3 --duration 2",
        ))
        .unwrap();
        assert_eq!(cmd, "loop");
        assert!(o.quick);
        assert_eq!(o.rates, Some(vec![1000.0, 5000.0]));
        assert_eq!(o.placements, Some(vec![[0, 0, 0], [0, 1, 1]]));
        assert_eq!(o.waits.as_ref().map(Vec::len), Some(2));
        assert_eq!(o.loads, Some(vec![load::Load::Quiet, load::Load::Hogs(3)]));
        assert_eq!(o.hops, Some(vec![refloop::Hops::Three]));
        assert_eq!(o.duration, Some(2.0));
    }

    #[test]
    fn bad_arguments_are_refused() {
        assert!(parse(&args("--core")).is_err());
        assert!(parse(&args("--core x")).is_err());
        assert!(parse(&args("--frobnicate")).is_err());
        assert!(parse(&args("sim extra")).is_err());
        assert!(parse(&args("loop --placements 0,0")).is_err());
        assert!(parse(&args("loop --hops 4")).is_err());
        // Loop options belong to `loop`.
        assert!(parse(&args("sim --rates 1000")).is_err());
    }

    #[test]
    fn every_subcommand_has_its_own_help() {
        for (sub, words) in [
            ("loop", "--placements"),
            ("soak", "--restart-every"),
            ("sim", "--scenario"),
        ] {
            let e = parse(&args(&format!("{sub} --help"))).unwrap_err();
            assert_eq!(e.kind(), clap::error::ErrorKind::DisplayHelp);
            let help = e.to_string();
            assert!(help.contains(words), "{sub}: {help}");
            if sub != "loop" {
                assert!(
                    !help.contains("--placements"),
                    "{sub} prints loop's help: {help}"
                );
            }
        }
    }
}
