//! SIGINT/SIGTERM as a stop flag: the cyclic loops poll it once per tick and shut down
//! cleanly (final sample published, telemetry flushed). SIGUSR1 as the explicit re-enable of
//! a plant in its safe state. SIGCONT counted, so that a loop can tell a sleep that a stop
//! lengthened from one the machine did (`offcpu::Switches`). Async-signal-safe: the handlers
//! only store to atomics.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);
static REENABLE: AtomicBool = AtomicBool::new(false);
static CONTINUED: AtomicU64 = AtomicU64::new(0);

extern "C" fn on_continue(_sig: libc::c_int) {
    CONTINUED.fetch_add(1, Ordering::Release);
}

extern "C" fn on_reenable(_sig: libc::c_int) {
    REENABLE.store(true, Ordering::Release);
}

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::Relaxed);
    STOP.store(true, Ordering::Release);
}

/// Installs the handlers for SIGINT and SIGTERM, SIGUSR1 and SIGCONT (idempotent). SIGCONT
/// keeps its default action (the process continues) and is counted.
pub fn install() {
    // SAFETY: sigaction with a handler that only touches atomics.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as *const () as usize;
        libc::sigemptyset(&mut action.sa_mask);
        action.sa_flags = libc::SA_RESTART;
        libc::sigaction(libc::SIGINT, &action, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &action, std::ptr::null_mut());
        let mut reenable: libc::sigaction = std::mem::zeroed();
        reenable.sa_sigaction = on_reenable as *const () as usize;
        libc::sigemptyset(&mut reenable.sa_mask);
        reenable.sa_flags = libc::SA_RESTART;
        libc::sigaction(libc::SIGUSR1, &reenable, std::ptr::null_mut());
        let mut cont: libc::sigaction = std::mem::zeroed();
        cont.sa_sigaction = on_continue as *const () as usize;
        libc::sigemptyset(&mut cont.sa_mask);
        cont.sa_flags = libc::SA_RESTART;
        libc::sigaction(libc::SIGCONT, &cont, std::ptr::null_mut());
    }
}

/// How many times the process was continued after a stop (SIGCONT) since [`install`].
#[inline]
pub fn continued() -> u64 {
    CONTINUED.load(Ordering::Acquire)
}

/// Takes a pending re-enable request (SIGUSR1): the operator's explicit "resume control"
/// after the plant latched its safe state.
#[inline]
pub fn take_reenable() -> bool {
    REENABLE.swap(false, Ordering::AcqRel)
}

/// Requests a re-enable from inside the process (tests).
pub fn request_reenable() {
    REENABLE.store(true, Ordering::Release);
}

/// True once SIGINT or SIGTERM arrived (or [`request_stop`] was called).
#[inline]
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Acquire)
}

/// The signal that requested the stop, 0 if none.
pub fn stop_signal() -> i32 {
    SIGNAL.load(Ordering::Relaxed)
}

/// Requests a stop from inside the process (tests, a peer failure).
pub fn request_stop() {
    STOP.store(true, Ordering::Release);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sigcont_is_counted_and_changes_nothing_else() {
        install();
        let (before, stop) = (continued(), stop_requested());
        // SAFETY: plain syscalls; SIGCONT to a running process only runs the handler.
        unsafe {
            libc::kill(libc::getpid(), libc::SIGCONT);
        }
        // Delivered to some thread of this process; wait for the handler.
        let t_end = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while continued() == before && std::time::Instant::now() < t_end {
            std::thread::yield_now();
        }
        assert!(continued() > before, "the SIGCONT was not counted");
        assert_eq!(stop_requested(), stop, "a SIGCONT is no stop request");
    }
}
