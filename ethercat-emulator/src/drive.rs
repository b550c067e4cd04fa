//! The drive behind the ESC: a CiA 402 servo in cyclic synchronous torque mode over a plant
//! [`Axis`], its process data mapped by the PDO configuration of [`crate::od`].
//!
//! **Per cycle** (the contract with the MainDevice backend, after the UDP drive emulator): the
//! inputs (SM3) carry x_k and state tick k; the outputs (SM2) carry torque k and setpoint tick
//! k. Lockstep: a setpoint tick k at state tick k applies torque k for one period and the
//! state tick becomes k+1 (ticks skipped are integrated with the held torque, at most
//! `max_tick_jump` of them; an older tick is never applied). Without 0x2001 mapped each new
//! SM2 buffer is one period. Real time: the drive integrates one period every `period_ns` of
//! its own clock with the latest torque. An LRW reads the inputs as they were before its
//! outputs were applied (the ESC's order), so the state it returns is the one before this
//! cycle's torque.
//!
//! Torque is applied only in OP, in "operation enabled", with no watchdog fault; it is
//! limited to +-`torque_limit` (counted). The sync-manager watchdog ([`crate::esc`]) removes
//! torque: CiA 402 fault (transitions 13, 14), error code 0x8130, the statusword's fault bit and
//! bit 8 (watchdog) until a fault reset.

use serde::Serialize;

use drive::cia402::{self, Command as Cw, PowerMachine, PowerState};
use drive_emulator::server::Axis;

use crate::coe::{self, MailboxCounters};
use crate::esc::{AlCause, AlState, Application, Sync0};
use crate::od::{Mapping, Object};

/// How the drive's time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// One period per new setpoint tick (or per SM2 buffer without 0x2001 mapped).
    Lockstep,
    /// One period every `period_ns` of the drive's own clock.
    RealTime { period_ns: u64 },
}

#[derive(Debug, Clone)]
pub struct DriveSettings {
    pub clock: Clock,
    /// Torque beyond +-limit is saturated (counted) [N m].
    pub torque_limit: f64,
    /// 0x6076 [mN m]: the unit of 0x6071/0x6077 (per mille of it).
    pub rated_torque_mnm: u32,
    /// A setpoint tick more than this far ahead is dropped (counted).
    pub max_tick_jump: u64,
}

/// Position resolution (0x608F): increments per motor revolution (a 22-bit encoder).
pub const ENCODER_INCREMENTS: u32 = 1 << 22;
/// Increments per radian of 0x6064 / 0x606C.
pub fn increments_per_rad() -> f64 {
    f64::from(ENCODER_INCREMENTS) / std::f64::consts::TAU
}
/// Setpoint tick (0x2001) meaning "no setpoint yet": never integrated.
pub const NO_SETPOINT: u64 = u64::MAX;

/// The only mode of operation (0x6060): cyclic synchronous torque.
pub const MODE_CST: i8 = 10;

/// What the drive counted.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DriveCounters {
    /// SM2 buffers received in OP (a cycle's outputs).
    pub setpoints: u64,
    /// SM2 buffers outside OP (outputs not applied).
    pub setpoints_outside_op: u64,
    /// Setpoints whose torque was applied (operation enabled).
    pub setpoints_applied: u64,
    pub setpoints_not_enabled: u64,
    /// Setpoint ticks older than the drive's: not applied.
    pub setpoints_stale: u64,
    /// Setpoint ticks repeated (the same cycle's outputs again): no new period.
    pub setpoints_repeated: u64,
    /// Setpoint tick [`NO_SETPOINT`]: the controlword is evaluated, no period passes.
    pub setpoints_none: u64,
    /// Setpoint ticks beyond `max_tick_jump`: dropped.
    pub tick_jumps: u64,
    /// Times the real-time clock was aligned to a (new) SYNC0 grid.
    pub sync0_alignments: u64,
    /// Ticks without a setpoint, integrated with the held torque.
    pub setpoints_lost: u64,
    pub setpoints_saturated: u64,
    pub setpoints_non_finite: u64,
    pub transitions: u64,
    pub commands_illegal: u64,
    pub watchdog_trips: u64,
    /// The state tick at each watchdog trip.
    pub watchdog_trip_ticks: Vec<u64>,
    /// Periods integrated (the state tick).
    pub ticks: u64,
    pub mailbox: MailboxCounters,
}

