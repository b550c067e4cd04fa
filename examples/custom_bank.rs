//! A custom bank design for the shipped plant: the same method as `hil design` with other
//! settings (a smaller region of the regional certificates, |theta_l| <= 0.8, and more of
//! the decay traded for the disturbance), its
//! certificates side by side with the shipped bank's, and the loop rate its dwells need.
//!
//! `cargo run -p examples --example custom_bank`, from the workspace root. To make such a bank
//! the one a scenario uses, write it with `Bank::to_toml` and name it in the scenario
//! (`hil design --settings FILE --out FILE` does exactly that).

use std::path::Path;

use plant_emulator::PlantConfig;
use supervisor::design::{self, DesignSettings};
use supervisor::{dwell, Bank};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let plant = PlantConfig::load(Path::new("config/plant.toml"))?;
    let shipped = Bank::<4>::load(Path::new("config/bank.toml"))?;
    // The shipped settings, then two changes.
    let text = std::fs::read_to_string("config/design.toml")?;
    let mut settings: DesignSettings = toml::from_str::<toml::Table>(&text)?["design"]
        .clone()
        .try_into()?;
    settings.region_theta_l_max = Some(0.8);
    settings.disturbance_split = 0.2;
    let bank = design::design(&plant, "config/plant.toml", &settings)?;

    println!(
        "{:<4} {:>16} {:>16}",
        "", "decay l (shipped)", "growth m (shipped)"
    );
    for (c, s) in bank.controllers.iter().zip(&shipped.controllers) {
        println!(
            "{:<4} {:>8.3} ({:>5.3}) {:>8.3} ({:>6.3})",
            c.name,
            c.certificate.decay,
            s.certificate.decay,
            c.certificate.growth,
            s.certificate.growth
        );
    }
    let max_growth = bank
        .controllers
        .iter()
        .map(|c| c.certificate.growth)
        .fold(0.0, f64::max);
    if let Some((tau, _)) = dwell::shortest_dwell(bank.len(), bank.beta, bank.chi, max_growth) {
        println!(
            "shortest dwell {:.2} ms: the loop must run at >= {:.0} Hz",
            tau * 1e3,
            (1.0 / tau).ceil()
        );
    }
    Ok(())
}
