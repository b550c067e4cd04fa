//! Facts of the machine a real-time run must record, sampled off the cyclic path.
//!
//! A late tick on this project's 2-vCPU VM is not always the loop's fault: the host steals CPU
//! time (`/proc/stat` steal, in ms-long chunks), the kernel may run without preemption
//! (`Dynamic Preempt: none`), and SCHED_FIFO threads are throttled once they use
//! `sched_rt_runtime_us` of every `sched_rt_period_us`. This module records those facts so a
//! run can say which late tick the machine explains:
//!
//! * [`HostSampler`]: a background thread (SCHED_OTHER, blocking sleeps, never polling) that
//!   reads every CPU's steal/iowait/irq counters from `/proc/stat` and the run-queue wait of the
//!   watched tasks (`/proc/<pid>/task/<tid>/schedstat`) every few ms into a preallocated ring.
//!   After the run, [`HostSeries::steal_between`] and [`HostSeries::runqueue_wait_bound`]
//!   say what happened around a late tick, and [`HostSeries::attribute`] names the cause.
//! * [`preemption`]: the kernel's preemption model and where it was read.
//! * [`RtThrottle::read`]: the RT throttling budget, and whether the kernel logged throttling.
//!
//! **Not for:** anything the loop does; this module knows no plant, controller or topic. It
//! never runs on the cyclic path: the sampler allocates its ring up front and the cyclic
//! threads never touch it.
//!
//! ```no_run
//! use runtime::host::{HostSampler, SamplerConfig, TaskId};
//! let sampler = HostSampler::start(SamplerConfig {
//!     tasks: vec![TaskId::current("plant")],
//!     ..SamplerConfig::default()
//! })
//! .unwrap();
//! // ... the run ...
//! let series = sampler.stop();
//! let (t0, t1) = (0, u64::MAX);
//! println!("steal during the run: {} ns", series.steal_between(t0, t1).total_ns);
//! ```

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use serde::{Deserialize, Serialize};

use crate::clock::{monotonic_ns, sleep_until_ns, QuietPhase};

/// The most CPUs a [`HostSample`] records (the rest are summed into none: counted in
/// [`HostSeries::cpus`] only up to this).
pub const MAX_CPUS: usize = 16;
/// The most tasks a [`HostSampler`] watches.
pub const MAX_TASKS: usize = 8;
/// The default sampling interval: 5 ms (half the 10 ms resolution of `/proc/stat` at
/// USER_HZ 100; short enough to place a late tick within a sample or two).
pub const DEFAULT_INTERVAL_NS: u64 = 5_000_000;
/// The default ring capacity: 2^16 samples, 5.5 minutes at 5 ms (then the oldest are
/// overwritten and counted in [`HostSeries::overwritten`]).
pub const DEFAULT_CAPACITY: usize = 1 << 16;

/// `sysconf(_SC_CLK_TCK)`: the unit of `/proc/stat` (USER_HZ, 100 on Linux).
pub fn clock_ticks_per_s() -> u64 {
    // SAFETY: plain query.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as u64
    } else {
        100
    }
}

/// The calling thread's kernel id (`gettid()`).
pub fn current_tid() -> i32 {
    // SAFETY: no arguments.
    unsafe { libc::syscall(libc::SYS_gettid) as i32 }
}

/// A task (thread) whose run-queue wait the sampler records.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskId {
    /// A name for the report (`plant`, `bank`, ...).
    pub label: String,
    /// The process id.
    pub pid: i32,
    /// The thread id (equal to `pid` for a process's main thread).
    pub tid: i32,
}

impl TaskId {
    /// The calling thread.
    pub fn current(label: &str) -> TaskId {
        TaskId {
            label: label.to_string(),
            pid: std::process::id() as i32,
            tid: current_tid(),
        }
    }

    /// The main thread of process `pid` (a child started by a launcher).
    pub fn process(label: &str, pid: i32) -> TaskId {
        TaskId {
            label: label.to_string(),
            pid,
            tid: pid,
        }
    }

    fn schedstat_path(&self) -> String {
        format!("/proc/{}/task/{}/schedstat", self.pid, self.tid)
    }
}

/// What a [`HostSampler`] reads and how often.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SamplerConfig {
    /// Between two samples, ns (absolute grid on CLOCK_MONOTONIC).
    pub interval_ns: u64,
    /// Ring capacity in samples, allocated at start.
    pub capacity: usize,
    /// Tasks whose run-queue wait is recorded (at most [`MAX_TASKS`]).
    pub tasks: Vec<TaskId>,
    /// CPUs the sampler thread may run on (`None`: its creator's). A sample reads /proc for
    /// 40-60 us in the kernel, which a loop thread on the same CPU waits out under
    /// `preempt=none`: give it the CPUs the loop does not use ([`crate::rt::helper_cpus`]).
    pub cpus: Option<Vec<usize>>,
    /// Sample at this phase of the loop's grid, so a read on a loop's CPU falls between its
    /// ticks ([`QuietPhase`]; `None`: a free-running grid from the start). With it the
    /// interval is the phase's, not `interval_ns`.
    pub phase: Option<QuietPhase>,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        SamplerConfig {
            interval_ns: DEFAULT_INTERVAL_NS,
            capacity: DEFAULT_CAPACITY,
            tasks: Vec::new(),
            cpus: None,
            phase: None,
        }
    }
}

/// Per-CPU counters of one `/proc/stat` line, in USER_HZ ticks (cumulative since boot).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CpuCounters {
    /// Time the hypervisor ran something else while this vCPU wanted to run.
    pub steal: u64,
    /// Idle with I/O outstanding.
    pub iowait: u64,
    /// Hard and soft interrupt time.
    pub irq: u64,
}

/// One task's `/proc/<pid>/task/<tid>/schedstat`: time on the CPU, time runnable but waiting
/// on the run queue (preempted, throttled, or not yet picked), in ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskCounters {
    /// Time on the CPU, ns.
    pub run_ns: u64,
    /// Time runnable but not running, ns.
    pub wait_ns: u64,
    /// Whether the file could be read (the task exists).
    pub valid: bool,
}

/// One sample: CLOCK_MONOTONIC time and the cumulative counters at that time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostSample {
    /// When the sample was read, CLOCK_MONOTONIC ns (before reading its files).
    pub t_ns: u64,
    /// When its files had been read, CLOCK_MONOTONIC ns (0: unknown, taken as `t_ns`). A
    /// counter read between the two may include anything up to this instant.
    pub read_end_ns: u64,
    /// `cpu0`, `cpu1`, ... in order (first [`MAX_CPUS`]).
    pub cpus: [CpuCounters; MAX_CPUS],
    /// The watched tasks, in the order of [`SamplerConfig::tasks`].
    pub tasks: [TaskCounters; MAX_TASKS],
}

impl Default for HostSample {
    fn default() -> Self {
        HostSample {
            t_ns: 0,
            read_end_ns: 0,
            cpus: [CpuCounters::default(); MAX_CPUS],
            tasks: [TaskCounters::default(); MAX_TASKS],
        }
    }
}