/// The drive: CiA 402, the object dictionary's values, the plant axis.
pub struct DriveApp<X: Axis> {
    pub(crate) axis: X,
    pub(crate) settings: DriveSettings,
    pub(crate) machine: PowerMachine,
    pub(crate) al: AlState,
    pub(crate) rx: Mapping,
    pub(crate) tx: Mapping,
    /// 0x1C12:00 / 0x1C13:00 (0 or 1: the one PDO of each direction assigned).
    pub(crate) rx_assigned: u8,
    pub(crate) tx_assigned: u8,
    pub(crate) mode: i8,
    pub(crate) controlword: u16,
    pub(crate) target_torque: i16,
    pub(crate) target_torque_nm: f64,
    pub(crate) setpoint_tick: u64,
    pub(crate) rated_torque_mnm: u32,
    /// The torque being applied [N m].
    pub(crate) held: f64,
    pub(crate) next_tick: u64,
    pub(crate) error_code: u16,
    pub(crate) watchdog_fault: bool,
    next_period_ns: Option<u64>,
    /// The SYNC0 grid the real-time clock follows, once the MainDevice activated it.
    sync0: Option<Sync0>,
    pub counters: DriveCounters,
}

impl<X: Axis> DriveApp<X> {
    pub fn new(axis: X, settings: DriveSettings) -> DriveApp<X> {
        DriveApp {
            axis,
            rated_torque_mnm: settings.rated_torque_mnm.max(1),
            settings,
            machine: PowerMachine::new(),
            al: AlState::Init,
            rx: Mapping::default_rx(),
            tx: Mapping::default_tx(),
            rx_assigned: 1,
            tx_assigned: 1,
            mode: MODE_CST,
            controlword: 0,
            target_torque: 0,
            target_torque_nm: 0.0,
            setpoint_tick: 0,
            held: 0.0,
            next_tick: 0,
            error_code: 0,
            watchdog_fault: false,
            next_period_ns: None,
            sync0: None,
            counters: DriveCounters::default(),
        }
    }

    pub fn axis(&self) -> &X {
        &self.axis
    }
    pub fn power_state(&self) -> PowerState {
        self.machine.state()
    }
    /// The torque being applied [N m].
    pub fn applied_torque(&self) -> f64 {
        self.held
    }
    /// The state tick (periods integrated).
    pub fn tick(&self) -> u64 {
        self.next_tick
    }
    /// When the real-time clock integrates next [ns].
    pub fn next_period_ns(&self) -> Option<u64> {
        self.next_period_ns
    }

    pub(crate) fn statusword(&self) -> u16 {
        let s = self.machine.state();
        s.status_word()
            | if self.watchdog_fault && s == PowerState::Fault {
                cia402::sw::WATCHDOG
            } else {
                0
            }
    }

    fn torque_enabled(&self) -> bool {
        self.al == AlState::Op && self.machine.state().torque_enabled() && !self.watchdog_fault
    }

    fn integrate(&mut self, torque: f64) {
        self.axis.step(torque);
        self.next_tick += 1;
        self.counters.ticks = self.next_tick;
    }

    fn apply(&mut self, enabled: bool, u: f64) {
        if enabled {
            self.counters.setpoints_applied += 1;
        } else {
            self.counters.setpoints_not_enabled += 1;
        }
        self.held = u;
    }

    /// The torque this cycle's outputs command, limited [N m].
    fn commanded_torque(&mut self) -> f64 {
        let u = if self.rx.contains(Object::TargetTorqueNm) {
            self.target_torque_nm
        } else {
            f64::from(self.target_torque) * f64::from(self.rated_torque_mnm) * 1e-6
        };
        if !u.is_finite() {
            self.counters.setpoints_non_finite += 1;
            return self.held;
        }
        let lim = self.settings.torque_limit;
        if u.abs() > lim {
            self.counters.setpoints_saturated += 1;
            return u.clamp(-lim, lim);
        }
        u
    }
}

impl<X: Axis> Application for DriveApp<X> {
    fn output_len(&self) -> usize {
        if self.rx_assigned == 0 {
            0
        } else {
            self.rx.bytes()
        }
    }

    fn input_len(&self) -> usize {
        if self.tx_assigned == 0 {
            0
        } else {
            self.tx.bytes()
        }
    }

    fn mailbox(&mut self, al: AlState, request: &[u8], response: &mut [u8]) -> usize {
        self.al = al;
        let mut c = std::mem::take(&mut self.counters.mailbox);
        let n = coe::serve(self, &mut c, request, response);
        self.counters.mailbox = c;
        n
    }

