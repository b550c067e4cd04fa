//! How a [`Subscriber`](crate::ports::Subscriber) waits for its next sample.
//!
//! Measured on this project's 2-vCPU VM (see `shared/notes/engineering.md`): polling with
//! `sched_yield` and every process on one core gave the best round trips; blocking event waits
//! across cores cost ~50 us per wake-up; three busy-spinning processes on two cores starve.

use core::fmt;
use core::str::FromStr;

/// A wait strategy. Parses from `spin`, `yield`, `event`, `hybrid` or `hybrid:<spin_ns>`.
///
/// ```
/// use runtime::wait::Wait;
/// assert_eq!("hybrid:20000".parse::<Wait>().unwrap(), Wait::Hybrid { spin_ns: 20_000 });
/// assert_eq!(Wait::Yield.to_string(), "yield");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Busy-poll the subscriber. Burns a core; starves peers sharing it.
    Spin,
    /// Poll the subscriber, `sched_yield` between polls.
    Yield,
    /// Block on the topic's event listener (with the deadline), then read.
    Event,
    /// Busy-poll for `spin_ns`, then as [`Wait::Event`].
    Hybrid {
        /// How long to spin before blocking.
        spin_ns: u64,
    },
}

impl Wait {
    /// The spin of `hybrid` without an explicit value, in ns.
    pub const DEFAULT_HYBRID_SPIN_NS: u64 = 20_000;

    /// Before waiting for a sample expected at `expected_ns` (CLOCK_MONOTONIC): a polling
    /// window sleeps until shortly before it; every other strategy returns at once.
    pub fn open_window(&self, _expected_ns: u64) {}
}

impl fmt::Display for Wait {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Wait::Spin => f.write_str("spin"),
            Wait::Yield => f.write_str("yield"),
            Wait::Event => f.write_str("event"),
            Wait::Hybrid { spin_ns } => write!(f, "hybrid:{spin_ns}"),
        }
    }
}

/// A string that is not a [`Wait`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseWaitError(pub String);

impl fmt::Display for ParseWaitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown wait strategy `{}` (expected spin, yield, event, hybrid or hybrid:<spin ns>)",
            self.0
        )
    }
}

impl std::error::Error for ParseWaitError {}

impl FromStr for Wait {
    type Err = ParseWaitError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "spin" => Ok(Wait::Spin),
            "yield" => Ok(Wait::Yield),
            "event" => Ok(Wait::Event),
            "hybrid" => Ok(Wait::Hybrid {
                spin_ns: Wait::DEFAULT_HYBRID_SPIN_NS,
            }),
            _ => match s.strip_prefix("hybrid:").map(str::parse::<u64>) {
                Some(Ok(spin_ns)) => Ok(Wait::Hybrid { spin_ns }),
                _ => Err(ParseWaitError(s.to_string())),
            },
        }
    }
}

/// `sched_yield()`.
pub fn yield_now() {
    // SAFETY: no arguments, cannot fail on Linux.
    unsafe {
        libc::sched_yield();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_display_round_trip() {
        for w in [
            Wait::Spin,
            Wait::Yield,
            Wait::Event,
            Wait::Hybrid { spin_ns: 0 },
            Wait::Hybrid { spin_ns: 123_456 },
        ] {
            assert_eq!(w.to_string().parse::<Wait>().unwrap(), w);
        }
        assert_eq!(
            "hybrid".parse::<Wait>().unwrap(),
            Wait::Hybrid { spin_ns: 20_000 }
        );
        for bad in ["", "Spin", "hybrid:", "hybrid:-1", "hybrid:x", "poll"] {
            let e = bad.parse::<Wait>().unwrap_err();
            assert!(e.to_string().contains(bad));
        }
    }
}
