//! Off-CPU time of a loop thread that wanted to run: the host's steal, measured per tick.
//!
//! A loop thread is runnable from the moment it wakes for a tick until it next sleeps, except
//! inside calls that block or hand the CPU away (an event wait, a socket poll, a yield, a
//! lockstep queue offer that waits for room), which it brackets with [`blocking`].
//! Over such a span, wall time minus the thread's own CPU time (`CLOCK_THREAD_CPUTIME_ID`)
//! minus the time it blocked is the time it wanted the CPU and did not have it. At SCHED_FIFO
//! nothing of the SCHED_OTHER load can take the CPU from it, so that time is either the host
//! holding the vCPU, or a thread of equal or higher priority on the same CPU (the stall probe
//! at 99, which runs for microseconds; a threshold of 20 us keeps it out).
//!
//! Why it is the host's: a kernel with `CONFIG_PARAVIRT_TIME_ACCOUNTING` takes steal out of the
//! running task's clock, so a vCPU stopped while the thread ran shows here to the microsecond,
//! where `/proc/stat` counts steal in 10 ms jiffies (and missed a 1.3 ms stop that a tracefs
//! trace showed: wall 1.32 ms, charged 0.21 ms). Without that option the stop is charged as
//! the thread's CPU and this measure undercounts (so does interrupt time where
//! `CONFIG_IRQ_TIME_ACCOUNTING` is off, as here: it is charged to the thread). It counts what
//! is not the host's too: RT throttling (the thread runnable, its class out of budget), a
//! higher-priority thread on the same CPU, interrupt time where `CONFIG_IRQ_TIME_ACCOUNTING`
//! is on, a wait inside a call nobody bracketed (a page fault served from disk, a lock in a
//! library call). That is why the attribution names throttling first, asks for half a period
//! or half a burst (and a short burst for the first), trusts the measure only at SCHED_FIFO
//! as the kernel reports the thread's policy and with no role above its priority.
//!
//! Cost: one `clock_gettime(CLOCK_THREAD_CPUTIME_ID)` per span (a system call, not the vDSO) and
//! two vDSO clock reads per blocking call; nothing allocated, no lock.

use crate::clock::monotonic_ns;
use core::cell::Cell;

thread_local! {
    /// Wall time this thread spent inside [`blocking`] calls, ns.
    static BLOCKED_NS: Cell<u64> = const { Cell::new(0) };
}

/// Runs `f`, a call that may block the thread, and books its wall time as blocked (so an
/// [`OffCpu`] span does not count it as time the thread wanted to run).
pub fn blocking<R>(f: impl FnOnce() -> R) -> R {
    let t0 = monotonic_ns();
    let r = f();
    let dt = monotonic_ns().saturating_sub(t0);
    BLOCKED_NS.with(|b| b.set(b.get().saturating_add(dt)));
    r
}

thread_local! {
    /// Whether this thread's poll-loop yields may hand the CPU to a sibling ([`poll_yield`]).
    static YIELDS_HAND_OVER: Cell<bool> = const { Cell::new(true) };
}

/// Tells the meter whether a yield of this thread's poll loops may hand the CPU away: false
/// for a loop thread alone at its priority on its CPU (the supervisor on a CPU of its own),
/// whose yields return at once. Its poll loop then spends most of its time inside
/// `sched_yield`, so a vCPU stopped while it polls would otherwise be booked as blocking and
/// never show as off-CPU.
pub fn set_yields_hand_over(hand_over: bool) {
    YIELDS_HAND_OVER.with(|y| y.set(hand_over));
}

/// Whether this thread's poll-loop yields may hand the CPU away ([`set_yields_hand_over`]).
pub fn yields_hand_over() -> bool {
    YIELDS_HAND_OVER.with(Cell::get)
}

/// A poll loop's `sched_yield`: booked as [`blocking`] where it may run a sibling of the same
/// priority until that sleeps (its time, not this thread's want of the CPU), else not booked.
pub fn poll_yield() {
    if YIELDS_HAND_OVER.with(Cell::get) {
        blocking(crate::wait::yield_now);
    } else {
        crate::wait::yield_now();
    }
}

