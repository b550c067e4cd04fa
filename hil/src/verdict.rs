//! The budget verdict of a real-time run: every late tick counted by kind and attributed,
//! the latency percentiles against the budget, PASS or FAIL.
//!
//! A late tick is one that did not run on time, of any kind (`protocol::late::LateKind`): the
//! plant's torque deadline missed, a grid point its clock skipped, a command the bank served
//! stale, a state the supervisor never saw. A tick late in two ways counts once in `total`.
//! Each burst of consecutive late ticks (one stall) is attributed to the machine when the host
//! explains it (CPU time stolen by the hypervisor around it, the kernel's RT throttling, or a
//! SCHED_FIFO thread kept off the CPU by a non-preemptible kernel), else it is `unexplained`:
//! the loop's own cause (at SCHED_OTHER, preemption by other load is the loop's exposure).

use protocol::late::{LateKind, LateLog};
use runtime::telemetry::Percentiles;
use serde::Serialize;

use crate::runconfig::{Budget, Limits};

/// One budget check.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub name: String,
    pub value: f64,
    pub budget: f64,
    pub pass: bool,
}

/// Late ticks of a run, by kind and by cause.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LateTicks {
    /// Distinct ticks that did not run on time.
    pub total: u64,
    pub torque_deadline: u64,
    pub grid_skipped: u64,
    pub command_stale: u64,
    pub state_missed: u64,
    /// Late ticks the host explains: vCPU time stolen around them.
    pub steal: u64,
    /// Late ticks the kernel's RT throttling explains.
    pub throttling: u64,
    /// Late ticks of a SCHED_FIFO thread that was runnable while another task ran: only the
    /// kernel's non-preemptible sections can do that (the machine's preemption model).
    pub preempted: u64,
    /// Late ticks nothing on the machine explains: the loop's own cause.
    pub unexplained: u64,
    /// The first late tick (the shadow's divergence is attributed to the last one before it).
    pub first: Option<u64>,
    /// Share of the run's ticks.
    pub fraction: f64,
}

/// Why a late tick happened, as far as the host can tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    Steal,
    Throttling,
    Preempted,
    Unexplained,
}

impl Cause {
    /// The name `late.csv` gives it, as in `late_ticks`.
    pub fn as_str(self) -> &'static str {
        match self {
            Cause::Steal => "steal",
            Cause::Throttling => "throttling",
            Cause::Preempted => "preempted",
            Cause::Unexplained => "unexplained",
        }
    }
}

impl LateTicks {
    /// Joins the processes' logs; `cause` attributes one late tick (by index).
    pub fn of(log: &LateLog, ticks: u64, mut cause: impl FnMut(u64) -> Cause) -> LateTicks {
        let distinct = log.distinct_ticks();
        // Indices past a log's capacity are counted but unknown: count them as unexplained.
        let dropped: u64 = LateKind::ALL.iter().map(|&k| log.kind(k).dropped).sum();
        let mut late = LateTicks {
            total: distinct.len() as u64 + dropped,
            torque_deadline: log.torque_deadline.count,
            grid_skipped: log.grid_skipped.count,
            command_stale: log.command_stale.count,
            state_missed: log.state_missed.count,
            unexplained: dropped,
            first: distinct.first().copied(),
            ..LateTicks::default()
        };
        for &k in &distinct {
            match cause(k) {
                Cause::Steal => late.steal += 1,
                Cause::Throttling => late.throttling += 1,
                Cause::Preempted => late.preempted += 1,
                Cause::Unexplained => late.unexplained += 1,
            }
        }
        late.fraction = if ticks > 0 {
            late.total as f64 / ticks as f64
        } else {
            0.0
        };
        late
    }
}

/// Whether the loop kept control of the plant: the plant side's safe state (torque missing
/// for `safe_state_after_ms`, or an explicit stop) and the drive's own fault (its setpoint
/// watchdog). Either one means the rest of the run was not controlled, whatever the
/// percentiles say, so each is a check of the verdict (budget 0).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Safety {
    /// The tick the plant side latched its safe state first (zero torque from then on, until
    /// an explicit re-enable).
    pub safe_state_at: Option<u64>,
    /// The tick the plant side first saw the drive in fault (it removed torque on its own).
    pub drive_fault_at: Option<u64>,
    /// Trips of the drive's setpoint watchdog, when the drive reports them (the emulator).
    pub drive_watchdog_trips: u64,
}

