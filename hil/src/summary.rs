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

/// The longest a CSV field can be: a time (at most 9 decimals) or a float in shortest
/// round-trip form (`-2.2250738585072014e-308` is 24 characters).
pub const MAX_FIELD: usize = 24;

/// The longest a CSV line can be for `m` controllers (without the newline).
pub fn max_line_len(m: usize) -> usize {
    // time, 4 states, active (<= 3 digits), m values, threshold, torque, and the commas.
    (7 + m) * MAX_FIELD + 3 + (7 + m)
}

/// A float in Rust's shortest round-trip form, which switches to an exponent for very small
/// and very large magnitudes (`4e-103`, `1e20`, `0.5`, `-3.0`); never more than
/// [`MAX_FIELD`] characters. `{}` would print `4e-103` with 103 digits.
fn float(out: &mut String, v: f64) {
    let _ = write!(out, "{v:?}");
}

/// A time in seconds at nanosecond resolution, trailing zeros dropped: the tick's time
/// `k / rate` as a user reads it (`0.059`, not `0.059000000000000004` from `k * dt`).
fn time(out: &mut String, t: f64) {
    if !(t.is_finite() && t.abs() < 1e9) {
        return float(out, t);
    }
    let start = out.len();
    let _ = write!(out, "{t:.9}");
    let trimmed = out[start..]
        .trim_end_matches('0')
        .trim_end_matches('.')
        .len();
    out.truncate(start + trimmed.max(1));
    if &out[start..] == "-0" {
        out.truncate(start);
        out.push('0');
    }
}

/// One CSV line (times at ns resolution, other floats in shortest round-trip form with
/// exponents; the active controller 1-based). At most [`max_line_len`] bytes.
pub fn csv_line(row: &Row, m: usize, out: &mut String) {
    out.clear();
    time(out, row.time_s);
    for v in row.x {
        out.push(',');
        float(out, v);
    }
    let _ = write!(out, ",{}", row.active + 1);
    for v in &row.v[..m] {
        out.push(',');
        float(out, *v);
    }
    out.push(',');
    float(out, row.threshold);
    out.push(',');
    float(out, row.torque);
}

/// Whether trajectory.csv keeps tick `k` when recording every `every` ticks.
pub fn keep_row(tick: u64, every: u64) -> bool {
    tick.is_multiple_of(every.max(1))
}

/// Writes a whole trajectory, the ticks that are multiples of `every`.
pub fn write_csv(path: &Path, rows: &[Row], m: usize, every: u64) -> io::Result<()> {
    let mut w = io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "{}", csv_header(m))?;
    let mut line = String::with_capacity(max_line_len(m));
    for r in rows.iter().filter(|r| keep_row(r.tick, every)) {
        csv_line(r, m, &mut line);
        writeln!(w, "{line}")?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(f: impl Fn(&mut String)) -> String {
        let mut o = String::new();
        f(&mut o);
        o
    }

    #[test]
    fn floats_use_exponents_and_round_trip() {
        for (v, want) in [
            (4e-103, "4e-103"),
            (0.5, "0.5"),
            (-3.0, "-3.0"),
            (1e20, "1e20"),
            (0.1 + 0.2, "0.30000000000000004"),
        ] {
            let got = s(|o| float(o, v));
            assert_eq!(got, want);
            assert_eq!(got.parse::<f64>().unwrap().to_bits(), v.to_bits());
        }
        for v in [
            f64::MIN_POSITIVE,
            -f64::MAX,
            -2.2250738585072014e-308,
            1.0 / 3.0,
        ] {
            assert!(s(|o| float(o, v)).len() <= MAX_FIELD, "{v:?}");
        }
    }

    #[test]
    fn times_read_as_the_tick_index() {
        let dt = 1.0 / 1000.0;
        assert_eq!(s(|o| time(o, 59.0 * dt)), "0.059");
        assert_eq!(s(|o| time(o, 0.0)), "0");
        assert_eq!(s(|o| time(o, 3.0)), "3");
        assert_eq!(s(|o| time(o, 1_799_999.0 / 10_000.0)), "179.9999");
        assert_eq!(s(|o| time(o, 7.0 / 20_000.0)), "0.00035");
    }

    #[test]
    fn a_row_is_bounded_whatever_its_values() {
        let m = 5;
        let mut row = Row {
            time_s: 179.9999,
            x: [
                4e-103,
                -f64::MAX,
                f64::MIN_POSITIVE,
                -1.2345678901234567e-300,
            ],
            active: 4,
            v: [-2.2250738585072014e-308; supervisor::MAX_CONTROLLERS],
            threshold: 1.0 / 3.0,
            torque: -1e308,
            tick: 1_799_999,
        };
        let mut line = String::new();
        csv_line(&row, m, &mut line);
        assert!(
            line.len() <= max_line_len(m),
            "{} > {}",
            line.len(),
            max_line_len(m)
        );
        row.x = [f64::NAN; 4];
        csv_line(&row, m, &mut line);
        assert!(line.len() <= max_line_len(m));
    }
}
