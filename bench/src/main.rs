//! `bench`: measurements of this workspace on the machine it runs on.
//!
//! ```text
//! bench [SUBCOMMAND] [--quick] [--core N] [--out DIR] [--scenario FILE]...
//! ```
//!
//! Subcommands (later issues add IPC latency benches next to `sim`):
//! * `sim` (default): simulated-tick throughput of `hil::sim::run` and the per-tick cost of
//!   `Supervisor::step` replayed on a recorded trajectory; a Markdown table on stdout and the
//!   same figures in `DIR/sim.json`.
//!
//! No argument parser crate: the options are few and shared by every subcommand.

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

const USAGE: &str = "\
usage: bench [SUBCOMMAND] [OPTIONS]

subcommands:
  sim        simulated ticks per second and Supervisor::step cost per tick (default)
  loop       the three-process closed loop over placements x waits x rates, side by side
             with the iceoryx2 floor, UDP on loopback and threads (report.md, report.json,
             .hlog files and percentile plots in DIR, default target/bench/loop)
  soak       one long real-time run with supervisor SIGKILL + restarts: RSS at start and
             end, deadline misses, every counter (soak.md, soak.json in DIR, default
             target/bench/soak); its own options: bench soak --help
  help       this text

options:
  --quick            ~0.2 s in total (CI smoke) instead of a few seconds
  --core N           pin the benchmark thread to core N
  --out DIR          where the JSON figures go (default target/bench)
  --scenario FILE    scenario to measure (repeatable; default: paper-case1 and
                     demo-case2-switching from config/scenarios, or every *.toml there
                     when one of them is missing; `loop` uses the first, default
                     bench-switching, whose fault switches twice in the first 0.55 s)

loop options:
  --rates R,R,...          loop rates in Hz (default 1000,5000,10000)
  --placements P;P;...     core placements plant,bank,supervisor (default 0,0,0;0,1,1;0,0,1;0,1,0)
  --waits W,W,...          spin, yield, event, hybrid[:ns] (default all four)
  --duration S             seconds per cell (default 3; 10 at 1 kHz = 10 000 ticks)
  --no-refs                skip the reference loops of the real-loop cells
  --no-real                skip the real `hil run` cells (references and bare matrix only)
  --load L,L,...           quiet, hogs (two CPU-bound processes at nice 0 that the bench
                           starts and kills itself), hogs:<n> (default quiet)
  --variants V,V,...       scheduling variants <other|fifo>+<wait>, e.g. other+yield,
                           fifo+event, fifo+window, fifo+window:150000 (default: --waits at
                           SCHED_OTHER for the real loop; the three above for the bare loop)
  --priority N             SCHED_FIFO priority of the fifo variants (default 80)
  --hops H,H,...           critical paths of the bare loop: 3 (plant -> supervisor -> bank ->
                           plant), 2 (plant -> {supervisor, bank} -> plant) (default 3,2)
  --bare                   also run the bare-loop scheduling matrix (loads x variants x hops
                           at each rate and placement); implied by --load, --variants, --hops
  --bare-duration S        seconds per bare-loop cell (default --duration)

FIFO variants of the real loop need `hil run --sched`; without it those cells are skipped
(listed in the report).";

/// Options every subcommand understands.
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
    /// The command line, for the report.
    pub command: String,
}

