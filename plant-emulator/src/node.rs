//! The plant side's per-tick state machine: what reaches the actuator over `[t_k, t_k+1)`.
//!
//! No I/O, no clock, no allocation: the in-process executor (`hil sim`) and the plant
//! process (`process.rs`, over iceoryx2) drive the same [`Actuator`], so the actuator limit,
//! the held torque, the safe state and the switch instants are written once.
//!
//! Per tick k the executor hands it the torque sample of tick k ([`TorqueIn::Arrived`]) or
//! says it did not come in time ([`TorqueIn::Missing`]); a grid point the clock skipped
//! (the plant's own wake-up was late) is [`Actuator::skipped`]. Each answers the torque to
//! write to the drive. A torque beyond the limit is saturated (counted), a non-finite one is
//! rejected (counted, the held torque goes out): the drive never sees a NaN. Missing and
//! skipped ticks count toward `safe_state_after`: after that many in a row the safe state
//! latches (zero torque, [`FLAG_SAFE_STATE`] on every later state sample) until an explicit
//! re-enable while torque arrives again.

use protocol::samples::{FLAG_HELD_TORQUE, FLAG_SAFE_STATE};
use serde::Serialize;

/// The torque sample of one tick, as the executor received it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TorqueIn {
    /// The bank's torque for this tick and the controller it came from (0-based).
    Arrived { torque: f64, active: u32 },
    /// Nothing for this tick before the torque deadline.
    Missing,
}

/// What the actuator counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ActuatorCounters {
    /// Torques applied as received (possibly saturated).
    pub applied: u64,
    /// Non-finite torques, rejected (never applied).
    pub rejected: u64,
    /// Torques beyond the actuator's limit, applied saturated.
    pub saturated: u64,
    /// Ticks without a usable torque before the deadline (held torque applied).
    pub deadline_misses: u64,
    /// Grid points the plant's clock skipped (its own wake-up was late), held torque applied.
    pub skipped: u64,
    pub max_consecutive_misses: u32,
    /// Tick at which the safe state latched (the first time).
    pub safe_state_at: Option<u64>,
}

/// One tick's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// What goes to the drive over `[t_k, t_k+1)`.
    pub torque: f64,
    /// This tick's torque came from another controller than the last applied one.
    pub switched_to: Option<u32>,
    /// The safe state latched on this tick.
    pub latched: bool,
}

/// How an explicit re-enable request ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reenable {
    /// The safe state was released.
    Released,
    /// Refused: torque is still missing.
    Refused,
    /// Not in the safe state: nothing to do.
    Ignored,
}

/// The actuator side of the tick contract.
#[derive(Debug, Clone)]
pub struct Actuator {
    limit: f64,
    safe_after: u32,
    last_u: f64,
    last_active: Option<u32>,
    consecutive: u32,
    safe: bool,
    held: bool,
    pub counters: ActuatorCounters,
}

impl Actuator {
    /// `limit`: the actuator's torque limit (`f64::INFINITY`: none); `safe_after`: consecutive
    /// missing or skipped ticks that latch the safe state (`u32::MAX`: never, as in lockstep).
    pub fn new(limit: f64, safe_after: u32) -> Actuator {
        Actuator {
            limit,
            safe_after: safe_after.max(1),
            last_u: 0.0,
            last_active: None,
            consecutive: 0,
            safe: false,
            held: false,
            counters: ActuatorCounters::default(),
        }
    }

    /// Tick `k`'s torque sample (or its absence): the torque for `[t_k, t_k+1)`.
    pub fn apply(&mut self, k: u64, input: TorqueIn) -> Applied {
        match input {
            TorqueIn::Arrived { torque, active } if torque.is_finite() => {
                let switched_to = self
                    .last_active
                    .is_some_and(|a| a != active)
                    .then_some(active);
                self.last_active = Some(active);
                self.counters.applied += 1;
                self.consecutive = 0;
                self.held = false;
                let mut u = torque;
                if u.abs() > self.limit {
                    self.counters.saturated += 1;
                    u = u.clamp(-self.limit, self.limit);
                }
                self.last_u = u;
                Applied {
                    torque: self.out(u),
                    switched_to,
                    latched: false,
                }
            }
            TorqueIn::Arrived { .. } => {
                self.counters.rejected += 1;
                self.miss(k)
            }
            TorqueIn::Missing => self.miss(k),
        }
    }

    /// A grid point the clock skipped: the held torque (zero in the safe state), counted
    /// toward the safe state like a missing torque.
    pub fn skipped(&mut self, k: u64) -> Applied {
        self.counters.skipped += 1;
        self.late(k)
    }

