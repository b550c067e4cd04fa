//! Keeps the loop's CPUs out of the halted idle state while a real-time run lasts.
//!
//! Why: a loop that sleeps between its ticks leaves its CPU idle most of the period. An idle
//! vCPU halts (HLT, a VM exit) and the host may give the physical CPU to someone else, so the
//! next tick waits for it and runs slower for a while after (consistent with what was
//! measured, not traced: the quiet loop ran faster beside a CPU hog on its own CPU than alone;
//! every hop's p99 is about twice the hogs' when quiet).
//!
//! Two remedies, the usual ones of a real-time Linux box, each held for the run and released
//! after it:
//! - [`CpuLatency`], on by default: a CPU latency QoS request of 0 us on `/dev/cpu_dma_latency`
//!   (the kernel's PM QoS interface; what cyclictest holds). Every cpuidle governor (menu,
//!   teo, ladder, haltpoll) then picks the polling state, so an idle CPU spins in the kernel's
//!   idle loop with `need_resched` watched: a wake-up needs no IPI and no VM entry, and any
//!   runnable task, of any policy, runs at once, so it takes no CPU time from anyone. It needs
//!   a cpuidle driver: without one (a plain HLT, as on this project's earlier VM) it changes
//!   nothing. [`CpuIdle`] says which, and [`IdleCounters`] show what the idle loop did.
//!   Measured on this VM (2 vCPU AMD EPYC, Firecracker, `cpuidle_haltpoll.force=1
//!   haltpoll.guest_halt_poll_ns=0`: without a request the governor halts at once):
//!   `bench loop` quiet, 3 rounds interleaved with and without, round trip p99 27.8-34.0 us
//!   against 56.7-112.2 (README, "Keeping the loop's CPUs awake").
//! - [`KeepAwake`], off by default: one spinner thread per loop CPU (beside the request, which
//!   [`PollingIdle`] holds or not on its own), pinned,
//!   at SCHED_OTHER nice 19. The loop's SCHED_FIFO threads preempt it at once (it never enters
//!   the kernel, so even `preempt=none` does not delay that), a nice-0 thread gets 98.5 % of
//!   the CPU beside it (weights 1024 and 15), and it keeps even a CPU with no cpuidle driver
//!   from halting. Not SCHED_IDLE: the kernel counts a CPU that runs only SCHED_IDLE tasks as
//!   idle when it places a waking task (`sched_idle_cpu`), so SCHED_OTHER wake-ups land on the
//!   loop's CPU; a SCHED_IDLE spinner moved the round trip p50 from 30-38 us to 19-21 but not
//!   the p99 (49-82 against 50-86; that draw is the likely reason, not traced). It spins on a
//!   plain load, never `PAUSE`: a hypervisor with pause-loop exiting takes a `PAUSE` loop for
//!   a spinning lock and deschedules the vCPU, the opposite of the point.
//!
//! Cost: a CPU that polls or spins is busy from the host's view (a host that meters the VM's
//! CPU counts it); on this VM the host's steal rose with two spinners (README). A spinner also
//! takes 1.5 % of its CPU beside CPU load; the polling idle loop takes nothing from any task.
//!
//! **Not for:** the cyclic path; a supervising process (the launcher, a process started by
//! hand before its loop) holds them.

use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use serde::{Deserialize, Serialize};

/// What a [`KeepAwake`] held, for the run's record.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AwakeReport {
    /// One entry per CPU a spinner was started for.
    pub spinners: Vec<SpinnerReport>,
}

/// One spinner of a [`KeepAwake`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SpinnerReport {
    pub cpu: usize,
    /// Pinned to `cpu` (false: the CPU is outside this process's allowed set).
    pub pinned: bool,
    /// At SCHED_OTHER nice 19, as the kernel reported it. A spinner that was not pinned and
    /// niced stopped at once rather than compete with anyone.
    pub nice_19: bool,
    /// The CPU time it used, ms: the time that CPU would otherwise have idled (what a host
    /// that meters the VM's CPU counts).
    pub cpu_time_ms: f64,
}

impl AwakeReport {
    /// Every spinner was pinned and niced.
    pub fn all_spinning(&self) -> bool {
        self.spinners.iter().all(|s| s.pinned && s.nice_19)
    }

