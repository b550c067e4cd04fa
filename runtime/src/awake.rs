//! Keeps the loop's CPUs out of the idle loop while a real-time run lasts.
//!
//! Why: a loop that sleeps between its ticks leaves its CPU idle most of the period. An idle
//! vCPU halts (HLT, a VM exit) and the host may give the physical CPU to someone else, so the
//! next tick may wait for it and run with cold caches (a hypothesis consistent with what was
//! measured, not traced). Measured on this project's Firecracker VM (no cpuidle driver, so the
//! guest's idle is a plain HLT; 1 kHz, cores 0,0,0, SCHED_FIFO 80 + window, 10 s a run, three
//! rounds, 2026-12-24): quiet, round trip p50 22.7-34.2 us, p99 52.9-61.8; with one SCHED_OTHER
//! `yes` pinned to the loop's CPU, p50 21.2-22.7, p99 47.4-49.4; with it on the *other* CPU
//! p50 24.8-34.3, p99 55.4-77.3. The loop ran faster beside a hog on its own CPU than alone.
//!
//! How: the two usual remedies of a real-time Linux box, held for the run and released after
//! it. (1) A PM QoS request of 0 us on `/dev/cpu_dma_latency` (what cyclictest does): with a
//! cpuidle driver the kernel then polls instead of entering a deep C-state; without one (this
//! VM) it changes nothing. (2) One spinner thread per loop CPU, pinned, at SCHED_OTHER nice 19:
//! the loop's SCHED_FIFO threads preempt it at once (it never enters the kernel, so even
//! `preempt=none` does not delay that), a nice-0 thread gets 98.5 % of the CPU beside it
//! (weights 1024 and 15), and it keeps the vCPU from halting. Not SCHED_IDLE: the kernel counts
//! a CPU that runs only SCHED_IDLE tasks as idle when it places a waking task
//! (`sched_idle_cpu`), so SCHED_OTHER wake-ups land on the loop's CPU; a SCHED_IDLE spinner
//! moved the round trip p50 from 30-38 us to 19-21 but not the p99 (49-82 against 50-86; that
//! draw is the likely reason, not traced). It spins on a plain
//! load, never `PAUSE`: a hypervisor with pause-loop exiting takes a `PAUSE` loop for a
//! spinning lock and deschedules the vCPU, the opposite of the point.
//!
//! Cost: the CPUs it keeps awake are busy from the host's view; on this VM the host's steal
//! rose with two spinners (README, "Keeping the loop's CPUs awake"). Beside CPU load the
//! spinner gets 1.5 % of its CPU.
//!
//! **Not for:** the cyclic path; a supervising process (the launcher) holds it.

use std::fs::File;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use serde::{Deserialize, Serialize};

/// What a [`KeepAwake`] held, for the run's record.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AwakeReport {
    /// One entry per CPU a spinner was started for.
    pub spinners: Vec<SpinnerReport>,
    /// The PM QoS request of 0 us on `/dev/cpu_dma_latency` was held (the device is root's).
    pub pm_qos: bool,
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
    pm_qos: Option<File>,
}

impl KeepAwake {
    /// Holds the PM QoS request (if permitted) and starts one spinner per CPU of `cpus`
    /// (deduplicated). A spinner that cannot be pinned or niced ends at once; the report
    /// says so. On a failed thread start the spinners already started are stopped and joined.
    pub fn start(cpus: &[usize]) -> std::io::Result<KeepAwake> {
        let mut cpus = cpus.to_vec();
        cpus.sort_unstable();
        cpus.dedup();
        let mut awake = KeepAwake {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::with_capacity(cpus.len()),
            pm_qos: pm_qos_zero(),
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

    /// Stops the spinners, releases the PM QoS request (closing the file does) and reports.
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
            pm_qos: self.pm_qos.take().is_some(),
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

/// Writes 0 (a 32-bit integer, as the kernel's PM QoS interface wants it) to
/// `/dev/cpu_dma_latency`; the request holds while the file stays open.
fn pm_qos_zero() -> Option<File> {
    let mut f = File::options()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .ok()?;
    f.write_all(&0i32.to_ne_bytes()).ok()?;
    Some(f)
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
}
