//! The latency of a real-time run as the figures need it: the plant's round trip (state
//! published to torque applied) from `plant-emulator.hlog`, every interval of the run merged,
//! and the budget the verdict judged it by (`summary.json`: `runtime.verdict.limits`).

use std::path::{Path, PathBuf};

use base64::Engine as _;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::Histogram;

use crate::PlotError;

/// The plant's `.hlog` in a run directory.
pub const PLANT_HLOG: &str = "plant-emulator.hlog";
/// Its round-trip stream.
pub const ROUND_TRIP: &str = "round_trip";
/// The quantiles of the spectrum, p50 ... p99.999 (the max is added at its own rank).
pub const QUANTILES: [f64; 6] = [0.5, 0.9, 0.99, 0.999, 0.9999, 0.99999];

/// The round trip of one run: (quantile, µs) points, p50 up to the max.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundTrip {
    /// Samples in the run's histograms.
    pub count: u64,
    /// (q, latency µs), q ascending; the max sits at q = 1 - 1/count (the top sample's rank).
    pub points: Vec<(f64, f64)>,
    pub max_us: f64,
}

/// A budget line: its label ("budget p99.9 ≤ 250 µs"), the quantile it bounds (the curve must
/// stay below it from there on; 0 for the max, which bounds every quantile) and its value [µs].
pub type BudgetLine = (String, f64, f64);

/// `dir`'s round trip from its `plant-emulator.hlog`, `None` when the run has none (`hil sim`
/// writes no `.hlog`) or it recorded no round trip.
pub fn round_trip(dir: &Path) -> Result<Option<RoundTrip>, PlotError> {
    let path = dir.join(PLANT_HLOG);
    if !path.exists() {
        return Ok(None);
    }
    let h = merged(&path, ROUND_TRIP)?;
    if h.is_empty() {
        return Ok(None);
    }
    let count = h.len();
    let us = |ns: u64| ns as f64 / 1e3;
    let top = 1.0 - 1.0 / count as f64;
    // Only the quantiles the sample count resolves: p99.999 needs 100 000 samples.
    let mut points: Vec<(f64, f64)> = QUANTILES
        .iter()
        .filter(|&&q| q < top)
        .map(|&q| (q, us(h.value_at_quantile(q))))
        .collect();
    let max_us = us(h.max());
    if count > 1 {
        points.push((top, max_us));
    }
    Ok(Some(RoundTrip {
        count,
        points,
        max_us,
    }))
}

/// Every interval of `tag` in the interval log at `path`, added into one histogram.
fn merged(path: &Path, tag: &str) -> Result<Histogram<u64>, PlotError> {
    let bytes = std::fs::read(path).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let parse = |msg: String| PlotError::Parse {
        path: path.to_path_buf(),
        line: None,
        msg,
    };
    let mut total = Histogram::<u64>::new(3).map_err(|e| parse(e.to_string()))?;
    let mut de = Deserializer::new();
    for entry in IntervalLogIterator::new(&bytes) {
        let entry = entry.map_err(|e| parse(format!("interval log: {e:?}")))?;
        let LogEntry::Interval(h) = entry else {
            continue;
        };
        if h.tag().map(|t| t.as_str()) != Some(tag) {
            continue;
        }
        let raw = base64::engine::general_purpose::STANDARD
            .decode(h.encoded_histogram())
            .map_err(|e| parse(format!("histogram of tag {tag}: {e}")))?;
        let one: Histogram<u64> = de
            .deserialize(&mut std::io::Cursor::new(raw))
            .map_err(|e| parse(format!("histogram of tag {tag}: {e:?}")))?;
        total.add(&one).map_err(|e| parse(format!("{e:?}")))?;
    }
    Ok(total)
}

/// The round-trip limits the run's verdict used (`runtime.verdict.limits` of summary.json:
/// p99.9 always, p99 and max when the scenario sets them); empty without a verdict.
pub fn budget(dir: &Path) -> Result<Vec<BudgetLine>, PlotError> {
    let path: PathBuf = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|source| PlotError::Io {
        path: path.clone(),
        source,
    })?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| PlotError::Parse {
        path: path.clone(),
        line: Some(e.line()),
        msg: e.to_string(),
    })?;
    let limits = &v["runtime"]["verdict"]["limits"];
    Ok([
        ("p99", 0.99, "round_trip_p99_us"),
        ("p99.9", 0.999, "round_trip_p999_us"),
        ("max", 0.0, "round_trip_max_us"),
    ]
    .into_iter()
    .filter_map(|(name, q, key)| {
        let us = limits[key].as_f64()?;
        let label = format!("budget {name} ≤ {} µs", crate::render::fmt_plain(us));
        Some((label, q, us))
    })
    .collect())
}