    /// The CPUs whose spinner did not run, for a warning.
    pub fn idle_cpus(&self) -> Vec<usize> {
        self.spinners
            .iter()
            .filter(|s| !(s.pinned && s.nice_19))
            .map(|s| s.cpu)
            .collect()
    }
}

/// Spinners on the loop's CPUs and a PM QoS request, until [`stop`](Self::stop) or drop.
pub struct KeepAwake {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<SpinnerReport>>,
}

impl KeepAwake {
    /// Starts one spinner per CPU of `cpus`
    /// (deduplicated). A spinner that cannot be pinned or niced ends at once; the report
    /// says so. On a failed thread start the spinners already started are stopped and joined.
    pub fn start(cpus: &[usize]) -> std::io::Result<KeepAwake> {
        let mut cpus = cpus.to_vec();
        cpus.sort_unstable();
        cpus.dedup();
        let mut awake = KeepAwake {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::with_capacity(cpus.len()),
        };
        for cpu in cpus {
            let stop = awake.stop.clone();
            // `?` drops `awake`, whose Drop stops and joins what was started.
            let t = std::thread::Builder::new()
                .name(format!("keep-awake-{cpu}"))
                .spawn(move || spin(cpu, &stop))?;
            awake.threads.push(t);
        }
        Ok(awake)
    }

    /// Stops the spinners and reports.
    /// A spinner beside a busy nice-0 thread gets 1.5 % of its CPU: it may take a few
    /// scheduler slices to see the stop.
    pub fn stop(mut self) -> AwakeReport {
        self.finish()
    }

    fn finish(&mut self) -> AwakeReport {
        self.stop.store(true, Ordering::Relaxed);
        AwakeReport {
            spinners: self
                .threads
                .drain(..)
                .map(|t| t.join().unwrap_or_default())
                .collect(),
        }
    }
}

impl Drop for KeepAwake {
    fn drop(&mut self) {
        if !self.threads.is_empty() {
            self.finish();
        }
    }
}

/// A CPU latency QoS request of 0 us (`/dev/cpu_dma_latency`), held while this value lives:
/// the idle loop polls instead of halting where a cpuidle driver lets it choose (module
/// documentation). The device is root's (mode 0600) unless the machine grants it.
#[derive(Debug)]
pub struct CpuLatency {
    _request: File,
}

impl CpuLatency {
    /// The device the kernel's CPU latency QoS requests are made through.
    pub const DEVICE: &'static str = "/dev/cpu_dma_latency";

    /// Writes 0 (a 32-bit integer, as the interface wants it) and keeps the file open; the
    /// kernel drops the request when it is closed, also when the process dies.
    pub fn hold() -> std::io::Result<CpuLatency> {
        let mut f = File::options().write(true).open(Self::DEVICE)?;
        f.write_all(&0i32.to_ne_bytes())?;
        Ok(CpuLatency { _request: f })
    }

    /// The machine-wide limit in force now, us (the lowest request of any process; the
    /// kernel's default, 2 000 000 000, when none is held). `None` where it cannot be read.
    pub fn in_force_us() -> Option<i32> {
        let mut f = File::open(Self::DEVICE).ok()?;
        let mut b = [0u8; 4];
        std::io::Read::read_exact(&mut f, &mut b).ok()?;
        Some(i32::from_ne_bytes(b))
    }
}

/// What `hil run` did about the CPU latency request (`runtime.host.cpu_latency`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CpuLatencyReport {
    /// `[runtime] pm_qos` (or `--pm-qos`/`--no-pm-qos`) asked for it.
    pub requested: bool,
    /// It was held for the run.
    pub held: bool,
    /// Why not, where it was asked for and refused.
    pub error: Option<String>,
    /// The cpuidle driver and governor, which decide whether the request does anything.
    pub cpuidle: CpuIdle,
    /// What each CPU's idle loop did during the run (empty without a cpuidle driver).
    pub idle: Vec<IdleDelta>,
}

/// The CPU latency request of one run and what the idle loop did meanwhile: held (when
/// asked for) by [`PollingIdle::start`], reported by [`PollingIdle::finish`].
#[derive(Debug)]
pub struct PollingIdle {
    requested: bool,
    request: Option<CpuLatency>,
    error: Option<String>,
    cpuidle: CpuIdle,
    before: IdleCounters,
}

