//! A probe that sees the vCPU stop: one thread per CPU, woken every millisecond, that records
//! each wake-up the machine delivered late while the guest's scheduler had nothing to do with it.
//!
//! Why: `/proc/stat` counts steal in USER_HZ ticks (10 ms), so a vCPU the host stops for 3 ms
//! often shows no steal at all, and a late tick it caused looks like the loop's own fault. On
//! this project's Firecracker VM the host also stops both vCPUs together once the VM has used
//! its CPU quota, until the host's 100 ms CFS period refreshes (measured: every stall ends at
//! one phase of CLOCK_MONOTONIC modulo 100 ms; docs/performance-matrix.md).
//!
//! Measured with a spinning SCHED_FIFO thread per CPU beside two CPU hogs (2026-12-17): every
//! gap lasted n x ~1.006 ms - ~90 us (n = 1..15), the host resuming the vCPU on its own 1 ms
//! tick, and 80-90 % of them ended in one 1 ms bin of CLOCK_MONOTONIC modulo 100 ms.
//!
//! How (cyclictest's idea, plus a check): each probe thread sleeps on an absolute
//! CLOCK_MONOTONIC grid at SCHED_FIFO 99 (above the loop; every 1 ms rather than 0.5 ms for
//! loops faster than 2 kHz: [`StallProbeConfig::for_loop`]; in the quiet phase of the loop's
//! aligned grid, between its round trip and its next window: [`crate::clock::QuietPhase`]),
//! pinned to its CPU. A wake-up later
//! than `threshold_ns` is a *stall* only if the thread's own run-queue wait
//! (`/proc/thread-self/schedstat`) over that wake-up is under half the lateness: then the timer
//! itself fired late (the vCPU did not run, or the kernel held interrupts off), not another task
//! of the guest (a kernel thread in a non-preemptible path makes the probe wait on the run
//! queue). Stalls go into a preallocated list; the probe never touches the loop's threads.
//! The other late wake-ups, woken but held off the CPU at least half their lateness, go into a
//! second list (*delays*): at priority 99 on a kernel without preemption only a non-preemptible
//! kernel path of another task can hold the probe so, or the host stopping the vCPU after the
//! timer woke it (the run-queue clock runs on through steal); the guest cannot tell the two apart,
//! and neither is the loop's doing (its cyclic path makes no long system call).
//!
//! Why above the loop: a probe below it (it was at 1) shares its CPU with a running SCHED_FIFO
//! loop thread; when the host stops the vCPU during that thread's slice, the probe's timer
//! fires on time, the probe waits behind the loop thread, and the stop comes out as run-queue
//! wait (the run-queue clock includes steal): never a stall, on exactly the CPU of the late
//! role. Traced (2026-12-20): the bank on its CPU for 1.32 ms of wall time, charged 0.21 ms,
//! the probe woken on time and run 1.3 ms later. At 99 the probe preempts the polling loop
//! thread at once (a return to user space, even without kernel preemption), so the same stop is
//! a late timer with no run-queue wait. Interleaved runs (paper-case1, 1 kHz, 20 s, 6 + 6 under
//! two hogs, 3 + 3 quiet): unexplained late ticks 15 -> 6 under hogs, 28 -> 1 quiet; the cost,
//! two ~10 us preemptions of the loop per ms per CPU, moved the round trip p50 by 0.2-1 us.
//! At 10 kHz the same preemptions are a tenth of a period and doubled the late ticks (paper-case1,
//! 60 000 ticks, quiet, two interleaved pairs: 1322 / 836 at priority 1, 2875 / 1581 at 99), so
//! the probe went below the loop (1) for faster loops, where it was blind in its turn: a host
//! stop while the loop threads slept, the probe woken after them behind the catching-up loop,
//! came out as run-queue wait (a 1.8 ms burst of 18 skipped grid points, unexplained, ending in
//! the host's quota phase; 18-19 unexplained per 60 000 ticks, 2026-12-23). Above the loop with
//! a 1 ms interval instead (paper-case1, 10 kHz, 60 000 ticks, interleaved 2026-12-23, three
//! rounds quiet and beside two hogs): unexplained 0 in 6 of 6 runs against 2 of 6 with 19 and
//! 789 at 1 / 0.5 ms, late ticks 214-536 against 300-4250 (the host's noise is larger than
//! either; those figures were attributed with the probe's interval allowed as part of a
//! stop, which the attribution no longer does: part of the gain was the looser rule). So
//! [`StallProbeConfig::for_loop`] keeps the probe above the loop at every rate
//! and wakes about every 1 ms instead of at most every 0.5 ms for loops faster than
//! [`ABOVE_LOOP_MIN_PERIOD_NS`]: the instrument must not make the late ticks it is there to
//! explain.
//!
//! **Not for:** the cyclic path. The probe runs in a supervising process (the launcher); it
//! costs two short wake-ups per millisecond on a 2-CPU machine.

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use serde::{Deserialize, Serialize};

