//! `summary.json` and `trajectory.csv`: the run record shared by `hil sim` and `hil run`.
//! Interface boundary: tools read these files.

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::sim::Row;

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
    /// max |x_j| per component after the fault onset (over the whole run without a fault).
    pub max_abs_state: [f64; 4],
    /// From when on max_j |x_j| stays within the settle band; null if it never does.
    pub settle_time_s: Option<f64>,
}

impl Summary {
    pub fn write(&self, path: &Path) -> io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(io::Error::other)?;
        std::fs::write(path, text + "\n")
    }
}

/// Header of `trajectory.csv` for `m` controllers.
pub fn csv_header(m: usize) -> String {
    let mut s = String::from("time_s,theta_m,omega_m,theta_l,omega_l,active");
    for i in 1..=m {
        let _ = write!(s, ",V{i}");
    }
    s.push_str(",threshold,torque");
    s
}

/// One CSV line (floats in shortest round-trip form; the active controller 1-based).
pub fn csv_line(row: &Row, m: usize, out: &mut String) {
    out.clear();
    let _ = write!(
        out,
        "{},{},{},{},{},{}",
        row.time_s,
        row.x[0],
        row.x[1],
        row.x[2],
        row.x[3],
        row.active + 1
    );
    for v in &row.v[..m] {
        let _ = write!(out, ",{v}");
    }
    let _ = write!(out, ",{},{}", row.threshold, row.torque);
}

/// Writes a whole trajectory.
pub fn write_csv(path: &Path, rows: &[Row], m: usize) -> io::Result<()> {
    let mut w = io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "{}", csv_header(m))?;
    let mut line = String::new();
    for r in rows {
        csv_line(r, m, &mut line);
        writeln!(w, "{line}")?;
    }
    w.flush()
}
