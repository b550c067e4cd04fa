//! `hil compare`: one scenario under Algorithm 1, Algorithm 2 and the standard FI baseline,
//! a Markdown table and the three runs' figures side by side.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use hil::scenario::{AnyScenario, Scenario};
use hil::sim;
use plant_emulator::PlantFile;
use supervisor::Choice;

#[derive(clap::Args)]
pub struct Args {
    scenario: PathBuf,
    /// Output directory (default runs/compare-<scenario>).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    cmd_compare(&a.scenario, a.out)
}

fn cmd_compare(path: &Path, out: Option<PathBuf>) -> Result<ExitCode, String> {
    let any = AnyScenario::load(path).map_err(|e| e.to_string())?;
    hil::for_plant!(any, sc => compare_scenario(sc, out))
}

fn compare_scenario<const N: usize, M: PlantFile<N>>(
    scenario: Scenario<N, M>,
    out: Option<PathBuf>,
) -> Result<ExitCode, String> {
    let dir = out.unwrap_or_else(|| PathBuf::from(format!("runs/compare-{}", scenario.name)));
    let mut runs = Vec::new();
    println!("| strategy | detection [s] | switching sequence | final | set at [s] | peak abs(x) after onset | settle [s] |");
    println!("|---|---|---|---|---|---|---|");
    for choice in Choice::ALL {
        if let Err(why) = scenario.check_choice(choice) {
            println!("| {} | not run: {why} | | | | | |", choice.label());
            continue;
        }
        let mut rows = Vec::with_capacity(scenario.ticks() as usize);
        let s = sim::run(&scenario, Some(choice), &mut rows);
        let sub = dir.join(choice.as_str());
        std::fs::create_dir_all(&sub).map_err(|e| format!("{}: {e}", sub.display()))?;
        s.write(&sub.join("summary.json"))
            .map_err(|e| e.to_string())?;
        sim::write_trajectory(&sub.join("trajectory.csv"), &scenario, &rows)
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
