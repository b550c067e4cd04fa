//! Late ticks: every tick that did not run on time, by kind, with its index.
//!
//! Each process records the ticks it saw go wrong into a [`LateLog`] preallocated before the
//! loop (recording never allocates: past the capacity a tick is counted but its index is
//! dropped, and the drop is counted too). The launcher joins the logs of all processes into
//! the run's `late_ticks` (a tick late in two ways counts once in the total) and attributes
//! each to the machine or to the loop.

use serde::{Deserialize, Serialize};

/// How a tick was late.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LateKind {
    /// The plant had no usable torque by its deadline (or no state from its drive): the held
    /// torque went out.
    TorqueDeadline,
    /// The plant's own wake-up was so late that the clock skipped this grid point: integrated
    /// on the held torque, never published.
    GridSkipped,
    /// The bank had no command for this tick by its deadline: it served the last one.
    CommandStale,
    /// The supervisor never saw this tick's state (or rejected it): nothing was judged.
    StateMissed,
}

impl LateKind {
    pub const ALL: [LateKind; 4] = [
        LateKind::TorqueDeadline,
        LateKind::GridSkipped,
        LateKind::CommandStale,
        LateKind::StateMissed,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            LateKind::TorqueDeadline => "torque_deadline",
            LateKind::GridSkipped => "grid_skipped",
            LateKind::CommandStale => "command_stale",
            LateKind::StateMissed => "state_missed",
        }
    }
}

/// The late ticks of one kind.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LateTicks {
    /// Every late tick of this kind.
    pub count: u64,
    /// Their indices, in order (the first [`LateLog::capacity`]).
    pub ticks: Vec<u64>,
    /// Indices not kept (past the capacity); `count` still has them.
    pub dropped: u64,
}

/// A process's late ticks, recorded on the cyclic path without allocating.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LateLog {
    pub torque_deadline: LateTicks,
    pub grid_skipped: LateTicks,
    pub command_stale: LateTicks,
    pub state_missed: LateTicks,
}

impl Default for LateLog {
    fn default() -> Self {
        LateLog::with_capacity(0)
    }
}

impl LateLog {
    /// Indices kept per kind by default: a minute at 1 kHz with every tick late.
    pub const DEFAULT_CAPACITY: usize = 65_536;

    /// A log that keeps up to `capacity` indices per kind (allocated now, never later).
    pub fn with_capacity(capacity: usize) -> LateLog {
        let kind = || LateTicks {
            count: 0,
            ticks: Vec::with_capacity(capacity),
            dropped: 0,
        };
        LateLog {
            torque_deadline: kind(),
            grid_skipped: kind(),
            command_stale: kind(),
            state_missed: kind(),
        }
    }

    pub fn kind(&self, kind: LateKind) -> &LateTicks {
        match kind {
            LateKind::TorqueDeadline => &self.torque_deadline,
            LateKind::GridSkipped => &self.grid_skipped,
            LateKind::CommandStale => &self.command_stale,
            LateKind::StateMissed => &self.state_missed,
        }
    }

    fn kind_mut(&mut self, kind: LateKind) -> &mut LateTicks {
        match kind {
            LateKind::TorqueDeadline => &mut self.torque_deadline,
            LateKind::GridSkipped => &mut self.grid_skipped,
            LateKind::CommandStale => &mut self.command_stale,
            LateKind::StateMissed => &mut self.state_missed,
        }
    }

    /// Records tick `k` as late; never allocates.
    pub fn record(&mut self, kind: LateKind, k: u64) {
        let t = self.kind_mut(kind);
        t.count += 1;
        if t.ticks.len() < t.ticks.capacity() {
            t.ticks.push(k);
        } else {
            t.dropped += 1;
        }
    }

    /// Late ticks of every kind (a tick late in two ways counted twice).
    pub fn total(&self) -> u64 {
        LateKind::ALL.iter().map(|&k| self.kind(k).count).sum()
    }

    /// Joins another process's log into this one (the launcher, after the run).
    pub fn merge(&mut self, other: &LateLog) {
        for kind in LateKind::ALL {
            let o = other.kind(kind);
            let t = self.kind_mut(kind);
            t.count += o.count;
            t.dropped += o.dropped;
            t.ticks.extend_from_slice(&o.ticks);
            t.ticks.sort_unstable();
            t.ticks.dedup();
        }
    }

