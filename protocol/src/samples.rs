//! The samples that cross process boundaries: one type per topic.
//!
//! **Interface boundary.** These types are laid out in shared memory (`#[repr(C)]`) and are
//! identified across processes by their `#[type_name]`, not by the Rust path: changing a field,
//! its order or its meaning is an interface change and must bump the `.vN` suffix of the type
//! name, so that old and new processes refuse to connect (iceoryx2 reports incompatible types)
//! instead of reading garbage.
//!
//! Every timestamp is CLOCK_MONOTONIC in nanoseconds ([`monotonic_ns`]), comparable across the
//! processes of one machine.

use runtime::ports::ZeroCopySend;

pub use runtime::clock::monotonic_ns;

/// The largest state dimension a [`StateSample`] or [`Command`] can carry: a plant model with
/// `N <= MAX_STATE` states writes `x[..N]` and `dim = N` (entries past `dim` are 0); a
/// receiver checks `dim` against its own model's `N` ([`state_of`]).
pub const MAX_STATE: usize = 8;

/// The state `x[..N]` of a sample whose `dim` is `N`; `None` when the sample carries another
/// dimension (a peer running another plant model) or `N > MAX_STATE`.
#[inline]
pub fn state_of<const N: usize>(x: &[f64; MAX_STATE], dim: u32) -> Option<[f64; N]> {
    if dim as usize != N || N > MAX_STATE {
        return None;
    }
    let mut out = [0.0; N];
    out.copy_from_slice(&x[..N]);
    Some(out)
}

/// `x` padded to [`MAX_STATE`] entries with zeros, and its dimension (for a sample's `x` and
/// `dim`). Panics when `N > MAX_STATE` (a model too large for the samples; checked when the
/// executors start).
#[inline]
pub fn padded<const N: usize>(x: &[f64; N]) -> ([f64; MAX_STATE], u32) {
    let mut out = [0.0; MAX_STATE];
    out[..N].copy_from_slice(x);
    (out, N as u32)
}

/// The largest controller bank a [`TorqueSample`] can carry.
pub const MAX_CANDIDATES: usize = 16;

/// The bank used the last command because this tick's command was late.
pub const FLAG_STALE_COMMAND: u32 = 1 << 0;
/// The plant is in its safe state and applies zero torque.
pub const FLAG_SAFE_STATE: u32 = 1 << 1;
/// The plant reused the last torque because this tick's torque was late.
pub const FLAG_HELD_TORQUE: u32 = 1 << 2;
/// The plant's final sample: peers shut down cleanly when they see it.
pub const FLAG_LAST: u32 = 1 << 3;
/// The sender runs degraded (for instance it missed deadlines); details go to telemetry.
pub const FLAG_DEGRADED: u32 = 1 << 4;

/// [`Command::event`]: the supervisor's detector fired on this tick.
pub const EVENT_DETECTED: u32 = 1;
/// [`Command::event`]: the supervisor switched the active controller on this tick.
pub const EVENT_SWITCHED: u32 = 2;
/// [`Command::event`]: candidates were pruned on this tick.
pub const EVENT_PRUNED: u32 = 4;
/// [`Command::event`]: a candidate was accepted on this tick.
pub const EVENT_ACCEPTED: u32 = 8;
/// [`Command::event`]: a candidate was rejected on this tick.
pub const EVENT_REJECTED: u32 = 16;
/// [`Command::event`]: the premise of the regional certificates changed (left or re-entered).
pub const EVENT_PREMISE: u32 = 32;
/// [`Command::event`]: the fault episode ran out of candidates; the fallback is held.
pub const EVENT_EXHAUSTED: u32 = 64;

/// Plant → bank and supervisor: the measured state x_k of tick `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::StateSample.v3")]
pub struct StateSample {
    /// The tick index k; contiguous, starting at 0.
    pub seq: u64,
    /// CLOCK_MONOTONIC ns when the plant published this sample.
    pub t_pub_ns: u64,
    /// The tick's instant t_k on the plant's absolute grid (0 in lockstep and on the
    /// handshake tick): peers sleep to shortly before `t_grid_ns + period` (a polling window).
    pub t_grid_ns: u64,
    /// The state x_k in `x[..dim]` (entries past `dim` are 0).
    pub x: [f64; MAX_STATE],
    /// `FLAG_*` bits.
    pub flags: u32,
    /// The state dimension N of the plant model (`<= MAX_STATE`).
    pub dim: u32,
}

