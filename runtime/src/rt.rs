//! Real-time setup of the calling thread/process: core pinning, SCHED_FIFO, mlockall, timer
//! slack.
//!
//! A core that does not exist is an error (a configuration mistake); a permission the process
//! lacks (SCHED_FIFO, mlockall without root or `CAP_SYS_NICE`/`CAP_IPC_LOCK`) is a warning, so a
//! development run still starts. Note from this project's VM: SCHED_FIFO with a polling wait hits
//! RT throttling (95 % of each second), a ~50 ms stall once a second.
//!
//! [`fifo_permission`] says up front whether SCHED_FIFO will be granted and why (root,
//! `CAP_SYS_NICE`, `RLIMIT_RTPRIO`), with what a refusal means and how to permit it, so a run
//! can warn once. Threads spawned from a SCHED_FIFO thread inherit SCHED_FIFO: a telemetry or
//! writer thread calls [`demote_current_thread`] first (or is started by [`spawn_other`]) so it
//! stays SCHED_OTHER and blocking, and never competes with the cyclic thread. It also leaves
//! the run's loop cores ([`RtSettings::loop_cores`]) when [`apply`] pinned the cyclic thread
//! and another core is allowed: on a kernel without preemption (`preempt=none`, as on this
//! project's VM) a helper's system call on a loop's core delays that loop until it returns,
//! whatever the loop's priority.

use core::cell::RefCell;
use core::fmt;

use serde::{Deserialize, Serialize};

