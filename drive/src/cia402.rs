//! The drive-side power state machine after CiA 402 (IEC 61800-7-201), and the setpoint
//! watchdog.
//!
//! Commands are decoded from the controlword as in the CiA 402 table (bit 0 switch on, 1
//! enable voltage, 2 quick stop (active low), 3 enable operation, 7 fault reset on a rising
//! edge). A command that the current state has no transition for is rejected ([`Illegal`]) and
//! the state stays; a command that keeps the state (e.g. enable operation while operation
//! enabled, the normal cyclic case) is accepted with no transition. Only "operation enabled"
//! applies torque.

/// The CiA 402 power states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PowerState {
    NotReadyToSwitchOn,
    SwitchOnDisabled,
    ReadyToSwitchOn,
    SwitchedOn,
    OperationEnabled,
    QuickStopActive,
    FaultReactionActive,
    Fault,
}

/// The controlword commands of CiA 402.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Shutdown,
    /// Also "disable operation" (same bits, 0b0111).
    SwitchOn,
    /// "Switch on + enable operation" / "enable operation" (0b1111).
    EnableOperation,
    DisableVoltage,
    QuickStop,
    FaultReset,
}

/// Controlword values that encode each command (the canonical ones a master writes).
pub mod cw {
    pub const SHUTDOWN: u16 = 0x0006;
    pub const SWITCH_ON: u16 = 0x0007;
    pub const DISABLE_OPERATION: u16 = 0x0007;
    pub const ENABLE_OPERATION: u16 = 0x000F;
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    pub const QUICK_STOP: u16 = 0x0002;
    pub const FAULT_RESET: u16 = 0x0080;
}

/// Status word bits.
pub mod sw {
    pub const READY_TO_SWITCH_ON: u16 = 1 << 0;
    pub const SWITCHED_ON: u16 = 1 << 1;
    pub const OPERATION_ENABLED: u16 = 1 << 2;
    pub const FAULT: u16 = 1 << 3;
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Active low: 0 while a quick stop is active.
    pub const QUICK_STOP: u16 = 1 << 5;
    pub const SWITCH_ON_DISABLED: u16 = 1 << 6;
    pub const WARNING: u16 = 1 << 7;
    /// Manufacturer-specific (bit 8): the setpoint watchdog tripped since the last fault reset.
    pub const WATCHDOG: u16 = 1 << 8;
}

/// Error code of a watchdog trip (CiA 301 0x8130: life guard / heartbeat error).
pub const ERROR_WATCHDOG: u16 = 0x8130;

/// The master's side of the power-up sequence: the controlword that moves a drive showing
/// `state` one step towards "operation enabled" (transitions 2, 3, 4; 16 from quick stop).
/// A drive in fault needs a fault reset first: an error naming the state.
pub fn enable_step(state: Option<PowerState>) -> Result<u16, String> {
    match state {
        None | Some(PowerState::SwitchOnDisabled | PowerState::NotReadyToSwitchOn) => {
            Ok(cw::SHUTDOWN)
        }
        Some(PowerState::ReadyToSwitchOn) => Ok(cw::SWITCH_ON),
        Some(
            PowerState::SwitchedOn | PowerState::QuickStopActive | PowerState::OperationEnabled,
        ) => Ok(cw::ENABLE_OPERATION),
        Some(s @ (PowerState::Fault | PowerState::FaultReactionActive)) => Err(format!(
            "enable: the drive is in {s:?}: a fault reset must come first"
        )),
    }
}

/// The master's fault reset: the controlword of each try, disable voltage and fault reset in
/// turn, so every second frame carries a rising edge of bit 7 (transition 15).
pub fn fault_reset_steps() -> impl FnMut(Option<PowerState>) -> Result<u16, String> {
    let mut edge = false;
    move |_| {
        edge = !edge;
        Ok(if edge {
            cw::DISABLE_VOLTAGE
        } else {
            cw::FAULT_RESET
        })
    }
}

/// Where a master's disable ends: the power stage off, or a fault.
pub fn disabled(state: Option<PowerState>) -> bool {
    matches!(
        state,
        Some(PowerState::SwitchOnDisabled | PowerState::Fault)
    )
}