use crate::clock::{monotonic_ns, sleep_until_ns, QuietPhase};

/// What a [`StallProbe`] watches and how.
#[derive(Debug, Clone)]
pub struct StallProbeConfig {
    /// The CPUs to watch (one thread each); empty: every online CPU up to 16.
    pub cpus: Vec<usize>,
    /// Wake-up period, ns (default 500 us: a stall began at most this long before the probe saw
    /// it; the host's stalls measured here last n x 1 ms - 80 us, n >= 1, so every one is seen).
    pub interval_ns: u64,
    /// A wake-up later than this is examined, ns (default 100 us).
    pub threshold_ns: u64,
    /// The most stalls kept per CPU (then counted in `dropped`).
    pub capacity: usize,
    /// SCHED_FIFO priority of the probe threads (default 99: above the loop; `hil run` picks it
    /// per loop period with [`for_loop`](Self::for_loop); see the module documentation).
    pub priority: i32,
    /// Wake at this phase of the loop's grid (`None`: free-running from the start, every
    /// `interval_ns`). With it the interval is the phase's ([`QuietPhase::interval_ns`]).
    pub phase: Option<QuietPhase>,
}

/// The shortest loop period, ns, for which the probe wakes at most every 0.5 ms (see the module
/// documentation): 500 us, where its ~10 us wake-ups are 2 % of a period. Faster loops get a
/// probe that wakes about every [`FAST_LOOP_INTERVAL_NS`].
pub const ABOVE_LOOP_MIN_PERIOD_NS: u64 = 500_000;

/// The probe's interval beside loops faster than [`ABOVE_LOOP_MIN_PERIOD_NS`]: 1 ms.
pub const FAST_LOOP_INTERVAL_NS: u64 = 1_000_000;

impl StallProbeConfig {
    /// The defaults for a loop of period `period_ns` whose processes open their polling
    /// windows `lead_ns` before each tick: always above the loop (99); at most every 0.5 ms
    /// from [`ABOVE_LOOP_MIN_PERIOD_NS`] up (a divisor of the period: 500 us at 1 kHz, 333 us
    /// at 1.5 kHz, so between 1 and 2 kHz twice a period), about every
    /// [`FAST_LOOP_INTERVAL_NS`] for faster loops (a multiple of the period; fewer preemptions
    /// of the loop; a stop shorter than that between two wake-ups is left to the loop threads'
    /// own off-CPU meters, `runtime::offcpu`); in the quiet phase of the loop's grid
    /// ([`QuietPhase`]), so the preemption lands on a round trip only when that runs past a
    /// quarter of the spacing (25 us at 10 kHz, 125 us at 1 kHz).
    pub fn for_loop(period_ns: u64, lead_ns: u64) -> Self {
        let every = if period_ns >= ABOVE_LOOP_MIN_PERIOD_NS {
            500_000
        } else {
            FAST_LOOP_INTERVAL_NS
        };
        let phase = QuietPhase::new(period_ns, lead_ns, every);
        StallProbeConfig {
            priority: 99,
            interval_ns: phase.interval_ns(),
            phase: Some(phase),
            ..StallProbeConfig::default()
        }
    }
}

impl Default for StallProbeConfig {
    fn default() -> Self {
        StallProbeConfig {
            cpus: Vec::new(),
            interval_ns: 500_000,
            threshold_ns: 100_000,
            capacity: 1 << 14,
            priority: 99,
            phase: None,
        }
    }
}

/// One late wake-up of a probe thread: the vCPU did not run from `due_ns` (at the latest) to
/// `woke_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stall {
    pub cpu: u16,
    /// When the probe's timer was due, CLOCK_MONOTONIC ns.
    pub due_ns: u64,
    /// When the probe ran, CLOCK_MONOTONIC ns.
    pub woke_ns: u64,
}

