//! `hil mcap-info FILE`: what `mcap info` prints for a recording (record::mcap::info).

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// An MCAP file, e.g. runs/<run>/run.mcap.
    file: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    let info = record::mcap::info(&a.file).map_err(|e| e.to_string())?;
    if a.json {
        let text = serde_json::to_string_pretty(&info).map_err(|e| e.to_string())?;
        println!("{text}");
    } else {
        print!("{info}");
    }
    Ok(ExitCode::SUCCESS)
}
