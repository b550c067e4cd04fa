//! How a [`Subscriber`](crate::ports::Subscriber) waits for its next sample.
//!
//! Measured on this project's 2-vCPU VM (see `shared/notes/engineering.md`): polling with
//! `sched_yield` and every process on one core gave the best round trips; blocking event waits
//! across cores cost ~50 us per wake-up; three busy-spinning processes on two cores starve.
//! Beside CPU load (two nice-0 hogs) polling at SCHED_OTHER collapses, and polling at
//! SCHED_FIFO without ever sleeping is throttled by the kernel (a ~50 ms stall a second at the
//! default 95 % RT runtime). [`Wait::Window`] is the time-triggered answer: sleep on the shared
//! absolute grid until shortly before the sample is due, poll only inside that window.
//!
//! The time-triggered window, for a sample expected at the grid instant `e` (CLOCK_MONOTONIC,
//! shared by all processes of the machine) with a lead `l`:
//!
//! ```text
//!   sleep (clock_nanosleep TIMER_ABSTIME)   | poll + sched_yield         | deadline
//! ------------------------------------------+----------------------------+--------->
//!                                         e - l        e (expected)   sample
//! ```
//!
//! The caller (the executor) calls [`Wait::open_window`] with `e`, then
//! [`Subscriber::wait`](crate::ports::Subscriber::wait), which polls like [`Wait::Yield`] up to
//! its deadline. For every other variant `open_window` returns at once, so an executor calls it
//! unconditionally.

use core::fmt;
use core::str::FromStr;

/// A wait strategy. Parses from `spin`, `yield`, `event`, `hybrid`, `hybrid:<spin_ns>`,
/// `window` or `window:<lead_ns>`.
///
/// ```
/// use runtime::wait::Wait;
/// assert_eq!("hybrid:20000".parse::<Wait>().unwrap(), Wait::Hybrid { spin_ns: 20_000 });
/// assert_eq!(Wait::Yield.to_string(), "yield");
/// assert_eq!("window".parse::<Wait>().unwrap(), Wait::Window { lead_ns: 200_000 });
/// assert_eq!(Wait::Window { lead_ns: 50_000 }.to_string(), "window:50000");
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
    /// Time-triggered polling window: [`Wait::open_window`] sleeps until `expected - lead_ns`,
    /// then the subscriber polls with `sched_yield` (as [`Wait::Yield`]) until the sample or
    /// the deadline. Made for SCHED_FIFO: the thread runs only inside its windows, so it stays
    /// far below the RT throttling limit and SCHED_OTHER load cannot preempt it.
    Window {
        /// How long before the expected arrival the window opens, in ns.
        lead_ns: u64,
    },
}

/// What [`Wait::open_window`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowOpen {
    /// When the window was due to open (`expected - lead`), CLOCK_MONOTONIC ns; equal to the
    /// call time for variants other than [`Wait::Window`].
    pub open_ns: u64,
    /// When control returned to the caller, CLOCK_MONOTONIC ns.
    pub woke_ns: u64,
    /// Whether the call slept (false: not a window, or the window was already open).
    pub slept: bool,
}

impl WindowOpen {
    /// How late the window opened: `woke_ns - open_ns` when the call slept, else 0.
    pub fn lateness_ns(&self) -> u64 {
        if self.slept {
            self.woke_ns.saturating_sub(self.open_ns)
        } else {
            0
        }
    }

    /// The sleep, if the call slept.
    pub fn sleep(&self) -> Option<crate::clock::Slept> {
        self.slept.then_some(crate::clock::Slept {
            due_ns: self.open_ns,
            woke_ns: self.woke_ns,
        })
    }
}

impl Wait {
    /// The spin of `hybrid` without an explicit value, in ns.
    pub const DEFAULT_HYBRID_SPIN_NS: u64 = 20_000;

