//! The one-link flexible-joint manipulator of Yang, Jiang and Staroswiecki (Automatica 2009,
//! section 5), emulated for the hardware-in-the-loop runtime.
//!
//! **For:** the plant interface ([`PlantModel`]: dimensions, derivative, the affine/sector form,
//! parameter boxes per fault mode, state names; every plant behind it, [`PlantConfig`] for the
//! flexible joint and [`two_mass::TwoMassConfig`] for a two-mass drive train), the plant model
//! ([`model`]: equations, the sector-linear form used by design),
//! its configuration ([`PlantConfig`], [`ModeSpec`]: nominal parameters, the certified
//! disturbance bound `dbar` and the fault modes 1..5 of the paper), fault injection
//! ([`FaultSpec`] → [`FaultSchedule`]), what a scenario needs of a plant file ([`PlantFile`]:
//! limits, admissible disturbances, fault parameters by name), the injected disturbance ([`Disturbance`]), the
//! stepping plant ([`Plant`], [`rk4_step`]), the plant side's per-tick actuator node
//! ([`node::Actuator`]: limit, held torque, safe state) and the model behind the drive
//! interface ([`drive::EmulatorDrive`]).
//!
//! **Not for:** controllers, certificates or the supervisor; no IPC, clock or I/O beyond reading
//! its config: the plant process's cycle (clock, ports, deadlines) is the `executor` crate's,
//! the drive emulator's server the `drive-emulator` crate's. [`Plant::truth`] is telemetry:
//! the supervisor side must never read it. [`Plant::step`] does not allocate.
//!
//! ```
//! use nalgebra::Vector4;
//! use plant_emulator::{Disturbance, FaultSpec, Plant, PlantConfig};
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/plant.toml");
//! let cfg = PlantConfig::load(path.as_ref()).unwrap();
//! let paper = FaultSpec { mode: 1, onset_s: 1.5, b: Some(11.69), ..Default::default() };
//! let fault = paper.resolve(&cfg).unwrap();
//! let d = Disturbance::new(&cfg.disturbance, &cfg.nominal);
//! let mut plant = Plant::new(&cfg, Vector4::new(1.0, 0.4, 0.5, 0.1), Some(fault), d);
//! for _ in 0..2000 {
//!     plant.step(0.0, 1e-3);
//! }
//! assert_eq!(plant.truth().mode, Some(0));
//! ```

pub mod config;
pub mod disturbance;
pub mod drive;
pub mod fault;
pub mod file;
pub mod model;
pub mod node;
pub mod plant;
pub mod two_mass;

pub use config::{model_of, ModeSpec, PlantConfig, PlantKind};
pub use disturbance::{Disturbance, DisturbanceSpec};
pub use fault::{FaultSchedule, FaultSpec};
pub use file::PlantFile;
pub use model::{Params, PlantModel, Sector, SpringSign, MAX_THETA, SIN_SECTOR_MIN};
pub use plant::{rk4, rk4_step, GroundTruth, Plant};