impl Stall {
    pub fn len_ns(&self) -> u64 {
        self.woke_ns.saturating_sub(self.due_ns)
    }
}

/// What one probe thread saw.
#[derive(Debug, Clone, Default)]
struct CpuRecord {
    cpu: usize,
    stalls: Vec<Stall>,
    /// Late wake-ups with a run-queue wait of at least half their lateness (a non-preemptible
    /// kernel path, or a stop after the wake-up), kept as far as the list goes.
    delays: Vec<Stall>,
    /// All such wake-ups, kept or not (also those with no run-queue reading).
    preempted: u64,
    wakeups: u64,
    dropped: u64,
    delays_dropped: u64,
    fifo: bool,
    pinned: bool,
}

/// The running probe; [`StallProbe::stop`] gives its [`Stalls`].
pub struct StallProbe {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<CpuRecord>>,
    interval_ns: u64,
    threshold_ns: u64,
    priority: i32,
    offset_ns: Option<u64>,
}

impl StallProbe {
    /// Starts one thread per CPU. A thread that may not be SCHED_FIFO (no permission) still
    /// runs, but its late wake-ups are load, not stalls: it records none ([`Stalls::fifo`]).
    pub fn start(config: StallProbeConfig) -> std::io::Result<StallProbe> {
        let cpus = if config.cpus.is_empty() {
            (0..crate::rt::core_count().min(16)).collect()
        } else {
            config.cpus.clone()
        };
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::with_capacity(cpus.len());
        for cpu in cpus {
            let stop = stop.clone();
            let cfg = config.clone();
            threads.push(
                std::thread::Builder::new()
                    .name(format!("stall-probe-{cpu}"))
                    .spawn(move || probe(cpu, &cfg, &stop))?,
            );
        }
        Ok(StallProbe {
            stop,
            threads,
            interval_ns: config.phase.map_or(config.interval_ns, |q| q.interval_ns()),
            threshold_ns: config.threshold_ns,
            priority: config.priority,
            offset_ns: config.phase.map(|q| q.offset_ns()),
        })
    }

    /// Stops the threads and joins them.
    pub fn stop(self) -> Stalls {
        self.stop.store(true, Ordering::Relaxed);
        let mut out = Stalls {
            interval_ns: self.interval_ns,
            threshold_ns: self.threshold_ns,
            priority: self.priority,
            offset_ns: self.offset_ns,
            fifo: true,
            ..Stalls::default()
        };
        for t in self.threads {
            if let Ok(r) = t.join() {
                out.cpus.push(r.cpu);
                out.fifo &= r.fifo;
                out.pinned_all &= r.pinned;
                out.wakeups += r.wakeups;
                out.preempted += r.preempted;
                out.dropped += r.dropped;
                out.delays_dropped += r.delays_dropped;
                out.stalls.extend(r.stalls);
                out.delays.extend(r.delays);
            }
        }
        out.stalls.sort_by_key(|s| (s.due_ns, s.cpu));
        out.delays.sort_by_key(|s| (s.due_ns, s.cpu));
        out
    }
}