thread_local! {
    /// The last instant this thread's poll loop read the clock with nothing received (0:
    /// unknown: no poll loop, or one that went on to block).
    static POLLED_AT: Cell<u64> = const { Cell::new(0) };
    /// The gaps between two looks of this thread's poll loops of at least [`POLL_GAP_NS`],
    /// summed, ns.
    static POLL_GAPS_NS: Cell<u64> = const { Cell::new(0) };
}

/// The least gap between two looks of a poll loop that [`poll_gaps_ns`] sums: a look costs
/// about a microsecond (a `try_recv`, a clock read, a yield).
pub const POLL_GAP_NS: u64 = 5_000;

/// A poll loop of this thread saw itself running at `now_ns` with nothing received yet.
pub fn polled(now_ns: u64) {
    let at = POLLED_AT.with(|p| p.replace(now_ns));
    let gap = now_ns.saturating_sub(at);
    if at != 0 && gap >= POLL_GAP_NS {
        POLL_GAPS_NS.with(|g| g.set(g.get().saturating_add(gap)));
    }
}

/// The gaps of at least [`POLL_GAP_NS`] between two looks of this thread's poll loops, summed
/// since the thread started, ns: on a CPU of its own, time it did not run while it polled.
pub fn poll_gaps_ns() -> u64 {
    POLL_GAPS_NS.with(Cell::get)
}

/// The wait that follows is not a poll loop (an event wait): [`unseen_ns`] knows nothing.
pub fn poll_unknown() {
    POLLED_AT.with(|p| p.set(0));
}

/// How long a sample published at `t_pub_ns` and picked up at `now_ns` waited while this
/// thread's poll loop did not run, ns: from the later of its publication and the loop's last
/// look ([`polled`]) to the pickup. A loop that runs looks about once a microsecond, so more
/// is time it was off its CPU, placed to the microsecond where the per-span off-CPU total
/// cannot be. Only for a thread whose yields hand nothing over ([`set_yields_hand_over`]:
/// alone on its CPU), 0 otherwise: there a gap is a sibling's turn. A pure reading; see
/// [`picked_up`] for the loop's end.
pub fn unseen_ns(t_pub_ns: u64, now_ns: u64) -> u64 {
    if yields_hand_over() {
        return 0;
    }
    match POLLED_AT.with(Cell::get) {
        0 => 0,
        at => now_ns.saturating_sub(at.max(t_pub_ns)),
    }
}

/// The poll loop picked up a sample published at `t_pub_ns` at `now_ns`: its unseen wait
/// ([`unseen_ns`]), and the loop's last gap (its last look to the pickup) booked with the
/// others ([`poll_gaps_ns`]), so a stop there is not counted again as time lost after it.
pub fn picked_up(t_pub_ns: u64, now_ns: u64) -> u64 {
    let unseen = unseen_ns(t_pub_ns, now_ns);
    polled(now_ns);
    poll_unknown();
    unseen
}

/// Wall time this thread has spent inside [`blocking`] calls, ns.
pub fn blocked_ns() -> u64 {
    BLOCKED_NS.with(Cell::get)
}

/// The CPU time this thread has used, ns (`CLOCK_THREAD_CPUTIME_ID`).
pub fn thread_cpu_ns() -> u64 {
    crate::clock::clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// What the kernel counted of the calling thread's sleeps (`getrusage(RUSAGE_THREAD)`), and
/// the process's SIGCONTs ([`signals::continued`](crate::signals::continued)): a timed sleep
/// that only slept adds exactly one voluntary switch, no major fault and no SIGCONT. A stop
/// (SIGSTOP, a debugger) inside it adds a switch (the signal ends the sleep first) or, when it
/// lands between the reading before the sleep and the sleep itself, a SIGCONT; a page read
/// from disk adds a major fault. Not told apart: a freezer that freezes a sleeper in place (the
/// system and cgroup-v1 freezers since Linux 6.1).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Switches {
    /// Voluntary context switches (`ru_nvcsw`).
    pub voluntary: u64,
    /// Page faults that waited for I/O (`ru_majflt`).
    pub major_faults: u64,
    /// SIGCONTs the process received (0 unless `signals::install` ran).
    pub continued: u64,
}