/// Parses the `cpuN` lines of `/proc/stat` into `out`; returns how many CPUs were found
/// (possibly more than `out.len()`; only the first `out.len()` are stored). Pure, for tests.
///
/// ```
/// use runtime::host::{parse_proc_stat, CpuCounters};
/// // The aggregate line's first field (user time) is no CPU number.
/// let text = "cpu  2558129 2 3 4 5 6 7 8 0 0\ncpu0 1 0 1 2 3 4 5 6 0 0\ncpu1 0 2 2 2 2 2 2 9 0 0\nintr 1\n";
/// let mut out = [CpuCounters::default(); 4];
/// assert_eq!(parse_proc_stat(text, &mut out), 2);
/// assert_eq!(out[0], CpuCounters { steal: 6, iowait: 3, irq: 9 });
/// assert_eq!(out[1].steal, 9);
/// ```
pub fn parse_proc_stat(text: &str, out: &mut [CpuCounters]) -> usize {
    let mut n = 0;
    for line in text.lines() {
        let Some(rest) = line.strip_prefix("cpu") else {
            continue;
        };
        // The aggregate line is `cpu  ...`; per-CPU lines are `cpuN ...`, the number right
        // after `cpu` (the aggregate's first field, its user time, is a number too).
        if !rest.starts_with(|c: char| c.is_ascii_digit()) {
            continue;
        }
        let mut fields = rest.split_ascii_whitespace();
        let Some(id) = fields.next() else { continue };
        let Ok(id) = id.parse::<usize>() else {
            continue;
        };
        // user nice system idle iowait irq softirq steal guest guest_nice
        let mut v = [0u64; 8];
        for slot in v.iter_mut() {
            *slot = fields.next().and_then(|f| f.parse().ok()).unwrap_or(0);
        }
        if id < out.len() {
            out[id] = CpuCounters {
                steal: v[7],
                iowait: v[4],
                irq: v[5] + v[6],
            };
        }
        n = n.max(id + 1);
    }
    n
}

/// Parses `/proc/.../schedstat` (`run_ns wait_ns timeslices`). Pure, for tests.
///
/// ```
/// use runtime::host::parse_schedstat;
/// let t = parse_schedstat("95040 2642240 2\n");
/// assert_eq!((t.run_ns, t.wait_ns, t.valid), (95040, 2642240, true));
/// assert!(!parse_schedstat("").valid);
/// ```
pub fn parse_schedstat(text: &str) -> TaskCounters {
    let mut f = text.split_ascii_whitespace().map(|x| x.parse::<u64>());
    match (f.next(), f.next()) {
        (Some(Ok(run_ns)), Some(Ok(wait_ns))) => TaskCounters {
            run_ns,
            wait_ns,
            valid: true,
        },
        _ => TaskCounters::default(),
    }
}

/// The samples of a run, oldest first, and how to read them.
#[derive(Debug, Clone)]
pub struct HostSeries {
    samples: Vec<HostSample>,
    /// Ring slot of the oldest sample once the ring has wrapped.
    head: usize,
    overwritten: u64,
    capacity: usize,
    cpus: usize,
    tasks: Vec<TaskId>,
    ns_per_tick: u64,
    interval_ns: u64,
    read_errors: u64,
    tasks_gone: u64,
}

/// Steal time over an interval, from the samples that cover it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StealBetween {
    /// Sum over the CPUs, ns.
    pub total_ns: u64,
    /// Per CPU, ns.
    pub per_cpu_ns: Vec<u64>,
    /// The interval actually covered by samples, CLOCK_MONOTONIC ns (the last sample at or
    /// before the start to the first at or after the end). `(0, 0)`: no sample covers it.
    pub covered_ns: (u64, u64),
}

/// Why a tick was late, as far as the machine's counters tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "cause")]
pub enum LateCause {
    /// The task was runnable but not running for most of a throttled period, at SCHED_FIFO:
    /// RT throttling (see [`RtThrottle::stall_ns`]).
    Throttling {
        /// Run-queue wait of the task over the covered interval, ns.
        wait_ns: u64,
    },
    /// The hypervisor stole CPU time in the covered interval.
    Steal {
        /// Steal over all CPUs in the covered interval, ns.
        steal_ns: u64,
    },
    /// The task was runnable but another task ran (CPU load at its priority or above).
    Preempted {
        /// Run-queue wait of the task over the covered interval, ns.
        wait_ns: u64,
    },
    /// None of the above: the loop's own cause (a late timer, a slow peer, the loop's work).
    Unexplained,
}

impl LateCause {
    /// `throttling`, `steal`, `preempted` or `unexplained`.
    pub fn as_str(&self) -> &'static str {
        match self {
            LateCause::Throttling { .. } => "throttling",
            LateCause::Steal { .. } => "steal",
            LateCause::Preempted { .. } => "preempted",
            LateCause::Unexplained => "unexplained",
        }
    }

    /// Whether the machine explains the late tick (everything but [`LateCause::Unexplained`]).
    pub fn explained(&self) -> bool {
        !matches!(self, LateCause::Unexplained)
    }
}

/// Totals of a series, for a run's summary (`runtime.host` in summary.json).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeriesSummary {
    /// First to last sample, CLOCK_MONOTONIC ns.
    pub span_ns: (u64, u64),
    /// Samples kept.
    pub samples: usize,
    /// Samples lost to the ring wrapping.
    pub overwritten: u64,
    /// Steal over the span, per CPU and in total.
    pub steal: StealBetween,
    /// iowait over the span, all CPUs, ns.
    pub iowait_ns: u64,
    /// irq + softirq over the span, all CPUs, ns.
    pub irq_ns: u64,
    /// Run-queue wait of every watched task, ns: from the first to the last sample its file
    /// was read in (0 when it never was; `host.csv` leaves those fields empty).
    pub runqueue_wait_ns: Vec<(String, u64)>,
    /// Failed reads of `/proc/stat` (samples without the CPUs' counters), and of a watched
    /// thread's schedstat for any reason but its exit.
    pub read_errors: u64,
    /// Watched threads whose schedstat could no longer be read: they exited (a launcher's
    /// sampler outlives its children). Each is counted once and read no more.
    #[serde(default)]
    pub tasks_gone: u64,
}

impl HostSeries {
    /// An empty series (nothing recorded); for callers that sample nothing.
    pub fn empty() -> HostSeries {
        HostSeries {
            samples: Vec::new(),
            head: 0,
            overwritten: 0,
            capacity: 0,
            cpus: 0,
            tasks: Vec::new(),
            ns_per_tick: 1_000_000_000 / clock_ticks_per_s(),
            interval_ns: DEFAULT_INTERVAL_NS,
            read_errors: 0,
            tasks_gone: 0,
        }
    }

    /// Builds a series from samples in time order (tests, replays).
    pub fn from_samples(
        samples: Vec<HostSample>,
        cpus: usize,
        tasks: Vec<TaskId>,
        ns_per_tick: u64,
    ) -> HostSeries {
        let capacity = samples.len();
        HostSeries {
            samples,
            head: 0,
            overwritten: 0,
            capacity,
            cpus: cpus.min(MAX_CPUS),
            tasks,
            ns_per_tick,
            interval_ns: DEFAULT_INTERVAL_NS,
            read_errors: 0,
            tasks_gone: 0,
        }
    }

    fn push(&mut self, s: HostSample) {
        if self.capacity == 0 {
            return;
        }
        if self.samples.len() < self.capacity {
            self.samples.push(s);
        } else {
            self.samples[self.head] = s;
            self.head = (self.head + 1) % self.capacity;
            self.overwritten += 1;
        }
    }

    /// The `i`-th oldest sample.
    pub fn get(&self, i: usize) -> Option<&HostSample> {
        if i >= self.samples.len() {
            return None;
        }
        self.samples.get((self.head + i) % self.samples.len())
    }

    /// Samples kept.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether nothing was sampled.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// CPUs found in `/proc/stat` (at most [`MAX_CPUS`]).
    pub fn cpus(&self) -> usize {
        self.cpus
    }

    /// The watched tasks.
    pub fn tasks(&self) -> &[TaskId] {
        &self.tasks
    }

    /// Samples lost to the ring wrapping.
    pub fn overwritten(&self) -> u64 {
        self.overwritten
    }

    /// The sampling interval, ns.
    pub fn interval_ns(&self) -> u64 {
        self.interval_ns
    }