impl PollingIdle {
    /// Where the kernel shows its CPUs.
    const SYSFS: &'static str = "/sys/devices/system/cpu";

    /// Holds the request if `requested` (a refusal is kept for [`warning`](Self::warning)
    /// and the report, not an error: the run goes on with halting CPUs).
    pub fn start(requested: bool) -> PollingIdle {
        let root = Path::new(Self::SYSFS);
        let (request, error) = match requested.then(CpuLatency::hold) {
            Some(Ok(r)) => (Some(r), None),
            Some(Err(e)) => (None, Some(format!("{}: {e}", CpuLatency::DEVICE))),
            None => (None, None),
        };
        PollingIdle {
            requested,
            request,
            error,
            cpuidle: CpuIdle::read(root),
            before: IdleCounters::read(root),
        }
    }

    /// One line for a run that asked for the request and did not get it (the caller adds how
    /// to grant it).
    pub fn warning(&self) -> Option<String> {
        self.error.as_ref().map(|e| {
            format!(
                "no CPU latency request ({e}): idle CPUs halt between ticks, and a quiet \
                 machine's round trip has a longer tail (on this project's VM about twice the \
                 p99)"
            )
        })
    }

    /// One line for a request held where it changes nothing: no cpuidle driver.
    pub fn note(&self) -> Option<String> {
        (self.request.is_some() && !self.cpuidle.has_driver()).then(|| {
            "the CPU latency request changes nothing here: no cpuidle driver (the idle loop is \
             a plain HLT)"
                .to_string()
        })
    }

    /// The request is held.
    pub fn held(&self) -> bool {
        self.request.is_some()
    }

    /// Releases the request and reports.
    pub fn finish(self) -> CpuLatencyReport {
        let idle = self
            .before
            .delta(&IdleCounters::read(Path::new(Self::SYSFS)));
        CpuLatencyReport {
            requested: self.requested,
            held: self.request.is_some(),
            error: self.error,
            cpuidle: self.cpuidle,
            idle,
        }
    }
}

/// The machine's cpuidle driver and governor (`/sys/devices/system/cpu/cpuidle`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CpuIdle {
    /// `haltpoll`, `intel_idle`, `acpi_idle`; `none` (or empty) where the kernel has none and
    /// idles by a plain HLT, which no request changes.
    pub driver: String,
    pub governor: String,
    /// The idle states of CPU 0, shallowest first (`POLL`, `haltpoll idle`, `C1`, ...).
    pub states: Vec<String>,
}

impl CpuIdle {
    /// Reads it from `root` (`/sys/devices/system/cpu` on a live system).
    pub fn read(root: &Path) -> CpuIdle {
        let dir = root.join("cpuidle");
        let governor = read_trimmed(&dir.join("current_governor"));
        CpuIdle {
            driver: read_trimmed(&dir.join("current_driver")),
            governor: if governor.is_empty() {
                read_trimmed(&dir.join("current_governor_ro"))
            } else {
                governor
            },
            states: state_dirs(&root.join("cpu0/cpuidle"))
                .iter()
                .map(|d| read_trimmed(&d.join("name")))
                .collect(),
        }
    }

    /// A driver is there: the request chooses among its states.
    pub fn has_driver(&self) -> bool {
        !self.driver.is_empty() && self.driver != "none" && !self.states.is_empty()
    }
}

/// Each CPU's idle-state counters (`cpuN/cpuidle/stateK/{usage,time}`), read before and after
/// a run: a CPU that polled shows its idle time in `POLL` and few entries into the halting
/// states.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct IdleCounters {
    /// Per CPU (index = CPU number), per state: (name, entries, time us).
    cpus: Vec<Vec<(String, u64, u64)>>,
}

/// One CPU's idle loop over a run: per state, how often it was entered and for how long.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IdleDelta {
    pub cpu: usize,
    pub states: Vec<IdleStateDelta>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IdleStateDelta {
    pub name: String,
    pub entered: u64,
    pub time_ms: f64,
}

/// At most this many CPUs and states per CPU are read (the kernel's counts, bounded anyway).
const MAX_IDLE_CPUS: usize = 256;
const MAX_IDLE_STATES: usize = 16;

