//! Real-time setup of the calling thread/process: core pinning, SCHED_FIFO, mlockall, timer
//! slack.
//!
//! A core that does not exist is an error (a configuration mistake); a permission the process
//! lacks (SCHED_FIFO, mlockall without root or `CAP_SYS_NICE`/`CAP_IPC_LOCK`) is a warning, so a
//! development run still starts. Note from this project's VM: SCHED_FIFO with a polling wait hits
//! RT throttling (95 % of each second), a ~50 ms stall once a second.

use core::fmt;

/// What to apply. `Default` applies nothing.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtSettings {
    /// Pin the calling thread to this core (0-based, as listed by the OS).
    pub core: Option<usize>,
    /// SCHED_FIFO at this priority (1..=99) for the calling thread.
    pub fifo_priority: Option<i32>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` for the process.
    pub lock_memory: bool,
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
        // Fails when a cpuset or `taskset` excludes the core: as good as absent.
        if !core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
            return Err(RtError::NoSuchCore {
                core,
                available: core_count(),
            });
        }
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