/// What to apply. `Default` applies nothing.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtSettings {
    /// Pin the calling thread to this core (0-based, as listed by the OS).
    pub core: Option<usize>,
    /// SCHED_FIFO at this priority (1..=99) for the calling thread.
    pub fifo_priority: Option<i32>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` for the process.
    pub lock_memory: bool,
    /// Every core a loop thread of the run is pinned to (this process's and its peers'): the
    /// helper threads of [`spawn_other`] avoid them all when another core is allowed.
    pub loop_cores: Vec<usize>,
    /// `prctl(PR_SET_TIMERSLACK, ns)` for the calling thread (the Linux default is 50 000 ns;
    /// 1 ns cut the wake-up lateness here from ~78 us to ~25-30 us).
    pub timer_slack_ns: Option<u64>,
}

/// A setting that could not be applied; the others were.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RtWarning {
    /// SCHED_FIFO was refused (`errno` in the message).
    FifoNotPermitted {
        /// The priority asked for.
        priority: i32,
        /// The OS error.
        cause: String,
    },
    /// mlockall was refused.
    LockMemoryNotPermitted {
        /// The OS error.
        cause: String,
    },
    /// The timer slack could not be set.
    TimerSlackFailed {
        /// The OS error.
        cause: String,
    },
}

impl fmt::Display for RtWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RtWarning::FifoNotPermitted { priority, cause } => {
                write!(f, "SCHED_FIFO priority {priority} not applied: {cause}")
            }
            RtWarning::LockMemoryNotPermitted { cause } => {
                write!(f, "mlockall not applied: {cause}")
            }
            RtWarning::TimerSlackFailed { cause } => {
                write!(f, "timer slack not applied: {cause}")
            }
        }
    }
}

/// A setting that is wrong, not merely refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RtError {
    /// The core does not exist, or the process may not run on it (cpuset, `taskset`).
    NoSuchCore {
        /// The core asked for.
        core: usize,
        /// Cores the OS lists.
        available: usize,
    },
    /// The priority is outside the SCHED_FIFO range.
    InvalidPriority {
        /// The priority asked for.
        priority: i32,
        /// Lowest allowed.
        min: i32,
        /// Highest allowed.
        max: i32,
    },
}

impl fmt::Display for RtError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RtError::NoSuchCore { core, available } => write!(
                f,
                "core {core} does not exist (this machine lists {available} core(s): 0..{available})"
            ),
            RtError::InvalidPriority { priority, min, max } => write!(
                f,
                "SCHED_FIFO priority {priority} is outside {min}..={max}"
            ),
        }
    }
}

impl std::error::Error for RtError {}

/// Online cores of the machine (`sysconf(_SC_NPROCESSORS_ONLN)`): `core` may name 0..count.
pub fn core_count() -> usize {
    // SAFETY: plain query.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n < 1 {
        1
    } else {
        n as usize
    }
}

fn last_os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Applies `settings` to the calling thread (pinning, SCHED_FIFO, timer slack) and process
/// (mlockall). Checks the core number and priority first, so those errors leave everything
/// unchanged.
pub fn apply(settings: &RtSettings) -> Result<Vec<RtWarning>, RtError> {
    if let Some(core) = settings.core {
        let available = core_count();
        if core >= available {
            return Err(RtError::NoSuchCore { core, available });
        }
    }
    if let Some(priority) = settings.fifo_priority {
        // SAFETY: plain queries.
        let (min, max) = unsafe {
            (
                libc::sched_get_priority_min(libc::SCHED_FIFO),
                libc::sched_get_priority_max(libc::SCHED_FIFO),
            )
        };
        if !(min..=max).contains(&priority) {
            return Err(RtError::InvalidPriority { priority, min, max });
        }
    }

    let mut warnings = Vec::new();
    if let Some(core) = settings.core {
        let allowed = current_affinity();
        // Fails when a cpuset or `taskset` excludes the core: as good as absent.
        if !core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
            return Err(RtError::NoSuchCore {
                core,
                available: core_count(),
            });
        }
        let mut avoid = settings.loop_cores.clone();
        avoid.push(core);
        HELPER_CPUS.with(|h| *h.borrow_mut() = Some(helper_cpus(&allowed, &avoid)));
    }
    if let Some(priority) = settings.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is valid; pid 0 is the calling thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            warnings.push(RtWarning::FifoNotPermitted {
                priority,
                cause: last_os_error(),
            });
        }
    }
    if settings.lock_memory {
        // SAFETY: no pointers.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            warnings.push(RtWarning::LockMemoryNotPermitted {
                cause: last_os_error(),
            });
        }
    }
    if let Some(ns) = settings.timer_slack_ns {
        // SAFETY: PR_SET_TIMERSLACK takes an unsigned long; the other arguments are unused.
        if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) } != 0 {
            warnings.push(RtWarning::TimerSlackFailed {
                cause: last_os_error(),
            });
        }
    }
    Ok(warnings)
}

/// A scheduling policy of a thread, as far as this crate sets them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Policy {
    /// SCHED_OTHER (the default, CFS/EEVDF).
    Other,
    /// SCHED_FIFO at a priority.
    Fifo(i32),
    /// SCHED_RR, SCHED_BATCH, SCHED_IDLE or SCHED_DEADLINE (the raw policy number).
    Unusual(i32),
}

impl Policy {
    /// SCHED_FIFO at any priority.
    pub fn is_fifo(self) -> bool {
        matches!(self, Policy::Fifo(_))
    }
}

/// The calling thread's scheduling policy (`sched_getscheduler(0)`).
pub fn current_policy() -> Policy {
    // SAFETY: pid 0 is the calling thread; `param` is valid and writable.
    let (policy, prio) = unsafe {
        let p = libc::sched_getscheduler(0);
        let mut param = libc::sched_param { sched_priority: 0 };
        libc::sched_getparam(0, &mut param);
        (p & !libc::SCHED_RESET_ON_FORK, param.sched_priority)
    };
    match policy {
        libc::SCHED_OTHER => Policy::Other,
        libc::SCHED_FIFO => Policy::Fifo(prio),
        p => Policy::Unusual(p),
    }
}

thread_local! {
    /// Where the helper threads of this thread go ([`spawn_other`]): set by [`apply`] when it
    /// pins the thread.
    static HELPER_CPUS: RefCell<Option<Vec<usize>>> = const { RefCell::new(None) };
}

/// The CPUs a helper of a pinned loop may use: those the loop's thread was allowed before it
/// was pinned, but the run's `loop_cores` when any other is left.
pub fn helper_cpus(allowed: &[usize], loop_cores: &[usize]) -> Vec<usize> {
    let others: Vec<usize> = allowed
        .iter()
        .copied()
        .filter(|c| !loop_cores.contains(c))
        .collect();
    if others.is_empty() {
        allowed.to_vec()
    } else {
        others
    }
}

/// The CPUs the calling thread may run on (`sched_getaffinity`).
pub fn current_affinity() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is valid and writable; pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

/// Restricts the calling thread (not the process) to `cpus`; false when the kernel refuses
/// (no such CPU, or a cpuset excludes them all) or `cpus` is empty.
pub fn set_current_affinity(cpus: &[usize]) -> bool {
    if cpus.is_empty() || cpus.iter().any(|&c| c >= libc::CPU_SETSIZE as usize) {
        return false;
    }
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET stays inside it (checked above);
    // sched_setaffinity(0) acts on the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// Pins the calling thread (not the process) to one CPU; false when the kernel refuses.
pub fn pin_current_thread(cpu: usize) -> bool {
    set_current_affinity(&[cpu])
}

/// Puts the calling thread (not the process) at SCHED_OTHER, nice unchanged. Lowering a policy
/// is always permitted. Call it first in any helper thread (telemetry, writers, samplers) that
/// may be spawned from a SCHED_FIFO thread: threads inherit their creator's policy.
pub fn demote_current_thread() -> Result<(), String> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is valid; pid 0 is the calling thread (Linux: a thread id).
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) } != 0 {
        return Err(last_os_error());
    }
    Ok(())
}

/// Spawns a named thread that runs `f` at SCHED_OTHER whatever its creator's policy (it calls
/// [`demote_current_thread`] first; a failure to demote is ignored, it can only fail when the
/// thread is already SCHED_OTHER-like), off the run's loop cores when [`apply`] pinned the
/// creator and another core is allowed ([`helper_cpus`]).
pub fn spawn_other<F, T>(name: &str, f: F) -> std::io::Result<std::thread::JoinHandle<T>>
where
    F: FnOnce() -> T + Send + 'static,
    T: Send + 'static,
{
    let cpus = HELPER_CPUS.with(|h| h.borrow().clone());
    std::thread::Builder::new()
        .name(name.to_string())
        .spawn(move || {
            let _ = demote_current_thread();
            if let Some(cpus) = cpus {
                let _ = set_current_affinity(&cpus);
            }
            f()
        })
}

/// Why SCHED_FIFO is or is not available to this process.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "reason")]
pub enum FifoReason {
    /// Effective user id 0 with CAP_SYS_NICE.
    Root,
    /// Not root, but the process has CAP_SYS_NICE (e.g. `setcap cap_sys_nice+ep`).
    CapSysNice,
    /// Allowed up to the soft RLIMIT_RTPRIO (`ulimit -r`, limits.conf `rtprio`).
    RlimitRtprio {
        /// The soft limit: the highest SCHED_FIFO priority permitted.
        limit: u64,
    },
    /// Refused: no capability and RLIMIT_RTPRIO 0 (or the kernel said no: a container,
    /// `sched_rt_runtime_us` 0 for the cgroup, seccomp).
    Denied {
        /// The OS error of the probe, or why it was not tried.
        cause: String,
    },
}

/// The answer of [`fifo_permission`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FifoPermission {
    /// Whether a probe thread was granted SCHED_FIFO priority 1.
    pub permitted: bool,
    /// The highest priority this process may ask for (99 with the capability; the RLIMIT_RTPRIO
    /// soft limit otherwise; 0 when denied).
    pub max_priority: i32,
    /// Why.
    #[serde(flatten)]
    pub reason: FifoReason,
    /// Effective user id.
    pub euid: u32,
    /// CAP_SYS_NICE in the effective set (`/proc/self/status` CapEff).
    pub cap_sys_nice: bool,
    /// RLIMIT_RTPRIO soft and hard limits.
    pub rlimit_rtprio: (u64, u64),
}

impl FifoPermission {
    /// What a refusal means for the figures of a run (empty when permitted).
    pub fn consequence(&self) -> &'static str {
        if self.permitted {
            ""
        } else {
            "the cyclic threads run at SCHED_OTHER: any CPU load on their cores (a build, a \
             browser) preempts them, and round trips and late ticks measured under load are \
             those of a time-shared process, not of the real-time configuration"
        }
    }

    /// How to permit SCHED_FIFO, for a message.
    pub fn how_to_permit(&self) -> &'static str {
        "run as root, or give the binaries the capability (`sudo setcap cap_sys_nice+ep \
         target/release/plant-emulator` and the other two), or raise RLIMIT_RTPRIO for the user \
         (`ulimit -r 99` in a shell allowed to, or `<user> - rtprio 99` in \
         /etc/security/limits.conf and a new login)"
    }

    /// One warning line for a run that asked for SCHED_FIFO priority `priority` (`None` when it
    /// will be granted).
    pub fn warning(&self, priority: i32) -> Option<String> {
        if self.permitted && priority <= self.max_priority {
            return None;
        }
        let why = match &self.reason {
            FifoReason::Denied { cause } => format!("SCHED_FIFO not permitted ({cause})"),
            FifoReason::RlimitRtprio { limit } => {
                format!("SCHED_FIFO priority {priority} above RLIMIT_RTPRIO {limit}")
            }
            _ => format!("SCHED_FIFO priority {priority} not permitted"),
        };
        Some(format!(
            "{why}: {}. To permit it: {}.",
            if self.permitted {
                "the priority will be refused"
            } else {
                self.consequence()
            },
            self.how_to_permit()
        ))
    }
}

impl fmt::Display for FifoPermission {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.reason {
            FifoReason::Root => write!(f, "SCHED_FIFO permitted (root)"),
            FifoReason::CapSysNice => write!(f, "SCHED_FIFO permitted (CAP_SYS_NICE)"),
            FifoReason::RlimitRtprio { limit } => {
                write!(
                    f,
                    "SCHED_FIFO permitted up to priority {limit} (RLIMIT_RTPRIO)"
                )
            }
            FifoReason::Denied { cause } => write!(f, "SCHED_FIFO not permitted: {cause}"),
        }
    }
}

fn cap_eff_has(bit: u32) -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        })
        .is_some_and(|caps| caps & (1u64 << bit) != 0)
}

/// Whether this process may use SCHED_FIFO: probes it on a short-lived thread (the priority
/// dies with the thread) and explains the answer. A few hundred us; call it once at start-up.
pub fn fifo_permission() -> FifoPermission {
    const CAP_SYS_NICE: u32 = 23;
    // SAFETY: plain queries; `lim` is valid and writable.
    let euid = unsafe { libc::geteuid() };
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, &mut lim) };
    let rlimit_rtprio = (lim.rlim_cur, lim.rlim_max);
    let cap_sys_nice = cap_eff_has(CAP_SYS_NICE);
    let probe = std::thread::spawn(|| {
        let param = libc::sched_param { sched_priority: 1 };
        // SAFETY: `param` is valid; the calling (probe) thread only.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            Ok(())
        } else {
            Err(last_os_error())
        }
    })
    .join()
    .unwrap_or_else(|_| Err("probe thread panicked".into()));
    // SAFETY: plain query.
    let fifo_max = unsafe { libc::sched_get_priority_max(libc::SCHED_FIFO) };
    let (permitted, reason, max_priority) = match probe {
        Err(cause) => (false, FifoReason::Denied { cause }, 0),
        Ok(()) if cap_sys_nice && euid == 0 => (true, FifoReason::Root, fifo_max),
        Ok(()) if cap_sys_nice => (true, FifoReason::CapSysNice, fifo_max),
        Ok(()) => {
            let limit = rlimit_rtprio.0.min(fifo_max as u64);
            (true, FifoReason::RlimitRtprio { limit }, limit as i32)
        }
    };
    FifoPermission {
        permitted,
        max_priority,
        reason,
        euid,
        cap_sys_nice,
        rlimit_rtprio,
    }
}

/// The calling thread's timer slack in ns (`prctl(PR_GET_TIMERSLACK)`).
pub fn timer_slack_ns() -> u64 {
    // SAFETY: no pointers.
    unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) as u64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_to_apply() {
        assert_eq!(apply(&RtSettings::default()), Ok(vec![]));
        assert!(core_count() >= 1);
    }

    #[test]
    fn missing_core_is_an_error() {
        let n = core_count();
        let err = apply(&RtSettings {
            core: Some(n + 100),
            ..Default::default()
        })
        .unwrap_err();
        assert!(matches!(err, RtError::NoSuchCore { .. }));
        assert!(err.to_string().contains("does not exist"));
    }

    #[test]
    fn bad_priority_is_an_error() {
        let err = apply(&RtSettings {
            fifo_priority: Some(1000),
            ..Default::default()
        })
        .unwrap_err();
        assert!(matches!(err, RtError::InvalidPriority { .. }));
    }

    #[test]
    fn demote_undoes_fifo_and_children_inherit() {
        std::thread::spawn(|| {
            let perm = fifo_permission();
            assert_eq!(perm.permitted, perm.max_priority > 0);
            if !perm.permitted {
                assert!(perm.warning(80).is_some());
                assert!(!perm.consequence().is_empty());
                return;
            }
            assert_eq!(perm.warning(1), None);
            let w = apply(&RtSettings {
                fifo_priority: Some(1),
                ..Default::default()
            })
            .unwrap();
            assert!(w.is_empty(), "{w:?}");
            assert_eq!(current_policy(), Policy::Fifo(1));
            // A plain child inherits SCHED_FIFO; spawn_other's child does not.
            let inherited = std::thread::spawn(current_policy).join().unwrap();
            assert_eq!(inherited, Policy::Fifo(1));
            let other = spawn_other("t-other", current_policy)
                .unwrap()
                .join()
                .unwrap();
            assert_eq!(other, Policy::Other);
            demote_current_thread().unwrap();
            assert_eq!(current_policy(), Policy::Other);
        })
        .join()
        .unwrap();
        // The test thread itself was never touched.
        assert_eq!(current_policy(), Policy::Other);
    }

    #[test]
    fn helpers_leave_the_loop_core_when_another_is_allowed() {
        assert_eq!(helper_cpus(&[0, 1], &[0]), vec![1]);
        assert_eq!(helper_cpus(&[0, 1, 2, 3], &[2]), vec![0, 1, 3]);
        // Placement 0,1,2 on four cores: every helper of the run goes to core 3.
        assert_eq!(helper_cpus(&[0, 1, 2, 3], &[0, 1, 2]), vec![3]);
        // Every core a loop's (0,1,1 on two): nothing else is left, the helpers may use all.
        assert_eq!(helper_cpus(&[0, 1], &[0, 1, 1]), vec![0, 1]);
        // A process confined to the loop's core (taskset -c 0): the helpers stay with it.
        assert_eq!(helper_cpus(&[0], &[0]), vec![0]);
        std::thread::spawn(|| {
            let allowed = current_affinity();
            assert!(!allowed.is_empty());
            let core = allowed[0];
            apply(&RtSettings {
                core: Some(core),
                ..Default::default()
            })
            .unwrap();
            assert_eq!(current_affinity(), vec![core]);
            let helper = spawn_other("t-helper", current_affinity)
                .unwrap()
                .join()
                .unwrap();
            assert_eq!(helper, helper_cpus(&allowed, &[core]));
            if allowed.len() > 1 {
                assert!(!helper.contains(&core), "{helper:?}");
            }
            // A plain child still inherits the pin.
            assert_eq!(
                std::thread::spawn(current_affinity).join().unwrap(),
                vec![core]
            );
        })
        .join()
        .unwrap();
        // Another thread, never pinned: its helpers inherit its mask as before.
        let mask = current_affinity();
        assert_eq!(
            spawn_other("t-plain", current_affinity)
                .unwrap()
                .join()
                .unwrap(),
            mask
        );
    }

    #[test]
    fn permission_messages() {
        let denied = FifoPermission {
            permitted: false,
            max_priority: 0,
            reason: FifoReason::Denied {
                cause: "Operation not permitted".into(),
            },
            euid: 1000,
            cap_sys_nice: false,
            rlimit_rtprio: (0, 0),
        };
        let w = denied.warning(80).unwrap();
        assert!(w.contains("not permitted") && w.contains("ulimit -r") && w.contains("setcap"));
        assert!(w.contains("limits.conf"));
        let limited = FifoPermission {
            permitted: true,
            max_priority: 50,
            reason: FifoReason::RlimitRtprio { limit: 50 },
            ..denied
        };
        assert_eq!(limited.warning(50), None);
        assert!(limited.warning(80).unwrap().contains("RLIMIT_RTPRIO 50"));
        let j = serde_json::to_value(&limited).unwrap();
        assert_eq!(j["reason"], "rlimit-rtprio");
        assert_eq!(j["limit"], 50);
    }

    #[test]
    fn pin_and_slack_on_a_scratch_thread() {
        // On a thread of its own so the test harness threads keep their settings.
        std::thread::spawn(|| {
            let w = apply(&RtSettings {
                core: Some(0),
                timer_slack_ns: Some(1),
                ..Default::default()
            })
            .unwrap();
            assert!(w.is_empty(), "{w:?}");
            assert_eq!(timer_slack_ns(), 1);
        })
        .join()
        .unwrap();
    }
}