impl IdleCounters {
    /// Reads the counters of CPUs `cpu0`, `cpu1`, ... under `root` (`/sys/devices/system/cpu`)
    /// up to the first number missing (at most 256 CPUs of 16 states, three small files a
    /// state): before or after the cyclic part, never in it.
    pub fn read(root: &Path) -> IdleCounters {
        let cpus = (0..MAX_IDLE_CPUS)
            .map(|c| root.join(format!("cpu{c}")))
            .take_while(|d| d.is_dir())
            .map(|d| {
                state_dirs(&d.join("cpuidle"))
                    .iter()
                    .map(|s| {
                        let n = |f: &str| read_trimmed(&s.join(f)).parse::<u64>().unwrap_or(0);
                        (read_trimmed(&s.join("name")), n("usage"), n("time"))
                    })
                    .collect()
            })
            .collect();
        IdleCounters { cpus }
    }

    /// What happened from `self` to `later`, per CPU that has idle states.
    pub fn delta(&self, later: &IdleCounters) -> Vec<IdleDelta> {
        self.cpus
            .iter()
            .zip(&later.cpus)
            .enumerate()
            .filter(|(_, (a, _))| !a.is_empty())
            .map(|(cpu, (a, b))| IdleDelta {
                cpu,
                states: a
                    .iter()
                    .zip(b)
                    .map(|((name, u0, t0), (_, u1, t1))| IdleStateDelta {
                        name: name.clone(),
                        entered: u1.saturating_sub(*u0),
                        time_ms: t1.saturating_sub(*t0) as f64 / 1e3,
                    })
                    .collect(),
            })
            .collect()
    }
}

/// `stateK` directories in order, while they exist.
fn state_dirs(cpuidle: &Path) -> Vec<std::path::PathBuf> {
    (0..MAX_IDLE_STATES)
        .map(|k| cpuidle.join(format!("state{k}")))
        .take_while(|d| d.is_dir())
        .collect()
}

fn read_trimmed(p: &Path) -> String {
    std::fs::read_to_string(p)
        .map(|t| t.trim().to_string())
        .unwrap_or_default()
}

