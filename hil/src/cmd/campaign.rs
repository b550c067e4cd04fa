//! `hil campaign`: a grid of deterministic simulations on every core, or one shard of it
//! (`--shard I/N`), and `hil campaign merge` of the shards (`hil::campaign`).

use std::path::PathBuf;
use std::process::ExitCode;

use hil::campaign::{self, AnyCampaign, Campaign, Shard};
use plant_emulator::PlantFile;

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    merge: Option<Merge>,
    /// The campaign spec (TOML).
    #[arg(required = true)]
    spec: Option<PathBuf>,
    /// Output directory (default runs/campaign-<name>, or runs/campaign-<name>-shard-I-of-N).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (default: the machine's cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Run only shard I of N, 0-based (0/4 .. 3/4): the grid points whose index i has
    /// i % N == I. Seeds and run names come from the grid index, so the shards' rows are
    /// the unsharded run's; join them with `hil campaign merge`.
    #[arg(long, value_name = "I/N", allow_hyphen_values = true)]
    shard: Option<Shard>,
}

#[derive(clap::Subcommand)]
enum Merge {
    /// Join shard directories into the runs.csv and summary.md of one unsharded run.
    Merge {
        /// The shards' output directories (every shard of one spec, each once).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where the merged campaign goes.
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(a: Args) -> Result<ExitCode, String> {
    match a.merge {
        Some(Merge::Merge { dirs, out }) => cmd_merge(&dirs, &out),
        None => cmd_campaign(
            &a.spec.expect("clap requires SPEC"),
            a.out,
            a.threads,
            a.shard.unwrap_or(Shard::WHOLE),
        ),
    }
}

fn cmd_campaign(
    spec: &std::path::Path,
    out: Option<PathBuf>,
    threads: Option<usize>,
    shard: Shard,
) -> Result<ExitCode, String> {
    match AnyCampaign::load(spec).map_err(|e| e.to_string())? {
        AnyCampaign::FlexibleJoint(c) => run_campaign(c, out, threads, shard),
        AnyCampaign::TwoMass(c) => run_campaign(c, out, threads, shard),
    }
}

fn run_campaign<const N: usize, M: PlantFile<N>>(
    c: Campaign<N, M>,
    out: Option<PathBuf>,
    threads: Option<usize>,
    shard: Shard,
) -> Result<ExitCode, String> {
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let dir = out.unwrap_or_else(|| {
        let whole = campaign::default_out(&c);
        if shard == Shard::WHOLE {
            whole
        } else {
            let name = whole.file_name().unwrap_or_default().to_string_lossy();
            whole.with_file_name(format!("{name}-shard-{}-of-{}", shard.index, shard.count))
        }
    });
    let points = c.shard_points(shard);
    if shard == Shard::WHOLE {
        eprintln!(
            "campaign {}: {} runs on {threads} threads",
            c.name,
            points.len()
        );
    } else {
        eprintln!(
            "campaign {} shard {shard}: {} of {} runs on {threads} threads",
            c.name,
            points.len(),
            c.points.len()
        );
    }
    let t0 = std::time::Instant::now();
    let bar = hil::progress::bar(points.len() as u64, "runs");
    let outcomes = c.run(&points, threads, &|done, _total| {
        bar.set_position(done as u64)
    });
    bar.finish_and_clear();
    let outcomes = outcomes?;
    let wall = t0.elapsed().as_secs_f64();
    let rows: Vec<_> = outcomes.iter().map(campaign::run_row).collect();
    let record = campaign::shard_record(&c, shard, rows.len(), wall, threads);
    campaign::write_dir(&dir, &record, &rows)?;
    if shard == Shard::WHOLE {
        println!("{}", campaign::summary_md(&record, &rows)?);
    }
    println!(
        "{} runs in {wall:.2} s on {threads} threads: {:.0} runs/s",
        rows.len(),
        rows.len() as f64 / wall.max(1e-9)
    );
    if shard == Shard::WHOLE {
        println!(
            "wrote {}/runs.csv, summary.md and shard.json",
            dir.display()
        );
    } else {
        println!(
            "wrote {}/runs.csv and shard.json (shard {shard}); join the shards with `hil campaign merge DIR... --out DIR`",
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_merge(dirs: &[PathBuf], out: &std::path::Path) -> Result<ExitCode, String> {
    let (record, rows) = campaign::merge(dirs)?;
    campaign::write_dir(out, &record, &rows)?;
    println!(
        "merged {} shards of campaign {} ({} runs, {:.2} s of shard wall time)",
        record.merged_from, record.campaign, record.runs, record.wall_s
    );
    println!(
        "wrote {}/runs.csv, summary.md and shard.json",
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}
