//! The HIL application's protocol: what the plant, the controller bank and the supervisor
//! exchange, on top of the application-agnostic [`runtime`].
//!
//! **For:** the three sample types ([`samples::StateSample`], [`samples::Command`],
//! [`samples::TorqueSample`]: `#[repr(C)]`, versioned type names, each carried on the
//! iceoryx2 service `runtime::ports` derives from its type name), their `FLAG_*` bits and
//! Algorithm 2's `EVENT_*` bits, the largest bank a torque sample carries
//! ([`samples::MAX_CANDIDATES`]), and the timing contract every process of a run agrees on
//! ([`timing::Timing`]: deadlines, `safe_state_after`, `degraded_after`, timeouts;
//! [`timing::Mode`]: lockstep or realtime), and the late ticks each process records by kind
//! without allocating ([`late::LateLog`], [`late::LateKind`]: torque deadline, grid skipped,
//! command stale, state missed; [`late::OffCpuLog`]: the time a loop thread wanted the CPU
//! and did not have it, per tick; [`late::LateWakeLog`]: its timed sleeps that returned
//! late; [`late::UnseenLog`]: the supervisor's states that waited while its poll loop did not
//! run), and the live status each process publishes at a low rate for `hil top`
//! ([`status::StatusSample`], handed over by the loop through a
//! [`status::StatusBoard`] without allocating or locking).
//!
//! **Not for:** transport, clocks or waiting (that is [`runtime`]), the drive link (the `drive`
//! crate), the plant model or the controllers. No I/O; nothing allocates on the cyclic path
//! (a [`late::LateLog`] allocates its capacity up front).
//!
//! **Interface boundary.** The sample types are laid out in shared memory between processes:
//! changing a field, its order or its meaning is an interface change (see [`samples`]).
//!
//! ```
//! use protocol::samples::{StateSample, FLAG_LAST};
//! use runtime::ports::service_name_of;
//! let last = StateSample { seq: 7, flags: FLAG_LAST, ..Default::default() };
//! assert_eq!(last.flags & FLAG_LAST, FLAG_LAST);
//! // The service is named after the type: no topic list to keep in sync.
//! assert!(service_name_of::<StateSample>().starts_with("hil::StateSample.v"));
//! ```

pub mod late;
pub mod samples;
pub mod status;
pub mod timing;
