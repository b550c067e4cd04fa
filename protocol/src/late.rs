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

#[cfg(test)]
mod tests {
    use super::*;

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
}
