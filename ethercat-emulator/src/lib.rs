//! An EtherCAT SubDevice emulator: what stands on the wire in place of a real CiA 402 servo
//! drive, so a MainDevice (the `ethercat` drive backend on `ethercrab`) can be tested with no
//! hardware.
//!
//! **For:** [`esc::Esc`], the SubDevice controller as ETG.1000.4/.6 publishes it, a pure state
//! machine `frame bytes in -> frame bytes out` over an emulated register space (station
//! addressing, the SII EEPROM of [`sii`], the AL state machine with its status codes, sync
//! managers, FMMUs and logical addressing, the DC registers, the sync-manager watchdog); the
//! frame codec [`frame`]; the CoE SDO mailbox server [`coe`] over the object dictionary
//! [`od`]; the drive behind it, [`drive::DriveApp`] (CiA 402 power states, cyclic synchronous
//! torque, the plant as a [`drive_emulator::server::Axis`]); and the raw-socket server
//! [`server`] (AF_PACKET, EtherType 0x88A4) with the seeded link faults of the UDP drive
//! emulator. The `ethercat-emulator` binary (`hil/src/bin/ethercat-emulator.rs`) serves a
//! scenario's plant with it.
//!
//! **Not for:** the control loop's processes (none links this crate), more than one SubDevice
//! per emulator, EoE/FoE/SoE, SDO information, segmented SDO transfers, bit-granular FMMUs.
//!
//! ```
//! use ethercat_emulator::{frame, new_subdevice, drive::{Clock, DriveSettings}};
//! # struct Still; impl drive_emulator::server::Axis for Still {
//! #     fn state(&self) -> [f64; 4] { [0.0; 4] } fn step(&mut self, _u: f64) {} }
//! let settings = DriveSettings { clock: Clock::Lockstep, torque_limit: 10.0,
//!     rated_torque_mnm: 10_000, max_tick_jump: 100 };
//! let mut esc = new_subdevice(Still, settings);
//! // BRD of the type register: one SubDevice answers, the working counter says so.
//! let mut f = frame::build([0x10; 6], &[(frame::Command::Brd, 0, 0, &[0], 0)]);
//! esc.process(&mut f, 0);
//! assert_eq!(u16::from_le_bytes([f[f.len() - 2], f[f.len() - 1]]), 1);
//! ```

pub mod coe;
pub mod drive;
pub mod esc;
pub mod frame;
pub mod identity;
pub mod layout;
pub mod od;
pub mod server;
pub mod sii;

use drive_emulator::server::Axis;

/// The emulated drive: an ESC with its SII and the CiA 402 drive behind it.
pub type SubDevice<X> = esc::Esc<drive::DriveApp<X>>;

/// A SubDevice after power-on (INIT), serving `axis`.
pub fn new_subdevice<X: Axis>(axis: X, settings: drive::DriveSettings) -> SubDevice<X> {
    esc::Esc::new(drive::DriveApp::new(axis, settings), sii::image())
}
