//! Figures from a run record (`summary.json` + `trajectory.csv`, read through the `record`
//! crate's types):
//!
//! - [`fig2`]: the paper's Fig. 2 (fault detection): V of the active controller and the
//!   threshold of law (6), log scale, with the fault onset and the detection marked;
//! - [`fig3`]: the paper's Fig. 3 (state trajectories): theta_m, omega_m, theta_l, omega_l of
//!   several runs on the same axes;
//! - [`active_controller`]: the active controller over time, one row per run, with the
//!   supervisor's decisions marked;
//! - [`percentile_spectrum`]: latency percentiles (x: 1/(1-q) on a log axis labelled 50 %,
//!   90 %, 99 %, ...; y: microseconds, log);
//! - [`latency`]: the round-trip percentile spectrum of a real-time run (p50 ... p99.999 and
//!   the max, from its `.hlog`) with the budget lines of its verdict;
//! - [`all`]: every figure of a set of runs into one directory.
//!
//! Late ticks of a real-time run (rows without a sample: NaN V, threshold and torque) are
//! gaps in the data, marked by a rug along the bottom of the axes, never drawn as values.
//!
//! Every figure is written twice, `<stem>.svg` and `<stem>.png`. Text is rendered with the
//! DejaVu Sans TTF compiled into the crate (`assets/DejaVuSans.ttf`, registered with plotters'
//! `ab_glyph` text backend on first use), so nothing depends on the fonts of the machine.

use std::fmt;
use std::path::{Path, PathBuf};

mod figures;
pub mod latency;
mod render;
mod run;

pub use figures::{
    active_controller, all, fig2, fig3, latency, percentile_spectrum,
    percentile_spectrum_with_budget,
};
pub use run::Run;

/// What went wrong, always naming the file concerned.
#[derive(Debug)]
pub enum PlotError {
    /// Reading a run file or creating an output directory failed.
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A run file is malformed (line is 1-based where known).
    Parse {
        path: PathBuf,
        line: Option<usize>,
        msg: String,
    },
    /// Drawing or writing a figure failed.
    Draw { path: PathBuf, msg: String },
    /// Nothing to draw (no runs, no samples, no finite values) for this figure.
    NoData { path: PathBuf, msg: String },
    /// The embedded font could not be registered (a broken build).
    Font(String),
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            PlotError::Parse {
                path,
                line: Some(l),
                msg,
            } => write!(f, "{}:{l}: {msg}", path.display()),
            PlotError::Parse {
                path,
                line: None,
                msg,
            } => write!(f, "{}: {msg}", path.display()),
            PlotError::Draw { path, msg } => write!(f, "{}: cannot draw: {msg}", path.display()),
            PlotError::NoData { path, msg } => {
                write!(f, "{}: nothing to plot: {msg}", path.display())
            }
            PlotError::Font(msg) => write!(f, "embedded font: {msg}"),
        }
    }
}

impl std::error::Error for PlotError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PlotError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// `<stem>.<ext>` (appends, so a stem containing dots keeps them).
pub fn with_ext(stem: &Path, ext: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}
