//! `hil design`: the controller bank from a plant file, written to (or checked against)
//! bank.toml.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use plant_emulator::PlantConfig;
use serde::Deserialize;
use supervisor::design::{self, DesignSettings};
use supervisor::dwell;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "config/plant.toml")]
    plant: PathBuf,
    #[arg(long, default_value = "config/design.toml")]
    settings: PathBuf,
    #[arg(long, default_value = "config/bank.toml")]
    out: PathBuf,
    /// Compare with the existing file instead of writing it (exit 1 if they differ).
    #[arg(long)]
    check: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SettingsFile {
    design: DesignSettings,
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    design_bank(&a.plant, &a.settings, &a.out, a.check)
}

fn design_bank(
    plant_path: &Path,
    settings_path: &Path,
    out: &Path,
    check: bool,
) -> Result<ExitCode, String> {
    let (file, src) =
        runtime::config::load::<SettingsFile>(settings_path).map_err(|e| e.to_string())?;
    if let Err((key, msg)) = file.design.validate() {
        return Err(src.error(&format!("design.{key}"), msg).to_string());
    }
    // The plant file names its model; the design is monomorphized per model.
    let label = plant_path.display().to_string();
    let designed = |e: design::DesignError| format!("{}: {e}", settings_path.display());
    match plant_emulator::config::model_of(plant_path).map_err(|e| e.to_string())? {
        plant_emulator::PlantKind::FlexibleJoint => {
            let plant = PlantConfig::load(plant_path).map_err(|e| e.to_string())?;
            let bank = design::design(&plant, &label, &file.design).map_err(designed)?;
            report_design(&bank, out, check)
        }
        plant_emulator::PlantKind::TwoMass => {
            let plant = plant_emulator::two_mass::TwoMassConfig::load(plant_path)
                .map_err(|e| e.to_string())?;
            let bank = design::design(&plant, &label, &file.design).map_err(designed)?;
            report_design(&bank, out, check)
        }
    }
}

/// Prints a designed bank's certificates and writes it to `out` (or checks `out` equals it).
fn report_design<const N: usize>(
    bank: &supervisor::Bank<N>,
    out: &Path,
    check: bool,
) -> Result<ExitCode, String> {
    let text = bank.to_toml();
    println!(
        "{:<4} {:<20} {:>9} {:>9} {:>9} {:>11}",
        "ctrl", "mode", "decay l", "growth m", "prune n", "gamma"
    );
    for c in &bank.controllers {
        let k = &c.certificate;
        println!(
            "{:<4} {:<20} {:>9.4} {:>9.4} {:>9.4} {:>11.3e}",
            c.name, c.mode, k.decay, k.growth, k.prune, k.gamma
        );
    }
    let max_growth = bank
        .controllers
        .iter()
        .map(|c| c.certificate.growth)
        .fold(0.0, f64::max);
    if let Some((tau, s)) = dwell::shortest_dwell(bank.len(), bank.beta, bank.chi, max_growth) {
        println!(
            "beta = {}, chi = {}; shortest dwell {:.6} s (step s = {s}): loop rate >= {:.0} Hz",
            bank.beta,
            bank.chi,
            tau,
            (1.0 / tau).ceil()
        );
    }
    if check {
        let existing =
            std::fs::read_to_string(out).map_err(|e| format!("{}: {e}", out.display()))?;
        if existing == text {
            println!("{} is up to date", out.display());
            return Ok(ExitCode::SUCCESS);
        }
        eprintln!(
            "{} differs from a fresh design; run `hil design` to regenerate it",
            out.display()
        );
        return Ok(ExitCode::from(1));
    }
    std::fs::write(out, &text).map_err(|e| format!("{}: {e}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}
