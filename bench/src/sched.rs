//! The scheduling matrix of `bench loop`: the bare three-process iceoryx2 loop (`refloop`, no
//! control work) over loads x scheduling variants x critical paths, at each rate and placement
//! of the run. Every cell counts late ticks by kind (missed deadline, skipped grid point),
//! attributes them with the host's counters (`runtime::host`: steal, RT throttling, run-queue
//! wait) and reports the round trip's p50 / p99 / p99.9 / max.

use std::fmt::Write as _;
use std::path::Path;

use runtime::wait::Wait;
use serde::Serialize;

use crate::load::Load;
use crate::matrix::{pct_ref, Pct};
use crate::refloop::{self, Attribution, Cell, Hops, Sched, Transport};

/// A scheduling variant: the policy of all three roles and their wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Variant {
    /// Whether the roles run at SCHED_FIFO (at the spec's priority).
    pub fifo: bool,
    pub wait: Wait,
}

impl Variant {
    /// `other+<wait>` or `fifo+<wait>` (`fifo+window`, `fifo+window:150000`, `other+yield`).
    pub fn parse(s: &str) -> Result<Variant, String> {
        let (sched, wait) = s
            .split_once('+')
            .ok_or_else(|| format!("variant `{s}`: expected <other|fifo>+<wait>"))?;
        let fifo = match sched {
            "other" => false,
            "fifo" => true,
            _ => return Err(format!("variant `{s}`: scheduling must be other or fifo")),
        };
        let wait = wait
            .parse::<Wait>()
            .map_err(|e| format!("variant `{s}`: {e}"))?;
        Ok(Variant { fifo, wait })
    }

    pub fn name(&self) -> String {
        format!("{}+{}", if self.fifo { "fifo" } else { "other" }, self.wait)
    }

    pub fn sched(&self, priority: i32) -> Sched {
        if self.fifo {
            Sched::Fifo(priority)
        } else {
            Sched::Other
        }
    }

    /// The three candidates of issue 10.
    pub fn defaults() -> Vec<Variant> {
        vec![
            Variant {
                fifo: false,
                wait: Wait::Yield,
            },
            Variant {
                fifo: true,
                wait: Wait::Event,
            },
            Variant {
                fifo: true,
                wait: Wait::Window {
                    lead_ns: Wait::DEFAULT_WINDOW_LEAD_NS,
                },
            },
        ]
    }
}

/// One cell of the scheduling matrix.
#[derive(Debug, Clone, Serialize)]
pub struct SchedCell {
    pub load: String,
    pub rate_hz: f64,
    pub cores: [usize; 3],
    /// `other` or `fifo`.
    pub sched: String,
    pub priority: Option<i32>,
    pub wait: String,
    pub hops: u8,
    pub ticks: u64,
    pub round_trip: Pct,
    pub clock_lateness: Pct,
    /// Ticks whose answer missed the deadline.
    pub missed: u64,
    /// Grid points the plant's clock skipped.
    pub skipped: u64,
    /// missed + skipped.
    pub late_ticks: u64,
    pub late_fraction: f64,
    pub attribution: Option<Attribution>,
    /// Steal over the cell, all CPUs, ms.
    pub steal_ms: Option<f64>,
    /// The longest late event (due to ran), ms.
    pub longest_late_ms: Option<f64>,
    pub rt_warnings: Vec<String>,
    /// The phase the plant's grid ran at, µs past multiples of the period.
    pub grid_phase_us: Option<f64>,
    /// Why the cell has no figures.
    pub error: Option<String>,
}

/// What the scheduling matrix measures.
#[derive(Debug, Clone)]
pub struct SchedSpec {
    pub loads: Vec<Load>,
    pub rates: Vec<f64>,
    pub placements: Vec<[usize; 3]>,
    pub variants: Vec<Variant>,
    pub hops: Vec<Hops>,
    pub duration_s: f64,
    pub priority: i32,
}

impl SchedSpec {
    pub fn cells(&self) -> usize {
        self.loads.len()
            * self.rates.len()
            * self.placements.len()
            * self.variants.len()
            * self.hops.len()
    }
}