    /// Every late tick index of any kind, sorted, each once.
    pub fn distinct_ticks(&self) -> Vec<u64> {
        let mut all: Vec<u64> = LateKind::ALL
            .iter()
            .flat_map(|&k| self.kind(k).ticks.iter().copied())
            .collect();
        all.sort_unstable();
        all.dedup();
        all
    }

    /// The kinds tick `k` was late in.
    pub fn kinds_of(&self, k: u64) -> Vec<LateKind> {
        LateKind::ALL
            .into_iter()
            .filter(|&kind| self.kind(kind).ticks.binary_search(&k).is_ok())
            .collect()
    }
}

/// A process's off-CPU time per tick: how long its loop thread wanted to run and did not
/// (`runtime::offcpu`), recorded on the cyclic path without allocating. Every tick's span is
/// summed; ticks of at least `threshold_ns` are kept with their index (the launcher looks them
/// up around late ticks to tell a stopped vCPU from a late loop).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct OffCpuLog {
    /// Whether the loop thread ran at SCHED_FIFO (read from the kernel, not the config): at
    /// SCHED_OTHER the load shares its CPU and its off-CPU time is not the host's.
    pub fifo: bool,
    /// Spans measured (one per tick the loop ran).
    pub spans: u64,
    /// Off-CPU time over all spans, ns.
    pub total_ns: u64,
    /// The longest off-CPU time of one span, ns.
    pub max_ns: u64,
    /// Ticks kept: off-CPU time of at least this, ns.
    pub threshold_ns: u64,
    /// `[tick, ns]` of the ticks kept, in tick order (the first [`OffCpuLog::capacity`]).
    pub ticks: Vec<[u64; 2]>,
    /// Ticks of at least the threshold not kept (past the capacity).
    pub dropped: u64,
}

impl OffCpuLog {
    /// Ticks kept by default: a minute at 1 kHz with every tick over the threshold.
    pub const DEFAULT_CAPACITY: usize = 65_536;

    /// A log keeping ticks of at least `threshold_ns`, up to `capacity` of them (allocated now,
    /// never later).
    pub fn with_capacity(capacity: usize, threshold_ns: u64) -> OffCpuLog {
        OffCpuLog {
            threshold_ns,
            ticks: Vec::with_capacity(capacity),
            ..OffCpuLog::default()
        }
    }

    /// The threshold for a loop of period `period_ns`: a tenth of the period, so the ticks
    /// kept can add up to the half period the attribution asks for, and at least 20 us, so the
    /// stall probe's preemptions (~10 us) stay out of the list at 10 kHz.
    pub fn threshold_for(period_ns: u64) -> u64 {
        (period_ns / 10).max(20_000)
    }

    pub fn capacity(&self) -> usize {
        self.ticks.capacity()
    }

    /// Records tick `k`'s off-CPU time; never allocates.
    pub fn record(&mut self, k: u64, off_ns: u64) {
        self.spans += 1;
        self.total_ns = self.total_ns.saturating_add(off_ns);
        self.max_ns = self.max_ns.max(off_ns);
        if off_ns < self.threshold_ns.max(1) {
            return;
        }
        if self.ticks.len() < self.ticks.capacity() {
            self.ticks.push([k, off_ns]);
        } else {
            self.dropped += 1;
        }
    }

    /// Off-CPU time of the kept ticks `from..=to`, ns.
    pub fn between(&self, from: u64, to: u64) -> u64 {
        let start = self.ticks.partition_point(|t| t[0] < from);
        self.ticks[start..]
            .iter()
            .take_while(|t| t[0] <= to)
            .map(|t| t[1])
            .sum()
    }
}

/// A process's late wake-ups: each timed sleep of its loop thread (the plant's cyclic clock, a
/// polling window's opening) that returned at least `threshold_ns` after it was due, with the
/// first tick it made late, recorded on the cyclic path without allocating.
///
/// Why: a vCPU the host stops while the loop thread sleeps shows in no off-CPU meter (the
/// thread did not want the CPU yet) and, at 10 kHz, often only in part to the stall probe,
/// which wakes every millisecond. The thread's own timer is then the probe: a SCHED_FIFO
/// sleeper (no timer slack) that returned late by `late` while it waited on the run queue for
/// at most `wait` was woken at least `late - wait` after its due time, so the interrupt that
/// wakes it came that late (the launcher bounds `wait` with the host sampler's counters).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LateWakeLog {
    /// Whether the loop thread ran at SCHED_FIFO (read from the kernel, not the config).
    pub fifo: bool,
    /// Timed sleeps of the loop thread.
    pub sleeps: u64,
    /// The latest return of one sleep after its due time, ns.
    pub max_ns: u64,
    /// Sleeps kept: late by at least this, ns.
    pub threshold_ns: u64,
    /// `[tick, due_ns, late_ns]` of the sleeps kept, in order: the first tick the sleep made
    /// late, when it was due (CLOCK_MONOTONIC), how late it returned.
    pub wakes: Vec<[u64; 3]>,
    /// Late sleeps not kept (past the capacity).
    pub dropped: u64,
    /// Late sleeps left out because the thread did more than sleep inside them (a stop by a
    /// signal or a debugger, a page read from disk: `runtime::offcpu::Switches`).
    pub not_only_sleep: u64,
}

