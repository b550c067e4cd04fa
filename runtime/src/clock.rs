//! The cyclic clock: absolute deadlines on CLOCK_MONOTONIC.
//!
//! Tick n is due at `t0 + n * period`. [`CyclicClock::wait`] sleeps with
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` until `deadline - spin_ns`, then spins to the
//! deadline. A late wake-up never shifts the grid: if the clock wakes after one or more later
//! deadlines, those ticks are skipped (counted in [`Tick::missed`]) and the tick served is the
//! newest grid point that is already due, so tick indices always equal grid indices.
//!
//! The accounting is pure arithmetic ([`next_deadline_after`], [`CyclicClock::account`]) and is
//! tested without sleeping.

use core::fmt;

/// The lowest rate [`CyclicClock::new`] accepts, in Hz.
pub const MIN_RATE_HZ: f64 = 100.0;
/// The highest rate [`CyclicClock::new`] accepts, in Hz.
pub const MAX_RATE_HZ: f64 = 20_000.0;

/// CLOCK_MONOTONIC now, in nanoseconds. Comparable across processes of one machine.
#[inline]
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// Clock `id` now, in nanoseconds (`id` one that always exists on Linux: CLOCK_MONOTONIC,
/// CLOCK_THREAD_CPUTIME_ID).
#[inline]
pub(crate) fn clock_ns(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the callers pass clocks Linux always has.
    let rc = unsafe { libc::clock_gettime(id, &mut ts) };
    debug_assert_eq!(rc, 0);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `t_ns` (returns at once if it has passed).
/// Restarts after signals.
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Sleeps until the time-triggered window for a sample expected at `expected_ns` opens
/// (`expected_ns - lead_ns`, absolute CLOCK_MONOTONIC, see [`Wait::Window`]); returns at once
/// if it is already open. The caller then polls until the sample or its deadline. No
/// allocation, no lock: one `clock_nanosleep(TIMER_ABSTIME)` and two clock reads.
///
/// [`Wait::Window`]: crate::wait::Wait::Window
pub fn sleep_until_window(expected_ns: u64, lead_ns: u64) -> crate::wait::WindowOpen {
    let open_ns = expected_ns.saturating_sub(lead_ns);
    let now = monotonic_ns();
    if now >= open_ns {
        return crate::wait::WindowOpen {
            open_ns,
            woke_ns: now,
            slept: false,
        };
    }
    sleep_until_ns(open_ns);
    crate::wait::WindowOpen {
        open_ns,
        woke_ns: monotonic_ns(),
        slept: true,
    }
}

/// The first grid point strictly after `t_ns` on the grid `t0_ns + n * period_ns`, n >= 0:
/// returns `(n, t0_ns + n * period_ns)`. For `t_ns < t0_ns` that is `(0, t0_ns)`.
///
/// ```
/// use runtime::clock::next_deadline_after;
/// assert_eq!(next_deadline_after(1_000, 100, 999), (0, 1_000));
/// assert_eq!(next_deadline_after(1_000, 100, 1_000), (1, 1_100));
/// assert_eq!(next_deadline_after(1_000, 100, 1_250), (3, 1_300));
/// ```
pub fn next_deadline_after(t0_ns: u64, period_ns: u64, t_ns: u64) -> (u64, u64) {
    assert!(period_ns > 0, "period must be positive");
    if t_ns < t0_ns {
        return (0, t0_ns);
    }
    let n = (t_ns - t0_ns) / period_ns + 1;
    (n, t0_ns + n * period_ns)
}

/// Why a [`CyclicClock`] could not be built.
#[derive(Debug, Clone, PartialEq)]
pub enum ClockError {
    /// The rate is outside [`MIN_RATE_HZ`]..=[`MAX_RATE_HZ`] (or not a number).
    RateOutOfRange(f64),
    /// `spin_ns` is not shorter than the period.
    SpinTooLong {
        /// The requested spin.
        spin_ns: u64,
        /// The clock period.
        period_ns: u64,
    },
}

