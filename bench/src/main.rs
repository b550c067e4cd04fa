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

mod machine;
mod sim;
mod stats;

use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "\
usage: bench [SUBCOMMAND] [OPTIONS]

subcommands:
  sim        simulated ticks per second and Supervisor::step cost per tick (default)
  help       this text

options:
  --quick            ~0.2 s in total (CI smoke) instead of a few seconds
  --core N           pin the benchmark thread to core N
  --out DIR          where the JSON figures go (default target/bench)
  --scenario FILE    scenario to measure (repeatable; default: paper-case1 and
                     demo-case2-switching from config/scenarios, or every *.toml there
                     when one of them is missing)";

/// Options every subcommand understands.
#[derive(Debug, Clone)]
pub struct Opts {
    pub quick: bool,
    pub core: Option<usize>,
    pub out: PathBuf,
    pub scenarios: Vec<PathBuf>,
}

fn parse(args: &[String]) -> Result<(String, Opts), String> {
    let mut cmd = None;
    let mut opts = Opts {
        quick: false,
        core: None,
        out: PathBuf::from("target/bench"),
        scenarios: Vec::new(),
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
    let (cmd, opts) = match parse(&args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("bench: {e}\n\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let result = match cmd.as_str() {
        "sim" => sim::main(&opts),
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