impl LateWakeLog {
    /// Sleeps kept by default.
    pub const DEFAULT_CAPACITY: usize = 16_384;

    /// The least lateness kept, and the least part of one the launcher weighs, ns: 200 us,
    /// fixed whatever the rate. Why: a floor scaled with the period (50 us at 10 kHz) would
    /// name ordinary wake-up latency the machine's. Measured 2026-12-24 (60 000 sleeps per
    /// role at 10 kHz, quiet and beside two hogs): 0.15-0.35 % of sleeps reach 50 us,
    /// 0.03-0.13 % reach 100 us, 0.02-0.07 % reach 200 us (the p99 of ~150 us in
    /// `runtime::wait` is an older figure, `shared/notes/engineering.md`). Such a sleep still names
    /// nothing unless its thread did not wait to run and the burst is no longer than its part
    /// and three periods.
    pub const FLOOR_NS: u64 = 200_000;

    /// A log keeping sleeps late by at least `threshold_ns`, up to `capacity` of them
    /// (allocated now, never later).
    pub fn with_capacity(capacity: usize, threshold_ns: u64) -> LateWakeLog {
        LateWakeLog {
            threshold_ns,
            wakes: Vec::with_capacity(capacity),
            ..LateWakeLog::default()
        }
    }

    /// Records a sleep due at `due_ns` that returned at `woke_ns`, for tick `k`; `only_slept`:
    /// the thread did nothing else inside it. Never allocates.
    pub fn record(&mut self, k: u64, due_ns: u64, woke_ns: u64, only_slept: bool) {
        self.sleeps += 1;
        let late = woke_ns.saturating_sub(due_ns);
        self.max_ns = self.max_ns.max(late);
        if late < self.threshold_ns.max(1) {
            return;
        }
        if !only_slept {
            self.not_only_sleep += 1;
        } else if self.wakes.len() < self.wakes.capacity() {
            self.wakes.push([k, due_ns, late]);
        } else {
            self.dropped += 1;
        }
    }

    /// The sleeps kept for ticks `from..=to`.
    pub fn between(&self, from: u64, to: u64) -> &[[u64; 3]] {
        let start = self.wakes.partition_point(|w| w[0] < from);
        let end = self.wakes.partition_point(|w| w[0] <= to).max(start);
        &self.wakes[start..end]
    }
}

/// The supervisor's ticks that lost time off the CPU where it costs the command: a state that
/// waited while its poll loop did not run (`runtime::offcpu::unseen_ns`), and the work after
/// the pickup (`OffCpu::off_so_far`), with how late the tick's command left; recorded
/// on the cyclic path without allocating.
///
/// Why: the off-CPU meter sums a whole span (the window's opening to the next one's, most of
/// a period at 0.15 T) and cannot say whether a stop fell before the state came, where it costs
/// nothing, or after, where it makes the command stale. A loop alone on its CPU looks about
/// once a microsecond, so a state that waited `unseen` for it waited on a thread that was off
/// the CPU; what the thread lost after the pickup is its off-CPU time outside the poll
/// loop's gaps, bounded by the wall time from the pickup to the send. When the two add up to
/// the command's lateness, the command would have been on time without them.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct UnseenLog {
    /// Whether the loop thread ran at SCHED_FIFO (read from the kernel).
    pub fifo: bool,
    /// Whether its poll loop was alone on its CPU, where a gap is time it did not run (on a
    /// shared CPU a gap is a sibling's turn and nothing is measured).
    pub alone: bool,
    /// Ticks measured (one per command sent).
    pub pickups: u64,
    /// The most one tick lost (unseen and after the pickup), ns.
    pub max_ns: u64,
    /// Ticks kept: at least this unseen or lost after the pickup, ns (and every tick whose
    /// command was late).
    pub threshold_ns: u64,
    /// `[tick, unseen_ns, off_after_ns, command_late_ns]` of the ticks kept, in tick order:
    /// how long the state waited unseen, how long the thread was off the CPU from the pickup
    /// to the send, how long after the command deadline the send returned (0: on time; the
    /// latest instant the command became visible to the bank).
    pub held: Vec<[u64; 4]>,
    /// Ticks of at least the threshold not kept (past the capacity).
    pub dropped: u64,
}

