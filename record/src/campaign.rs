//! A campaign's `runs.csv`: one row per grid point, a flat serde record (the header is the
//! field names), written and read by the same type; and `shard.json` ([`ShardRecord`]): which
//! slice of which grid a campaign directory holds, so shards run apart can be merged.
//!
//! Lists inside one field are space-separated: `fault_value` as `name=value` pairs
//! (`b=11.69`), `x0` as the initial state's components in state order (`1.0 0.4 0.5 0.1`), so
//! the columns do not depend on the plant's dimension. Empty fields are absent values
//! (no detection, no setting time).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::RecordError;

/// One run of a campaign grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRow {
    pub index: usize,
    /// Paper mode number, `none` for a fault-free run.
    pub mode: String,
    /// The fault's parameter values (those the mode changes), `name=value` separated by
    /// spaces; empty without a fault.
    pub fault_value: String,
    pub onset_s: f64,
    /// The initial state, components separated by spaces.
    pub x0: String,
    pub strategy: String,
    pub policy: String,
    pub detected: bool,
    pub detection_time_s: Option<f64>,
    pub detection_delay_s: Option<f64>,
    pub switches: usize,
    pub final_controller: String,
    pub correct_final: bool,
    pub setting_time_s: Option<f64>,
    pub setting_delay_s: Option<f64>,
    pub peak_during_setting: f64,
    pub x_at_correct: Option<f64>,
    pub peak_after_onset: f64,
    pub cost: f64,
    pub settle_time_s: Option<f64>,
}

/// `x0` as [`RunRow::x0`] writes it (each component in shortest round-trip form).
pub fn join_state(x0: &[f64]) -> String {
    x0.iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// [`RunRow::x0`] read back.
pub fn split_state(x0: &str) -> Result<Vec<f64>, String> {
    x0.split_whitespace()
        .map(|v| {
            v.parse::<f64>()
                .map_err(|_| format!("`{v}` is not a number"))
        })
        .collect()
}

/// Writes `path`: the header, then one row per run.
pub fn write_runs(path: &Path, rows: &[RunRow]) -> Result<(), RecordError> {
    let mut w = csv::Writer::from_path(path).map_err(|e| RecordError::csv(path, e))?;
    for r in rows {
        w.serialize(r).map_err(|e| RecordError::csv(path, e))?;
    }
    w.flush().map_err(|e| RecordError::io(path, e))
}

/// Reads `path` back.
pub fn read_runs(path: &Path) -> Result<Vec<RunRow>, RecordError> {
    let mut r = csv::Reader::from_path(path).map_err(|e| RecordError::csv(path, e))?;
    r.deserialize()
        .map(|row| row.map_err(|e| RecordError::csv(path, e)))
        .collect()
}

/// `shard.json`: what a campaign directory holds. Every campaign writes one (an unsharded run
/// is shard 0 of 1), last, after `runs.csv`: a directory without it did not finish.
///
/// `spec_hash` identifies the grid: shards of one campaign agree on it, on `shards` and on
/// `grid_size`; the rest is what `summary.md` needs to be written from the rows alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardRecord {
    /// The spec's `name`.
    pub campaign: String,
    /// SHA-256 (hex) of the spec file and every file it loads, as written.
    pub spec_hash: String,
    /// This directory's slice, 0-based: the runs whose grid index `i` has `i % shards == shard`.
    pub shard: usize,
    pub shards: usize,
    /// Runs in the whole grid.
    pub grid_size: usize,
    /// Runs in this directory's `runs.csv`.
    pub runs: usize,
    /// The base scenario's name, duration and rate, and the plant's mode names (paper
    /// numbering: `mode_names[m - 1]`), for `summary.md`.
    pub base: String,
    pub duration_s: f64,
    pub rate_hz: f64,
    pub mode_names: Vec<String>,
    /// Wall time of the runs, s, and worker threads; in a merged directory, the sum of the
    /// shards' wall times and the largest thread count.
    pub wall_s: f64,
    pub threads: usize,
    /// Shards this directory was merged from (0: it ran them itself).
    #[serde(default)]
    pub merged_from: usize,
    /// The `hil` version that ran it.
    pub hil_version: String,
}

impl ShardRecord {
    pub fn write(&self, path: &Path) -> Result<(), RecordError> {
        crate::write_json(path, self)
    }

    pub fn read(path: &Path) -> Result<ShardRecord, RecordError> {
        crate::read_json(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_with_absent_values() {
        let dir = std::env::temp_dir().join(format!("record-runs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("runs.csv");
        let row = RunRow {
            index: 3,
            mode: "2".into(),
            fault_value: "k=13.632".into(),
            onset_s: 0.5,
            x0: join_state(&[1.0, 0.4, 0.5, 0.1]),
            strategy: "algorithm-1".into(),
            policy: "pessimistic".into(),
            detected: true,
            detection_time_s: Some(0.586),
            detection_delay_s: Some(0.086),
            switches: 3,
            final_controller: "u2".into(),
            correct_final: true,
            setting_time_s: None,
            setting_delay_s: None,
            peak_during_setting: 1e-300,
            x_at_correct: None,
            peak_after_onset: 1.49,
            cost: 5.994,
            settle_time_s: Some(4.0),
        };
        let free = RunRow {
            mode: "none".into(),
            fault_value: String::new(),
            detected: false,
            detection_time_s: None,
            ..row.clone()
        };
        write_runs(&path, &[row.clone(), free.clone()]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.starts_with("index,mode,fault_value,onset_s,x0,strategy,"),
            "{text}"
        );
        assert!(text.contains(",1.0 0.4 0.5 0.1,"), "{text}");
        assert_eq!(read_runs(&path).unwrap(), [row, free]);
        assert_eq!(
            split_state("1.0 0.4 0.5 0.1").unwrap(),
            [1.0, 0.4, 0.5, 0.1]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn shard_record_round_trips() {
        let dir = std::env::temp_dir().join(format!("record-shard-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("shard.json");
        let r = ShardRecord {
            campaign: "grid".into(),
            spec_hash: "ab".repeat(32),
            shard: 2,
            shards: 4,
            grid_size: 1708,
            runs: 427,
            base: "demo".into(),
            duration_s: 6.0,
            rate_hz: 1000.0,
            mode_names: vec!["friction".into(), "nominal".into()],
            wall_s: 0.25,
            threads: 2,
            merged_from: 0,
            hil_version: "0.1.0".into(),
        };
        r.write(&path).unwrap();
        assert_eq!(ShardRecord::read(&path).unwrap(), r);
        std::fs::write(&path, "{\"campaign\": 1}").unwrap();
        let e = ShardRecord::read(&path).unwrap_err();
        assert_eq!(e.path(), path);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