/// Runs every cell; the hogs of a load run across all its cells and are killed before the
/// next load (and on any error or panic, by their guard).
pub fn run(
    spec: &SchedSpec,
    scratch: &Path,
    mut progress: impl FnMut(usize, usize, &str),
) -> Result<Vec<SchedCell>, String> {
    std::fs::create_dir_all(scratch).map_err(|e| format!("{}: {e}", scratch.display()))?;
    let total = spec.cells();
    let mut out = Vec::with_capacity(total);
    let mut i = 0;
    for load in &spec.loads {
        let mut hogs = load.start()?;
        for &rate in &spec.rates {
            for &cores in &spec.placements {
                for v in &spec.variants {
                    for &hops in &spec.hops {
                        let period = (1e9 / rate).round() as u64;
                        let wait = v.wait.clamped_to_period(period);
                        let sched = v.sched(spec.priority);
                        let label = format!(
                            "bare {} {:.0}Hz cores {}{}{} {}+{} {}-hop",
                            load.name(),
                            rate,
                            cores[0],
                            cores[1],
                            cores[2],
                            sched.name(),
                            wait,
                            hops.count()
                        );
                        progress(i, total, &label);
                        i += 1;
                        let cell = Cell {
                            rate_hz: rate,
                            ticks: (spec.duration_s * rate).round().max(2.0) as u64,
                            wait,
                            cores,
                            torque_deadline: 0.5,
                            sched,
                            hops,
                            // The phase `hil run` takes at this rate by default.
                            grid_phase_ns: grid_phase_ns(rate),
                        };
                        let r = refloop::run_processes(
                            Transport::Iox,
                            &cell,
                            scratch,
                            &format!("s{i}"),
                        );
                        let mut c = SchedCell {
                            load: load.name(),
                            rate_hz: rate,
                            cores,
                            sched: sched.name().into(),
                            priority: match sched {
                                Sched::Fifo(p) => Some(p),
                                Sched::Other => None,
                            },
                            wait: wait.to_string(),
                            hops: hops.count(),
                            ticks: cell.ticks,
                            round_trip: Pct::default(),
                            clock_lateness: Pct::default(),
                            missed: 0,
                            skipped: 0,
                            late_ticks: 0,
                            late_fraction: f64::NAN,
                            attribution: None,
                            steal_ms: None,
                            longest_late_ms: None,
                            rt_warnings: Vec::new(),
                            grid_phase_us: None,
                            error: None,
                        };
                        match r {
                            Ok(r) => {
                                c.ticks = r.ticks;
                                c.round_trip = pct_ref(&r, false);
                                c.clock_lateness = pct_ref(&r, true);
                                c.missed = r.deadline_misses;
                                c.skipped = r.skipped;
                                c.late_ticks = r.late_ticks();
                                c.late_fraction = r.late_ticks() as f64 / r.ticks.max(1) as f64;
                                c.attribution = r.attribution;
                                c.steal_ms = r.steal_ns.map(|n| n as f64 / 1e6);
                                c.longest_late_ms = r
                                    .late_events
                                    .iter()
                                    .map(|e| (e.ran_ns - e.due_ns) as f64 / 1e6)
                                    .reduce(f64::max);
                                c.grid_phase_us = r.grid_phase_us(rate);
                                c.rt_warnings = r.rt_warnings;
                            }
                            Err(e) => c.error = Some(e),
                        }
                        if !hogs.all_running() {
                            return Err(format!("a hog of load {} died", load.name()));
                        }
                        out.push(c);
                    }
                }
            }
        }
        drop(hogs);
    }
    Ok(out)
}

/// The grid phase, ns, that `hil run` takes by default at `rate_hz`
/// (`hil::runconfig::default_grid_phase`).
pub fn grid_phase_ns(rate_hz: f64) -> u64 {
    let period = 1e9 / rate_hz;
    (hil::runconfig::default_grid_phase(period) * period) as u64
}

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

