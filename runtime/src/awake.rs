//! Keeps the loop's CPUs out of the idle loop while a real-time run lasts.
//!
//! Why: a loop that sleeps between its ticks leaves its CPU idle most of the period. An idle
//! vCPU halts (HLT, a VM exit), the host gives the physical CPU to someone else, and the next
//! tick runs on a CPU the host must first hand back, with cold caches. Measured on this
//! project's Firecracker VM (no cpuidle driver, so the guest's idle is a plain HLT; 1 kHz,
//! cores 0,0,0, SCHED_FIFO 80 + window, 10 s a run, three rounds, 2026-12-24): quiet, round trip p50
//! 22.7-34.2 us, p99 48.7-61.8; with one SCHED_OTHER `yes` pinned to the loop's CPU,
//! p50 21.2-22.7, p99 47.4-49.4; with one on the *other* CPU, no better than quiet. The loop
//! runs faster beside a hog than alone: the CPU never halts.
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
//! Cost: the CPUs it keeps awake are busy from the host's view (on a VM with a CPU quota, the
//! quota is spent sooner; measured in the README's Performance section). Beside CPU load the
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
    /// The CPUs a spinner ran on.
    pub cpus: Vec<usize>,
    /// Every spinner was pinned to its CPU.
    pub pinned: bool,
    /// Every spinner ran at SCHED_OTHER nice 19, as the kernel reported it (a spinner that
    /// could not be put there stops at once rather than compete with anyone).
    pub niced: bool,
    /// The PM QoS request of 0 us on `/dev/cpu_dma_latency` was held (needs root).
    pub pm_qos: bool,
    /// Spin iterations of all spinners (a spinner that never ran adds 0).
    pub spins: u64,
}

/// Spinners on the loop's CPUs and a PM QoS request, until [`stop`](Self::stop) or drop.
pub struct KeepAwake {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<Spinner>>,
    pm_qos: Option<File>,
    cpus: Vec<usize>,
}

#[derive(Debug, Default)]
struct Spinner {
    pinned: bool,
    niced: bool,
    spins: u64,
}

impl KeepAwake {
    /// Holds the PM QoS request (if permitted) and starts one spinner per CPU of `cpus`
    /// (deduplicated). A spinner that cannot be pinned or niced ends at once; the
    /// report says so.
    pub fn start(cpus: &[usize]) -> std::io::Result<KeepAwake> {
        let mut cpus = cpus.to_vec();
        cpus.sort_unstable();
        cpus.dedup();
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::with_capacity(cpus.len());
        for &cpu in &cpus {
            let stop = stop.clone();
            threads.push(
                std::thread::Builder::new()
                    .name(format!("keep-awake-{cpu}"))
                    .spawn(move || spin(cpu, &stop))?,
            );
        }
        Ok(KeepAwake {
            stop,
            threads,
            pm_qos: pm_qos_zero(),
            cpus,
        })
    }

    /// Stops the spinners, releases the PM QoS request (closing the file does) and reports.
    pub fn stop(mut self) -> AwakeReport {
        self.finish()
    }

    fn finish(&mut self) -> AwakeReport {
        self.stop.store(true, Ordering::Relaxed);
        let mut report = AwakeReport {
            cpus: std::mem::take(&mut self.cpus),
            pinned: true,
            niced: true,
            pm_qos: self.pm_qos.take().is_some(),
            spins: 0,
        };
        for t in self.threads.drain(..) {
            match t.join() {
                Ok(s) => {
                    report.pinned &= s.pinned;
                    report.niced &= s.niced;
                    report.spins += s.spins;
                }
                Err(_) => (report.pinned, report.niced) = (false, false),
            }
        }
        report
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

fn spin(cpu: usize, stop: &AtomicBool) -> Spinner {
    let mut s = Spinner {
        pinned: crate::rt::pin_current_thread(cpu),
        ..Spinner::default()
    };
    // SAFETY: plain system calls on this thread (setpriority takes a thread id on Linux).
    let set = unsafe {
        let tid = libc::gettid() as libc::id_t;
        crate::rt::demote_current_thread().is_ok()
            && libc::setpriority(libc::PRIO_PROCESS, tid, 19) == 0
            && libc::getpriority(libc::PRIO_PROCESS, tid) == 19
    };
    s.niced = set && crate::rt::current_policy() == crate::rt::Policy::Other;
    if !(s.pinned && s.niced) {
        return s;
    }
    // A plain load per iteration (no PAUSE, see the module documentation).
    while !stop.load(Ordering::Relaxed) {
        s.spins = s.spins.wrapping_add(1);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tests count spinner threads by name: one at a time.
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

    #[test]
    fn spinners_run_niced_on_their_cpus_and_stop() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let cpu = crate::rt::core_count() - 1;
        let awake = KeepAwake::start(&[cpu, cpu]).expect("spawn");
        std::thread::sleep(std::time::Duration::from_millis(200));
        let r = awake.stop();
        assert_eq!(r.cpus, vec![cpu], "deduplicated");
        assert!(r.pinned, "{r:?}");
        // Nice 19 needs no privilege (lowering a priority is always permitted).
        assert!(r.niced, "{r:?}");
        // Even beside other tests' threads a nice-19 thread gets a sliver of 200 ms.
        assert!(r.spins > 0, "{r:?}");
    }

    #[test]
    fn dropping_it_stops_the_spinners() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let spinners = || {
            std::fs::read_dir("/proc/self/task")
                .unwrap()
                .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("comm")).ok())
                .filter(|c| c.trim() == "keep-awake-0")
                .count()
        };
        let awake = KeepAwake::start(&[0]).expect("spawn");
        // A spawned thread names itself once it runs.
        let t0 = std::time::Instant::now();
        while spinners() == 0 && t0.elapsed() < std::time::Duration::from_secs(10) {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(spinners(), 1);
        drop(awake);
        // Joined by the drop: nothing is left spinning.
        assert_eq!(spinners(), 0);
    }
}