impl fmt::Display for ClockError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ClockError::RateOutOfRange(r) => write!(
                f,
                "clock rate {r} Hz is outside {MIN_RATE_HZ}..={MAX_RATE_HZ} Hz"
            ),
            ClockError::SpinTooLong { spin_ns, period_ns } => write!(
                f,
                "spin of {spin_ns} ns is not shorter than the period of {period_ns} ns"
            ),
        }
    }
}

impl std::error::Error for ClockError {}

/// One served tick of a [`CyclicClock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The grid index n of this tick (deadline `t0 + n * period`).
    pub index: u64,
    /// The tick's deadline, CLOCK_MONOTONIC ns.
    pub deadline_ns: u64,
    /// When the clock returned control, CLOCK_MONOTONIC ns.
    pub woke_ns: u64,
    /// `woke_ns - deadline_ns` (0 if woke early, which only [`CyclicClock::account`] allows).
    pub lateness_ns: u64,
    /// Grid points skipped just before this tick because the wake-up came after them.
    pub missed: u64,
    /// The sleep [`CyclicClock::wait`] took before this tick, if it slept (the spin after it
    /// is not part of it): its lateness is the timer's, not the loop's.
    pub slept: Option<Slept>,
}

/// A timed sleep of a loop thread (`clock_nanosleep(TIMER_ABSTIME)`): when it was due and when
/// control came back, CLOCK_MONOTONIC ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slept {
    pub due_ns: u64,
    pub woke_ns: u64,
}

impl Slept {
    /// How late the sleep returned, ns (0 if not late).
    pub fn late_ns(&self) -> u64 {
        self.woke_ns.saturating_sub(self.due_ns)
    }
}

/// A cyclic clock on absolute CLOCK_MONOTONIC deadlines. See the module documentation.
#[derive(Debug, Clone)]
pub struct CyclicClock {
    period_ns: u64,
    spin_ns: u64,
    t0_ns: u64,
    /// Grid index of the next tick to serve.
    next_index: u64,
    /// Deadline of the next tick to serve (`t0 + next_index * period`).
    next_ns: u64,
    started: bool,
    /// Ticks that were served after skipping one or more grid points.
    overruns: u64,
    /// Grid points skipped in total.
    missed_total: u64,
}

impl CyclicClock {
    /// A clock at `rate_hz` (100..=20 000 Hz) that spins the last `spin_ns` before each deadline
    /// (0: sleep only). The period is `round(1e9 / rate_hz)` ns. Not started: call
    /// [`start_at`](Self::start_at), or the first [`wait`](Self::wait) starts it at "now".
    pub fn new(rate_hz: f64, spin_ns: u64) -> Result<Self, ClockError> {
        if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz) {
            return Err(ClockError::RateOutOfRange(rate_hz));
        }
        let period_ns = (1e9 / rate_hz).round() as u64;
        if spin_ns >= period_ns {
            return Err(ClockError::SpinTooLong { spin_ns, period_ns });
        }
        Ok(Self {
            period_ns,
            spin_ns,
            t0_ns: 0,
            next_index: 0,
            next_ns: 0,
            started: false,
            overruns: 0,
            missed_total: 0,
        })
    }

    /// Puts tick 0 at `t_ns` (CLOCK_MONOTONIC) and resets the counters.
    pub fn start_at(&mut self, t_ns: u64) {
        self.t0_ns = t_ns;
        self.next_index = 0;
        self.next_ns = t_ns;
        self.started = true;
        self.overruns = 0;
        self.missed_total = 0;
    }

    /// Sleeps until the next deadline (sleep to `deadline - spin_ns`, then spin) and accounts
    /// for it with [`account`](Self::account). Returns at once, skipping grid points, when the
    /// caller is already late.
    pub fn wait(&mut self) -> Tick {
        if !self.started {
            self.start_at(monotonic_ns());
        }
        let deadline = self.next_ns;
        let mut now = monotonic_ns();
        let mut slept = None;
        if now < deadline {
            let wake = deadline.saturating_sub(self.spin_ns);
            if now < wake {
                sleep_until_ns(wake);
                now = monotonic_ns();
                slept = Some(Slept {
                    due_ns: wake,
                    woke_ns: now,
                });
            }
            while now < deadline {
                core::hint::spin_loop();
                now = monotonic_ns();
            }
        }
        Tick {
            slept,
            ..self.account(now)
        }
    }

    /// The accounting of [`wait`](Self::wait) for a wake-up at `woke_ns`, without sleeping.
    /// Serves the newest grid point due at `woke_ns` (at least the next one), counts the grid
    /// points skipped on the way, and moves the next deadline to the grid point after it.
    pub fn account(&mut self, woke_ns: u64) -> Tick {
        if !self.started {
            self.start_at(woke_ns);
        }
        let (after, _) = next_deadline_after(self.t0_ns, self.period_ns, woke_ns);
        // `after` is the first grid point strictly in the future; the newest due one is after-1.
        let index = after.saturating_sub(1).max(self.next_index);
        let missed = index - self.next_index;
        let deadline_ns = self.t0_ns + index * self.period_ns;
        if missed > 0 {
            self.overruns += 1;
            self.missed_total += missed;
        }
        self.next_index = index + 1;
        self.next_ns = self.t0_ns + self.next_index * self.period_ns;
        Tick {
            index,
            deadline_ns,
            woke_ns,
            lateness_ns: woke_ns.saturating_sub(deadline_ns),
            missed,
            slept: None,
        }
    }

    /// The period in ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The configured spin before each deadline, in ns.
    pub fn spin_ns(&self) -> u64 {
        self.spin_ns
    }

    /// The deadline of tick 0 (0 before the clock is started).
    pub fn t0_ns(&self) -> u64 {
        self.t0_ns
    }

    /// The grid index of the next tick to serve.
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// The deadline of the next tick to serve (0 before the clock is started).
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_ns
    }

    /// Ticks that were served after skipping one or more grid points.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Grid points skipped in total.
    pub fn missed_total(&self) -> u64 {
        self.missed_total
    }
}