fn probe(cpu: usize, cfg: &StallProbeConfig, stop: &AtomicBool) -> CpuRecord {
    let mut rec = CpuRecord {
        cpu,
        stalls: Vec::with_capacity(cfg.capacity),
        delays: Vec::with_capacity(cfg.capacity),
        ..CpuRecord::default()
    };
    rec.pinned = crate::rt::pin_current_thread(cpu);
    let param = libc::sched_param {
        sched_priority: cfg.priority,
    };
    // SAFETY: `param` is valid; pid 0 is this thread.
    rec.fifo = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
    let schedstat = File::open("/proc/thread-self/schedstat").ok();
    let mut buf = [0u8; 96];
    let mut wait_ns = || -> Option<u64> {
        let n = schedstat.as_ref()?.read_at(&mut buf, 0).ok()?;
        let t = crate::host::parse_schedstat(std::str::from_utf8(&buf[..n]).ok()?);
        t.valid.then_some(t.wait_ns)
    };
    let mut due = match cfg.phase {
        Some(q) => q.next_after(monotonic_ns()),
        None => monotonic_ns() + cfg.interval_ns,
    };
    let mut wait_before = wait_ns();
    while !stop.load(Ordering::Relaxed) {
        sleep_until_ns(due);
        let woke = monotonic_ns();
        rec.wakeups += 1;
        let late = woke.saturating_sub(due);
        if late > cfg.threshold_ns {
            let wait_after = wait_ns();
            let waited = match (wait_before, wait_after) {
                (Some(a), Some(b)) => Some(b.saturating_sub(a)),
                _ => None,
            };
            wait_before = wait_after;
            let seen = Stall {
                cpu: cpu as u16,
                due_ns: due,
                woke_ns: woke,
            };
            match waited {
                Some(w) if rec.fifo && w < late / 2 => {
                    if rec.stalls.len() < cfg.capacity {
                        rec.stalls.push(seen);
                    } else {
                        rec.dropped += 1;
                    }
                }
                Some(_) if rec.fifo => {
                    rec.preempted += 1;
                    if rec.delays.len() < cfg.capacity {
                        rec.delays.push(seen);
                    } else {
                        rec.delays_dropped += 1;
                    }
                }
                _ => rec.preempted += 1,
            }
        } else {
            // The wait since the last reading is small by construction; re-read rarely so
            // the probe stays cheap, yet a preemption never hides in an old baseline.
            if rec.wakeups.is_multiple_of(64) {
                wait_before = wait_ns();
            }
        }
        // The next grid point after now: a long stall does not produce a burst of catch-up
        // wake-ups.
        if let Some(q) = cfg.phase {
            due = q.next_after(woke.max(due));
        } else {
            due += cfg.interval_ns;
            if due <= woke {
                due = woke - (woke - due) % cfg.interval_ns + cfg.interval_ns;
            }
        }
    }
    rec
}

/// What the probe saw over a run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Stalls {
    pub interval_ns: u64,
    pub threshold_ns: u64,
    /// The probe threads' SCHED_FIFO priority.
    #[serde(default)]
    pub priority: i32,
    /// The wake-ups' offset after each tick of the loop's grid (`None`: free-running).
    #[serde(default)]
    pub offset_ns: Option<u64>,
    /// Every probe thread ran at SCHED_FIFO (else no stall is recorded at all).
    pub fifo: bool,
    /// Every probe thread is pinned to its CPU.
    pub pinned_all: bool,
    pub cpus: Vec<usize>,
    pub wakeups: u64,
    /// Late wake-ups the guest's scheduler explains (run-queue wait): not stalls.
    pub preempted: u64,
    /// Stalls beyond the preallocated lists: counted, not kept.
    pub dropped: u64,
    /// Oldest first.
    pub stalls: Vec<Stall>,
    /// The `preempted` wake-ups of a SCHED_FIFO probe with a run-queue reading, oldest first:
    /// woken, then held off the CPU (a non-preemptible kernel path, or a stop after the
    /// wake-up).
    #[serde(default)]
    pub delays: Vec<Stall>,
    /// Delays beyond the preallocated lists: counted, not kept.
    #[serde(default)]
    pub delays_dropped: u64,
}

impl Default for Stalls {
    fn default() -> Self {
        Stalls {
            interval_ns: 0,
            threshold_ns: 0,
            priority: 0,
            offset_ns: None,
            fifo: false,
            pinned_all: true,
            cpus: Vec::new(),
            wakeups: 0,
            preempted: 0,
            dropped: 0,
            stalls: Vec::new(),
            delays: Vec::new(),
            delays_dropped: 0,
        }
    }
}

/// Totals for a run's summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StallSummary {
    pub fifo: bool,
    /// The probe threads' SCHED_FIFO priority (99: above the loop; 1: below it).
    #[serde(default)]
    pub priority: i32,
    pub interval_us: f64,
    /// The wake-ups' phase after each tick of the loop's grid, us (absent: free-running).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_us: Option<f64>,
    pub threshold_us: f64,
    pub wakeups: u64,
    pub stalls: u64,
    pub dropped: u64,
    pub preempted: u64,
    /// The delays kept ([`Stalls::delays`]), their total over all CPUs (ms) and those dropped.
    #[serde(default)]
    pub delays: u64,
    #[serde(default)]
    pub delayed_ms: f64,
    #[serde(default)]
    pub delays_dropped: u64,
    /// Sum of the stalls' lengths over all CPUs, ms.
    pub stalled_ms: f64,
    pub longest_ms: f64,
    /// The 1 ms bin of CLOCK_MONOTONIC modulo 100 ms (the host CFS period) where most stalls
    /// end, and the fraction of stalls ending within one bin of it: near 1 when the host's CPU
    /// quota stops the VM.
    pub end_phase_mod_100ms: Option<u32>,
    pub end_phase_fraction: f64,
}

