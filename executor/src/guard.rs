//! The input guard of the bank and the supervisor: every state sample is checked before it is
//! used, and what is wrong with it is counted per kind.
//!
//! Order of the checks: the header first (a replayed or reordered sample is rejected whatever
//! its values), then the values. A sample whose header is sound but whose values are not (NaN,
//! infinite, beyond the bound) still advances the sequence bookkeeping: its tick happened, only
//! its payload is garbage.
//!
//! * `seq <= last accepted seq`: a repeat (or an older sample): rejected, `seq_repeats`;
//! * `seq > last + 1`: a gap. Up to `max_gap` ticks it is what an overrun of the plant's clock
//!   produces (the plant integrates the skipped grid points): accepted, counted in `seq_jumps`.
//!   A larger jump cannot come from a live plant (the peers would have declared it gone after
//!   the peer timeout): rejected, `seq_implausible` (it would also make the supervisor fill
//!   billions of ticks);
//! * `t_pub_ns` below the last accepted one: the clock went backwards: rejected,
//!   `time_backwards`;
//! * a NaN value: `nan`; an infinite one: `infinite`; a finite one beyond `state_bound` in
//!   absolute value: `out_of_range`. Rejected (the bank publishes no torque for it, the
//!   supervisor treats the tick as missing).

use protocol::samples::{StateSample, FLAG_LAST};
use protocol::timing::Timing;
use serde::Serialize;

/// The default bound on every state component (rad, rad/s): far beyond anything the
/// manipulator reaches, so only garbage trips it.
pub const DEFAULT_STATE_BOUND: f64 = 1e6;

/// What the guard accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guards {
    /// A state component beyond this (absolute value) is out of range.
    pub state_bound: f64,
    /// The largest sequence gap accepted as an overrun, in ticks.
    pub max_gap: u64,
}

impl Guards {
    /// The default bound, and gaps up to the peer timeout (a plant silent for longer is gone).
    pub fn for_timing(timing: &Timing) -> Guards {
        Guards {
            state_bound: DEFAULT_STATE_BOUND,
            max_gap: (timing.peer_timeout_ns / timing.period_ns().max(1)).max(1) + 1,
        }
    }
}

/// Rejected (or, for `seq_jumps`, suspicious but accepted) state samples, per kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Rejections {
    pub nan: u64,
    pub infinite: u64,
    pub out_of_range: u64,
    /// Repeated or older sequence numbers (rejected).
    pub seq_repeats: u64,
    /// Gaps of at most `max_gap` ticks (accepted: clock overruns).
    pub seq_jumps: u64,
    /// Gaps beyond `max_gap` (rejected).
    pub seq_implausible: u64,
    /// Publication time below the last accepted one (rejected).
    pub time_backwards: u64,
    /// A state of another dimension than this process's plant model (rejected).
    pub wrong_dim: u64,
}

impl Rejections {
    /// Rejected samples of every kind (`seq_jumps` are accepted and not included).
    pub fn rejected(&self) -> u64 {
        self.nan
            + self.infinite
            + self.out_of_range
            + self.seq_repeats
            + self.seq_implausible
            + self.time_backwards
            + self.wrong_dim
    }
}

/// What the guard made of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Use it.
    Accept,
    /// The header is sound (its tick counts) but the values are not: do not use them.
    BadValues,
    /// Replayed, reordered, implausible or from a clock going backwards: ignore it entirely.
    BadHeader,
}

/// The per-stream state of the checks.
#[derive(Debug, Clone)]
pub struct StateGuard {
    guards: Guards,
    /// The state dimension samples must carry (`None`: not checked).
    dim: Option<u32>,
    last_seq: Option<u64>,
    last_t_ns: u64,
    pub counts: Rejections,
}

impl StateGuard {
    pub fn new(guards: Guards) -> StateGuard {
        StateGuard {
            guards,
            dim: None,
            last_seq: None,
            last_t_ns: 0,
            counts: Rejections::default(),
        }
    }

    /// Rejects samples whose `dim` is not `n` (the plant model's state dimension).
    pub fn with_dim(mut self, n: usize) -> StateGuard {
        self.dim = Some(n as u32);
        self
    }

    /// The last sequence number whose header was accepted.
    pub fn last_seq(&self) -> Option<u64> {
        self.last_seq
    }

    /// Checks `s` and counts what is wrong with it.
    pub fn check(&mut self, s: &StateSample) -> Verdict {
        if let Some(last) = self.last_seq {
            if s.seq <= last {
                self.counts.seq_repeats += 1;
                return Verdict::BadHeader;
            }
            let gap = s.seq - last;
            if gap > self.guards.max_gap {
                self.counts.seq_implausible += 1;
                return Verdict::BadHeader;
            }
            if s.t_pub_ns < self.last_t_ns {
                self.counts.time_backwards += 1;
                return Verdict::BadHeader;
            }
            if gap > 1 {
                self.counts.seq_jumps += 1;
            }
        }
        self.last_seq = Some(s.seq);
        self.last_t_ns = s.t_pub_ns;
        if self.dim.is_some_and(|d| d != s.dim) {
            self.counts.wrong_dim += 1;
            Verdict::BadValues
        } else if s.x.iter().any(|v| v.is_nan()) {
            self.counts.nan += 1;
            Verdict::BadValues
        } else if s.x.iter().any(|v| v.is_infinite()) {
            self.counts.infinite += 1;
            Verdict::BadValues
        } else if s.x.iter().any(|v| v.abs() > self.guards.state_bound) {
            self.counts.out_of_range += 1;
            Verdict::BadValues
        } else {
            Verdict::Accept
        }
    }
}

