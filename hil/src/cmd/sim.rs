//! `hil sim`: a scenario on a simulated clock (the in-process executor, `hil::sim`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use hil::scenario::{AnyScenario, Scenario};
use hil::sim;
use plant_emulator::PlantFile;
use record::trajectory;
use supervisor::Choice;

#[derive(clap::Args)]
pub struct Args {
    scenario: PathBuf,
    /// Override the scenario's strategy: 1 (Algorithm 1), 2 (Algorithm 2) or fi (the
    /// standard fault-isolation baseline).
    #[arg(long, value_parser = ["1", "2", "fi"])]
    algorithm: Option<String>,
    /// Output directory (default runs/<scenario>-<strategy>).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    cmd_sim(&a.scenario, a.algorithm.as_deref(), a.out)
}

fn cmd_sim(path: &Path, algorithm: Option<&str>, out: Option<PathBuf>) -> Result<ExitCode, String> {
    let any = AnyScenario::load(path).map_err(|e| e.to_string())?;
    hil::for_plant!(any, sc => sim_scenario(sc, algorithm, out))
}

fn sim_scenario<const N: usize, M: PlantFile<N>>(
    scenario: Scenario<N, M>,
    algorithm: Option<&str>,
    out: Option<PathBuf>,
) -> Result<ExitCode, String> {
    let choice = algorithm.map(|a| a.parse::<Choice>()).transpose()?;
    scenario.check_choice(choice.unwrap_or(scenario.choice))?;
    let mut rows = Vec::with_capacity(scenario.ticks() as usize);
    let summary = sim::run(&scenario, choice, &mut rows);
    let dir = out
        .unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}", scenario.name, summary.strategy)));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    summary
        .write(&dir.join("summary.json"))
        .map_err(|e| e.to_string())?;
    sim::write_trajectory(&dir.join("trajectory.csv"), &scenario, &rows)
        .map_err(|e| e.to_string())?;
    super::print_summary(&summary);
    let every = scenario.record_every();
    println!(
        "wrote {}/summary.json and trajectory.csv ({} rows{})",
        dir.display(),
        rows.iter()
            .filter(|r| trajectory::keep_row(r.tick, every))
            .count(),
        if every > 1 {
            format!(", every {every}th of {} ticks", rows.len())
        } else {
            String::new()
        }
    );
    Ok(ExitCode::SUCCESS)
}