/// The first instant at or after `t_ns` that is a multiple of `period_ns` on CLOCK_MONOTONIC:
/// where a cyclic loop's grid starts, so that every process and helper thread of the machine
/// knows the phase of its ticks (0) without being told ([`QuietPhase`]).
///
/// Linux puts its scheduler tick on multiples of its own period (`TICK_NSEC`, 4 ms at
/// CONFIG_HZ=250) on CLOCK_MONOTONIC, on every CPU together unless booted with `skew_tick=1`;
/// for a period that divides 4 ms (1, 2, 5, 10, 20 kHz, 500 and 250 Hz) every fourth tick at
/// 1 kHz then runs in the same timer interrupt as the kernel's (traced 2026-12-24, `perf record
/// -e timer:hrtimer_expire_entry`: `tick_nohz_handler` beside the plant's `hrtimer_wakeup`).
/// Half a period off that tick was tried and lost: 25 late ticks in 15 runs of 10 000 ticks
/// against 2 at phase 0 and 20 in 21 runs at the old free phase, all attributed to the host
/// (docs/performance-matrix.md, "The launcher's helpers in the loop's quiet phase"); one wake-up
/// of a halted vCPU for both is the likely reason, not traced. Three quarters of a period off
/// (the kernel's tick a quarter period after a grid instant, where the loop sleeps) won at
/// 1 kHz beside two hogs on the round trip's p99 (2026-12-25): the supervisor, polling on its
/// own CPU, no longer picks up a state inside the kernel's tick ([`grid_start_at_phase`]).
pub fn grid_start_at_or_after(t_ns: u64, period_ns: u64) -> u64 {
    grid_start_at_phase(t_ns, period_ns, 0)
}

/// The first instant at or after `t_ns` that is `phase_ns` past a multiple of `period_ns`
/// (`phase_ns < period_ns`): a grid whose ticks sit at that phase, off the kernel's tick
/// ([`grid_start_at_or_after`] is phase 0).
pub fn grid_start_at_phase(t_ns: u64, period_ns: u64, phase_ns: u64) -> u64 {
    assert!(period_ns > 0, "period must be positive");
    assert!(phase_ns < period_ns, "the phase is within a period");
    t_ns.saturating_sub(phase_ns).div_ceil(period_ns) * period_ns + phase_ns
}