/// The Markdown table of the scheduling matrix. **Bold**: per load, rate and placement, the
/// cell with the fewest late ticks, then the lowest p99.
pub fn markdown(cells: &[SchedCell]) -> String {
    let mut s = String::new();
    if cells.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "## Scheduling under load: the bare loop (iceoryx2, no control work)\n\n\
         Round trip in us (p50 / p99 / p99.9 / max). Late ticks: missed = the answer came after \
         half a period; skipped = grid points the plant's clock slept through (the tick never \
         ran). Attributed with the host's counters sampled every 5 ms (`runtime::host`): steal \
         (the hypervisor), throttling (SCHED_FIFO run-queue wait >= half the RT throttling \
         stall), preempted (run-queue wait >= half the lateness), unexplained (the rest). \
         3 hops: plant → supervisor → bank → plant; 2 hops: plant → {{supervisor, bank}} → \
         plant.\n"
    );
    let _ = writeln!(
        s,
        "| load | rate | cores | sched + wait | hops | round trip | missed | skipped | late (%) | steal / throttling / preempted / unexplained | steal in cell (ms) | longest late (ms) | clock late p99 / max |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    // Best per (load, rate, cores).
    let key = |c: &SchedCell| (c.load.clone(), c.rate_hz.to_bits(), c.cores);
    let mut best = std::collections::BTreeMap::new();
    for (i, c) in cells.iter().enumerate() {
        if c.error.is_some() {
            continue;
        }
        let e = best.entry(key(c)).or_insert(i);
        let b = &cells[*e];
        if (c.late_ticks, c.round_trip.p99) < (b.late_ticks, b.round_trip.p99) {
            *e = i;
        }
    }
    for (i, c) in cells.iter().enumerate() {
        let bold = |t: String| {
            if best.get(&key(c)) == Some(&i) {
                format!("**{t}**")
            } else {
                t
            }
        };
        let variant = match c.priority {
            Some(p) => format!("fifo {p} + {}", c.wait),
            None => format!("other + {}", c.wait),
        };
        if let Some(e) = &c.error {
            let _ = writeln!(
                s,
                "| {} | {:.0} | {},{},{} | {variant} | {} | failed: {e} | | | | | | | |",
                c.load, c.rate_hz, c.cores[0], c.cores[1], c.cores[2], c.hops
            );
            continue;
        }
        let rt = &c.round_trip;
        let a = c
            .attribution
            .map(|a| {
                format!(
                    "{} / {} / {} / {}",
                    a.steal, a.throttling, a.preempted, a.unexplained
                )
            })
            .unwrap_or_else(|| "–".into());
        let _ =
            writeln!(
            s,
            "| {} | {:.0} | {},{},{} | {} | {} | {} | {} | {} | {} ({:.2}) | {a} | {} | {} | {} / {} |",
            c.load,
            c.rate_hz,
            c.cores[0],
            c.cores[1],
            c.cores[2],
            bold(variant),
            c.hops,
            bold(format!(
                "{} / {} / {} / {}",
                f(rt.p50),
                f(rt.p99),
                f(rt.p999),
                f(rt.max)
            )),
            c.missed,
            c.skipped,
            c.late_ticks,
            c.late_fraction * 100.0,
            c.steal_ms.map(|m| format!("{m:.0}")).unwrap_or_else(|| "–".into()),
            c.longest_late_ms
                .map(|m| format!("{m:.1}"))
                .unwrap_or_else(|| "–".into()),
            f(c.clock_lateness.p99),
            f(c.clock_lateness.max),
        );
    }
    let warnings: Vec<&String> = cells.iter().flat_map(|c| &c.rt_warnings).collect();
    if let Some(w) = warnings.first() {
        let _ = writeln!(
            s,
            "\n{} real-time warning(s) in the roles, first: {w}",
            warnings.len()
        );
    }
    let _ = writeln!(s);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_parse() {
        let v = Variant::parse("fifo+window").unwrap();
        assert!(v.fifo);
        assert_eq!(v.wait, Wait::Window { lead_ns: 200_000 });
        assert_eq!(v.name(), "fifo+window:200000");
        assert_eq!(Variant::parse(&v.name()).unwrap(), v);
        assert_eq!(v.sched(80), Sched::Fifo(80));
        let o = Variant::parse("other+yield").unwrap();
        assert_eq!(
            (o.fifo, o.wait, o.sched(80)),
            (false, Wait::Yield, Sched::Other)
        );
        for bad in ["fifo", "rr+yield", "fifo+poll", "+yield"] {
            assert!(Variant::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(Variant::defaults().len(), 3);
    }

    #[test]
    fn markdown_counts_and_marks_the_best() {
        let cell = |wait: &str, missed, skipped, p99| SchedCell {
            load: "hogs".into(),
            rate_hz: 1000.0,
            cores: [0, 0, 0],
            sched: "fifo".into(),
            priority: Some(80),
            wait: wait.into(),
            hops: 3,
            ticks: 1000,
            round_trip: Pct {
                p99,
                ..Default::default()
            },
            clock_lateness: Pct::default(),
            missed,
            skipped,
            late_ticks: missed + skipped,
            late_fraction: (missed + skipped) as f64 / 1000.0,
            attribution: Some(Attribution {
                steal: 1,
                throttling: 0,
                preempted: 2,
                unexplained: missed + skipped - 3,
            }),
            steal_ms: Some(20.0),
            longest_late_ms: Some(1.5),
            rt_warnings: vec![],
            grid_phase_us: Some(750.0),
            error: None,
        };
        let cells = vec![cell("event", 3, 5, 50.0), cell("window:200000", 2, 2, 30.0)];
        let md = markdown(&cells);
        assert!(md.contains("**fifo 80 + window:200000**"), "{md}");
        assert!(!md.contains("**fifo 80 + event**"), "{md}");
        assert!(md.contains("| 3 | 5 | 8 (0.80) | 1 / 0 / 2 / 5 |"), "{md}");
    }
}