impl Stalls {
    /// The time, ns, that CPU `cpu` (any CPU: `None`) was stalled inside `[t0_ns, t1_ns]`:
    /// the overlap of that window with the stalls, counted once where several CPUs' stalls
    /// overlap.
    pub fn stalled_between(&self, t0_ns: u64, t1_ns: u64, cpu: Option<usize>) -> u64 {
        self.stalled_on(t0_ns, t1_ns, cpu.as_ref().map(core::slice::from_ref))
    }

    /// [`stalled_between`](Self::stalled_between) for any of `cpus` (`None`: any CPU): the
    /// time at least one of them was stalled, counted once where their stalls overlap. A loop
    /// whose roles run on several CPUs in a chain waits while any of them is stopped.
    pub fn stalled_on(&self, t0_ns: u64, t1_ns: u64, cpus: Option<&[usize]>) -> u64 {
        covered(&self.stalls, t0_ns, t1_ns, cpus)
    }

    /// [`stalled_on`](Self::stalled_on) for the [`delays`](Self::delays): the time at least
    /// one of `cpus` held a woken probe off its CPU.
    pub fn delayed_on(&self, t0_ns: u64, t1_ns: u64, cpus: Option<&[usize]>) -> u64 {
        covered(&self.delays, t0_ns, t1_ns, cpus)
    }

    pub fn summary(&self) -> StallSummary {
        let mut bins = [0u32; 100];
        for s in &self.stalls {
            bins[((s.woke_ns % 100_000_000) / 1_000_000) as usize] += 1;
        }
        let n = self.stalls.len();
        let (phase, fraction) = match (0..100).max_by_key(|&i| bins[i]) {
            Some(i) if n > 0 => {
                let near = bins[(i + 99) % 100] + bins[i] + bins[(i + 1) % 100];
                (Some(i as u32), near as f64 / n as f64)
            }
            _ => (None, 0.0),
        };
        StallSummary {
            fifo: self.fifo,
            priority: self.priority,
            interval_us: self.interval_ns as f64 / 1e3,
            offset_us: self.offset_ns.map(|o| o as f64 / 1e3),
            threshold_us: self.threshold_ns as f64 / 1e3,
            wakeups: self.wakeups,
            stalls: n as u64,
            dropped: self.dropped,
            preempted: self.preempted,
            delays: self.delays.len() as u64,
            delayed_ms: self.delays.iter().map(|s| s.len_ns()).sum::<u64>() as f64 / 1e6,
            delays_dropped: self.delays_dropped,
            stalled_ms: self.stalls.iter().map(|s| s.len_ns()).sum::<u64>() as f64 / 1e6,
            longest_ms: self.stalls.iter().map(|s| s.len_ns()).max().unwrap_or(0) as f64 / 1e6,
            end_phase_mod_100ms: phase,
            end_phase_fraction: fraction,
        }
    }
}

