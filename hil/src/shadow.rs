//! The shadow simulation of a real-time run: the same scenario replayed through the
//! in-process executor (the same nodes, a simulated clock that is never late) and compared
//! with the run's `trajectory.csv` tick by tick.
//!
//! A run without a late tick must be equivalent: every row bit-identical (the rows are read
//! back through `record::trajectory`, whose floats are written in shortest round-trip form,
//! and compared value by value, NaN equal to NaN) and the same switches. Otherwise the first divergence is attributed to the last late tick at or before
//! it; a divergence with no late tick before it is a defect of the runtime, said so.
//! Detections are labelled: `false-alarm` before the fault onset, `timing-suspect` when a
//! late tick falls inside the detector's window before it (from the activation of the
//! controller it watched), else `fault`.

use std::path::Path;

use protocol::late::LateLog;
use serde::Serialize;

use record::trajectory::{Reader, RowOwned};
use record::Summary;

use crate::scenario::Scenario;
use crate::sim::{self, Row};
use plant_emulator::PlantFile;

/// The comparison, for `runtime.shadow` in summary.json.
#[derive(Debug, Clone, Serialize)]
pub struct Shadow {
    /// Every row and every switch equal to the replay.
    pub equivalent: bool,
    /// Every row before the first late tick equal to the replay.
    pub equivalent_before_first_late: bool,
    /// Rows of the run compared (realtime may drop rows: counted in the supervisor's report).
    pub rows_compared: u64,
    pub first_divergence_tick: Option<u64>,
    /// Why the run left the replay: `late tick K (kinds)`, or `unexplained` with no late tick
    /// before it.
    pub cause: Option<String>,
    /// The replay's switches equal the run's.
    pub switches_equal: bool,
    /// The replay's own outcome, for comparison.
    pub replay_final_controller: String,
    pub replay_detection_time_s: Option<f64>,
}

/// One detection of the run, labelled.
#[derive(Debug, Clone, Serialize)]
pub struct Detection {
    pub tick: u64,
    pub time_s: f64,
    /// `fault`, `false-alarm` or `timing-suspect`.
    pub label: &'static str,
    /// The late tick that makes it suspect.
    pub late_tick: Option<u64>,
}

/// Replays `sc` and compares it with the run in `dir`; `late` is the run's joined late log.
pub fn compare<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    dir: &Path,
    late: &LateLog,
    run: &Summary,
) -> Result<Shadow, String> {
    let mut rows: Vec<Row<N>> = Vec::with_capacity(sc.ticks() as usize);
    let replay = sim::run(sc, None, &mut rows);
    let path = dir.join("trajectory.csv");
    let mut reader = Reader::open(&path).map_err(|e| e.to_string())?;
    let m = sc.bank.len();
    let late_ticks = late.distinct_ticks();
    let mut compared = 0u64;
    let mut divergence = None;
    if *reader.layout() != sim::trajectory_layout(sc) {
        divergence = Some(0);
    }
    while divergence.is_none() {
        let Some(row) = reader.next_row() else { break };
        // A row that does not parse (a torn last line) diverges where it stands.
        let Some(k) = row.as_ref().ok().and_then(|r| r.tick(sc.rate_hz)) else {
            divergence = Some(compared);
            break;
        };
        let Some(r) = rows.get(k as usize) else {
            divergence = Some(k);
            break;
        };
        compared += 1;
        if !row
            .as_ref()
            .is_ok_and(|got| same_row(got, r, m, sc.rate_hz))
        {
            divergence = Some(k);
            break;
        }
    }
    let switches_equal = switch_ticks(run) == switch_ticks(&replay);
    if divergence.is_none() && !switches_equal {
        divergence = run
            .switches
            .iter()
            .zip(&replay.switches)
            .find(|(a, b)| a.tick != b.tick || a.controller != b.controller)
            .map(|(a, b)| a.tick.min(b.tick));
    }
    let cause = divergence.map(|d| match late_ticks.iter().rev().find(|&&k| k <= d) {
        Some(&k) => {
            let kinds: Vec<&str> = late.kinds_of(k).iter().map(|k| k.as_str()).collect();
            format!("late tick {k} ({})", kinds.join(", "))
        }
        None => "unexplained: no late tick before it".to_string(),
    });
    let first_late = late_ticks.first().copied();
    Ok(Shadow {
        equivalent: divergence.is_none() && switches_equal,
        equivalent_before_first_late: match (divergence, first_late) {
            (None, _) => true,
            (Some(d), Some(f)) => d >= f,
            (Some(_), None) => false,
        },
        rows_compared: compared,
        first_divergence_tick: divergence,
        cause,
        switches_equal,
        replay_final_controller: replay.final_controller.clone(),
        replay_detection_time_s: replay.detection_time_s,
    })
}

/// Labels every detection of the run.
pub fn label_detections<const N: usize, M: PlantFile<N>>(
    sc: &Scenario<N, M>,
    run: &Summary,
    late: &LateLog,
) -> Vec<Detection> {
    let onset = sc.fault.map(|_| sim::onset_tick(sc));
    let late_ticks = late.distinct_ticks();
    run.detection_ticks
        .iter()
        .map(|&d| {
            // The detector's window: from the activation of the controller it watched.
            let from = run
                .switches
                .iter()
                .filter(|s| s.tick < d)
                .map(|s| s.tick)
                .max()
                .unwrap_or(0);
            let suspect = late_ticks
                .iter()
                .rev()
                .find(|&&k| k >= from && k <= d)
                .copied();
            let label = match (onset, suspect) {
                (None, _) => "false-alarm",
                (Some(o), _) if d < o => "false-alarm",
                (_, Some(_)) => "timing-suspect",
                _ => "fault",
            };
            Detection {
                tick: d,
                time_s: d as f64 / sc.rate_hz,
                label,
                late_tick: suspect,
            }
        })
        .collect()
}

fn switch_ticks(s: &Summary) -> Vec<(u64, &str, &str)> {
    s.switches
        .iter()
        .map(|w| (w.tick, w.controller.as_str(), w.why.as_str()))
        .collect()
}

/// A recorded row equals the replay's: the same tick and every value the same bits (NaN
/// equal to NaN: the file keeps no NaN payload).
fn same_row<const N: usize>(got: &RowOwned, want: &Row<N>, m: usize, rate_hz: f64) -> bool {
    let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
    let all =
        |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same(*x, *y));
    got.tick(rate_hz) == Some(want.tick)
        && got.active as usize == want.active + 1
        && all(&got.x, &want.x)
        && all(&got.v, &want.v[..m])
        && same(got.threshold, want.threshold)
        && same(got.torque, want.torque)
}