    /// Indices (oldest = 0) of the last sample at or before `t0` and the first at or after
    /// `t1` (clamped to the series). `None` if the series has fewer than two samples or does
    /// not overlap the interval.
    fn cover(&self, t0_ns: u64, t1_ns: u64) -> Option<(usize, usize)> {
        let n = self.samples.len();
        if n < 2 || t1_ns < t0_ns {
            return None;
        }
        let t = |i: usize| self.get(i).map_or(0, |s| s.t_ns);
        if t(n - 1) < t0_ns || t(0) > t1_ns {
            return None;
        }
        // Binary searches on a time-ordered ring.
        let (mut lo, mut hi) = (0usize, n - 1);
        while lo < hi {
            let mid = (lo + hi).div_ceil(2);
            if t(mid) <= t0_ns {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        let a = lo;
        let (mut lo, mut hi) = (a, n - 1);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if t(mid) >= t1_ns {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        let b = lo.max(a + 1).min(n - 1);
        Some((a.min(b - 1), b))
    }

    /// Steal time (per CPU and in total) between the CLOCK_MONOTONIC instants `t0_ns` and
    /// `t1_ns`, from the last sample at or before `t0_ns` to the first at or after `t1_ns`.
    ///
    /// Resolution: the kernel reports steal in USER_HZ ticks (10 ms at USER_HZ 100), so an
    /// interval shorter than that shows either 0 or a whole tick; read a non-zero value as
    /// "the host stole CPU time around this instant", not as an exact duration.
    pub fn steal_between(&self, t0_ns: u64, t1_ns: u64) -> StealBetween {
        let Some((a, b)) = self.cover(t0_ns, t1_ns) else {
            return StealBetween {
                per_cpu_ns: vec![0; self.cpus],
                ..Default::default()
            };
        };
        let (sa, sb) = (self.get(a).unwrap(), self.get(b).unwrap());
        let per_cpu_ns: Vec<u64> = (0..self.cpus)
            .map(|c| sb.cpus[c].steal.saturating_sub(sa.cpus[c].steal) * self.ns_per_tick)
            .collect();
        StealBetween {
            total_ns: per_cpu_ns.iter().sum(),
            per_cpu_ns,
            covered_ns: (sa.t_ns, sb.t_ns),
        }
    }

    /// Run-queue wait (runnable, not running) of watched task `task` (index into
    /// [`tasks`](Self::tasks)) over the samples covering `t0_ns..t1_ns`, ns. `None` when the
    /// task is not watched, was not readable, or no sample covers the interval. Nanosecond
    /// resolution (the scheduler's own clock).
    pub fn runqueue_wait_between(&self, task: usize, t0_ns: u64, t1_ns: u64) -> Option<u64> {
        if task >= self.tasks.len().min(MAX_TASKS) {
            return None;
        }
        let (a, b) = self.cover(t0_ns, t1_ns)?;
        let (sa, sb) = (self.get(a)?.tasks[task], self.get(b)?.tasks[task]);
        (sa.valid && sb.valid).then(|| sb.wait_ns.saturating_sub(sa.wait_ns))
    }

    /// An upper bound of watched task `task`'s run-queue wait inside `t0_ns..t1_ns`, ns: its
    /// wait from the last sample whose files had all been read by `t0_ns` to the first that
    /// began reading at or after `t1_ns`, so that no wait inside the interval falls outside
    /// (the kernel adds a wait when the task gets the CPU). `None` as for
    /// [`runqueue_wait_between`](Self::runqueue_wait_between), and also when no sample was
    /// clocked at or after `t1_ns`, or none had been read by `t0_ns` in which the task was.
    pub fn runqueue_wait_bound(&self, task: usize, t0_ns: u64, t1_ns: u64) -> Option<u64> {
        if task >= self.tasks.len().min(MAX_TASKS) {
            return None;
        }
        let (mut a, b) = self.cover(t0_ns, t1_ns)?;
        let read_end = |s: &HostSample| s.read_end_ns.max(s.t_ns);
        // A sample delayed between its clock read and its files may have read them after
        // `t0_ns`: step back to one that had finished.
        while read_end(self.get(a)?) > t0_ns {
            a = a.checked_sub(1)?;
        }
        let (sa, sb) = (self.get(a)?, self.get(b)?);
        if sb.t_ns < t1_ns {
            return None;
        }
        let (ta, tb) = (sa.tasks[task], sb.tasks[task]);
        (ta.valid && tb.valid).then(|| tb.wait_ns.saturating_sub(ta.wait_ns))
    }

    /// The cause of a tick that was due at `due_ns` and ran (or gave up) at `ran_ns`, as far as
    /// the counters tell. The rule (a heuristic, documented in docs/performance-matrix.md):
    ///
    /// 1. Steal in the covered interval of at least half the lateness: [`LateCause::Steal`]
    ///    (a vCPU the host did not run; its tasks look runnable to the guest, so this comes
    ///    before the run-queue rules).
    /// 2. `fifo`, the tick late by at least half the throttling stall (`throttle.stall_ns()`,
    ///    50 ms by default), the task's run-queue wait around the tick
    ///    ([`runqueue_wait_bound`](Self::runqueue_wait_bound)) at least as long, and the kernel log not known to be free of throttling
    ///    (`throttle.throttled_since_boot != Some(false)`; read it after the run):
    ///    [`LateCause::Throttling`].
    /// 3. Steal in the covered interval that, widened by one counter tick (its resolution, a
    ///    jiffy), reaches half the lateness: [`LateCause::Steal`] (a 10 ms jiffy names a burst
    ///    of a few ms, not one of a second).
    /// 4. The task's run-queue wait around the tick (the bound, as for rule 2) is at least half
    ///    the lateness: [`LateCause::Preempted`]
    ///    (another task of its priority or above ran; at SCHED_FIFO on a `Dynamic Preempt:
    ///    none` kernel, mostly another task's non-preemptible kernel path).
    /// 5. Otherwise [`LateCause::Unexplained`].
    ///
    /// `task`: index of the late task in [`tasks`](Self::tasks), if watched.
    pub fn attribute(
        &self,
        due_ns: u64,
        ran_ns: u64,
        task: Option<usize>,
        fifo: bool,
        throttle: &RtThrottle,
    ) -> LateCause {
        let late_ns = ran_ns.saturating_sub(due_ns);
        // The bound, not the plain cover: a sample whose files were read late (the sampler
        // held off its CPU, as the loop was) already holds the tick's wait, and the plain
        // cover from it would miss it. Where there is no bound (past the last sample, or
        // before the task's first), the plain cover, as before.
        let wait = task.and_then(|t| {
            self.runqueue_wait_bound(t, due_ns, ran_ns)
                .or_else(|| self.runqueue_wait_between(t, due_ns, ran_ns))
        });
        let steal = self.steal_between(due_ns, ran_ns).total_ns;
        if steal > 0 && steal >= late_ns / 2 {
            return LateCause::Steal { steal_ns: steal };
        }
        if let (true, Some(w), Some(stall)) = (fifo, wait, throttle.stall_ns()) {
            // A throttling stall is long: the tick itself is late by a good part of it, and
            // the task spent it runnable. (The wait alone is not enough: when the sampler is
            // delayed the covering samples span more than the late tick.)
            let possible = throttle.throttled_since_boot != Some(false);
            if possible && late_ns >= stall / 2 && w >= stall / 2 {
                return LateCause::Throttling { wait_ns: w };
            }
        }
        // Any steal, allowing the counter's resolution (a tick more than counted), but no
        // more: a tick of steal does not explain a tick late by a second.
        if steal > 0 && 2 * (steal + self.ns_per_tick) >= late_ns {
            return LateCause::Steal { steal_ns: steal };
        }
        if let Some(w) = wait {
            if late_ns > 0 && w >= late_ns / 2 {
                return LateCause::Preempted { wait_ns: w };
            }
        }
        LateCause::Unexplained
    }

    /// The series as CSV, one row per sample, for checking an attribution by hand (`host.csv`
    /// of a run): `time_s` (the sample's clock read, from `t0_ns`), `read_us` (how long its
    /// files took), `steal_ms` (all CPUs), then `<label>_wait_us` per watched task (its
    /// run-queue wait); counters cumulative from the first sample (a task's from the first it
    /// was read in; empty where it was not).
    pub fn to_csv(&self, t0_ns: u64) -> String {
        use std::fmt::Write as _;
        let tasks = &self.tasks[..self.tasks.len().min(MAX_TASKS)];
        let mut text = String::from("time_s,read_us,steal_ms");
        for t in tasks {
            // A column name other tools take as an identifier (R, attribute access).
            let _ = write!(text, ",{}_wait_us", t.label.replace(['-', ' '], "_"));
        }
        text.push('\n');
        let steal = |s: &HostSample| -> u64 {
            s.cpus[..self.cpus].iter().map(|c| c.steal).sum::<u64>() * self.ns_per_tick
        };
        let Some(first) = self.get(0) else {
            return text;
        };
        let mut wait0: Vec<Option<u64>> = vec![None; tasks.len()];
        for s in (0..self.len()).filter_map(|i| self.get(i)) {
            let _ = write!(
                text,
                "{},{},{}",
                (s.t_ns as i128 - t0_ns as i128) as f64 / 1e9,
                s.read_end_ns.saturating_sub(s.t_ns) as f64 / 1e3,
                steal(s).saturating_sub(steal(first)) as f64 / 1e6
            );
            for (i, w0) in wait0.iter_mut().enumerate() {
                let c = s.tasks[i];
                if c.valid {
                    let base = *w0.get_or_insert(c.wait_ns);
                    let _ = write!(text, ",{}", c.wait_ns.saturating_sub(base) as f64 / 1e3);
                } else {
                    text.push(',');
                }
            }
            text.push('\n');
        }
        text
    }

    /// Totals over the whole series.
    pub fn summary(&self) -> SeriesSummary {
        let n = self.samples.len();
        if n < 2 {
            return SeriesSummary {
                samples: n,
                overwritten: self.overwritten,
                read_errors: self.read_errors,
                tasks_gone: self.tasks_gone,
                ..Default::default()
            };
        }
        let (first, last) = (self.get(0).unwrap(), self.get(n - 1).unwrap());
        let sum = |f: fn(&CpuCounters) -> u64| -> u64 {
            (0..self.cpus)
                .map(|c| f(&last.cpus[c]).saturating_sub(f(&first.cpus[c])) * self.ns_per_tick)
                .sum()
        };
        SeriesSummary {
            span_ns: (first.t_ns, last.t_ns),
            samples: n,
            overwritten: self.overwritten,
            steal: self.steal_between(first.t_ns, last.t_ns),
            iowait_ns: sum(|c| c.iowait),
            irq_ns: sum(|c| c.irq),
            // From the first to the last sample the task's file was read in: a launcher's
            // sampler outlives the children it watches, so its last samples find no task.
            runqueue_wait_ns: self
                .tasks
                .iter()
                .enumerate()
                .take(MAX_TASKS)
                .map(|(i, t)| {
                    let valid = |k: usize| self.get(k).map(|s| s.tasks[i]).filter(|c| c.valid);
                    let w = match ((0..n).find_map(valid), (0..n).rev().find_map(valid)) {
                        (Some(a), Some(b)) => b.wait_ns.saturating_sub(a.wait_ns),
                        _ => 0,
                    };
                    (t.label.clone(), w)
                })
                .collect(),
            read_errors: self.read_errors,
            tasks_gone: self.tasks_gone,
        }
    }
}

/// Why a [`HostSampler`] did not start.
#[derive(Debug)]
pub enum SamplerError {
    /// More tasks than [`MAX_TASKS`].
    TooManyTasks(usize),
    /// A zero interval or capacity.
    Invalid(&'static str),
    /// `/proc/stat` cannot be opened.
    ProcStat(std::io::Error),
    /// The thread could not be spawned.
    Spawn(std::io::Error),
}

impl std::fmt::Display for SamplerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SamplerError::TooManyTasks(n) => {
                write!(
                    f,
                    "{n} tasks to watch; the sampler watches at most {MAX_TASKS}"
                )
            }
            SamplerError::Invalid(what) => write!(f, "host sampler: {what}"),
            SamplerError::ProcStat(e) => write!(f, "cannot open /proc/stat: {e}"),
            SamplerError::Spawn(e) => write!(f, "cannot spawn the host sampler thread: {e}"),
        }
    }
}

impl std::error::Error for SamplerError {}

/// The background sampler. See the module documentation; [`stop`](Self::stop) returns the
/// series.
pub struct HostSampler {
    stop: Arc<AtomicBool>,
    series: Arc<Mutex<HostSeries>>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for HostSampler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HostSampler").finish_non_exhaustive()
    }
}