impl Switches {
    /// The calling thread's counts now (one system call; nothing allocated).
    pub fn now() -> Switches {
        // SAFETY: `usage` is a valid out-pointer; RUSAGE_THREAD is the calling thread.
        let mut usage: libc::rusage = unsafe { core::mem::zeroed() };
        let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) };
        let continued = crate::signals::continued();
        if rc != 0 {
            // Unknown: never "only slept" against a later reading.
            return Switches {
                voluntary: u64::MAX,
                major_faults: 0,
                continued,
            };
        }
        Switches {
            voluntary: usage.ru_nvcsw as u64,
            major_faults: usage.ru_majflt as u64,
            continued,
        }
    }

    /// Whether the thread, between `self` (before a sleep) and `after`, did nothing but sleep
    /// once: exactly one voluntary switch, no major fault, no SIGCONT.
    pub fn only_slept(&self, after: &Switches) -> bool {
        self.voluntary != u64::MAX
            && after.voluntary.wrapping_sub(self.voluntary) == 1
            && after.major_faults == self.major_faults
            && after.continued == self.continued
    }
}

/// Meters the off-CPU time of one thread's active spans, from [`woke`](Self::woke) to
/// [`span_end`](Self::span_end).
///
/// The CPU clock is read once per span, at its end: the CPU time a sleeping thread uses is
/// nil, so the previous end stands for the next wake-up (the few microseconds of the sleep's
/// own system call count as CPU, which only lowers the measure).
#[derive(Debug, Clone, Copy)]
pub struct OffCpu {
    woke_ns: u64,
    blocked_at_wake: u64,
    gaps_at_wake: u64,
    cpu_ns: u64,
    open: bool,
    last: Span,
}

/// One span of a loop thread, from its wake-up to its next sleep, ns: what it lasted, what the
/// thread ran, what it spent in calls that block ([`blocking`]); the rest is off-CPU.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Span {
    pub wall_ns: u64,
    pub ran_ns: u64,
    pub blocked_ns: u64,
}

impl Default for OffCpu {
    fn default() -> Self {
        OffCpu::new()
    }
}

impl OffCpu {
    /// A meter for the calling thread (and only that thread: the clocks are per thread).
    pub fn new() -> OffCpu {
        OffCpu {
            woke_ns: 0,
            blocked_at_wake: 0,
            gaps_at_wake: 0,
            cpu_ns: thread_cpu_ns(),
            open: false,
            last: Span::default(),
        }
    }

    /// The span [`span_end`](Self::span_end) measured last.
    pub fn last_span(&self) -> Span {
        self.last
    }

    /// The thread woke at `now_ns` (CLOCK_MONOTONIC): a span begins.
    pub fn woke(&mut self, now_ns: u64) {
        self.woke_ns = now_ns;
        self.blocked_at_wake = blocked_ns();
        self.gaps_at_wake = poll_gaps_ns();
        self.open = true;
    }

    /// The open span's off-CPU time up to `now_ns`, ns: in all (wall minus what the thread ran
    /// and blocked, as [`span_end`](Self::span_end) counts it) and outside its poll loops'
    /// gaps ([`poll_gaps_ns`]): on a CPU of its own, what the thread lost outside its polling
    /// (after a pickup: the work the sample started). `None` without an open span. Reads the
    /// thread's CPU clock (a system call, ~0.6 us here): for the rare tick that needs it.
    /// Gaps under [`POLL_GAP_NS`] count as outside, a few microseconds per span at most; the
    /// total, from the CPU clock, leaves out interrupt time charged to the thread, which the
    /// gaps (wall time) do not.
    pub fn off_so_far(&self, now_ns: u64) -> Option<[u64; 2]> {
        if !self.open {
            return None;
        }
        let ran = thread_cpu_ns().saturating_sub(self.cpu_ns);
        let blocked = blocked_ns().saturating_sub(self.blocked_at_wake);
        let gaps = poll_gaps_ns().saturating_sub(self.gaps_at_wake);
        let total = now_ns
            .saturating_sub(self.woke_ns)
            .saturating_sub(ran)
            .saturating_sub(blocked);
        Some([total, total.saturating_sub(gaps)])
    }

