//! SIGINT/SIGTERM as a stop flag: the cyclic loops poll it once per tick and shut down
//! cleanly (final sample published, telemetry flushed). SIGUSR1 as the explicit re-enable of
//! a plant in its safe state. Async-signal-safe: the handlers only store to atomics.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);
static REENABLE: AtomicBool = AtomicBool::new(false);

extern "C" fn on_reenable(_sig: libc::c_int) {
    REENABLE.store(true, Ordering::Release);
}

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::Relaxed);
    STOP.store(true, Ordering::Release);
}

/// Installs the handler for SIGINT and SIGTERM (idempotent).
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
    }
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