fn read_into(f: &mut File, buf: &mut Vec<u8>) -> std::io::Result<()> {
    buf.clear();
    f.seek(SeekFrom::Start(0))?;
    f.read_to_end(buf)?;
    Ok(())
}

impl HostSampler {
    /// Starts the sampler thread (named `host-sampler`, SCHED_OTHER even when started from a
    /// SCHED_FIFO thread, nice -10 when permitted, sleeping on an absolute grid between
    /// samples). Takes one sample
    /// before returning, so a series always starts before the caller's run.
    pub fn start(config: SamplerConfig) -> Result<HostSampler, SamplerError> {
        if config.tasks.len() > MAX_TASKS {
            return Err(SamplerError::TooManyTasks(config.tasks.len()));
        }
        if config.interval_ns == 0 {
            return Err(SamplerError::Invalid("interval must be positive"));
        }
        if config.capacity < 2 {
            return Err(SamplerError::Invalid("capacity must be at least 2"));
        }
        let mut stat = File::open("/proc/stat").map_err(SamplerError::ProcStat)?;
        let mut series = HostSeries {
            samples: Vec::with_capacity(config.capacity),
            head: 0,
            overwritten: 0,
            capacity: config.capacity,
            cpus: 0,
            tasks: config.tasks.clone(),
            ns_per_tick: 1_000_000_000 / clock_ticks_per_s(),
            interval_ns: config.phase.map_or(config.interval_ns, |q| q.interval_ns()),
            read_errors: 0,
            tasks_gone: 0,
        };
        let mut task_files: Vec<Option<File>> = config
            .tasks
            .iter()
            .map(|t| File::open(t.schedstat_path()).ok())
            .collect();
        let mut buf = Vec::with_capacity(8192);
        let mut sample_once = move |series: &mut HostSeries| {
            let mut s = HostSample {
                t_ns: monotonic_ns(),
                ..Default::default()
            };
            match read_into(&mut stat, &mut buf) {
                Ok(()) => {
                    let n = parse_proc_stat(&String::from_utf8_lossy(&buf), &mut s.cpus);
                    series.cpus = n.min(MAX_CPUS);
                }
                Err(_) => series.read_errors += 1,
            }
            for (i, file) in task_files.iter_mut().enumerate() {
                if let Some(f) = file {
                    match read_into(f, &mut buf) {
                        Ok(()) => s.tasks[i] = parse_schedstat(&String::from_utf8_lossy(&buf)),
                        // An exited thread's file reads ESRCH from then on.
                        Err(e) if e.raw_os_error() == Some(libc::ESRCH) => {
                            series.tasks_gone += 1;
                            *file = None;
                        }
                        Err(_) => series.read_errors += 1,
                    }
                }
            }
            s.read_end_ns = monotonic_ns();
            series.push(s);
        };
        sample_once(&mut series);
        let series = Arc::new(Mutex::new(series));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (series, stop) = (series.clone(), stop.clone());
            let interval = config.interval_ns;
            let phase = config.phase;
            let cpus = config.cpus.clone();
            std::thread::Builder::new()
                .name("host-sampler".into())
                .spawn(move || {
                    let _ = crate::rt::demote_current_thread();
                    if let Some(cpus) = cpus {
                        let _ = crate::rt::set_current_affinity(&cpus);
                    }
                    // SCHED_OTHER but favoured over nice-0 load (root only; ignored otherwise),
                    // so the samples stay close to their grid beside CPU hogs.
                    // SAFETY: plain syscall on this thread.
                    unsafe {
                        libc::setpriority(libc::PRIO_PROCESS, current_tid() as libc::id_t, -10);
                    }
                    let mut next = match phase {
                        Some(q) => q.next_after(monotonic_ns()),
                        None => monotonic_ns() + interval,
                    };
                    while !stop.load(Ordering::Relaxed) {
                        sleep_until_ns(next);
                        let now = monotonic_ns();
                        if let Some(q) = phase {
                            // The next slot after now: a suspension skips the lost ones.
                            next = q.next_after(now.max(next));
                        } else {
                            next += interval;
                            if next < now {
                                // Fell behind (suspended): keep the grid, skip the lost slots.
                                next = now + interval - (now - next) % interval;
                            }
                        }
                        let mut g = series.lock().unwrap_or_else(|e| e.into_inner());
                        sample_once(&mut g);
                    }
                })
                .map_err(SamplerError::Spawn)?
        };
        Ok(HostSampler {
            stop,
            series,
            thread: Some(thread),
        })
    }

    /// A copy of the series so far (the sampler keeps running).
    pub fn snapshot(&self) -> HostSeries {
        self.series
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Stops the thread (within one interval) and returns the series, with one last sample.
    pub fn stop(mut self) -> HostSeries {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let g = self.series.lock().unwrap_or_else(|e| e.into_inner());
        g.clone()
    }
}

