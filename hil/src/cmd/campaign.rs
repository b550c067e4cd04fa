//! `hil campaign`: a grid of deterministic simulations on every core (`hil::campaign`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use hil::campaign::{AnyCampaign, Campaign};
use plant_emulator::PlantFile;

#[derive(clap::Args)]
pub struct Args {
    spec: PathBuf,
    /// Output directory (default runs/campaign-<name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (default: the machine's cores).
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    cmd_campaign(&a.spec, a.out, a.threads)
}

fn cmd_campaign(
    spec: &Path,
    out: Option<PathBuf>,
    threads: Option<usize>,
) -> Result<ExitCode, String> {
    match AnyCampaign::load(spec).map_err(|e| e.to_string())? {
        AnyCampaign::FlexibleJoint(c) => run_campaign(c, out, threads),
        AnyCampaign::TwoMass(c) => run_campaign(c, out, threads),
    }
}

fn run_campaign<const N: usize, M: PlantFile<N>>(
    c: Campaign<N, M>,
    out: Option<PathBuf>,
    threads: Option<usize>,
) -> Result<ExitCode, String> {
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let dir = out.unwrap_or_else(|| hil::campaign::default_out(&c));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    eprintln!(
        "campaign {}: {} runs on {threads} threads",
        c.name,
        c.points.len()
    );
    let t0 = std::time::Instant::now();
    let bar = hil::progress::bar(c.points.len() as u64, "runs");
    let outcomes = c.run(threads, &|done, _total| bar.set_position(done as u64));
    bar.finish_and_clear();
    let outcomes = outcomes?;
    let wall = t0.elapsed().as_secs_f64();
    hil::campaign::write_csv(&dir.join("runs.csv"), &outcomes).map_err(|e| e.to_string())?;
    let md = hil::campaign::summary_md(&c, &outcomes, wall, threads);
    std::fs::write(dir.join("summary.md"), &md).map_err(|e| e.to_string())?;
    println!("{md}");
    println!("wrote {}/runs.csv and summary.md", dir.display());
    Ok(ExitCode::SUCCESS)
}