fn spin(cpu: usize, stop: &AtomicBool) -> SpinnerReport {
    let mut s = SpinnerReport {
        cpu,
        pinned: crate::rt::pin_current_thread(cpu),
        ..SpinnerReport::default()
    };
    // SAFETY: plain system calls on this thread (setpriority takes a thread id on Linux).
    let set = unsafe {
        let tid = libc::gettid() as libc::id_t;
        crate::rt::demote_current_thread().is_ok()
            && libc::setpriority(libc::PRIO_PROCESS, tid, 19) == 0
            && libc::getpriority(libc::PRIO_PROCESS, tid) == 19
    };
    s.nice_19 = set && crate::rt::current_policy() == crate::rt::Policy::Other;
    if s.pinned && s.nice_19 {
        // A plain load per iteration (no PAUSE, see the module documentation).
        while !stop.load(Ordering::Relaxed) {}
    }
    s.cpu_time_ms = crate::offcpu::thread_cpu_ns() as f64 / 1e6;
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    /// The tests count spinner threads by name: one at a time.
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

    fn threads_named(name: &str) -> usize {
        std::fs::read_dir("/proc/self/task")
            .unwrap()
            .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("comm")).ok())
            .filter(|c| c.trim() == name)
            .count()
    }

    /// Polls `f` until it holds; the bound is a liveness guard, not a speed limit.
    fn eventually(mut f: impl FnMut() -> bool) -> bool {
        let t0 = Instant::now();
        while !f() {
            if t0.elapsed() > Duration::from_secs(60) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        true
    }

    #[test]
    fn spinners_run_niced_on_their_cpus_and_stop() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let cpu = *crate::rt::current_affinity()
            .last()
            .expect("an allowed CPU");
        let awake = KeepAwake::start(&[cpu, cpu]).expect("spawn");
        // Wait until the spinner has used some CPU (it named itself first, then spun).
        let name = format!("keep-awake-{cpu}");
        assert!(eventually(|| threads_named(&name) == 1));
        std::thread::sleep(Duration::from_millis(50));
        let r = awake.stop();
        assert_eq!(r.spinners.len(), 1, "deduplicated: {r:?}");
        let s = &r.spinners[0];
        assert_eq!(s.cpu, cpu);
        assert!(s.pinned, "{r:?}");
        // Nice 19 needs no privilege (lowering a priority is always permitted).
        assert!(s.nice_19, "{r:?}");
        assert!(r.all_spinning() && r.idle_cpus().is_empty(), "{r:?}");
        assert!(s.cpu_time_ms >= 0.0, "{r:?}");
    }

    #[test]
    fn a_cpu_outside_the_allowed_set_is_reported_not_spun() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let allowed = crate::rt::current_affinity();
        // A CPU number no machine of this kind has: pinning there fails.
        let absent = libc::CPU_SETSIZE as usize - 1;
        assert!(!allowed.contains(&absent));
        let r = KeepAwake::start(&[absent]).expect("spawn").stop();
        assert_eq!(r.idle_cpus(), vec![absent], "{r:?}");
        assert!(!r.all_spinning());
        assert!(!r.spinners[0].pinned);
    }

    #[test]
    fn dropping_it_stops_the_spinners() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let cpu = crate::rt::current_affinity()[0];
        let name = format!("keep-awake-{cpu}");
        let awake = KeepAwake::start(&[cpu]).expect("spawn");
        // A spawned thread names itself once it runs.
        assert!(eventually(|| threads_named(&name) == 1));
        drop(awake);
        // Joined by the drop; the kernel lists an exited thread a little longer.
        assert!(eventually(|| threads_named(&name) == 0));
    }
    /// A fake `/sys/devices/system/cpu` with two CPUs and two idle states each.
    fn fake_sysfs(tag: &str, polls: [u64; 2]) -> std::path::PathBuf {
        let root = std::env::temp_dir().join(format!("cpuidle-{tag}-{}", std::process::id()));
        let put = |p: std::path::PathBuf, v: &str| {
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, v).unwrap();
        };
        put(root.join("cpuidle/current_driver"), "haltpoll\n");
        put(root.join("cpuidle/current_governor_ro"), "haltpoll\n");
        for (cpu, polled) in polls.iter().enumerate() {
            let s = root.join(format!("cpu{cpu}/cpuidle"));
            put(s.join("state0/name"), "POLL\n");
            put(s.join("state0/usage"), &format!("{polled}\n"));
            put(s.join("state0/time"), &format!("{}\n", polled * 1000));
            put(s.join("state1/name"), "haltpoll idle\n");
            put(s.join("state1/usage"), "500\n");
            put(s.join("state1/time"), "9000000\n");
        }
        root
    }

    #[test]
    fn cpuidle_driver_and_states_are_read() {
        let root = fake_sysfs("facts", [1, 2]);
        let idle = CpuIdle::read(&root);
        assert_eq!(idle.driver, "haltpoll");
        // No `current_governor` (a kernel that only offers the read-only one).
        assert_eq!(idle.governor, "haltpoll");
        assert_eq!(idle.states, vec!["POLL", "haltpoll idle"]);
        assert!(idle.has_driver());
        let none = CpuIdle::read(&root.join("absent"));
        assert!(!none.has_driver(), "{none:?}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn idle_counters_give_what_each_state_did_over_a_run() {
        let before = IdleCounters::read(&fake_sysfs("before", [10, 20]));
        let root = fake_sysfs("after", [1010, 20]);
        let after = IdleCounters::read(&root);
        let d = before.delta(&after);
        assert_eq!(d.len(), 2);
        assert_eq!(d[0].cpu, 0);
        assert_eq!(d[0].states[0].name, "POLL");
        assert_eq!(d[0].states[0].entered, 1000);
        assert_eq!(d[0].states[0].time_ms, 1000.0);
        assert_eq!(d[1].states[0].entered, 0);
        assert_eq!(d[1].states[1].entered, 0, "{d:?}");
        for tag in ["before", "after"] {
            let r = std::env::temp_dir().join(format!("cpuidle-{tag}-{}", std::process::id()));
            std::fs::remove_dir_all(r).unwrap();
        }
    }

    #[test]
    fn a_held_request_is_in_force_or_refused_by_name() {
        match CpuLatency::hold() {
            // Other tests may hold one too: only "at most 0 while held" is certain.
            Ok(held) => {
                assert_eq!(CpuLatency::in_force_us(), Some(0));
                drop(held);
            }
            Err(e) => assert!(
                matches!(
                    e.kind(),
                    std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::NotFound
                ),
                "{e}"
            ),
        }
    }
}
