//! The drive interface: what the plant process talks to, whatever is behind it (the
//! in-process emulator, a drive on the wire speaking the UDP cyclic protocol, an EtherCAT
//! CiA 402 drive). See docs/drive.md.
//!
//! **For:** the [`Drive`] trait the plant cycle calls every tick, its errors
//! ([`DriveError`]) and health counters ([`DriveHealth`]); the versioned UDP cyclic frame
//! authenticated with HMAC-SHA256 ([`frame::Frame`], [`frame::Auth`]); the session (key file,
//! nonces, per-reason drop counters: [`session`]); the CiA 402 power state machine
//! ([`cia402::PowerMachine`]); the master (runtime) side of the link ([`udp::UdpDrive`]).
//!
//! **Not for:** the drive side of the protocol (the server with its seeded link-fault
//! injection lives in the `drive-emulator` crate, which no process of the control loop links),
//! the plant model, iceoryx2, the controllers.
//!
//! **Per tick k** the plant process calls [`Drive::read_state`]`(k, deadline)` (x_k, measured
//! at t_k after torque k-1 was applied over `[t_(k-1), t_k)`), publishes it, and then
//! [`Drive::write_torque`]`(k, u)` (torque k over `[t_k, t_(k+1))`). Ticks the clock skipped
//! get a `write_torque` with the held torque and no `read_state`. Implementations allocate
//! nothing on these two calls.
//!
//! - [`frame`]: the protocol's frame (layout, MAC or lab-only CRC).
//! - [`session`]: the key file, the handshake's nonces, the per-reason drop counters.
//! - [`cia402`]: the drive-side power state machine and setpoint watchdog.
//! - [`link`]: the receive-side accounting (lost, late, duplicated, reordered, corrupted).
//! - [`udp`]: the runtime side of the protocol ([`udp::UdpDrive`]).
//! - [`ethercat`]: a CiA 402 drive on an EtherCAT segment ([`ethercat::EthercatDrive`], on
//!   `ethercrab`; docs/ethercat.md).

pub mod cia402;
pub mod ethercat;
pub mod frame;
pub mod link;
pub mod session;
pub mod udp;

use serde::Serialize;

/// What can go wrong talking to a drive.
#[derive(Debug)]
pub enum DriveError {
    Io(std::io::Error),
    /// The drive did not reach the requested power state.
    Power(String),
    /// Lockstep: no state for the tick before the timeout.
    Timeout {
        tick: u64,
        waited_ms: u64,
    },
    /// No state frame for a tick within the peer timeout: the link is lost. Names the drive,
    /// its address and the last frame seen from it.
    LinkLost {
        address: std::net::SocketAddr,
        tick: u64,
        waited_ms: u64,
        /// The last authentic frame received from the drive, described; `None` if none ever.
        last: Option<String>,
    },
}

impl std::fmt::Display for DriveError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DriveError::Io(e) => write!(f, "drive: {e}"),
            DriveError::Power(e) => write!(f, "drive: {e}"),
            DriveError::Timeout { tick, waited_ms } => write!(
                f,
                "drive: no state frame for tick {tick} within {waited_ms} ms: the drive is gone"
            ),
            DriveError::LinkLost {
                address,
                tick,
                waited_ms,
                last,
            } => write!(
                f,
                "drive link lost: the udp drive at {address} sent no state frame for tick {tick} \
                 within {waited_ms} ms; last frame seen from it: {}",
                last.as_deref().unwrap_or("none (it never answered)")
            ),
        }
    }
}

impl std::error::Error for DriveError {}

impl From<std::io::Error> for DriveError {
    fn from(e: std::io::Error) -> Self {
        DriveError::Io(e)
    }
}

/// The drive's health: link counters (zero for an in-process backend) and the drive's power
/// state as last reported. Serialized into the plant's report.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DriveHealth {
    /// `emulator`, `udp` or `ethercat`.
    pub backend: &'static str,
    /// Setpoint frames sent.
    pub frames_sent: u64,
    /// State frames accepted for the tick they were waited for.
    pub frames_ok: u64,
    /// Valid state frames for a tick already given up (after its deadline): discarded.
    pub frames_late: u64,
    /// Valid state frames whose sequence number is below one already received (out of order):
    /// discarded.
    pub frames_reordered: u64,
    /// State frames with a sequence number already received: discarded.
    pub frames_duplicated: u64,
    /// Datagrams that failed the length, magic, version or CRC checks: discarded.
    pub frames_corrupted: u64,
    /// Datagrams dropped by the link checks, per reason (`frames_corrupted` =
    /// `dropped.malformed + dropped.unauthenticated` from the drive's address).
    pub dropped: session::Drops,
    /// State frames of the awaited tick with a non-finite component or one beyond the plant's
    /// physical state bounds: rejected, the tick counts as missed.
    pub states_out_of_bounds: u64,
    /// Sequence numbers never received (gaps) beyond those a corrupted datagram explains.
    pub frames_lost: u64,
    /// Frames for ticks the plant's clock skipped (nobody waited for them): discarded.
    pub frames_skipped: u64,
    /// Ticks whose state frame did not arrive before the deadline (the tick is not published).
    pub states_missed: u64,
    /// EtherCAT: exchanges whose working counter was not the one expected (a SubDevice that
    /// did not read or write its process data): treated like a lost frame.
    pub working_counter_errors: u64,
    /// EtherCAT: valid exchanges during which a SubDevice was not in OP (e.g. its watchdog
    /// took it to SAFE-OP).
    pub subdevice_not_op: u64,
    /// State frames whose status word showed a fault (e.g. the drive's watchdog).
    pub fault_frames: u64,
    /// Ticks at which the drive was first seen in fault.
    pub first_fault_tick: Option<u64>,
    /// The drive's last status word and the power state it shows.
    pub status_word: u16,
    pub power_state: Option<cia402::PowerState>,
    /// The drive's last error code (0 = none).
    pub error_code: u16,
}

/// The interface of a drive.
pub trait Drive {
    /// Brings the drive to "operation enabled" (CiA 402 transitions 2, 3, 4, or 16 from quick
    /// stop).
    fn enable(&mut self) -> Result<(), DriveError>;
    /// Removes torque and switches the power stage off (transition 9 / 12).
    fn disable(&mut self) -> Result<(), DriveError>;
    /// Leaves the fault state (transition 15); `enable` must follow.
    fn fault_reset(&mut self) -> Result<(), DriveError>;
    /// Quick stop: zero torque until the next `enable` (transition 11).
    fn safe_stop(&mut self) -> Result<(), DriveError>;
    /// x_k, or `None` when it did not arrive before `deadline_ns` (CLOCK_MONOTONIC).
    fn read_state(&mut self, k: u64, deadline_ns: u64) -> Result<Option<[f64; 4]>, DriveError>;
    /// Torque k (finite, already limited by the caller) over `[t_k, t_(k+1))`.
    fn write_torque(&mut self, k: u64, torque: f64) -> Result<(), DriveError>;
    /// Counters and the last reported power state.
    fn health(&self) -> DriveHealth;
    /// The drive reported a fault (e.g. its watchdog tripped): it applies no torque until
    /// `fault_reset` and `enable`.
    fn faulted(&self) -> bool {
        false
    }
    /// The link round trip of the last state frame received [ns], once (then `None`).
    fn take_round_trip_ns(&mut self) -> Option<u64> {
        None
    }
    /// The run is over: tell the drive (the UDP emulator exits on it).
    fn finish(&mut self) -> Result<(), DriveError> {
        self.disable()
    }
}
