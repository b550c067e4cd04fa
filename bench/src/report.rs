//! The matrix report: Markdown (a table per rate, the best placement highlighted, the machine
//! described), JSON with every figure, and percentile-spectrum plots per cell.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::matrix::{CellResult, Pct, Report};

fn f(v: f64) -> String {
    if v.is_finite() {
        if v >= 100.0 {
            format!("{v:.0}")
        } else {
            format!("{v:.1}")
        }
    } else {
        "–".into()
    }
}

fn fo(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into())
}

fn p4(p: &Pct) -> String {
    format!("{} / {} / {} / {}", f(p.p50), f(p.p99), f(p.p999), f(p.max))
}

/// A cell's cores, with its round when the report has several.
fn cores_of(c: &CellResult, rounds: bool) -> String {
    let cores = format!("{},{},{}", c.cores[0], c.cores[1], c.cores[2]);
    if rounds {
        format!("{cores} r{}", c.round)
    } else {
        cores
    }
}

/// The median of the finite values (`None` if there is none).
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

/// Each cell run in several rounds: the real loop against its references round by round,
/// and the medians.
fn rounds_markdown(cells: &[CellResult]) -> String {
    let mut s = String::new();
    let key = |c: &CellResult| {
        (
            c.load.clone(),
            c.rate_hz.to_bits(),
            c.cores,
            c.sched.clone(),
            c.wait.clone(),
        )
    };
    let mut keys: Vec<_> = cells.iter().map(key).collect();
    keys.dedup();
    let ratio = |a: f64, b: Option<f64>| b.filter(|&b| b > 0.0).map(|b| a / b).unwrap_or(f64::NAN);
    for k in keys {
        let group: Vec<&CellResult> = cells.iter().filter(|c| key(c) == k).collect();
        if group.len() < 2 {
            continue;
        }
        if s.is_empty() {
            let _ = writeln!(s, "## Rounds\n");
            let _ = writeln!(
                s,
                "Each cell and its references run back to back, round after round; ratios are \
                 real / reference (< 1: the real loop is faster), the median over the rounds last.\n"
            );
            let _ = writeln!(s, "| load | rate | cores | wait | real / floor p99 | median | real / floor p99.9 | median | real / udp p99 | median |");
            let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
        }
        let p99: Vec<f64> = group
            .iter()
            .map(|c| ratio(c.round_trip.p99, c.floor.as_ref().map(|f| f.p99)))
            .collect();
        let p999: Vec<f64> = group
            .iter()
            .map(|c| ratio(c.round_trip.p999, c.floor.as_ref().map(|f| f.p999)))
            .collect();
        let udp: Vec<f64> = group
            .iter()
            .map(|c| ratio(c.round_trip.p99, c.udp.as_ref().map(|u| u.p99)))
            .collect();
        let list = |v: &[f64]| {
            v.iter()
                .map(|&x| fo(x.is_finite().then_some(x)))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let c = group[0];
        let _ = writeln!(
            s,
            "| {} | {:.0} | {},{},{} | {} | {} | {} | {} | {} | {} | {} |",
            c.load,
            c.rate_hz,
            c.cores[0],
            c.cores[1],
            c.cores[2],
            if c.sched == "fifo" {
                format!("fifo + {}", c.wait)
            } else {
                c.wait.clone()
            },
            list(&p99),
            fo(median(&p99)),
            list(&p999),
            fo(median(&p999)),
            list(&udp),
            fo(median(&udp)),
        );
    }
    if !s.is_empty() {
        s.push('\n');
    }
    s
}

/// The best cell of a rate: fewest misses, then lowest round-trip p99.
pub fn best(cells: &[&CellResult]) -> Option<usize> {
    (0..cells.len()).min_by(|&a, &b| {
        let (x, y) = (cells[a], cells[b]);
        (x.deadline_misses + x.clock_skipped)
            .cmp(&(y.deadline_misses + y.clock_skipped))
            .then(x.round_trip.p99.total_cmp(&y.round_trip.p99))
    })
}

pub fn markdown(r: &Report, command: &str) -> String {
    let mut s = String::new();
    let m = &r.machine;
    let _ = writeln!(s, "# Closed-loop latency on this machine\n");
    let _ = writeln!(
        s,
        "Machine: {}, {} logical CPUs, Linux {}. SCHED_FIFO permitted: {} (each cell runs at the \
         scheduling it names, SCHED_OTHER unless `fifo`; timer slack 1 ns). Scenario `{}`, {} s \
         per cell. Keep-awake (`runtime::awake`, the real cells and their references): {}. \
         CPU latency request (0 us, the whole run): {}; cpuidle driver `{}`, governor `{}`.\n",
        m["cpu"].as_str().unwrap_or("?"),
        m["logical_cpus"],
        m["kernel"].as_str().unwrap_or("?"),
        if r.fifo_permitted { "yes" } else { "no" },
        r.scenario,
        r.duration_s,
        match (r.keep_awake, r.cells.iter().all(|c| c.kept_awake)) {
            (false, _) => "off",
            (true, true) => "on",
            (true, false) =>
                "asked for, but some spinners did not run (see report.json, kept_awake)",
        },
        match (r.cpu_latency.requested, r.cpu_latency.held) {
            (false, _) => "off (--no-pm-qos)".to_string(),
            (true, true) => "held".to_string(),
            (true, false) => format!(
                "refused ({})",
                r.cpu_latency.error.as_deref().unwrap_or("?")
            ),
        },
        or_none(&r.cpu_latency.cpuidle.driver),
        or_none(&r.cpu_latency.cpuidle.governor),
    );
    let h = &r.host;
    let _ =
        writeln!(
        s,
        "Kernel preemption: {} (read from {}{}): {}. RT throttling: {} us of every {} us{}. {}.\n",
        h.preempt.model,
        h.preempt.source,
        if h.preempt.dynamic { ", PREEMPT_DYNAMIC" } else { "" },
        h.preempt.meaning(),
        h.rt_throttle
            .rt_runtime_us
            .map_or("?".into(), |v| v.to_string()),
        h.rt_throttle
            .rt_period_us
            .map_or("?".into(), |v| v.to_string()),
        match h.rt_throttle.throttled_since_boot {
            Some(true) => " (the kernel has throttled since boot)",
            _ => "",
        },
        h.fifo
    );
    let _ = writeln!(s, "Command: `{command}`\n");
    let _ = writeln!(
        s,
        "Round trip = state published by the plant → torque received by the plant (4 hops, 3 \
         processes), in us as p50 / p99 / p99.9 / max. Cores are plant, bank, supervisor. floor = \
         the same topology and payloads over iceoryx2 with no control work; udp = over UDP on \
         loopback; threads = three threads over crossbeam channels. overhead = real / floor; \
         ×udp, ×thr = reference p99 / real p99 (> 1: the real loop is faster). **Bold**: the best \
         cell of the rate and load (fewest late ticks, missed + skipped, then lowest p99).\n"
    );
    let mut groups: Vec<(String, f64)> = r
        .cells
        .iter()
        .map(|c| (c.load.clone(), c.rate_hz))
        .collect();
    groups.dedup();
    let rounds = r.cells.iter().any(|c| c.round > 1);
    for (load, rate) in groups {
        let cells: Vec<&CellResult> = r
            .cells
            .iter()
            .filter(|c| c.rate_hz == rate && c.load == load)
            .collect();
        let b = best(&cells);
        let _ = writeln!(
            s,
            "## {rate:.0} Hz (period {:.0} us), load: {load}\n",
            1e6 / rate
        );
        let _ = writeln!(
            s,
            "| cores | wait | round trip | missed / skipped (miss rate) | sup. compute p50/p99 | clock late p50/p99 | switch latency p50/max (n, tick ok) | floor | overhead p50/p99 | udp | ×udp | threads | ×thr |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for (i, c) in cells.iter().enumerate() {
            let bold = |t: String| if Some(i) == b { format!("**{t}**") } else { t };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} / {} ({:.2e}) | {} / {} | {} / {} | {} / {} ({}, {}) | {} | {} / {} | {} | {} | {} | {} |",
                bold(cores_of(c, rounds)),
                bold(if c.sched == "fifo" {
                    format!("fifo + {}", c.wait)
                } else {
                    c.wait.clone()
                }),
                bold(p4(&c.round_trip)),
                c.deadline_misses,
                c.clock_skipped,
                c.miss_rate,
                f(c.supervisor_compute.p50),
                f(c.supervisor_compute.p99),
                f(c.clock_lateness.p50),
                f(c.clock_lateness.p99),
                f(c.switch_latency.p50),
                f(c.switch_latency.max),
                c.switches_at_plant,
                if c.switch_ticks_match { "0 ticks" } else { "mismatch" },
                c.floor.as_ref().map(p4).unwrap_or_else(|| "–".into()),
                fo(c.overhead_p50),
                fo(c.overhead_p99),
                c.udp.as_ref().map(p4).unwrap_or_else(|| "–".into()),
                fo(c.speedup_udp_p99),
                c.threads.as_ref().map(p4).unwrap_or_else(|| "–".into()),
                fo(c.speedup_threads_p99),
            );
        }
        let _ = writeln!(s);
        let _ = writeln!(s, "Per-hop latency (p50 / p99 us) of the same cells:\n");
        let _ = writeln!(s, "| cores | wait | plant→supervisor | plant→bank | supervisor→bank | bank→plant | bank compute p99 |");
        let _ = writeln!(s, "|---|---|---|---|---|---|---|");
        for c in &cells {
            let h = |k: &str| {
                c.hops
                    .get(k)
                    .map(|p| format!("{} / {}", f(p.p50), f(p.p99)))
                    .unwrap_or_else(|| "–".into())
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} |",
                cores_of(c, rounds),
                c.wait,
                h("plant_to_supervisor"),
                h("plant_to_bank"),
                h("supervisor_to_bank"),
                h("bank_to_plant"),
                f(c.bank_compute.p99)
            );
        }
        let _ = writeln!(s);
    }
    s.push_str(&rounds_markdown(&r.cells));
    if !r.real_skipped.is_empty() {
        let _ = writeln!(s, "Real-loop cells not run:\n");
        for k in &r.real_skipped {
            let _ = writeln!(s, "- {k}");
        }
        let _ = writeln!(s);
    }
    s.push_str(&crate::sched::markdown(&r.sched_cells));
    s
}