    /// The lead of `window` without an explicit value: 200 us, in ns.
    ///
    /// Why 200 us: on this project's 2-vCPU VM a SCHED_FIFO absolute-deadline wake-up is late
    /// by p50 ~40 us and p99 ~150 us (`shared/notes/engineering.md`), so a 200 us lead has the
    /// process polling before the sample is due in all but the rarest wake-ups. At 1 kHz the
    /// window (lead plus the sample's own latency, ~250 us) keeps each process busy ~25 % of
    /// the period, far below the 95 % RT runtime; measured with two hogs beside the bare loop it
    /// gave the lowest p99 of the SCHED_FIFO variants. A lead longer than the period makes the
    /// window permanent (continuous polling); see [`Wait::clamped_to_period`].
    pub const DEFAULT_WINDOW_LEAD_NS: u64 = 200_000;

    /// Whether [`Subscriber::wait`](crate::ports::Subscriber::wait) uses the topic's event
    /// listener with this strategy ([`Wait::Event`], [`Wait::Hybrid`]).
    pub fn uses_events(&self) -> bool {
        matches!(self, Wait::Event | Wait::Hybrid { .. })
    }

    /// Whether the strategy polls the CPU while waiting (everything but [`Wait::Event`]). A
    /// polling wait at SCHED_FIFO without a window is throttled by the kernel.
    pub fn polls(&self) -> bool {
        !matches!(self, Wait::Event)
    }

    /// A [`Wait::Window`] whose lead is at most a quarter of `period_ns`; every other variant
    /// unchanged.
    ///
    /// Why a quarter: a window stays open for the lead plus the sample's own latency, and the
    /// bank's and supervisor's windows wait for two hops, so at 10 kHz a half-period lead (50
    /// us) kept each of them polling ~80 % of the time: three SCHED_FIFO processes on two CPUs
    /// then ran into RT throttling (measured 2026-12-20, 10 kHz, 60 000 ticks, three rounds
    /// interleaved: 24-54 % late ticks, nearly all attributed to throttling, against 0.9-4.8 %
    /// and no throttling with a quarter-period lead of 25 us). At 1 kHz the 200 us default is
    /// below a quarter and unchanged.
    ///
    /// ```
    /// use runtime::wait::Wait;
    /// let w = Wait::Window { lead_ns: 200_000 };
    /// assert_eq!(w.clamped_to_period(1_000_000), w);
    /// assert_eq!(w.clamped_to_period(100_000), Wait::Window { lead_ns: 25_000 });
    /// assert_eq!(Wait::Yield.clamped_to_period(100_000), Wait::Yield);
    /// ```
    pub fn clamped_to_period(self, period_ns: u64) -> Wait {
        match self {
            Wait::Window { lead_ns } => Wait::Window {
                lead_ns: lead_ns.min(period_ns / 4),
            },
            w => w,
        }
    }

    /// How long before a sample is due its window opens: the lead of [`Wait::Window`], 0 for
    /// the other variants.
    pub fn lead_ns(&self) -> u64 {
        match *self {
            Wait::Window { lead_ns } => lead_ns,
            _ => 0,
        }
    }

    /// The instant a window for a sample expected at `expected_ns` opens: `expected - lead`
    /// for [`Wait::Window`], `None` for the other variants (they never sleep before a wait).
    pub fn window_start_ns(&self, expected_ns: u64) -> Option<u64> {
        match *self {
            Wait::Window { lead_ns } => Some(expected_ns.saturating_sub(lead_ns)),
            _ => None,
        }
    }

    /// For [`Wait::Window`]: sleeps (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`) until
    /// the window for a sample expected at `expected_ns` opens, see
    /// [`clock::sleep_until_window`](crate::clock::sleep_until_window). Returns at once for the
    /// other variants and when the window is already open. Allocates nothing, takes no lock.
    pub fn open_window(&self, expected_ns: u64) -> WindowOpen {
        match *self {
            Wait::Window { lead_ns } => crate::clock::sleep_until_window(expected_ns, lead_ns),
            _ => {
                let now = crate::clock::monotonic_ns();
                WindowOpen {
                    open_ns: now,
                    woke_ns: now,
                    slept: false,
                }
            }
        }
    }
}