impl Drop for HostSampler {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

// ---- preemption model ---------------------------------------------------------------------

/// The kernel's preemption model.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Preemption {
    /// `none`, `voluntary`, `full`, `lazy`, `rt` or `unknown`.
    pub model: String,
    /// Whether the model can be changed at boot or run time (`PREEMPT_DYNAMIC`).
    pub dynamic: bool,
    /// Where the model was read: `debugfs`, `kmsg`, `boot-config`, `uname` or `none`.
    pub source: String,
    /// `uname -v` (the kernel's build string).
    pub version: String,
}

impl Preemption {
    /// What the model means for the figures, in one sentence.
    pub fn meaning(&self) -> &'static str {
        match self.model.as_str() {
            "none" => {
                "no kernel preemption: a SCHED_FIFO task waits until the running task leaves the \
                 kernel, so millisecond kernel paths (page faults, I/O) delay the loop"
            }
            "voluntary" => {
                "kernel preemption only at explicit points: ms-long kernel paths delay the loop"
            }
            "full" | "lazy" => {
                "preemptible kernel: a SCHED_FIFO task preempts kernel code of other tasks"
            }
            "rt" => "PREEMPT_RT: fully preemptible kernel with threaded interrupts",
            _ => "unknown preemption model",
        }
    }
}

/// Parses the active mode of `/sys/kernel/debug/sched/preempt` (`none (voluntary) full`).
///
/// ```
/// use runtime::host::parse_debugfs_preempt;
/// assert_eq!(parse_debugfs_preempt("none voluntary (full) lazy\n"), Some("full".into()));
/// assert_eq!(parse_debugfs_preempt("(none) voluntary full"), Some("none".into()));
/// assert_eq!(parse_debugfs_preempt("full"), None);
/// ```
pub fn parse_debugfs_preempt(text: &str) -> Option<String> {
    let a = text.find('(')?;
    let b = text[a..].find(')')? + a;
    Some(text[a + 1..b].trim().to_string()).filter(|s| !s.is_empty())
}

/// The mode of a `Dynamic Preempt: <mode>` kernel log line.
///
/// ```
/// use runtime::host::parse_kmsg_preempt;
/// assert_eq!(parse_kmsg_preempt("6,60,255059,-;Dynamic Preempt: none"), Some("none".into()));
/// assert_eq!(parse_kmsg_preempt("[    0.255] Dynamic Preempt: voluntary"), Some("voluntary".into()));
/// assert_eq!(parse_kmsg_preempt("rcu: Preemptible hierarchical RCU"), None);
/// ```
pub fn parse_kmsg_preempt(line: &str) -> Option<String> {
    let i = line.find("Dynamic Preempt:")?;
    line[i + "Dynamic Preempt:".len()..]
        .split_whitespace()
        .next()
        .map(str::to_string)
}

/// The model from `uname -v`: `(model, dynamic)`. Without PREEMPT_DYNAMIC, `PREEMPT_RT` means
/// rt and `PREEMPT` full; a dynamic kernel's active mode is not in the string (`unknown`).
///
/// ```
/// use runtime::host::parse_uname_preempt;
/// assert_eq!(parse_uname_preempt("#1 SMP PREEMPT_DYNAMIC @0"), ("unknown".into(), true));
/// assert_eq!(parse_uname_preempt("#1 SMP PREEMPT_RT Tue"), ("rt".into(), false));
/// assert_eq!(parse_uname_preempt("#1 SMP PREEMPT Debian"), ("full".into(), false));
/// assert_eq!(parse_uname_preempt("#1 SMP Debian 6.1"), ("unknown".into(), false));
/// ```
pub fn parse_uname_preempt(version: &str) -> (String, bool) {
    let words: Vec<&str> = version.split_whitespace().collect();
    let dynamic = words.contains(&"PREEMPT_DYNAMIC");
    let model = if words.contains(&"PREEMPT_RT") {
        "rt"
    } else if dynamic {
        "unknown"
    } else if words.contains(&"PREEMPT") {
        "full"
    } else {
        // Neither string: none or voluntary, the build does not say which.
        "unknown"
    };
    (model.to_string(), dynamic)
}

/// The model from a kernel build configuration (`/boot/config-<release>`).
///
/// ```
/// use runtime::host::parse_kconfig_preempt;
/// let c = "CONFIG_PREEMPT_NONE=y\n# CONFIG_PREEMPT is not set\nCONFIG_PREEMPT_DYNAMIC=y\n";
/// assert_eq!(parse_kconfig_preempt(c), Some(("none".into(), true)));
/// assert_eq!(parse_kconfig_preempt("CONFIG_PREEMPT_RT=y\n"), Some(("rt".into(), false)));
/// assert_eq!(parse_kconfig_preempt("CONFIG_X=y\n"), None);
/// ```
pub fn parse_kconfig_preempt(config: &str) -> Option<(String, bool)> {
    let set = |k: &str| config.lines().any(|l| l.trim() == format!("{k}=y"));
    let dynamic = set("CONFIG_PREEMPT_DYNAMIC");
    let model = if set("CONFIG_PREEMPT_RT") {
        "rt"
    } else if set("CONFIG_PREEMPT_LAZY") {
        "lazy"
    } else if set("CONFIG_PREEMPT") {
        "full"
    } else if set("CONFIG_PREEMPT_VOLUNTARY") {
        "voluntary"
    } else if set("CONFIG_PREEMPT_NONE") {
        "none"
    } else {
        return None;
    };
    Some((model.to_string(), dynamic))
}

fn uname_version() -> String {
    // SAFETY: utsname is plain data; uname fills it.
    let mut u: libc::utsname = unsafe { core::mem::zeroed() };
    if unsafe { libc::uname(&mut u) } != 0 {
        return String::new();
    }
    let field = |f: &[libc::c_char]| {
        let bytes: Vec<u8> = f
            .iter()
            .take_while(|&&c| c != 0)
            .map(|&c| c as u8)
            .collect();
        String::from_utf8_lossy(&bytes).into_owned()
    };
    field(&u.version)
}

fn uname_release() -> String {
    // SAFETY: as above.
    let mut u: libc::utsname = unsafe { core::mem::zeroed() };
    if unsafe { libc::uname(&mut u) } != 0 {
        return String::new();
    }
    let bytes: Vec<u8> = u
        .release
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Kernel log lines containing `needle`, read from `/dev/kmsg` without blocking (needs root or
/// `CAP_SYSLOG` when `dmesg_restrict` is set; empty when unreadable). Only the log still in
/// the kernel's ring buffer is seen.
pub fn kmsg_lines_containing(needle: &str) -> Vec<String> {
    use std::os::unix::fs::OpenOptionsExt;
    let Ok(mut f) = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open("/dev/kmsg")
    else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut buf = vec![0u8; 8192];
    // Each read returns one record; EAGAIN at the end, EPIPE when a record was overwritten.
    for _ in 0..100_000 {
        match f.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                let line = String::from_utf8_lossy(&buf[..n]);
                if line.contains(needle) {
                    out.push(line.trim_end().to_string());
                }
            }
            Err(e) if e.raw_os_error() == Some(libc::EPIPE) => continue,
            Err(_) => break,
        }
    }
    out
}

