//! The user-facing commands' library: scenario files, the deterministic simulation, the
//! launcher of `hil run` and what the process binaries share, and what each run records as
//! `run.mcap` ([`recording`]). The run record's files (`summary.json`, `trajectory.csv`,
//! `run.mcap`, `runs.csv`) are the `record` crate's.
//!
//! Not for: control logic (in `supervisor`) or the plant model (in `plant-emulator`); this crate
//! wires them together on a simulated clock. Main types: [`scenario::Scenario`],
//! [`sim::run`], [`launch::run`].

pub mod campaign;
pub mod drivelink;
pub mod ecatlink;
pub mod entry;
pub mod launch;
pub mod live;
pub mod progress;
pub mod recording;
pub mod runconfig;
pub mod scenario;
pub mod shadow;
pub mod sim;
pub mod verdict;
