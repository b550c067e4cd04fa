//! Latency summaries shared by the benches.

use hdrhistogram::Histogram;

/// A histogram of nanoseconds, 1 ns to 1 s, 3 significant figures.
pub fn histogram() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("valid histogram bounds")
}

/// Percentiles of one histogram [ns].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    pub samples: u64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
    /// Mean of the individually timed samples (timer overhead included).
    pub mean: f64,
}

impl Summary {
    pub fn of(h: &Histogram<u64>) -> Option<Summary> {
        if h.is_empty() {
            return None;
        }
        Some(Summary {
            samples: h.len(),
            p50: h.value_at_quantile(0.5),
            p90: h.value_at_quantile(0.9),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
            mean: h.mean(),
        })
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "samples": self.samples,
            "p50_ns": self.p50,
            "p90_ns": self.p90,
            "p99_ns": self.p99,
            "p99_9_ns": self.p999,
            "max_ns": self.max,
            "mean_individual_ns": self.mean,
        })
    }
}

/// Median of a non-empty sample (mean of the middle two for an even count).
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    assert!(n > 0, "median of nothing");
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// A rate for a table cell: `12.34 M` from 10^6 up, in full below.
pub fn fmt_rate(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.2} M", v / 1e6)
    } else {
        format!("{:.0}", v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_samples() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn summary_reads_the_histogram() {
        let mut h = histogram();
        assert_eq!(Summary::of(&h), None);
        for v in 1..=1000u64 {
            h.saturating_record(v);
        }
        let s = Summary::of(&h).unwrap();
        assert_eq!(s.samples, 1000);
        assert_eq!(s.p50, 500);
        assert_eq!(s.max, 1000);
        assert!((s.mean - 500.5).abs() < 1.0);
    }

    #[test]
    fn rates_format_for_the_table() {
        assert_eq!(fmt_rate(11_234_567.0), "11.23 M");
        assert_eq!(fmt_rate(987_654.4), "987654");
    }
}