/// Where a helper's periodic wake-ups go beside a loop whose grid starts at
/// [`grid_start_at_or_after`] (ticks at phase 0): in the quiet part of the
/// period, after the round trip and, when the window leaves room, before the next polling
/// window opens. A helper that preempts the loop (the stall probe at SCHED_FIFO 99) or holds
/// its CPU in the kernel (the host sampler reading /proc, which a SCHED_FIFO wake-up waits out
/// under `preempt=none`) then does so while the loop sleeps or only polls.
///
/// The interval is made commensurate with the period (a divisor of it, or a multiple), so the
/// phase holds for the whole run. With a free-running interval the phase is whatever the
/// start gave: in some runs a wake-up lands on the round trip of every tick, in others never.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QuietPhase {
    period_ns: u64,
    /// Wake-ups per period (>= 1) when the interval divides the period, else 1.
    per_period: u64,
    /// Periods per wake-up (>= 1) when the interval is a multiple of the period, else 1.
    periods: u64,
    /// Phase of the wake-ups after a tick (or after each `period / per_period`), ns.
    offset_ns: u64,
    /// The grid's ticks sit this far past multiples of the period
    /// ([`grid_start_at_phase`]), ns.
    grid_phase_ns: u64,
}

impl QuietPhase {
    /// Wake-ups about every `every_ns` beside a loop of period `period_ns` whose processes open
    /// their polling windows `lead_ns` before each tick (0 for other waits).
    ///
    /// The interval is `period / ceil(period / every)` when `every` is shorter than the period
    /// (never longer than asked: a probe's coverage depends on it), else `period * floor(every
    /// / period)`. The spacing is the interval or the period, whichever is shorter; the offset
    /// lies midway between a quarter spacing after the tick (the round trip's allowance: 25 us
    /// at 10 kHz, where a round trip beyond it can still meet a wake-up) and the opening of the
    /// next window seen from the period's last wake-up. A window longer than that room (a lead
    /// of more than about three quarters of the spacing) cannot be avoided by wake-ups that
    /// must come every spacing; they then avoid only the round trip, at 5/8 of the spacing,
    /// and some fall inside the window, where the processes only poll.
    pub fn new(period_ns: u64, lead_ns: u64, every_ns: u64) -> QuietPhase {
        assert!(
            period_ns > 0 && every_ns > 0,
            "period and interval must be positive"
        );
        let (per_period, periods) = if every_ns >= period_ns {
            (1, every_ns / period_ns)
        } else {
            (period_ns.div_ceil(every_ns), 1)
        };
        let spacing = period_ns / per_period;
        let busy_until = spacing / 4;
        // The last wake-up of a period sits (per_period - 1) spacings after the first.
        let room = period_ns
            .saturating_sub(lead_ns)
            .saturating_sub((per_period - 1) * period_ns / per_period);
        let window_opens = if room > busy_until {
            room.min(spacing)
        } else {
            spacing
        };
        QuietPhase {
            period_ns,
            per_period,
            periods,
            offset_ns: (busy_until + window_opens) / 2,
            grid_phase_ns: 0,
        }
    }

    /// The same wake-ups beside a grid whose ticks sit `phase_ns` past multiples of the
    /// period ([`grid_start_at_phase`]).
    pub fn at_grid_phase(self, phase_ns: u64) -> QuietPhase {
        QuietPhase {
            grid_phase_ns: phase_ns % self.period_ns,
            ..self
        }
    }

    /// The nominal interval between wake-ups, ns.
    pub fn interval_ns(&self) -> u64 {
        self.period_ns * self.periods / self.per_period
    }

    /// The offset of the wake-ups after their tick, ns.
    pub fn offset_ns(&self) -> u64 {
        self.offset_ns
    }