    fn miss(&mut self, k: u64) -> Applied {
        self.counters.deadline_misses += 1;
        self.late(k)
    }

    fn late(&mut self, k: u64) -> Applied {
        self.consecutive += 1;
        self.counters.max_consecutive_misses =
            self.counters.max_consecutive_misses.max(self.consecutive);
        self.held = true;
        let latched = !self.safe && self.consecutive >= self.safe_after;
        if latched {
            self.safe = true;
            self.counters.safe_state_at.get_or_insert(k);
        }
        Applied {
            torque: self.out(self.last_u),
            switched_to: None,
            latched,
        }
    }

    fn out(&self, u: f64) -> f64 {
        if self.safe {
            0.0
        } else {
            u
        }
    }

    /// The drive removed torque on its own (its watchdog): the loop is in its safe state too.
    /// Returns true if that latched it now.
    pub fn drive_faulted(&mut self, k: u64) -> bool {
        if self.safe {
            return false;
        }
        self.safe = true;
        self.counters.safe_state_at.get_or_insert(k);
        true
    }

    /// An explicit re-enable request (SIGUSR1): released only while torque arrives again.
    pub fn reenable(&mut self) -> Reenable {
        match (self.safe, self.consecutive) {
            (false, _) => Reenable::Ignored,
            (true, 0) => {
                self.safe = false;
                Reenable::Released
            }
            (true, _) => Reenable::Refused,
        }
    }

    /// `FLAG_*` bits for the next state sample: safe state, and whether the last tick's
    /// torque was held.
    pub fn flags(&self) -> u32 {
        (if self.safe { FLAG_SAFE_STATE } else { 0 }) | if self.held { FLAG_HELD_TORQUE } else { 0 }
    }

    pub fn is_safe(&self) -> bool {
        self.safe
    }

    /// The torque held on a missing tick (before the safe state's zero).
    pub fn held_torque(&self) -> f64 {
        self.last_u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arrived(torque: f64, active: u32) -> TorqueIn {
        TorqueIn::Arrived { torque, active }
    }

    #[test]
    fn saturates_rejects_and_holds() {
        let mut a = Actuator::new(2.0, 3);
        assert_eq!(a.apply(0, arrived(1.0, 4)).torque, 1.0);
        assert_eq!(a.apply(1, arrived(5.0, 4)).torque, 2.0);
        assert_eq!(a.counters.saturated, 1);
        // NaN: rejected, the held (saturated) torque goes out.
        assert_eq!(a.apply(2, arrived(f64::NAN, 4)).torque, 2.0);
        assert_eq!(a.counters.rejected, 1);
        assert_eq!(a.counters.deadline_misses, 1);
        assert_eq!(a.flags(), FLAG_HELD_TORQUE);
        assert_eq!(a.apply(3, arrived(-1.0, 4)).torque, -1.0);
        assert_eq!(a.flags(), 0);
    }

    #[test]
    fn skipped_and_missing_latch_the_safe_state_together() {
        let mut a = Actuator::new(f64::INFINITY, 3);
        a.apply(0, arrived(1.5, 0));
        assert!(!a.skipped(1).latched);
        assert!(!a.apply(2, TorqueIn::Missing).latched);
        let third = a.skipped(3);
        assert!(third.latched);
        assert_eq!(third.torque, 0.0);
        assert_eq!(a.counters.skipped, 2);
        assert_eq!(a.counters.deadline_misses, 1);
        assert_eq!(a.counters.safe_state_at, Some(3));
        assert_eq!(a.reenable(), Reenable::Refused);
        // Torque again: still zero until the explicit re-enable.
        assert_eq!(a.apply(4, arrived(1.0, 0)).torque, 0.0);
        assert_eq!(a.reenable(), Reenable::Released);
        assert_eq!(a.apply(5, arrived(1.0, 0)).torque, 1.0);
        assert_eq!(a.reenable(), Reenable::Ignored);
    }

    #[test]
    fn switch_instants_are_the_ticks_whose_controller_changed() {
        let mut a = Actuator::new(f64::INFINITY, 5);
        assert_eq!(a.apply(0, arrived(1.0, 4)).switched_to, None);
        assert_eq!(a.apply(1, arrived(1.0, 4)).switched_to, None);
        assert_eq!(a.apply(2, arrived(1.0, 1)).switched_to, Some(1));
        assert_eq!(a.apply(3, TorqueIn::Missing).switched_to, None);
        assert_eq!(a.apply(4, arrived(1.0, 1)).switched_to, None);
    }
}