    /// The span ends at `now_ns` (the thread is about to sleep): the time since
    /// [`woke`](Self::woke) it neither ran nor blocked, ns. `None` without an open span.
    pub fn span_end(&mut self, now_ns: u64) -> Option<u64> {
        let cpu = thread_cpu_ns();
        let ran = cpu.saturating_sub(self.cpu_ns);
        self.cpu_ns = cpu;
        if !core::mem::take(&mut self.open) {
            return None;
        }
        let blocked = blocked_ns().saturating_sub(self.blocked_at_wake);
        let wall = now_ns.saturating_sub(self.woke_ns);
        self.last = Span {
            wall_ns: wall,
            ran_ns: ran,
            blocked_ns: blocked,
        };
        Some(wall.saturating_sub(blocked).saturating_sub(ran))
    }
}

/// Which tick a windowed loop's span belongs to. A window opens for the tick after the one
/// served last; a stop inside it makes that tick late, whichever tick the loop serves at last
/// (it may catch up to a newer one): the span counts toward the earlier of the two.
#[derive(Debug, Clone, Copy, Default)]
pub struct WindowTicks {
    served: Option<u64>,
    last_served: Option<u64>,
    window_for: Option<u64>,
}

impl WindowTicks {
    /// The loop served tick `k` in the current span.
    pub fn served(&mut self, k: u64) {
        (self.served, self.last_served) = (Some(k), Some(k));
    }