/// The overlap of `[t0_ns, t1_ns]` with the late wake-ups `list` (sorted by due time) of
/// `cpus` (`None`: any), counted once where they overlap.
fn covered(list: &[Stall], t0_ns: u64, t1_ns: u64, cpus: Option<&[usize]>) -> u64 {
    let mut covered = 0;
    let mut reach = t0_ns;
    for s in list {
        if cpus.is_some_and(|c| !c.contains(&(s.cpu as usize))) {
            continue;
        }
        if s.due_ns >= t1_ns {
            break;
        }
        let (a, b) = (s.due_ns.max(reach), s.woke_ns.min(t1_ns));
        if b > a {
            covered += b - a;
            reach = b;
        }
    }
    covered
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stalls(list: &[(u16, u64, u64)]) -> Stalls {
        Stalls {
            fifo: true,
            stalls: list
                .iter()
                .map(|&(cpu, due_ns, woke_ns)| Stall {
                    cpu,
                    due_ns,
                    woke_ns,
                })
                .collect(),
            ..Stalls::default()
        }
    }

    #[test]
    fn stalled_between_counts_overlaps_once() {
        // Both CPUs stopped together (the host quota), and one more stall on CPU 1 alone.
        let s = stalls(&[(0, 100, 400), (1, 150, 450), (1, 1_000, 1_200)]);
        assert_eq!(s.stalled_between(0, 2_000, None), 350 + 200);
        assert_eq!(s.stalled_between(0, 2_000, Some(0)), 300);
        assert_eq!(s.stalled_between(300, 1_100, Some(1)), 150 + 100);
        assert_eq!(s.stalled_between(500, 900, None), 0);
    }

    #[test]
    fn summary_finds_the_host_period_phase() {
        let ms = 1_000_000u64;
        let list: Vec<_> = (0..10u64)
            .map(|i| (0u16, i * 100 * ms + 5 * ms, i * 100 * ms + 9 * ms + 300_000))
            .chain([(1u16, 42 * ms, 43 * ms)])
            .collect();
        let s = stalls(&list).summary();
        assert_eq!(s.stalls, 11);
        assert_eq!(s.end_phase_mod_100ms, Some(9));
        assert!((s.end_phase_fraction - 10.0 / 11.0).abs() < 1e-12);
        assert!((s.longest_ms - 4.3).abs() < 1e-9);
    }

    #[test]
    fn the_probe_is_above_the_loop_and_wakes_less_often_beside_fast_loops() {
        let of = |p: u64, lead: u64| {
            let c = StallProbeConfig::for_loop(p, lead);
            (c.priority, c.interval_ns, c.phase.map(|q| q.offset_ns()))
        };
        assert_eq!(of(1_000_000, 200_000), (99, 500_000, Some(212_500)));
        assert_eq!(of(500_000, 125_000), (99, 500_000, Some(250_000)));
        assert_eq!(
            of(100_000, 25_000),
            (99, FAST_LOOP_INTERVAL_NS, Some(50_000))
        );
        // 1.5 kHz: 0.5 ms does not divide its period; half of it does.
        assert_eq!(of(666_667, 166_666).1, 333_333);
        let probe = StallProbe::start(StallProbeConfig {
            cpus: vec![0],
            ..StallProbeConfig::for_loop(100_000, 25_000)
        })
        .unwrap();
        let s = probe.stop();
        assert_eq!((s.priority, s.summary().priority), (99, 99));
        assert_eq!(s.summary().interval_us, 1000.0);
        assert_eq!(s.summary().offset_us, Some(50.0));
        // The interval reported is the phase's, whatever the configuration's field says.
        let probe = StallProbe::start(StallProbeConfig {
            cpus: vec![0],
            interval_ns: 123,
            phase: Some(QuietPhase::new(1_000_000, 200_000, 500_000)),
            ..StallProbeConfig::default()
        })
        .unwrap();
        assert_eq!(probe.stop().summary().interval_us, 500.0);
    }

    /// A SCHED_FIFO task above the probe (here at 1, below the task) keeps its CPU for 20 ms:
    /// the probe is late, but it waited on the run queue, so it records a preemption, not a
    /// stall.
    #[test]
    fn a_higher_priority_task_is_not_a_stall() {
        let fifo_ok = crate::rt::fifo_permission().permitted;
        let probe = StallProbe::start(StallProbeConfig {
            cpus: vec![0],
            priority: 1,
            ..StallProbeConfig::default()
        })
        .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let hog = std::thread::spawn(move || {
            // SAFETY: as in `probe`.
            unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(0, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                let param = libc::sched_param { sched_priority: 10 };
                libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
            }
            let end = monotonic_ns() + 20_000_000;
            while monotonic_ns() < end {
                std::hint::spin_loop();
            }
        });
        hog.join().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(5));
        let s = probe.stop();
        assert!(s.wakeups > 10, "{s:?}");
        if !fifo_ok {
            assert!(!s.fifo && s.stalls.is_empty());
            eprintln!("SCHED_FIFO not permitted: the probe records no stall (checked)");
            return;
        }
        assert!(s.fifo && s.pinned_all);
        assert!(
            s.preempted >= 1,
            "the 20 ms hog must show as a preemption: {s:?}"
        );
        // ... kept with its times: the probe was held off CPU 0 for most of the 20 ms.
        assert!(
            s.delayed_on(0, u64::MAX, Some(&[0][..])) >= 10_000_000,
            "{s:?}"
        );
        assert_eq!(s.summary().delays, s.delays.len() as u64);
        // Whatever the host did meanwhile, the hog's 20 ms is not counted as a stall.
        assert!(
            s.stalled_between(0, u64::MAX, Some(0)) < 15_000_000,
            "{s:?}"
        );
    }
}