impl fmt::Display for Wait {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Wait::Spin => f.write_str("spin"),
            Wait::Yield => f.write_str("yield"),
            Wait::Event => f.write_str("event"),
            Wait::Hybrid { spin_ns } => write!(f, "hybrid:{spin_ns}"),
            Wait::Window { lead_ns } => write!(f, "window:{lead_ns}"),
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
            "unknown wait strategy `{}` (expected spin, yield, event, hybrid, hybrid:<spin ns>, \
             window or window:<lead ns>)",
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
            "window" => Ok(Wait::Window {
                lead_ns: Wait::DEFAULT_WINDOW_LEAD_NS,
            }),
            _ => {
                if let Some(v) = s.strip_prefix("hybrid:") {
                    v.parse::<u64>()
                        .map(|spin_ns| Wait::Hybrid { spin_ns })
                        .map_err(|_| ParseWaitError(s.to_string()))
                } else if let Some(v) = s.strip_prefix("window:") {
                    v.parse::<u64>()
                        .map(|lead_ns| Wait::Window { lead_ns })
                        .map_err(|_| ParseWaitError(s.to_string()))
                } else {
                    Err(ParseWaitError(s.to_string()))
                }
            }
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
            Wait::Window { lead_ns: 0 },
            Wait::Window { lead_ns: 200_000 },
            Wait::Window { lead_ns: 987_654 },
        ] {
            assert_eq!(w.to_string().parse::<Wait>().unwrap(), w);
        }
        assert_eq!(
            "hybrid".parse::<Wait>().unwrap(),
            Wait::Hybrid { spin_ns: 20_000 }
        );
        assert_eq!(
            "window".parse::<Wait>().unwrap(),
            Wait::Window { lead_ns: 200_000 }
        );
        assert_eq!(
            "window:50000".parse::<Wait>().unwrap(),
            Wait::Window { lead_ns: 50_000 }
        );
        for bad in [
            "",
            "Spin",
            "hybrid:",
            "hybrid:-1",
            "hybrid:x",
            "poll",
            "window:",
            "window:-5",
            "window:1us",
            "Window",
        ] {
            let e = bad.parse::<Wait>().unwrap_err();
            assert!(e.to_string().contains(bad));
        }
    }

    #[test]
    fn strategy_properties() {
        let w = Wait::Window { lead_ns: 10 };
        assert!(!w.uses_events() && w.polls());
        assert!(Wait::Event.uses_events() && !Wait::Event.polls());
        assert!(Wait::Hybrid { spin_ns: 1 }.uses_events());
        assert!(!Wait::Yield.uses_events() && Wait::Yield.polls());
        assert_eq!(w.window_start_ns(1_000), Some(990));
        assert_eq!(w.window_start_ns(5), Some(0));
        assert_eq!(Wait::Yield.window_start_ns(1_000), None);
        assert_eq!(
            Wait::Window { lead_ns: 900_000 }.clamped_to_period(1_000_000),
            Wait::Window { lead_ns: 250_000 }
        );
    }

    #[test]
    fn open_window_sleeps_only_for_a_window() {
        // Other variants return at once, however far the expected arrival.
        let far = crate::clock::monotonic_ns() + 10_000_000_000;
        for w in [
            Wait::Spin,
            Wait::Yield,
            Wait::Event,
            Wait::Hybrid { spin_ns: 5 },
        ] {
            let o = w.open_window(far);
            assert!(!o.slept, "{w}");
            assert_eq!(o.lateness_ns(), 0);
        }
        // A window already open (expected in the past, or within the lead): no sleep.
        let w = Wait::Window { lead_ns: 1_000_000 };
        let now = crate::clock::monotonic_ns();
        for expected in [0, now, now + 500_000] {
            let o = w.open_window(expected);
            assert!(!o.slept);
            assert_eq!(o.open_ns, expected.saturating_sub(1_000_000));
        }
        // A window in the future: sleeps, and never returns before it opens.
        let expected = crate::clock::monotonic_ns() + 50_000_000;
        let o = w.open_window(expected);
        assert!(o.slept);
        assert_eq!(o.open_ns, expected - 1_000_000);
        assert!(o.woke_ns >= o.open_ns);
        assert_eq!(o.lateness_ns(), o.woke_ns - o.open_ns);
    }
}