    /// The span ends and the next window opens: the tick the ended span counts toward, `None`
    /// when it served nothing (a window that timed out is not a tick's).
    pub fn window_opens(&mut self) -> Option<u64> {
        let tick = self
            .served
            .take()
            .map(|k| self.window_for.map_or(k, |f| f.min(k)));
        self.window_for = self.last_served.map(|k| k + 1);
        tick
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_span_counts_toward_the_tick_its_window_was_for() {
        let mut w = WindowTicks::default();
        // Before the first window: the tick served (the meter has no span open yet).
        w.served(7);
        assert_eq!(w.window_opens(), Some(7));
        // The window for 8; the loop caught up to 10: the stop made 8 late.
        w.served(10);
        assert_eq!(w.window_opens(), Some(8));
        // The window for 11 served 11.
        w.served(11);
        assert_eq!(w.window_opens(), Some(11));
        // A window that served nothing is no tick's, and the next is still for 12.
        assert_eq!(w.window_opens(), None);
        w.served(12);
        assert_eq!(w.window_opens(), Some(12));
    }

    #[test]
    fn a_sleep_inside_a_span_is_off_cpu_unless_booked_as_blocking() {
        let mut m = OffCpu::new();
        m.woke(monotonic_ns());
        std::thread::sleep(Duration::from_millis(5));
        let off = m.span_end(monotonic_ns()).unwrap();
        // Asleep, the thread used no CPU: at least the sleep is off-CPU.
        assert!(off >= 4_000_000, "off {off} ns");

        let blocked0 = blocked_ns();
        let t0 = monotonic_ns();
        m.woke(t0);
        blocking(|| std::thread::sleep(Duration::from_millis(5)));
        let t1 = monotonic_ns();
        let off = m.span_end(t1).unwrap();
        let blocked = blocked_ns() - blocked0;
        assert!(blocked >= 5_000_000, "blocked {blocked} ns");
        // The blocked time is out of the measure: what is left is at most the span without it.
        assert!(off <= (t1 - t0) - blocked, "off {off} ns of {} ns", t1 - t0);
    }

    #[test]
    fn a_gap_between_two_looks_of_a_poll_loop_is_out_of_the_time_lost_outside_polls() {
        set_yields_hand_over(false);
        let mut m = OffCpu::new();
        let gaps0 = poll_gaps_ns();
        poll_unknown();
        let t0 = monotonic_ns();
        m.woke(t0);
        polled(monotonic_ns());
        // Two looks 5 ms apart (asleep, not booked: a stopped vCPU looks the same).
        std::thread::sleep(Duration::from_millis(5));
        polled(monotonic_ns());
        let gap = poll_gaps_ns() - gaps0;
        assert!(gap >= 5_000_000, "gap {gap} ns");
        let t1 = monotonic_ns();
        let [total, outside] = m.off_so_far(t1).unwrap();
        assert!(
            total >= 4_000_000 && outside <= (t1 - t0) - gap,
            "{total} {outside} ns"
        );
        // Asleep 5 ms after the last look, then picked up: that gap is booked with the
        // others, not lost outside them.
        std::thread::sleep(Duration::from_millis(5));
        assert!(picked_up(0, monotonic_ns()) >= 5_000_000);
        let [total, before] = m.off_so_far(monotonic_ns()).unwrap();
        assert!(
            total >= 9_000_000 && before < 5_000_000,
            "{total} {before} ns"
        );
        // Then 5 ms lost after the pickup (the work a sample started): outside the gaps. (Off
        // the CPU for a little less than the 5 ms: the sleep's own system call is CPU time.)
        std::thread::sleep(Duration::from_millis(5));
        let [_, outside] = m.off_so_far(monotonic_ns()).unwrap();
        assert!(
            outside >= before + 4_000_000,
            "outside {outside} ns, {before} before"
        );
        // An unknown look starts no gap; looks closer than the floor add none.
        poll_unknown();
        let before = poll_gaps_ns();
        polled(1_000_000);
        polled(1_000_000 + POLL_GAP_NS - 1);
        assert_eq!(poll_gaps_ns(), before);
        polled(1_000_000 + 2 * POLL_GAP_NS);
        assert_eq!(poll_gaps_ns(), before + POLL_GAP_NS + 1);
        assert!(m.span_end(monotonic_ns()).is_some());
        assert_eq!(m.off_so_far(monotonic_ns()), None, "no span open");
        set_yields_hand_over(true);
    }

    #[test]
    fn unseen_counts_from_the_later_of_the_publication_and_the_last_look() {
        set_yields_hand_over(false);
        polled(1_000);
        assert_eq!(unseen_ns(500, 5_000), 4_000);
        assert_eq!(unseen_ns(2_000, 5_000), 3_000);
        assert_eq!(unseen_ns(6_000, 5_000), 0);
        poll_unknown();
        assert_eq!(unseen_ns(500, 5_000), 0);
        // The pickup ends the loop: its last gap booked, nothing more to see.
        polled(1_000);
        let gaps = poll_gaps_ns();
        assert_eq!(picked_up(500, 9_000), 8_000);
        assert_eq!(poll_gaps_ns(), gaps + 8_000);
        assert_eq!(unseen_ns(500, 9_500), 0);
        polled(1_000);
        set_yields_hand_over(true);
        assert_eq!(
            unseen_ns(500, 5_000),
            0,
            "a shared CPU: a gap is a sibling's turn"
        );
    }

    #[test]
    fn the_thread_clock_advances_only_while_running() {
        let c0 = thread_cpu_ns();
        std::thread::sleep(Duration::from_millis(20));
        let c1 = thread_cpu_ns();
        assert!(c1 - c0 < 20_000_000, "asleep 20 ms, charged {} ns", c1 - c0);
        let t_end = monotonic_ns() + 2_000_000;
        while monotonic_ns() < t_end {}
        assert!(thread_cpu_ns() > c1, "a busy thread's clock did not move");
    }

    #[test]
    fn a_timed_sleep_is_one_voluntary_switch() {
        let before = Switches::now();
        crate::clock::sleep_until_ns(monotonic_ns() + 2_000_000);
        let after = Switches::now();
        assert!(before.only_slept(&after), "{before:?} -> {after:?}");
        // Two sleeps are not one.
        crate::clock::sleep_until_ns(monotonic_ns() + 1_000_000);
        crate::clock::sleep_until_ns(monotonic_ns() + 1_000_000);
        assert!(!after.only_slept(&Switches::now()));
        // Nor is no sleep at all.
        let now = Switches::now();
        assert!(!now.only_slept(&Switches::now()));
        // Nor a sleep the process was continued in.
        let before = Switches::now();
        crate::clock::sleep_until_ns(monotonic_ns() + 1_000_000);
        let after = Switches {
            continued: before.continued + 1,
            ..Switches::now()
        };
        assert!(!before.only_slept(&after));
    }

    #[test]
    fn a_span_must_be_opened_first() {
        let mut m = OffCpu::new();
        assert_eq!(m.span_end(monotonic_ns()), None);
        m.woke(monotonic_ns());
        assert!(m.span_end(monotonic_ns()).is_some());
        assert_eq!(m.span_end(monotonic_ns()), None, "one span, one measure");
    }
}
