//! `hil plot`: figures of one or several run directories.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    #[arg(required = true)]
    runs: Vec<String>,
    /// Output directory (default: the first run's directory).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    cmd_plot(&a.runs, a.out)
}

fn cmd_plot(runs: &[String], out: Option<PathBuf>) -> Result<ExitCode, String> {
    let mut loaded = Vec::new();
    for r in runs {
        let (dir, label) = match r.split_once('=') {
            Some((d, l)) => (d, Some(l)),
            None => (r.as_str(), None),
        };
        let run = plot::Run::load(dir).map_err(|e| e.to_string())?;
        loaded.push(match label {
            Some(l) => run.with_label(l),
            None => run,
        });
    }
    let out = out.unwrap_or_else(|| PathBuf::from(runs[0].split('=').next().unwrap_or(".")));
    let files = plot::all(&loaded, &out).map_err(|e| e.to_string())?;
    for f in &files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}