/// Decodes a controlword into its command (bit 7 set means fault reset; the edge is the
/// machine's business).
pub fn decode(controlword: u16) -> Command {
    let b = |i: u16| controlword & (1 << i) != 0;
    if b(7) {
        Command::FaultReset
    } else if !b(1) {
        Command::DisableVoltage
    } else if !b(2) {
        Command::QuickStop
    } else if !b(0) {
        Command::Shutdown
    } else if !b(3) {
        Command::SwitchOn
    } else {
        Command::EnableOperation
    }
}

impl PowerState {
    /// The status word of the state (bits 0-3, 5, 6 as in CiA 402; bit 4 with the voltage).
    pub fn status_word(self) -> u16 {
        use sw::*;
        match self {
            PowerState::NotReadyToSwitchOn => 0,
            PowerState::SwitchOnDisabled => SWITCH_ON_DISABLED,
            PowerState::ReadyToSwitchOn => QUICK_STOP | READY_TO_SWITCH_ON,
            PowerState::SwitchedOn => {
                QUICK_STOP | VOLTAGE_ENABLED | READY_TO_SWITCH_ON | SWITCHED_ON
            }
            PowerState::OperationEnabled => {
                QUICK_STOP | VOLTAGE_ENABLED | READY_TO_SWITCH_ON | SWITCHED_ON | OPERATION_ENABLED
            }
            PowerState::QuickStopActive => {
                VOLTAGE_ENABLED | READY_TO_SWITCH_ON | SWITCHED_ON | OPERATION_ENABLED
            }
            PowerState::FaultReactionActive => {
                READY_TO_SWITCH_ON | SWITCHED_ON | OPERATION_ENABLED | FAULT
            }
            PowerState::Fault => FAULT,
        }
    }

    /// The state a status word shows (the masks of CiA 402); `None` for a pattern no state
    /// has.
    pub fn from_status_word(w: u16) -> Option<PowerState> {
        let all = [
            PowerState::NotReadyToSwitchOn,
            PowerState::SwitchOnDisabled,
            PowerState::ReadyToSwitchOn,
            PowerState::SwitchedOn,
            PowerState::OperationEnabled,
            PowerState::QuickStopActive,
            PowerState::FaultReactionActive,
            PowerState::Fault,
        ];
        let core = w & 0x006F;
        all.into_iter().find(|s| s.status_word() & 0x006F == core)
    }

    /// Whether the drive applies torque in this state.
    pub fn torque_enabled(self) -> bool {
        self == PowerState::OperationEnabled
    }
}

/// A command the current state has no transition for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Illegal {
    pub state: PowerState,
    pub command: Command,
}

impl std::fmt::Display for Illegal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "command {:?} is illegal in state {:?}",
            self.command, self.state
        )
    }
}

/// The power state machine. Transition numbers are those of the CiA 402 diagram.
#[derive(Debug, Clone)]
pub struct PowerMachine {
    state: PowerState,
    last_reset_bit: bool,
}

impl Default for PowerMachine {
    fn default() -> Self {
        Self::new()
    }
}

impl PowerMachine {
    /// After power-on: transitions 0 and 1 run at once (self test passed).
    pub fn new() -> PowerMachine {
        PowerMachine {
            state: PowerState::SwitchOnDisabled,
            last_reset_bit: false,
        }
    }

    pub fn state(&self) -> PowerState {
        self.state
    }

    /// Evaluates a controlword: `Ok(Some(n))` took transition n, `Ok(None)` kept the state,
    /// `Err` rejected an illegal command (state unchanged).
    pub fn controlword(&mut self, controlword: u16) -> Result<Option<u8>, Illegal> {
        let reset = controlword & cw::FAULT_RESET != 0;
        let rising = reset && !self.last_reset_bit;
        self.last_reset_bit = reset;
        let command = decode(controlword);
        if command == Command::FaultReset && !rising {
            // Bit 7 held high: no new edge, nothing to do.
            return Ok(None);
        }
        self.command(command)
    }