impl UnseenLog {
    /// Ticks kept by default.
    pub const DEFAULT_CAPACITY: usize = 16_384;

    /// The least time kept, ns: 20 us, well above a loop's look (about 1 us) and the stall
    /// probe's preemption (about 1.5 us), well below a command deadline (40 us at least).
    pub const THRESHOLD_NS: u64 = 20_000;

    /// A log keeping ticks that lost at least `threshold_ns`, up to `capacity` of them
    /// (allocated now, never later).
    pub fn with_capacity(capacity: usize, threshold_ns: u64) -> UnseenLog {
        UnseenLog {
            threshold_ns,
            held: Vec::with_capacity(capacity),
            ..UnseenLog::default()
        }
    }

    /// Records tick `k`: its state waited `unseen_ns` unseen, the thread lost `off_after_ns`
    /// after the pickup, the command left `command_late_ns` after the deadline. Never
    /// allocates.
    pub fn record(&mut self, k: u64, unseen_ns: u64, off_after_ns: u64, command_late_ns: u64) {
        self.pickups += 1;
        self.max_ns = self.max_ns.max(unseen_ns + off_after_ns);
        // A late command is kept whatever it lost: a prompt supervisor whose command was
        // late anyway is the case for someone else's evidence.
        if unseen_ns.max(off_after_ns) < self.threshold_ns.max(1) && command_late_ns == 0 {
            return;
        }
        if self.held.len() < self.held.capacity() {
            self.held
                .push([k, unseen_ns, off_after_ns, command_late_ns]);
        } else {
            self.dropped += 1;
        }
    }

    /// The row kept for tick `k`, if any.
    pub fn of(&self, k: u64) -> Option<[u64; 4]> {
        let i = self.held.partition_point(|p| p[0] < k);
        self.held.get(i).copied().filter(|p| p[0] == k)
    }
}

/// A process's long spans: each time its loop thread stayed awake (from a wake-up to its next
/// sleep) for at least `threshold_ns`, with what it ran and what it blocked on
/// (`runtime::offcpu::Span`), recorded on the cyclic path without allocating. A diagnostic for
/// late ticks no counter explains: a loop that ran long, or one that waited on a peer.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LongSpanLog {
    /// Spans measured.
    pub spans: u64,
    /// Spans kept: at least this long, ns.
    pub threshold_ns: u64,
    /// `[tick, wall_ns, ran_ns, blocked_ns]` of the spans kept, in order.
    pub long: Vec<[u64; 4]>,
    /// Long spans not kept (past the capacity).
    pub dropped: u64,
}

impl LongSpanLog {
    /// Spans kept by default.
    pub const DEFAULT_CAPACITY: usize = 16_384;

    /// A log keeping spans of at least `threshold_ns` (allocated now, never later).
    pub fn with_capacity(capacity: usize, threshold_ns: u64) -> LongSpanLog {
        LongSpanLog {
            threshold_ns,
            long: Vec::with_capacity(capacity),
            ..LongSpanLog::default()
        }
    }

