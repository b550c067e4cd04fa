//! The run record: what `hil sim`, `hil run` and `hil campaign` write, and what `plot`, the
//! shadow replay and the tests read back, through the same types.
//!
//! For: the files of a run directory, [`summary::Summary`] (`summary.json`) and the trajectory
//! ([`trajectory`]: `trajectory.csv`, one row per recorded tick), and a campaign's
//! [`campaign::RunRow`] (`runs.csv`), and the recording [`mcap`] (`run.mcap`, every tick on
//! every channel for Foxglove and PlotJuggler). The CSV files are written and read with the `csv` crate
//! and serde, floats in shortest round-trip form (exponents for tiny and huge magnitudes:
//! `4e-103`, `1e20`; Rust's `{:?}` in the trajectory, ryu in `runs.csv`), so a value read back
//! is the value written, bit for bit, and any CSV tool reads them.
//!
//! Not for: deciding what a run records (the executors in `hil` do), plotting (`plot`), or
//! the cyclic path (rows are written by the supervisor's writer thread, off the loop).
//!
//! Interface boundary: these files are read by tools and by the comparison tests; changing a
//! column or a key is an interface change. The trajectory's state columns are named by the
//! caller ([`trajectory::Layout`]), so the record does not know the plant.
//!
//! Main types: [`summary::Summary`], [`trajectory::Layout`], [`trajectory::Writer`],
//! [`trajectory::Reader`], [`trajectory::Trajectory`], [`campaign::RunRow`],
//! [`mcap::McapWriter`], [`RecordError`].

use std::fmt;
use std::path::{Path, PathBuf};

pub mod campaign;
pub mod mcap;
pub mod pagewrites;
pub mod summary;
pub mod trajectory;

pub use summary::{FaultSummary, Summary, SwitchRecord};

/// What went wrong with a record file, always naming it (and the line where known).
#[derive(Debug)]
pub enum RecordError {
    /// Opening, reading or writing the file failed.
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is malformed (line is 1-based where known).
    Parse {
        path: PathBuf,
        line: Option<u64>,
        msg: String,
    },
}

impl RecordError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> RecordError {
        RecordError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn parse(path: &Path, line: Option<u64>, msg: impl Into<String>) -> RecordError {
        RecordError::Parse {
            path: path.to_path_buf(),
            line,
            msg: msg.into(),
        }
    }

    /// A `csv` error on `path`: an I/O error stays one, anything else is a parse error at
    /// the line the reader reports.
    pub(crate) fn csv(path: &Path, e: csv::Error) -> RecordError {
        let line = e.position().map(|p| p.line());
        match e.into_kind() {
            csv::ErrorKind::Io(source) => RecordError::io(path, source),
            kind => RecordError::parse(path, line, csv_message(kind)),
        }
    }

    /// The file concerned.
    pub fn path(&self) -> &Path {
        match self {
            RecordError::Io { path, .. } | RecordError::Parse { path, .. } => path,
        }
    }
}

/// Writes `value` to `path` as pretty JSON with a final newline (`summary.json`,
/// `shard.json`).
pub(crate) fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), RecordError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| RecordError::parse(path, None, e.to_string()))?;
    std::fs::write(path, text + "\n").map_err(|e| RecordError::io(path, e))
}

/// Reads the JSON file `path`, errors at the line serde reports.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, RecordError> {
    let text = std::fs::read_to_string(path).map_err(|e| RecordError::io(path, e))?;
    parse_json(&text, path)
}

/// Parses `text`, the contents of `path`.
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, RecordError> {
    serde_json::from_str(text)
        .map_err(|e| RecordError::parse(path, Some(e.line() as u64), e.to_string()))
}

fn csv_message(kind: csv::ErrorKind) -> String {
    match kind {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("{len} fields, the header has {expected_len}"),
        csv::ErrorKind::Deserialize { err, .. } => match err.field() {
            Some(f) => format!("field {}: {}", f + 1, err.kind()),
            None => err.kind().to_string(),
        },
        csv::ErrorKind::Utf8 { err, .. } => format!("not UTF-8: {err}"),
        other => format!("{other:?}"),
    }
}

impl fmt::Display for RecordError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RecordError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            RecordError::Parse {
                path,
                line: Some(l),
                msg,
            } => write!(f, "{}:{l}: {msg}", path.display()),
            RecordError::Parse {
                path,
                line: None,
                msg,
            } => write!(f, "{}: {msg}", path.display()),
        }
    }
}

impl std::error::Error for RecordError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            RecordError::Io { source, .. } => Some(source),
            RecordError::Parse { .. } => None,
        }
    }
}