/// The kernel's preemption model: `/sys/kernel/debug/sched/preempt` (debugfs mounted), else
/// the boot log's `Dynamic Preempt:` line (`/dev/kmsg`), else `/boot/config-<release>`, else
/// `uname -v`, else `unknown`.
pub fn preemption() -> Preemption {
    let version = uname_version();
    let (uname_model, uname_dynamic) = parse_uname_preempt(&version);
    let mk = |model: String, dynamic: bool, source: &str| Preemption {
        model,
        dynamic,
        source: source.to_string(),
        version: version.clone(),
    };
    if let Some(m) = std::fs::read_to_string("/sys/kernel/debug/sched/preempt")
        .ok()
        .and_then(|t| parse_debugfs_preempt(&t))
    {
        return mk(m, true, "debugfs");
    }
    if let Some(m) = kmsg_lines_containing("Dynamic Preempt:")
        .last()
        .and_then(|l| parse_kmsg_preempt(l))
    {
        return mk(m, true, "kmsg");
    }
    if let Some((m, d)) = std::fs::read_to_string(format!("/boot/config-{}", uname_release()))
        .ok()
        .and_then(|t| parse_kconfig_preempt(&t))
    {
        return mk(m, d, "boot-config");
    }
    if uname_model != "unknown" || uname_dynamic {
        return mk(uname_model, uname_dynamic, "uname");
    }
    mk("unknown".into(), false, "none")
}

// ---- RT throttling ------------------------------------------------------------------------

/// The kernel's RT throttling budget: SCHED_FIFO/RR tasks of a CPU may run `rt_runtime_us` of
/// every `rt_period_us`; then they are not run for the rest of the period (a stall of
/// `period - runtime`, 50 ms by default).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtThrottle {
    /// `/proc/sys/kernel/sched_rt_runtime_us` (-1: throttling disabled; `None`: unreadable).
    pub rt_runtime_us: Option<i64>,
    /// `/proc/sys/kernel/sched_rt_period_us`.
    pub rt_period_us: Option<i64>,
    /// Whether the kernel log holds `sched: RT throttling activated` (printed once per boot,
    /// the first time it throttles); `None` when the log is unreadable.
    pub throttled_since_boot: Option<bool>,
}

impl RtThrottle {
    /// Reads the sysctls and the kernel log.
    pub fn read() -> RtThrottle {
        let num = |p: &str| {
            std::fs::read_to_string(p)
                .ok()
                .and_then(|t| t.trim().parse::<i64>().ok())
        };
        let readable = std::fs::File::open("/dev/kmsg").is_ok();
        RtThrottle {
            rt_runtime_us: num("/proc/sys/kernel/sched_rt_runtime_us"),
            rt_period_us: num("/proc/sys/kernel/sched_rt_period_us"),
            throttled_since_boot: readable
                .then(|| !kmsg_lines_containing("RT throttling activated").is_empty()),
        }
    }

    /// Whether RT throttling is on (runtime not -1 and below the period).
    pub fn enabled(&self) -> bool {
        match (self.rt_runtime_us, self.rt_period_us) {
            (Some(r), Some(p)) => r >= 0 && r < p,
            _ => false,
        }
    }

    /// The stall a throttled CPU's RT tasks see once per period: `period - runtime`, ns.
    pub fn stall_ns(&self) -> Option<u64> {
        match (self.rt_runtime_us, self.rt_period_us) {
            (Some(r), Some(p)) if r >= 0 && r < p => Some((p - r) as u64 * 1_000),
            _ => None,
        }
    }

    /// The share of each period RT tasks may use (0.95 by default; 1.0 when disabled).
    pub fn budget_fraction(&self) -> f64 {
        match (self.rt_runtime_us, self.rt_period_us) {
            (Some(r), Some(p)) if r >= 0 && p > 0 => r as f64 / p as f64,
            _ => 1.0,
        }
    }
}

/// Everything a run records about the machine (`runtime.host` in summary.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostFacts {
    /// The kernel's preemption model.
    pub preempt: Preemption,
    /// The RT throttling budget.
    pub rt_throttle: RtThrottle,
    /// Whether this process may use SCHED_FIFO, and why.
    pub fifo: crate::rt::FifoPermission,
    /// Online CPUs.
    pub cpus: usize,
    /// The kernel release (`/proc/sys/kernel/osrelease`): figures are the machine's, and a
    /// VM's kernel can change under the same name. Empty where it cannot be read.
    #[serde(default)]
    pub kernel: String,
    /// The kernel's DAMON monitors (`kdamond` threads): on this project's VM one samples the
    /// physical memory every 500 ms (512 ms at HZ 250) for proactive reclaim and holds the CPU
    /// it runs on for ~0.2-0.7 ms each time on a kernel without preemption (traced 2026-12-25:
    /// `kdamond.0` before the stall probe, at SCHED_FIFO 99, every 512 ms); a loop thread woken
    /// then waits behind it.
    #[serde(default)]
    pub damon: Vec<Kdamond>,
}

/// One DAMON monitor as `/sys/kernel/mm/damon/admin/kdamonds/<n>` shows it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Kdamond {
    /// `on` or `off`.
    pub state: String,
    /// Its thread (`kdamond.<n>`; absent when off).
    pub pid: Option<u32>,
    /// The first context's address space (`paddr`: physical memory, `vaddr`: processes).
    pub operations: String,
    /// The first context's sampling interval, us.
    pub sample_us: Option<u64>,
}

/// The DAMON monitors under `root` (`/sys/kernel/mm/damon/admin` on a live system): none
/// where DAMON is not built in or not configured.
pub fn read_damon(root: &std::path::Path) -> Vec<Kdamond> {
    let read = |p: std::path::PathBuf| {
        std::fs::read_to_string(p)
            .map(|t| t.trim().to_string())
            .unwrap_or_default()
    };
    let dir = root.join("kdamonds");
    let n: usize = read(dir.join("nr_kdamonds")).parse().unwrap_or(0);
    // The count comes from the kernel; bounded anyway.
    (0..n.min(16))
        .map(|i| {
            let k = dir.join(i.to_string());
            let ctx = k.join("contexts/0");
            Kdamond {
                state: read(k.join("state")),
                pid: read(k.join("pid")).parse().ok().filter(|&p| p > 0),
                operations: read(ctx.join("operations")),
                sample_us: read(ctx.join("monitoring_attrs/intervals/sample_us"))
                    .parse()
                    .ok(),
            }
        })
        .collect()
}