impl Safety {
    /// Drive faults seen from either end (a real drive reports only its status word).
    pub fn drive_faults(&self) -> u64 {
        self.drive_watchdog_trips
            .max(u64::from(self.drive_fault_at.is_some()))
    }
}

/// The budget verdict of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    pub mode: &'static str,
    pub period_us: f64,
    pub round_trip: Percentiles,
    pub supervisor_compute: Percentiles,
    pub late_ticks: LateTicks,
    pub safety: Safety,
    /// The plant's torque deadline misses (a kind of late tick; kept for older readers).
    pub deadline_misses: u64,
    pub ticks: u64,
    /// The shortest dwell the supervisor granted in this run, and how many periods it spans.
    pub shortest_dwell_s: Option<f64>,
    pub shortest_dwell_periods: Option<f64>,
    /// What the scenario set, and the limits checked (defaults from the period).
    pub budget: Budget,
    pub limits: Limits,
    pub checks: Vec<Check>,
    /// PASS, FAIL or "n/a (lockstep)".
    pub verdict: String,
    pub reasons: Vec<String>,
}

/// The checks of a run against its limits.
pub fn checks(
    limits: &Limits,
    round_trip: &Percentiles,
    compute: &Percentiles,
    late: &LateTicks,
    safety: &Safety,
) -> Vec<Check> {
    let check = |name: &str, value: f64, budget: f64| Check {
        name: name.into(),
        value,
        budget,
        pass: value <= budget,
    };
    let mut checks = vec![
        check(
            "late_ticks",
            late.total as f64,
            limits.max_late_ticks as f64,
        ),
        check(
            "round_trip_p999_us",
            round_trip.p999_us,
            limits.round_trip_p999_us,
        ),
        check(
            "supervisor_p99_us",
            compute.p99_us,
            limits.supervisor_p99_us,
        ),
        check(
            "safe_state_latched",
            f64::from(u8::from(safety.safe_state_at.is_some())),
            0.0,
        ),
        check("drive_faults", safety.drive_faults() as f64, 0.0),
    ];
    if let Some(b) = limits.round_trip_p99_us {
        checks.push(check("round_trip_p99_us", round_trip.p99_us, b));
    }
    if let Some(b) = limits.round_trip_max_us {
        checks.push(check("round_trip_max_us", round_trip.max_us, b));
    }
    checks
}

/// Whether a check judges timing (late ticks, latencies): a lockstep run has no clock to
/// judge, so its verdict is "n/a" and these give no reason (the safety checks still do).
pub fn judges_timing(c: &Check) -> bool {
    !matches!(c.name.as_str(), "safe_state_latched" | "drive_faults")
}

/// The failed checks as sentences.
pub fn reasons(checks: &[Check]) -> Vec<String> {
    checks
        .iter()
        .filter(|c| !c.pass)
        .map(|c| {
            format!(
                "{} = {} exceeds the budget {}",
                c.name,
                trim(c.value),
                trim(c.budget)
            )
        })
        .collect()
}

fn trim(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}

/// One line per late-tick kind, for a process's own end-of-run line.
pub fn late_line(log: &LateLog) -> String {
    let parts: Vec<String> = LateKind::ALL
        .iter()
        .filter(|&&k| log.kind(k).count > 0)
        .map(|&k| format!("{} {}", log.kind(k).count, k.as_str().replace('_', " ")))
        .collect();
    if parts.is_empty() {
        "0 late ticks".into()
    } else {
        format!("late ticks: {}", parts.join(", "))
    }
}