    fn outputs(&mut self, al: AlState, data: &[u8], _now_ns: u64) {
        self.al = al;
        if al != AlState::Op {
            self.counters.setpoints_outside_op += 1;
            return;
        }
        self.counters.setpoints += 1;
        let had_tick = self.rx.contains(Object::SetpointTick);
        let rx = self.rx;
        rx.unpack(self, data);
        if self.rx.contains(Object::Controlword) {
            match self.machine.controlword(self.controlword) {
                Ok(Some(n)) => {
                    self.counters.transitions += 1;
                    if n == 15 {
                        self.watchdog_fault = false;
                        self.error_code = 0;
                    }
                }
                Ok(None) => {}
                Err(_) => self.counters.commands_illegal += 1,
            }
        }
        let enabled = self.torque_enabled();
        let u = if enabled {
            self.commanded_torque()
        } else {
            0.0
        };
        match self.settings.clock {
            Clock::RealTime { .. } => self.apply(enabled, u),
            Clock::Lockstep if !had_tick => {
                self.apply(enabled, u);
                self.integrate(u);
            }
            Clock::Lockstep => {
                let t = self.setpoint_tick;
                if t == NO_SETPOINT {
                    // The MainDevice has no setpoint yet (enable phase): no period passes.
                    self.counters.setpoints_none += 1;
                    return;
                }
                if t < self.next_tick {
                    if t + 1 == self.next_tick {
                        self.counters.setpoints_repeated += 1;
                    } else {
                        self.counters.setpoints_stale += 1;
                    }
                    return;
                }
                if t > self.next_tick.saturating_add(self.settings.max_tick_jump) {
                    self.counters.tick_jumps += 1;
                    return;
                }
                // Bounded by `max_tick_jump` (checked above).
                while self.next_tick < t {
                    self.counters.setpoints_lost += 1;
                    let h = if enabled { self.held } else { 0.0 };
                    self.integrate(h);
                }
                self.apply(enabled, u);
                self.integrate(u);
            }
        }
    }

    fn inputs(&mut self, al: AlState, out: &mut [u8]) {
        self.al = al;
        let tx = self.tx;
        tx.pack(self, out);
    }

    fn al_changed(&mut self, _from: AlState, to: AlState, cause: AlCause) {
        self.al = to;
        if cause == AlCause::Watchdog {
            if self.machine.fault() {
                self.counters.watchdog_trips += 1;
                self.counters.watchdog_trip_ticks.push(self.next_tick);
            }
            self.watchdog_fault = true;
            self.error_code = cia402::ERROR_WATCHDOG;
        } else if to != AlState::Op && self.machine.state().torque_enabled() {
            // Outputs are no longer valid: disable voltage (transition 9).
            let _ = self.machine.command(Cw::DisableVoltage);
            self.counters.transitions += 1;
        }
        if to != AlState::Op {
            self.held = 0.0;
        }
    }

    fn poll(&mut self, al: AlState, now_ns: u64, sync0: Option<Sync0>) {
        self.al = al;
        let Clock::RealTime { period_ns } = self.settings.clock else {
            return;
        };
        let mut period_ns = period_ns.max(1);
        if let Some(g) = sync0 {
            period_ns = g.cycle_ns;
            if self.sync0 != Some(g) && self.next_period_ns.is_some() {
                // Integrate on the SYNC0 pulses from the next one on (distributed clocks).
                self.sync0 = Some(g);
                self.counters.sync0_alignments += 1;
                let next = if now_ns < g.first_ns {
                    g.first_ns
                } else {
                    g.first_ns + ((now_ns - g.first_ns) / g.cycle_ns + 1) * g.cycle_ns
                };
                self.next_period_ns = Some(next);
            }
        }
        let next = match self.next_period_ns {
            Some(n) => n,
            None if al == AlState::Op => {
                // The clock starts with OP.
                self.next_period_ns = Some(now_ns + period_ns);
                return;
            }
            None => return,
        };
        let mut due = next;
        let mut n = 0u64;
        while due <= now_ns && n < self.settings.max_tick_jump.max(1) {
            let u = if self.torque_enabled() {
                self.held
            } else {
                0.0
            };
            self.integrate(u);
            due += period_ns;
            n += 1;
        }
        if due <= now_ns {
            // Further behind than max_tick_jump: the clock re-bases (counted as lost).
            let behind = (now_ns - due) / period_ns + 1;
            self.counters.setpoints_lost += behind;
            due += behind * period_ns;
        }
        self.next_period_ns = Some(due);
    }
}