fn parse(args: &[String]) -> Result<(String, Opts), String> {
    let mut cmd = None;
    let mut opts = Opts {
        quick: false,
        core: None,
        out: PathBuf::from("target/bench"),
        scenarios: Vec::new(),
        rates: None,
        placements: None,
        waits: None,
        duration: None,
        no_refs: false,
        no_real: false,
        loads: None,
        variants: None,
        priority: None,
        hops: None,
        bare: false,
        bare_duration: None,
        command: std::iter::once("bench".to_string())
            .chain(args.iter().cloned())
            .collect::<Vec<_>>()
            .join(" "),
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .cloned()
                .ok_or_else(|| format!("{name} needs a value"))
        };
        match a.as_str() {
            "--quick" => opts.quick = true,
            "--core" => {
                let v = value("--core")?;
                opts.core = Some(
                    v.parse()
                        .map_err(|_| format!("--core: not a core number: `{v}`"))?,
                );
            }
            "--out" => opts.out = PathBuf::from(value("--out")?),
            "--scenario" => opts.scenarios.push(PathBuf::from(value("--scenario")?)),
            "--rates" => {
                let v = value("--rates")?;
                opts.rates = Some(
                    v.split(',')
                        .map(|r| {
                            r.parse::<f64>()
                                .map_err(|_| format!("--rates: not a rate: `{r}`"))
                        })
                        .collect::<Result<_, _>>()?,
                );
            }
            "--placements" => {
                let v = value("--placements")?;
                let mut ps = Vec::new();
                for p in v.split(';') {
                    let cores: Vec<usize> = p
                        .split(',')
                        .map(|c| {
                            c.trim()
                                .parse::<usize>()
                                .map_err(|_| format!("--placements: not a core: `{c}`"))
                        })
                        .collect::<Result<_, _>>()?;
                    let cores: [usize; 3] = cores.try_into().map_err(|_| {
                        format!("--placements: `{p}` needs three cores (plant,bank,supervisor)")
                    })?;
                    ps.push(cores);
                }
                opts.placements = Some(ps);
            }
            "--waits" => {
                let v = value("--waits")?;
                opts.waits = Some(
                    v.split(',')
                        .map(|w| {
                            w.parse::<runtime::wait::Wait>()
                                .map_err(|e| format!("--waits: {e}"))
                        })
                        .collect::<Result<_, _>>()?,
                );
            }
            "--duration" => {
                let v = value("--duration")?;
                opts.duration = Some(
                    v.parse()
                        .map_err(|_| format!("--duration: not a number: `{v}`"))?,
                );
            }
            "--no-refs" => opts.no_refs = true,
            "--no-real" => opts.no_real = true,
            "--bare" => opts.bare = true,
            "--load" => {
                let v = value("--load")?;
                opts.loads = Some(
                    v.split(',')
                        .map(|l| load::Load::parse(l).map_err(|e| format!("--load: {e}")))
                        .collect::<Result<_, _>>()?,
                );
            }
            "--variants" => {
                let v = value("--variants")?;
                opts.variants = Some(
                    v.split(',')
                        .map(|x| sched::Variant::parse(x).map_err(|e| format!("--variants: {e}")))
                        .collect::<Result<_, _>>()?,
                );
            }
            "--hops" => {
                let v = value("--hops")?;
                opts.hops = Some(
                    v.split(',')
                        .map(|h| refloop::Hops::parse_arg(h).map_err(|e| format!("--hops: {e}")))
                        .collect::<Result<_, _>>()?,
                );
            }
            "--priority" => {
                let v = value("--priority")?;
                opts.priority = Some(
                    v.parse()
                        .map_err(|_| format!("--priority: not a priority: `{v}`"))?,
                );
            }
            "--bare-duration" => {
                let v = value("--bare-duration")?;
                opts.bare_duration = Some(
                    v.parse()
                        .map_err(|_| format!("--bare-duration: not a number: `{v}`"))?,
                );
            }
            "-h" | "--help" => cmd = Some("help".to_string()),
            s if s.starts_with('-') => return Err(format!("unknown option `{s}`")),
            s if cmd.is_none() => cmd = Some(s.to_string()),
            s => return Err(format!("unexpected argument `{s}`")),
        }
    }
    Ok((cmd.unwrap_or_else(|| "sim".into()), opts))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // A CPU hog of `--load hogs`, started by `bench loop` itself.
    if args.first().map(String::as_str) == Some("hog") {
        load::hog_main();
    }
    // A role of a reference loop, started by `bench loop` itself.
    if args.first().map(String::as_str) == Some("ref-role") {
        return match refloop::parse_role(&args[1..]).and_then(|a| refloop::role_main(&a)) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("bench ref-role: {e}");
                ExitCode::FAILURE
            }
        };
    }
    // `bench soak` parses its own options (--minutes, --rate, --restart-every).
    if args.first().map(String::as_str) == Some("soak") {
        return match soak::main(&args[1..]) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("bench soak: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let (cmd, opts) = match parse(&args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("bench: {e}\n\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let result = match cmd.as_str() {
        "sim" => sim::main(&opts),
        "loop" => loop_main(&opts),
        "help" => {
            println!("{USAGE}");
            Ok(())
        }
        other => {
            eprintln!("bench: unknown subcommand `{other}`\n\n{USAGE}");
            return ExitCode::from(2);
        }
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
    let t0 = std::time::Instant::now();
    let report = matrix::run(&spec, |i, n, label| {
        let elapsed = t0.elapsed().as_secs_f64();
        let eta = if i > 0 {
            elapsed / i as f64 * (n - i) as f64
        } else {
            f64::NAN
        };
        eprintln!(
            "[{:>3}/{n}] {label}  ({elapsed:.0} s elapsed, ~{eta:.0} s left)",
            i + 1
        );
    })?;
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
    }

    #[test]
    fn bad_arguments_are_refused() {
        assert!(parse(&args("--core")).is_err());
        assert!(parse(&args("--core x")).is_err());
        assert!(parse(&args("--frobnicate")).is_err());
        assert!(parse(&args("sim extra")).is_err());
    }
}