/// The verdict as a few lines for the terminal.
pub fn print(v: &Verdict) {
    let p = |x: &Percentiles| {
        format!(
            "p50 {:.1} / p99 {:.1} / p99.9 {:.1} / max {:.1} us",
            x.p50_us, x.p99_us, x.p999_us, x.max_us
        )
    };
    let l = &v.late_ticks;
    println!(
        "period {:.1} us, {} ticks, {} late ticks ({:.3} %): {} torque deadline, {} grid skipped, {} command stale, {} state missed",
        v.period_us,
        v.ticks,
        l.total,
        100.0 * l.fraction,
        l.torque_deadline,
        l.grid_skipped,
        l.command_stale,
        l.state_missed
    );
    if l.total > 0 {
        println!(
            "late ticks by cause: {} steal, {} RT throttling, {} kernel preemption, {} unexplained",
            l.steal, l.throttling, l.preempted, l.unexplained
        );
    }
    let s = &v.safety;
    let at = |k: u64| format!("tick {k} ({:.3} s)", k as f64 * v.period_us * 1e-6);
    if let Some(k) = s.safe_state_at {
        println!("safe state latched at {}: zero torque from then on", at(k));
    }
    if s.drive_faults() > 0 {
        let seen = s
            .drive_fault_at
            .map(&at)
            .unwrap_or_else(|| "no tick".into());
        println!(
            "drive fault: {} watchdog trip(s), seen by the plant side at {seen}",
            s.drive_watchdog_trips
        );
    }
    println!("round trip          {}", p(&v.round_trip));
    println!("supervisor compute  {}", p(&v.supervisor_compute));
    if let (Some(d), Some(n)) = (v.shortest_dwell_s, v.shortest_dwell_periods) {
        println!("shortest dwell used {:.4} s = {n:.0} periods", d);
    }
    println!("verdict: {}", v.verdict);
    for r in &v.reasons {
        println!("  - {r}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_late_twice_counts_once_and_causes_add_up() {
        let mut log = LateLog::with_capacity(16);
        log.record(LateKind::TorqueDeadline, 5);
        log.record(LateKind::CommandStale, 5);
        log.record(LateKind::GridSkipped, 9);
        log.record(LateKind::StateMissed, 9);
        log.record(LateKind::StateMissed, 12);
        let late = LateTicks::of(&log, 100, |k| {
            if k == 9 {
                Cause::Steal
            } else {
                Cause::Unexplained
            }
        });
        assert_eq!(late.total, 3);
        assert_eq!(
            (
                late.torque_deadline,
                late.grid_skipped,
                late.command_stale,
                late.state_missed
            ),
            (1, 1, 1, 2)
        );
        assert_eq!((late.steal, late.throttling, late.unexplained), (1, 0, 2));
        assert_eq!(late.first, Some(5));
        assert!((late.fraction - 0.03).abs() < 1e-12);
    }

    #[test]
    fn defaults_follow_the_period() {
        let limits = Budget::default().resolve(1000.0);
        assert_eq!(limits.round_trip_p999_us, 250.0);
        assert_eq!(limits.supervisor_p99_us, 10.0);
        assert_eq!(limits.max_late_ticks, 0);
        let late = LateTicks {
            total: 1,
            ..LateTicks::default()
        };
        let c = checks(
            &limits,
            &Percentiles::default(),
            &Percentiles::default(),
            &late,
            &Safety::default(),
        );
        assert_eq!(reasons(&c), vec!["late_ticks = 1 exceeds the budget 0"]);
        // Timing checks are the ones a lockstep run leaves unjudged; safety is always judged.
        let timing: Vec<&str> = c
            .iter()
            .filter(|c| judges_timing(c))
            .map(|c| c.name.as_str())
            .collect();
        assert_eq!(
            timing,
            ["late_ticks", "round_trip_p999_us", "supervisor_p99_us"]
        );
    }

    #[test]
    fn a_safe_state_or_a_drive_fault_fails_the_run() {
        let limits = Budget::default().resolve(1000.0);
        let fails = |safety: Safety| {
            reasons(&checks(
                &limits,
                &Percentiles::default(),
                &Percentiles::default(),
                &LateTicks::default(),
                &safety,
            ))
        };
        assert!(fails(Safety::default()).is_empty());
        let latched = Safety {
            safe_state_at: Some(388_825),
            ..Safety::default()
        };
        assert_eq!(
            fails(latched),
            vec!["safe_state_latched = 1 exceeds the budget 0"]
        );
        // The plant side saw the drive fault but the drive does not report its trips (a real
        // drive): still one fault.
        let faulted = Safety {
            drive_fault_at: Some(388_788),
            ..Safety::default()
        };
        assert_eq!(faulted.drive_faults(), 1);
        assert_eq!(
            fails(faulted),
            vec!["drive_faults = 1 exceeds the budget 0"]
        );
        let tripped = Safety {
            drive_watchdog_trips: 2,
            drive_fault_at: Some(10),
            safe_state_at: Some(10),
        };
        assert_eq!(fails(tripped).len(), 2);
    }
}