    /// Applies one command.
    pub fn command(&mut self, command: Command) -> Result<Option<u8>, Illegal> {
        use Command as C;
        use PowerState as S;
        let (next, n) = match (self.state, command) {
            (S::SwitchOnDisabled, C::Shutdown) => (S::ReadyToSwitchOn, 2),
            (S::SwitchOnDisabled, C::DisableVoltage | C::QuickStop) => return Ok(None),
            (S::ReadyToSwitchOn, C::SwitchOn) => (S::SwitchedOn, 3),
            // "Switch on + enable operation": transition 3, then 4 on the next evaluation.
            (S::ReadyToSwitchOn, C::EnableOperation) => (S::SwitchedOn, 3),
            (S::ReadyToSwitchOn, C::Shutdown) => return Ok(None),
            (S::ReadyToSwitchOn, C::DisableVoltage | C::QuickStop) => (S::SwitchOnDisabled, 7),
            (S::SwitchedOn, C::EnableOperation) => (S::OperationEnabled, 4),
            (S::SwitchedOn, C::Shutdown) => (S::ReadyToSwitchOn, 6),
            (S::SwitchedOn, C::SwitchOn) => return Ok(None),
            (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => (S::SwitchOnDisabled, 10),
            (S::OperationEnabled, C::SwitchOn) => (S::SwitchedOn, 5),
            (S::OperationEnabled, C::Shutdown) => (S::ReadyToSwitchOn, 8),
            (S::OperationEnabled, C::DisableVoltage) => (S::SwitchOnDisabled, 9),
            (S::OperationEnabled, C::QuickStop) => (S::QuickStopActive, 11),
            (S::OperationEnabled, C::EnableOperation) => return Ok(None),
            (S::QuickStopActive, C::DisableVoltage) => (S::SwitchOnDisabled, 12),
            (S::QuickStopActive, C::EnableOperation) => (S::OperationEnabled, 16),
            (S::QuickStopActive, C::QuickStop) => return Ok(None),
            (S::Fault, C::FaultReset) => (S::SwitchOnDisabled, 15),
            (s, C::FaultReset) if s != S::Fault && s != S::FaultReactionActive => return Ok(None),
            (state, command) => return Err(Illegal { state, command }),
        };
        self.state = next;
        Ok(Some(n))
    }

    /// A fault (e.g. the watchdog): transition 13 to "fault reaction active" (torque removed),
    /// then 14 to "fault" once the reaction completed, which here is at once. Returns whether
    /// the drive was not already in fault.
    pub fn fault(&mut self) -> bool {
        if matches!(
            self.state,
            PowerState::Fault | PowerState::FaultReactionActive
        ) {
            return false;
        }
        self.state = PowerState::FaultReactionActive; // 13
        self.state = PowerState::Fault; // 14
        true
    }
}

/// The setpoint watchdog: armed while torque is enabled, it trips when `limit` drive periods
/// passed without a valid setpoint (like a drive's sync-manager watchdog).
#[derive(Debug, Clone)]
pub struct Watchdog {
    limit: u32,
    missed: u32,
}

impl Watchdog {
    pub fn new(limit: u32) -> Watchdog {
        Watchdog {
            limit: limit.max(1),
            missed: 0,
        }
    }

    pub fn limit(&self) -> u32 {
        self.limit
    }

    /// Periods without a setpoint so far.
    pub fn missed(&self) -> u32 {
        self.missed
    }

    /// A valid setpoint arrived: the count restarts.
    pub fn feed(&mut self) {
        self.missed = 0;
    }

    /// One drive period ended without a setpoint. Returns true exactly once, on the period
    /// that reaches the limit (the drive must then remove torque).
    pub fn period_elapsed(&mut self) -> bool {
        if self.missed >= self.limit {
            return false;
        }
        self.missed += 1;
        self.missed == self.limit
    }

    /// Whether the limit was reached (torque must stay off until a new setpoint and a fault
    /// reset).
    pub fn expired(&self) -> bool {
        self.missed >= self.limit
    }
}