/// Percentile-spectrum plots, one per cell (real loop and its references).
pub fn plots(r: &Report, dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let _ = std::fs::create_dir_all(dir);
    let rounds = r.cells.iter().any(|c| c.round > 1);
    for c in &r.cells {
        let mut series = Vec::new();
        let pts = |p: &Pct| {
            vec![
                (0.5, p.p50),
                (0.9, p.p90),
                (0.99, p.p99),
                (0.999, p.p999),
                (0.9999, p.p9999),
            ]
        };
        series.push(("closed loop".to_string(), pts(&c.round_trip)));
        if let Some(p) = &c.floor {
            series.push(("iceoryx2 floor".to_string(), pts(p)));
        }
        if let Some(p) = &c.udp {
            series.push(("UDP loopback".to_string(), pts(p)));
        }
        if let Some(p) = &c.threads {
            series.push(("threads".to_string(), pts(p)));
        }
        let series: Vec<(String, Vec<(f64, f64)>)> = series
            .into_iter()
            .map(|(n, v)| {
                (
                    n,
                    v.into_iter()
                        .filter(|(_, y)| y.is_finite() && *y > 0.0)
                        .collect::<Vec<_>>(),
                )
            })
            .filter(|(_, v): &(String, Vec<(f64, f64)>)| !v.is_empty())
            .collect();
        let stem = dir.join(format!(
            "{:.0}hz-{}{}{}-{}{}",
            c.rate_hz,
            c.cores[0],
            c.cores[1],
            c.cores[2],
            c.wait.replace(':', "-"),
            if rounds {
                format!("-r{}", c.round)
            } else {
                String::new()
            }
        ));
        let title = format!(
            "{:.0} Hz, cores {},{},{}, {}: round trip",
            c.rate_hz, c.cores[0], c.cores[1], c.cores[2], c.wait
        );
        if let Ok(mut f) = plot::percentile_spectrum(&series, &title, &stem) {
            files.append(&mut f);
        }
    }
    files
}

/// `none` for a fact the kernel did not give.
fn or_none(s: &str) -> &str {
    if s.is_empty() {
        "none"
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn the_median_of_the_finite_rounds() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[f64::NAN]), None);
        assert_eq!(median(&[1.76, 1.05, 1.22]), Some(1.22));
        assert_eq!(median(&[1.0, f64::NAN, 3.0, 2.0, 4.0]), Some(2.5));
    }
}