/// What [`StateGuard::drain`] counted, added to a process report's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Drained {
    /// Samples taken from the subscriber.
    pub received: u64,
    /// Sound samples passed over for a newer sound one (the process fell behind).
    pub skipped: u64,
}

impl StateGuard {
    /// Every sample waiting, from `first` on, through the guard; returns the newest one whose
    /// header is sound (with its verdict), stopping at the plant's final sample. `next` gives
    /// the following sample (realtime: the subscriber's next, lockstep: none). The bank and
    /// the supervisor both serve the tick this returns.
    pub fn drain<E>(
        &mut self,
        first: StateSample,
        mut next: impl FnMut() -> Result<Option<StateSample>, E>,
        counted: &mut Drained,
    ) -> Result<Option<(StateSample, Verdict)>, E> {
        let mut served: Option<(StateSample, Verdict)> = None;
        let mut sample = Some(first);
        while let Some(s) = sample {
            counted.received += 1;
            match self.check(&s) {
                Verdict::BadHeader => {}
                v => {
                    if served.is_some() {
                        counted.skipped += 1;
                    }
                    served = Some((s, v));
                }
            }
            if served.is_some_and(|(s, _)| s.flags & FLAG_LAST != 0) {
                break;
            }
            sample = next()?;
        }
        Ok(served)
    }
}

/// The first `N` entries of a sample's state (its `dim` checked by [`StateGuard::with_dim`]).
#[inline]
pub fn state<const N: usize>(x: &[f64; protocol::samples::MAX_STATE]) -> [f64; N] {
    std::array::from_fn(|j| x[j])
}

/// "after seq 41" or, before any sample, "since the start": how a gone-plant error says
/// where the stream stopped.
pub fn after(last_seq: Option<u64>) -> String {
    match last_seq {
        Some(seq) => format!("after seq {seq}"),
        None => "since the start (no state sample received)".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(seq: u64, t: u64, x: [f64; 4]) -> StateSample {
        let (x, dim) = protocol::samples::padded(&x);
        StateSample {
            seq,
            t_pub_ns: t,
            t_grid_ns: 0,
            x,
            flags: 0,
            dim,
        }
    }

    #[test]
    fn each_kind_is_counted_once() {
        let mut g = StateGuard::new(Guards {
            state_bound: 10.0,
            max_gap: 5,
        })
        .with_dim(4);
        let ok = [0.1, 0.2, 0.3, 0.4];
        assert_eq!(g.check(&s(0, 100, ok)), Verdict::Accept);
        assert_eq!(
            g.check(&s(1, 200, [f64::NAN, 0.0, 0.0, 0.0])),
            Verdict::BadValues
        );
        assert_eq!(
            g.check(&s(2, 300, [0.0, f64::INFINITY, 0.0, 0.0])),
            Verdict::BadValues
        );
        assert_eq!(
            g.check(&s(3, 400, [0.0, 0.0, -11.0, 0.0])),
            Verdict::BadValues
        );
        assert_eq!(g.check(&s(3, 500, ok)), Verdict::BadHeader);
        assert_eq!(g.check(&s(1, 500, ok)), Verdict::BadHeader);
        assert_eq!(g.check(&s(4, 350, ok)), Verdict::BadHeader);
        assert_eq!(g.check(&s(100, 600, ok)), Verdict::BadHeader);
        assert_eq!(g.check(&s(6, 600, ok)), Verdict::Accept);
        let mut three = s(7, 700, ok);
        three.dim = 3;
        assert_eq!(g.check(&three), Verdict::BadValues);
        assert_eq!(
            g.counts,
            Rejections {
                nan: 1,
                infinite: 1,
                out_of_range: 1,
                seq_repeats: 2,
                seq_jumps: 1,
                seq_implausible: 1,
                time_backwards: 1,
                wrong_dim: 1,
            }
        );
        assert_eq!(g.counts.rejected(), 8);
        assert_eq!(g.last_seq(), Some(7));
    }

    /// The drain serves the newest sample with a sound header, counts every sample taken and
    /// every sound one passed over, ignores a replayed one, and stops at the final sample
    /// (what follows it stays in the subscriber).
    #[test]
    fn the_drain_serves_the_newest_sound_sample_and_counts_the_rest() {
        let ok = [0.1, 0.2, 0.3, 0.4];
        let mut g = StateGuard::new(Guards {
            state_bound: 10.0,
            max_gap: 5,
        });
        let mut last = s(4, 400, ok);
        last.flags = FLAG_LAST;
        let mut queue = vec![s(5, 500, ok), last, s(3, 300, ok), s(2, 200, ok)];
        let mut counted = Drained::default();
        let mut pop = || Ok::<_, ()>(queue.pop());
        let (served, v) = g
            .drain(s(1, 100, ok), &mut pop, &mut counted)
            .unwrap()
            .expect("a sample served");
        assert_eq!((served.seq, v), (4, Verdict::Accept));
        // 1, 2, 3 passed over for 4; 5 never taken.
        assert_eq!(
            counted,
            Drained {
                received: 4,
                skipped: 3
            }
        );
        assert_eq!(queue.len(), 1);
        // A lone replay: taken, counted as rejected, nothing served.
        let served = g.drain(s(2, 600, ok), || Ok::<_, ()>(None), &mut counted);
        assert_eq!(served, Ok(None));
        assert_eq!(
            counted,
            Drained {
                received: 5,
                skipped: 3
            }
        );
        assert_eq!(g.counts.seq_repeats, 1);
    }
}