/// Supervisor → bank: which controller is active for the state `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::Command.v3")]
pub struct Command {
    /// The state seq this command answers.
    pub seq: u64,
    /// [`StateSample::t_pub_ns`] of the state it answers.
    pub t_state_ns: u64,
    /// When the supervisor received that state.
    pub t_recv_ns: u64,
    /// When the supervisor published this command.
    pub t_pub_ns: u64,
    /// The state the controllers act on: the sample itself, or the observer's estimate
    /// (section 3.4) when only some components are measured; `x[..dim]`, the rest 0.
    pub x: [f64; MAX_STATE],
    /// The index of the active controller.
    pub active: u32,
    /// `EVENT_*` bits of what the supervisor did on this tick.
    pub event: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// The state dimension N of the plant model (`<= MAX_STATE`).
    pub dim: u32,
}

/// Bank → plant and supervisor: the torque to apply over [t_k, t_k+1) and every candidate.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::TorqueSample.v1")]
pub struct TorqueSample {
    /// The state seq this torque answers.
    pub seq: u64,
    /// [`StateSample::t_pub_ns`] of that state.
    pub t_state_ns: u64,
    /// [`Command::t_pub_ns`] of the command used.
    pub t_cmd_pub_ns: u64,
    /// When the bank received that command.
    pub t_cmd_recv_ns: u64,
    /// When the bank published this sample.
    pub t_pub_ns: u64,
    /// The torque of the active controller.
    pub torque: f64,
    /// The index of the active controller used.
    pub active: u32,
    /// How many entries of `candidates` are valid.
    pub n_candidates: u32,
    /// Every candidate torque u_i(x_k); entries past `n_candidates` are 0.
    pub candidates: [f64; MAX_CANDIDATES],
    /// `FLAG_*` bits.
    pub flags: u32,
    /// Explicit padding; write 0.
    pub _pad: u32,
}

/// What every sample type of this protocol offers to generic code (guards, recorders).
pub trait Sample: core::fmt::Debug + Copy + ZeroCopySend + 'static {
    /// The sequence number ([`StateSample::seq`] or the state seq answered).
    fn seq(&self) -> u64;
    /// The `FLAG_*` bits.
    fn flags(&self) -> u32;
}

macro_rules! impl_sample {
    ($($t:ty),*) => {$(
        impl Sample for $t {
            fn seq(&self) -> u64 { self.seq }
            fn flags(&self) -> u32 { self.flags }
        }
    )*};
}
impl_sample!(StateSample, Command, TorqueSample);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_no_implicit_padding() {
        assert_eq!(
            core::mem::size_of::<StateSample>(),
            3 * 8 + MAX_STATE * 8 + 8
        );
        assert_eq!(
            core::mem::size_of::<Command>(),
            4 * 8 + MAX_STATE * 8 + 4 * 4
        );
        assert_eq!(
            core::mem::size_of::<TorqueSample>(),
            6 * 8 + 2 * 4 + MAX_CANDIDATES * 8 + 2 * 4
        );
    }

    #[test]
    fn type_names_are_stable() {
        unsafe {
            assert_eq!(StateSample::type_name(), "hil::StateSample.v3");
            assert_eq!(Command::type_name(), "hil::Command.v3");
            assert_eq!(TorqueSample::type_name(), "hil::TorqueSample.v1");
        }
    }

    #[test]
    fn states_round_trip_with_their_dimension_checked() {
        let (x, dim) = padded(&[1.0, 2.0, 3.0]);
        assert_eq!(dim, 3);
        assert_eq!(&x[3..], &[0.0; MAX_STATE - 3]);
        assert_eq!(state_of::<3>(&x, dim), Some([1.0, 2.0, 3.0]));
        assert_eq!(state_of::<4>(&x, dim), None);
        assert_eq!(state_of::<3>(&x, 4), None);
    }

    #[test]
    fn flags_and_events_are_distinct_bits() {
        let flags = [
            FLAG_STALE_COMMAND,
            FLAG_SAFE_STATE,
            FLAG_HELD_TORQUE,
            FLAG_LAST,
            FLAG_DEGRADED,
        ];
        let events = [
            EVENT_DETECTED,
            EVENT_SWITCHED,
            EVENT_PRUNED,
            EVENT_ACCEPTED,
            EVENT_REJECTED,
            EVENT_PREMISE,
            EVENT_EXHAUSTED,
        ];
        for set in [&flags[..], &events[..]] {
            let mut all = 0;
            for &b in set {
                assert_eq!(b.count_ones(), 1);
                assert_eq!(all & b, 0);
                all |= b;
            }
        }
    }
}
