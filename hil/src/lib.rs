//! The user-facing commands' library: scenario files, the deterministic simulation and the
//! run record (`summary.json`, `trajectory.csv`).
//!
//! Not for: control logic (in `supervisor`) or the plant model (in `plant-emulator`); this crate
//! wires them together on a simulated clock. Main types: [`scenario::Scenario`],
//! [`sim::run`], [`summary::Summary`].

pub mod campaign;
pub mod drivelink;
pub mod entry;
pub mod launch;
pub mod runconfig;
pub mod scenario;
pub mod shadow;
pub mod sim;
pub mod summary;
pub mod verdict;