impl HostFacts {
    /// Reads every fact (a few ms: run it before or after the cyclic part, never in it).
    pub fn read() -> HostFacts {
        HostFacts {
            preempt: preemption(),
            rt_throttle: RtThrottle::read(),
            fifo: crate::rt::fifo_permission(),
            cpus: crate::rt::core_count(),
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .map(|r| r.trim().to_string())
                .unwrap_or_default(),
            damon: read_damon(std::path::Path::new("/sys/kernel/mm/damon/admin")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damon_monitors_are_read_from_sysfs() {
        let root = std::env::temp_dir().join(format!("damon-{}", std::process::id()));
        let k = root.join("kdamonds/0");
        let ctx = k.join("contexts/0/monitoring_attrs/intervals");
        std::fs::create_dir_all(&ctx).unwrap();
        let put = |p: std::path::PathBuf, v: &str| std::fs::write(p, v).unwrap();
        put(root.join("kdamonds/nr_kdamonds"), "2\n");
        put(k.join("state"), "on\n");
        put(k.join("pid"), "350\n");
        put(k.join("contexts/0/operations"), "paddr\n");
        put(ctx.join("sample_us"), "500000\n");
        let found = read_damon(&root);
        // The second monitor's directory is missing: reported empty, not an error.
        assert_eq!(found.len(), 2);
        assert_eq!(
            found[0],
            Kdamond {
                state: "on".into(),
                pid: Some(350),
                operations: "paddr".into(),
                sample_us: Some(500_000),
            }
        );
        assert_eq!((found[1].state.as_str(), found[1].pid), ("", None));
        assert!(read_damon(&root.join("absent")).is_empty());
        std::fs::remove_dir_all(&root).unwrap();
    }

    fn sample(t_ns: u64, steal: [u64; 2], wait_ns: u64) -> HostSample {
        let mut s = HostSample {
            t_ns,
            ..Default::default()
        };
        s.cpus[0].steal = steal[0];
        s.cpus[1].steal = steal[1];
        s.tasks[0] = TaskCounters {
            run_ns: 0,
            wait_ns,
            valid: true,
        };
        s
    }

    #[test]
    fn the_wait_bound_starts_at_a_sample_read_before_the_interval() {
        let ms = 1_000_000;
        let mut late_read = sample(10 * ms, [0, 0], 500_000);
        // Clocked at 10 ms, its files read at 12 ms, after a wake-up that waited 0.5 ms.
        late_read.read_end_ns = 12 * ms;
        let s = HostSeries::from_samples(
            vec![
                sample(0, [0, 0], 0),
                sample(5 * ms, [0, 0], 0),
                late_read,
                sample(15 * ms, [0, 0], 600_000),
                sample(20 * ms, [0, 0], 600_000),
            ],
            2,
            vec![TaskId::process("plant", 1)],
            10 * ms,
        );
        // The plain cover starts at the 10 ms sample and misses the 0.5 ms.
        assert_eq!(s.runqueue_wait_between(0, 11 * ms, 14 * ms), Some(100_000));
        // The bound steps back to the 5 ms sample, read by then.
        assert_eq!(s.runqueue_wait_bound(0, 11 * ms, 14 * ms), Some(600_000));
        // Read by 12 ms: from 12 ms on, the 10 ms sample starts the bound.
        assert_eq!(s.runqueue_wait_bound(0, 12 * ms, 14 * ms), Some(100_000));
        // Past the last sample: not covered, no bound.
        assert_eq!(s.runqueue_wait_bound(0, 18 * ms, 21 * ms), None);
        // Before the first sample finished reading: no bound either.
        let mut first = sample(0, [0, 0], 0);
        first.read_end_ns = 2 * ms;
        let s = HostSeries::from_samples(
            vec![first, sample(5 * ms, [0, 0], 7)],
            2,
            vec![TaskId::process("plant", 1)],
            10 * ms,
        );
        assert_eq!(s.runqueue_wait_bound(0, ms, 3 * ms), None);
        assert_eq!(s.runqueue_wait_bound(0, 2 * ms, 3 * ms), Some(7));
        // An unwatched task has no bound.
        assert_eq!(s.runqueue_wait_bound(1, 2 * ms, 3 * ms), None);
    }

    #[test]
    fn a_task_read_in_only_some_samples_counts_from_its_first_to_its_last() {
        let ms = 1_000_000;
        let gone = |t_ns, steal| {
            let mut s = sample(t_ns, steal, 0);
            s.tasks[0].valid = false;
            s
        };
        let mut read = sample(10 * ms, [5, 7], 2 * ms);
        read.read_end_ns = 10 * ms + 25_000;
        let s = HostSeries::from_samples(
            vec![
                gone(5 * ms, [5, 7]),
                read,
                sample(15 * ms, [5, 8], 2 * ms + 300_500),
                gone(20 * ms, [5, 8]),
            ],
            2,
            vec![TaskId::process("plant", 1)],
            10 * ms,
        );
        // Not started at the first sample, exited before the last: 300.5 us between.
        assert_eq!(
            s.summary().runqueue_wait_ns,
            vec![("plant".into(), 300_500)]
        );
        assert_eq!(
            s.to_csv(10 * ms),
            "time_s,read_us,steal_ms,plant_wait_us\n\
             -0.005,0,0,\n\
             0,25,0,0\n\
             0.005,0,10,300.5\n\
             0.01,0,10,\n"
        );
    }

    fn series() -> HostSeries {
        // Samples every 5 ms; steal: cpu1 +1 tick between 10 and 15 ms; task wait +30 ms
        // between 20 and 25 ms (a throttled FIFO task), +1 ms between 30 and 35 ms.
        let ms = 1_000_000;
        HostSeries::from_samples(
            vec![
                sample(0, [5, 7], 0),
                sample(5 * ms, [5, 7], 0),
                sample(10 * ms, [5, 7], 10),
                sample(15 * ms, [5, 8], 10),
                sample(20 * ms, [5, 8], 20),
                sample(25 * ms, [5, 8], 30 * ms),
                sample(30 * ms, [5, 8], 30 * ms),
                sample(35 * ms, [5, 8], 31 * ms),
            ],
            2,
            vec![TaskId::process("plant", 1)],
            10 * ms,
        )
    }

    #[test]
    fn steal_between_uses_the_covering_samples() {
        let s = series();
        let ms = 1_000_000;
        let st = s.steal_between(11 * ms, 12 * ms);
        assert_eq!(st.covered_ns, (10 * ms, 15 * ms));
        assert_eq!(st.per_cpu_ns, vec![0, 10 * ms]);
        assert_eq!(st.total_ns, 10 * ms);
        assert_eq!(s.steal_between(16 * ms, 19 * ms).total_ns, 0);
        // Exactly on samples.
        assert_eq!(s.steal_between(10 * ms, 15 * ms).total_ns, 10 * ms);
        assert_eq!(s.steal_between(15 * ms, 20 * ms).total_ns, 0);
        // The whole series and beyond it.
        assert_eq!(s.steal_between(0, u64::MAX).total_ns, 10 * ms);
        assert_eq!(s.steal_between(40 * ms, 50 * ms).covered_ns, (0, 0));
        assert_eq!(s.summary().steal.total_ns, 10 * ms);
        assert_eq!(
            s.summary().runqueue_wait_ns,
            vec![("plant".into(), 31 * ms)]
        );
    }

    #[test]
    fn late_ticks_are_attributed() {
        let s = series();
        let ms = 1_000_000;
        let throttle = RtThrottle {
            rt_runtime_us: Some(950_000),
            rt_period_us: Some(1_000_000),
            throttled_since_boot: None,
        };
        assert_eq!(throttle.stall_ns(), Some(50 * ms));
        assert!(throttle.enabled());
        let c = s.attribute(20 * ms + 1, 25 * ms, Some(0), true, &throttle);
        assert_eq!(
            c.as_str(),
            "preempted",
            "wait 30 ms, but the tick is 5 ms late: not a stall"
        );
        // A stall: 30 ms of run-queue wait in a tick 30 ms late, at SCHED_FIFO.
        let throttled = HostSeries::from_samples(
            vec![sample(0, [0, 0], 0), sample(40 * ms, [0, 0], 30 * ms)],
            2,
            vec![TaskId::process("plant", 1)],
            10 * ms,
        );
        let c = throttled.attribute(5 * ms, 35 * ms, Some(0), true, &throttle);
        assert_eq!(c.as_str(), "throttling");
        // Same wait at SCHED_OTHER: preempted, not throttled.
        let c = throttled.attribute(5 * ms, 35 * ms, Some(0), false, &throttle);
        assert_eq!(c.as_str(), "preempted");
        // A short late tick inside a long covering interval is not throttling.
        let c = throttled.attribute(20 * ms, 21 * ms, Some(0), true, &throttle);
        assert_eq!(c.as_str(), "preempted");
        // The kernel log has no throttling since boot: it was not throttling.
        let never = RtThrottle {
            throttled_since_boot: Some(false),
            ..throttle.clone()
        };
        let c = throttled.attribute(5 * ms, 35 * ms, Some(0), true, &never);
        assert_eq!(c.as_str(), "preempted");
        // A stall covered by as much steal: the host, even at SCHED_FIFO.
        let stolen = HostSeries::from_samples(
            vec![sample(0, [0, 0], 0), sample(40 * ms, [3, 0], 30 * ms)],
            2,
            vec![TaskId::process("plant", 1)],
            10 * ms,
        );
        let c = stolen.attribute(5 * ms, 35 * ms, Some(0), true, &throttle);
        assert_eq!(c, LateCause::Steal { steal_ns: 30 * ms });
        // Steal, and nothing.
        assert_eq!(
            s.attribute(11 * ms, 12 * ms, Some(0), true, &throttle),
            LateCause::Steal { steal_ns: 10 * ms }
        );
        assert_eq!(
            s.attribute(16 * ms, 17 * ms, Some(0), false, &throttle),
            LateCause::Unexplained
        );
        // 1 ms of wait for a 3 ms late tick: not enough to blame preemption.
        assert_eq!(
            s.attribute(31 * ms, 34 * ms, Some(0), false, &throttle),
            LateCause::Unexplained
        );
        // A sample clocked before the tick whose files were read after it (the sampler held
        // off its CPU as the loop was, 2026-12-25 at 10 kHz): it already holds the tick's
        // 0.5 ms wait, which the covering interval from it would miss.
        let mut held = sample(10 * ms, [0, 0], 500_000);
        held.read_end_ns = 12 * ms;
        let delayed = HostSeries::from_samples(
            vec![
                sample(5 * ms, [0, 0], 0),
                held,
                sample(15 * ms, [0, 0], 500_000),
            ],
            2,
            vec![TaskId::process("plant", 1)],
            10 * ms,
        );
        assert_eq!(
            delayed.attribute(11 * ms, 11 * ms + 600_000, Some(0), true, &throttle),
            LateCause::Preempted { wait_ns: 500_000 }
        );
        assert!(!LateCause::Unexplained.explained());
        let disabled = RtThrottle {
            rt_runtime_us: Some(-1),
            ..throttle
        };
        assert!(!disabled.enabled() && disabled.stall_ns().is_none());
        assert_eq!(disabled.budget_fraction(), 1.0);
    }

    #[test]
    fn ring_overwrites_the_oldest() {
        let mut s = HostSeries::from_samples(Vec::new(), 1, Vec::new(), 1);
        s.capacity = 3;
        for t in 1..=5u64 {
            s.push(HostSample {
                t_ns: t,
                ..Default::default()
            });
        }
        assert_eq!(s.len(), 3);
        assert_eq!(s.overwritten(), 2);
        let ts: Vec<u64> = (0..3).map(|i| s.get(i).unwrap().t_ns).collect();
        assert_eq!(ts, [3, 4, 5]);
        assert_eq!(s.cover(3, 5), Some((0, 2)));
        assert_eq!(s.cover(4, 4), Some((1, 2)));
    }

    #[test]
    fn sampler_records_this_machine() {
        let cpu = crate::rt::current_affinity()[0];
        let sampler = HostSampler::start(SamplerConfig {
            interval_ns: 1_000_000,
            capacity: 1000,
            tasks: vec![TaskId::current("test")],
            cpus: Some(vec![cpu]),
            phase: None,
        })
        .unwrap();
        let t0 = monotonic_ns();
        // Some CPU work and a sleep.
        let mut x = 0u64;
        while monotonic_ns() < t0 + 20_000_000 {
            x = x.wrapping_add(1);
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
        // Samples were taken by now, so the thread has pinned itself.
        // The sampler thread runs where it was told (another test's may run beside it).
        let pinned = std::fs::read_dir("/proc/self/task").unwrap().any(|t| {
            let dir = t.unwrap().path();
            let comm = std::fs::read_to_string(dir.join("comm")).unwrap_or_default();
            let status = std::fs::read_to_string(dir.join("status")).unwrap_or_default();
            comm.trim() == "host-sampler"
                && status.lines().any(|l| {
                    l.split_whitespace().collect::<Vec<_>>()
                        == ["Cpus_allowed_list:", cpu.to_string().as_str()]
                })
        });
        assert!(pinned, "no host-sampler thread pinned to CPU {cpu}");
        let series = sampler.stop();
        assert!(x > 0);
        assert!(series.len() >= 2, "{}", series.len());
        assert!(series.cpus() >= 1);
        assert_eq!(series.overwritten(), 0);
        for i in 1..series.len() {
            assert!(series.get(i).unwrap().t_ns > series.get(i - 1).unwrap().t_ns);
        }
        assert!(series.get(0).unwrap().tasks[0].valid);
        let sum = series.summary();
        assert_eq!(sum.samples, series.len());
        assert_eq!(sum.steal.per_cpu_ns.len(), series.cpus());
        // One entry per `cpuN` line, not the aggregate's user time taken for a CPU number.
        let per_cpu_lines = std::fs::read_to_string("/proc/stat")
            .unwrap()
            .lines()
            .filter(|l| l.len() > 3 && l.starts_with("cpu") && l.as_bytes()[3].is_ascii_digit())
            .count();
        assert_eq!(series.cpus(), per_cpu_lines.min(MAX_CPUS));
        assert_eq!((sum.read_errors, sum.tasks_gone), (0, 0), "{sum:?}");
        assert!(series
            .runqueue_wait_between(0, t0, monotonic_ns())
            .is_some());
        assert!(series
            .runqueue_wait_between(1, t0, monotonic_ns())
            .is_none());
        assert!(HostSampler::start(SamplerConfig {
            tasks: vec![TaskId::current("x"); MAX_TASKS + 1],
            ..Default::default()
        })
        .is_err());
    }

    /// A watched thread that exits is counted once as gone and read no more; /proc/stat's
    /// reads are not failures because of it.
    #[test]
    fn a_watched_thread_that_exits_is_counted_gone_once() {
        let (tx, rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
        let worker = std::thread::spawn(move || {
            tx.send(TaskId::current("worker")).unwrap();
            let _ = stop_rx.recv();
        });
        let task = rx.recv().unwrap();
        let sampler = HostSampler::start(SamplerConfig {
            interval_ns: 1_000_000,
            capacity: 1000,
            tasks: vec![task],
            cpus: None,
            phase: None,
        })
        .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(10));
        stop_tx.send(()).unwrap();
        worker.join().unwrap();
        // The kernel lists an exited thread a little longer: wait until it no longer does.
        let gone = |s: &HostSeries| s.summary().tasks_gone == 1;
        let t0 = monotonic_ns();
        while !gone(&sampler.snapshot()) && monotonic_ns() < t0 + 60_000_000_000 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
        let series = sampler.stop();
        let sum = series.summary();
        assert_eq!((sum.tasks_gone, sum.read_errors), (1, 0), "{sum:?}");
        assert!(series.get(0).unwrap().tasks[0].valid);
        assert!(!series.get(series.len() - 1).unwrap().tasks[0].valid);
    }

    /// With a phase the samples fall at it (a sleep never returns early; the margin before the
    /// next tick, 37.5 ms, is far more than a late wake-up here) and the series reports the
    /// phase's interval.
    #[test]
    fn a_phased_sampler_samples_between_ticks() {
        let period = 100_000_000;
        let q = QuietPhase::new(period, 0, period);
        assert_eq!(q.offset_ns(), 62_500_000);
        let sampler = HostSampler::start(SamplerConfig {
            interval_ns: 1_000_000,
            phase: Some(q),
            ..Default::default()
        })
        .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(320));
        let series = sampler.stop();
        assert_eq!(series.interval_ns(), period);
        // The first sample is the one taken at start, off the grid.
        assert!(series.len() >= 3, "{}", series.len());
        for i in 1..series.len() {
            let phase = series.get(i).unwrap().t_ns % period;
            assert!(
                phase >= q.offset_ns(),
                "sample {i} at {phase} ns after its tick"
            );
        }
    }

    #[test]
    fn facts_of_this_machine_serialize() {
        let f = HostFacts::read();
        assert!(!f.preempt.model.is_empty() && !f.preempt.source.is_empty());
        assert!(!f.preempt.meaning().is_empty());
        let j = serde_json::to_string(&f).unwrap();
        assert!(
            j.contains("\"preempt\"") && j.contains("rt_runtime_us"),
            "{j}"
        );
    }
}