    /// The first wake-up strictly after `t_ns`.
    pub fn next_after(&self, t_ns: u64) -> u64 {
        let step = self.period_ns * self.periods;
        // The wake-ups of the grid cycle starting at `base`, in order; the next cycle's first.
        let phase = self.grid_phase_ns;
        let base = t_ns.saturating_sub(phase) / step * step + phase;
        for cycle in [base, base + step] {
            for i in 0..self.per_period {
                let w = cycle + i * self.period_ns / self.per_period + self.offset_ns;
                if w > t_ns {
                    return w;
                }
            }
        }
        unreachable!("the next cycle's first wake-up is after t")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_limits() {
        assert!(CyclicClock::new(99.9, 0).is_err());
        assert!(CyclicClock::new(20_000.1, 0).is_err());
        assert!(CyclicClock::new(f64::NAN, 0).is_err());
        assert_eq!(CyclicClock::new(100.0, 0).unwrap().period_ns(), 10_000_000);
        assert_eq!(CyclicClock::new(1000.0, 0).unwrap().period_ns(), 1_000_000);
        assert_eq!(CyclicClock::new(20_000.0, 0).unwrap().period_ns(), 50_000);
        assert_eq!(CyclicClock::new(3000.0, 0).unwrap().period_ns(), 333_333);
        assert_eq!(
            CyclicClock::new(20_000.0, 50_000).unwrap_err(),
            ClockError::SpinTooLong {
                spin_ns: 50_000,
                period_ns: 50_000
            }
        );
        assert!(ClockError::RateOutOfRange(5.0).to_string().contains("5 Hz"));
    }

    #[test]
    fn next_deadline_after_grid() {
        assert_eq!(next_deadline_after(1_000, 100, 0), (0, 1_000));
        assert_eq!(next_deadline_after(1_000, 100, 999), (0, 1_000));
        assert_eq!(next_deadline_after(1_000, 100, 1_000), (1, 1_100));
        assert_eq!(next_deadline_after(1_000, 100, 1_099), (1, 1_100));
        assert_eq!(next_deadline_after(1_000, 100, 1_100), (2, 1_200));
        assert_eq!(next_deadline_after(1_000, 100, 10_050), (91, 10_100));
    }

    #[test]
    fn on_time_ticks_are_contiguous() {
        let mut c = CyclicClock::new(1000.0, 0).unwrap();
        let t0 = 5_000_000_000;
        c.start_at(t0);
        for n in 0..100u64 {
            let d = t0 + n * 1_000_000;
            assert_eq!(c.next_deadline_ns(), d);
            let t = c.account(d + 30_000);
            assert_eq!(t.index, n);
            assert_eq!(t.deadline_ns, d);
            assert_eq!(t.lateness_ns, 30_000);
            assert_eq!(t.missed, 0);
        }
        assert_eq!(c.overruns(), 0);
        assert_eq!(c.missed_total(), 0);
    }

    #[test]
    fn overrun_skips_and_keeps_phase() {
        let p = 1_000_000;
        let mut c = CyclicClock::new(1000.0, 0).unwrap();
        let t0 = 1_000_000_000;
        c.start_at(t0);
        assert_eq!(c.account(t0).index, 0);
        // Tick 1 is due at t0 + p; wake at t0 + 3.5p: ticks 1 and 2 are skipped, 3 is served.
        let t = c.account(t0 + 3 * p + p / 2);
        assert_eq!(t.index, 3);
        assert_eq!(t.missed, 2);
        assert_eq!(t.deadline_ns, t0 + 3 * p);
        assert_eq!(t.lateness_ns, p / 2);
        // The next deadline stays on the original grid.
        assert_eq!(c.next_deadline_ns(), t0 + 4 * p);
        assert_eq!(c.next_index(), 4);
        // Waking exactly on the next-but-one deadline skips exactly one.
        let t = c.account(t0 + 5 * p);
        assert_eq!((t.index, t.missed, t.lateness_ns), (5, 1, 0));
        // Late but before the following deadline: no skip.
        let t = c.account(t0 + 7 * p - 1);
        assert_eq!((t.index, t.missed, t.lateness_ns), (6, 0, p - 1));
        assert_eq!(c.overruns(), 2);
        assert_eq!(c.missed_total(), 3);
        assert_eq!(c.next_deadline_ns(), t0 + 7 * p);
    }

    #[test]
    fn early_account_serves_the_next_tick() {
        let mut c = CyclicClock::new(1000.0, 0).unwrap();
        c.start_at(10_000_000);
        let t = c.account(9_000_000);
        assert_eq!((t.index, t.missed, t.lateness_ns), (0, 0, 0));
        let t = c.account(10_500_000);
        assert_eq!((t.index, t.missed), (1, 0));
    }

    #[test]
    fn start_at_resets_counters() {
        let mut c = CyclicClock::new(500.0, 0).unwrap();
        c.start_at(0);
        c.account(0);
        c.account(10 * c.period_ns());
        assert_eq!(c.missed_total(), 9);
        c.start_at(100);
        assert_eq!(c.missed_total(), 0);
        assert_eq!(c.overruns(), 0);
        assert_eq!(c.next_deadline_ns(), 100);
    }

    #[test]
    fn wait_returns_on_the_grid() {
        // Accounting only; no latency assertion.
        let mut c = CyclicClock::new(10_000.0, 20_000).unwrap();
        let t0 = monotonic_ns() + 1_000_000;
        c.start_at(t0);
        let mut last = None;
        for _ in 0..20 {
            let t = c.wait();
            assert!(t.woke_ns >= t.deadline_ns);
            assert_eq!(t.deadline_ns, t0 + t.index * c.period_ns());
            if let Some(prev) = last {
                assert_eq!(t.index, prev + 1 + t.missed);
            }
            last = Some(t.index);
        }
        assert_eq!(last.unwrap() + 1, 20 + c.missed_total());
    }

    #[test]
    fn wait_reports_its_sleep_and_not_its_spin() {
        let period = 1_000_000;
        let spin = 200_000;
        let mut c = CyclicClock::new(1000.0, spin).unwrap();
        // Far enough ahead that a preemption before the sleep (a loaded machine) cannot
        // leave it nothing to sleep.
        let t0 = monotonic_ns() + 50 * period;
        c.start_at(t0);
        let t = c.wait();
        let s = t.slept.expect("50 periods ahead: the clock slept");
        // The sleep was due a spin before the deadline and returned before the spin ended
        // the wait (or, on a slow wake-up, with it).
        assert_eq!(s.due_ns, t0 - spin);
        assert!(s.woke_ns >= s.due_ns && s.woke_ns <= t.woke_ns);
        assert_eq!(s.late_ns(), s.woke_ns - s.due_ns);
        // Already past the next deadline: no sleep, nothing to report.
        let busy_until = c.next_deadline_ns() + 10_000;
        while monotonic_ns() < busy_until {}
        assert_eq!(c.wait().slept, None);
        // The accounting alone never sleeps.
        assert_eq!(c.account(monotonic_ns()).slept, None);
    }

    #[test]
    fn a_grid_starts_on_a_multiple_of_the_period() {
        assert_eq!(grid_start_at_or_after(0, 1_000), 0);
        assert_eq!(grid_start_at_or_after(1, 1_000), 1_000);
        assert_eq!(grid_start_at_or_after(1_000, 1_000), 1_000);
        assert_eq!(grid_start_at_or_after(5_000_001, 1_000_000), 6_000_000);
        for period in [50_000, 333_333, 1_000_000, 10_000_000] {
            let t = grid_start_at_or_after(123_456_789, period);
            assert!(t >= 123_456_789 && t < 123_456_789 + period && t.is_multiple_of(period));
        }
    }

    #[test]
    fn a_grid_at_a_phase_starts_that_far_past_a_multiple_and_its_quiet_phase_follows() {
        assert_eq!(
            grid_start_at_phase(5_000_001, 1_000_000, 750_000),
            5_750_000
        );
        assert_eq!(
            grid_start_at_phase(5_750_000, 1_000_000, 750_000),
            5_750_000
        );
        assert_eq!(
            grid_start_at_phase(5_750_001, 1_000_000, 750_000),
            6_750_000
        );
        assert_eq!(grid_start_at_phase(5_000_001, 1_000_000, 0), 6_000_000);
        let q = QuietPhase::new(1_000_000, 200_000, 1_000_000);
        let shifted = q.at_grid_phase(750_000);
        let t0 = grid_start_at_phase(123_456_789, 1_000_000, 750_000);
        let mut t = t0;
        for _ in 0..20 {
            let (w, w0) = (shifted.next_after(t), q.next_after(t - 750_000));
            assert_eq!(
                w,
                w0 + 750_000,
                "the same offset after each tick of the grid"
            );
            assert_eq!((w - t0) % 1_000_000, q.offset_ns());
            t = w;
        }
    }

    /// Every wake-up of a quiet phase, over many periods, lies after the round trip's
    /// allowance and (when the window leaves room) before the next window opens, evenly
    /// spaced, beside a grid from [`grid_start_at_or_after`].
    fn assert_quiet(period: u64, lead: u64, every: u64) -> QuietPhase {
        let q = QuietPhase::new(period, lead, every);
        let spacing = period.min(q.interval_ns());
        let window_avoidable = spacing.saturating_sub(lead) > spacing / 4;
        let t0 = grid_start_at_or_after(7_777 * period + 123, period);
        let mut t = t0;
        let mut seen = 0;
        while t < t0 + 40 * period.max(q.interval_ns()) {
            let w = q.next_after(t);
            assert!(w > t);
            // Phase after the loop's tick.
            let phase = (w - t0) % period;
            assert!(phase >= spacing / 4, "{period} {lead} {every}: {phase}");
            if window_avoidable {
                assert!(phase < period - lead, "{period} {lead} {every}: {phase}");
            }
            if seen > 0 {
                // Evenly spaced, to the nanosecond a period that the interval does not divide
                // exactly leaves over.
                let gap = (w - t).abs_diff(q.interval_ns());
                assert!(gap <= 1, "{period} {lead} {every}: {} apart", w - t);
            }
            seen += 1;
            t = w;
        }
        assert!(seen >= 40);
        q
    }

    #[test]
    fn quiet_wake_ups_avoid_the_tick_and_the_window() {
        // The stall probe at 1 kHz (0.5 ms) and 10 kHz (1 ms), the host sampler (5 ms).
        let q = assert_quiet(1_000_000, 200_000, 500_000);
        assert_eq!((q.interval_ns(), q.offset_ns()), (500_000, 212_500));
        let q = assert_quiet(100_000, 25_000, 1_000_000);
        assert_eq!((q.interval_ns(), q.offset_ns()), (1_000_000, 50_000));
        assert_eq!(
            assert_quiet(1_000_000, 200_000, 5_000_000).interval_ns(),
            5_000_000
        );
        // Slow loops: a divisor of the period; 300 Hz: 3 333 333 ns / 7.
        assert_eq!(
            assert_quiet(10_000_000, 200_000, 500_000).interval_ns(),
            500_000
        );
        assert_quiet(3_333_333, 200_000, 500_000);
        assert_quiet(3_333_333, 200_000, 5_000_000);
        // 3 kHz and 20 kHz, waits without a window, and windows as long as the clamp allows
        // (a quarter period): at 100 and 500 Hz longer than the probe's spacing.
        assert_quiet(333_333, 83_333, 1_000_000);
        assert_quiet(50_000, 12_500, 1_000_000);
        assert_quiet(1_000_000, 0, 500_000);
        assert_quiet(1_000_000, 250_000, 500_000);
        assert_quiet(2_000_000, 500_000, 500_000);
        let q = assert_quiet(10_000_000, 2_500_000, 500_000);
        assert_eq!(q.offset_ns(), 312_500);
        // Skipping ahead (a helper that fell behind) keeps the phase.
        let q = QuietPhase::new(1_000_000, 200_000, 500_000);
        assert_eq!(q.next_after(9_000_000_000 + 999_999), 9_001_212_500);
        assert_eq!(q.next_after(9_000_212_500), 9_000_712_500);
        assert_eq!(q.next_after(9_000_212_499), 9_000_212_500);
    }

    #[test]
    fn monotonic_is_monotonic() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
        assert!(a > 0);
    }
}
