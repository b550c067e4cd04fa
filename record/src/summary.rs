//! `summary.json`: the outcome of one run, the same record from `hil sim` and `hil run`
//! (`hil run` adds a `runtime` section beside these keys, which [`Summary`] ignores on reading).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::RecordError;

/// The fault injected, as the summary reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultSummary {
    /// Paper mode number (1-based).
    pub mode: usize,
    pub name: String,
    /// The faulty parameter values that differ from nominal.
    pub value: serde_json::Map<String, serde_json::Value>,
    pub onset_s: f64,
}

/// One supervisor decision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwitchRecord {
    pub time_s: f64,
    pub tick: u64,
    pub controller: String,
    /// The dwell granted (switched), held (accepted), or null (last candidate, pruned).
    pub dwell_s: Option<f64>,
    pub dwell_ticks: Option<u64>,
    /// detected / dwell-expired / pruned / accepted / last-candidate
    pub why: String,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    /// The paper's algorithm (1 or 2); null for the standard FI baseline.
    pub algorithm: Option<u8>,
    /// algorithm-1, algorithm-2 or standard-fi.
    pub strategy: String,
    pub policy: String,
    pub detector_reference: String,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub ticks: u64,
    pub fault: Option<FaultSummary>,
    /// First detection, null if none.
    pub detection_time_s: Option<f64>,
    pub detections: u32,
    /// The tick of every detection (law (6) fired), in order.
    #[serde(default)]
    pub detection_ticks: Vec<u64>,
    pub switches: Vec<SwitchRecord>,
    pub final_controller: String,
    /// Telemetry only (the supervisor never sees the ground truth).
    pub final_controller_matches_fault: bool,
    /// max |x_j| per state component after the fault onset (over the whole run without a
    /// fault), in the order of the trajectory's state columns.
    pub max_abs_state: Vec<f64>,
    /// From when on max_j |x_j| stays within the settle band; null if it never does.
    pub settle_time_s: Option<f64>,
    /// `hil run` only, and only when not 0: ticks whose trajectory row was dropped because the
    /// writer fell behind the loop. `max_abs_state` and `settle_time_s` then come from the
    /// rows kept; the detections, the switches, the final controller and `ticks` come from the
    /// supervisor loop's own log, which does not depend on the writer.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rows_dropped: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

impl Summary {
    /// Writes `path` (pretty JSON, a final newline).
    pub fn write(&self, path: &Path) -> Result<(), RecordError> {
        crate::write_json(path, self)
    }

    /// Reads `path`; a `runtime` section (from `hil run`) is ignored.
    pub fn read(path: &Path) -> Result<Summary, RecordError> {
        crate::read_json(path)
    }

    /// Parses the text of `path`.
    pub fn parse(text: &str, path: &Path) -> Result<Summary, RecordError> {
        crate::parse_json(text, path)
    }
}