    /// Records tick `k`'s span; never allocates.
    pub fn record(&mut self, k: u64, wall_ns: u64, ran_ns: u64, blocked_ns: u64) {
        self.spans += 1;
        if wall_ns < self.threshold_ns.max(1) {
            return;
        }
        if self.long.len() < self.long.capacity() {
            self.long.push([k, wall_ns, ran_ns, blocked_ns]);
        } else {
            self.dropped += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_spans_keep_the_ones_over_the_threshold() {
        let mut log = LongSpanLog::with_capacity(1, 100);
        log.record(1, 99, 50, 0);
        log.record(2, 300, 20, 250);
        log.record(3, 100, 100, 0);
        assert_eq!(log.spans, 3);
        assert_eq!(log.long, vec![[2, 300, 20, 250]]);
        assert_eq!(log.dropped, 1);
    }

    #[test]
    fn late_wakes_keep_the_sleeps_over_the_threshold_and_count_every_one() {
        let mut log = LateWakeLog::with_capacity(2, 20_000);
        log.record(1, 1_000, 6_000, true);
        log.record(2, 10_000, 410_000, true);
        log.record(3, 20_000, 19_999, true);
        // Stopped inside the sleep: counted, not kept.
        log.record(4, 25_000, 900_000, false);
        log.record(5, 30_000, 50_000, true);
        log.record(6, 40_000, 940_000, true);
        // A clock read before the due time (a sleep that returned at once) is not late.
        log.record(7, 50_000, 49_000, true);
        assert_eq!(log.sleeps, 7);
        assert_eq!(log.not_only_sleep, 1);
        assert_eq!(log.max_ns, 900_000);
        assert_eq!(log.wakes, vec![[2, 10_000, 400_000], [5, 30_000, 20_000]]);
        assert_eq!(log.dropped, 1, "tick 6 is past the capacity");
        assert_eq!(log.between(2, 4), &[[2, 10_000, 400_000]]);
        assert_eq!(log.between(3, 4), &[] as &[[u64; 3]]);
        assert_eq!(log.between(0, 9).len(), 2);
        assert_eq!(log.between(9, 0), &[] as &[[u64; 3]]);
    }

    #[test]
    fn unseen_pickups_keep_the_waits_over_the_threshold_and_count_every_one() {
        let mut log = UnseenLog::with_capacity(4, UnseenLog::THRESHOLD_NS);
        log.record(1, 900, 3_000, 0);
        log.record(4, 300_000, 0, 120_000);
        log.record(5, 19_999, 19_999, 0);
        log.record(6, 1_000, 200_000, 70_000);
        log.record(7, 20_000, 0, 0);
        // Late with nothing lost: kept.
        log.record(8, 2_000, 0, 5_000);
        log.record(9, 500_000, 0, 400_000);
        assert_eq!(log.pickups, 7);
        assert_eq!(log.max_ns, 500_000);
        assert_eq!(
            log.held,
            vec![
                [4, 300_000, 0, 120_000],
                [6, 1_000, 200_000, 70_000],
                [7, 20_000, 0, 0],
                [8, 2_000, 0, 5_000]
            ]
        );
        assert_eq!(log.dropped, 1, "tick 9 is past the capacity");
        assert_eq!(log.of(4), Some([4, 300_000, 0, 120_000]));
        assert_eq!(log.of(5), None);
        assert_eq!(log.of(9), None);
        assert_eq!(log.of(0), None);
    }

    #[test]
    fn records_counts_and_drops_past_the_capacity() {
        let mut log = LateLog::with_capacity(2);
        for k in [3, 4, 9] {
            log.record(LateKind::GridSkipped, k);
        }
        log.record(LateKind::TorqueDeadline, 4);
        let g = log.kind(LateKind::GridSkipped);
        assert_eq!(
            (g.count, g.ticks.as_slice(), g.dropped),
            (3, &[3, 4][..], 1)
        );
        assert_eq!(log.total(), 4);
        assert_eq!(log.distinct_ticks(), vec![3, 4]);
        assert_eq!(
            log.kinds_of(4),
            vec![LateKind::TorqueDeadline, LateKind::GridSkipped]
        );
    }

    #[test]
    fn merge_joins_processes() {
        let mut a = LateLog::with_capacity(8);
        a.record(LateKind::StateMissed, 7);
        let mut b = LateLog::with_capacity(8);
        b.record(LateKind::CommandStale, 5);
        b.record(LateKind::StateMissed, 6);
        a.merge(&b);
        assert_eq!(a.kind(LateKind::StateMissed).ticks, vec![6, 7]);
        assert_eq!(a.distinct_ticks(), vec![5, 6, 7]);
        assert_eq!(a.total(), 3);
    }

    #[test]
    fn off_cpu_keeps_ticks_over_the_threshold_and_sums_every_span() {
        let mut log = OffCpuLog::with_capacity(2, OffCpuLog::threshold_for(1_000_000));
        for (k, ns) in [
            (1, 5_000),
            (2, 400_000),
            (3, 99_999),
            (4, 100_000),
            (5, 900_000),
        ] {
            log.record(k, ns);
        }
        assert_eq!(log.spans, 5);
        assert_eq!(log.total_ns, 1_504_999);
        assert_eq!(log.max_ns, 900_000);
        assert_eq!(log.ticks, vec![[2, 400_000], [4, 100_000]]);
        assert_eq!(log.dropped, 1, "tick 5 is past the capacity");
        assert_eq!(log.between(2, 4), 500_000);
        assert_eq!(log.between(3, 3), 0);
        assert_eq!(log.between(0, 1), 0);
        assert_eq!(log.between(4, 99), 100_000);
    }
}
