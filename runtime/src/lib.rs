//! What every HIL process shares and nothing control-specific.
//!
//! **For:** loading configuration files with errors that name the file, line and key
//! ([`config::load`], [`config::Source`], [`config::ConfigError`]); sample types, ports, the
//! cyclic clock and wait strategies ([`wait::Wait`], with the time-triggered
//! [`wait::Wait::Window`]); real-time setup and SCHED_FIFO permission ([`rt`]); telemetry; the
//! machine's facts a run records, sampled off the cyclic path ([`host`]: steal time, run-queue
//! wait, preemption model, RT throttling).
//!
//! **Not for:** anything about the plant, the controllers or the supervisor; this crate knows
//! no paper symbol. Crates define their own `#[serde(deny_unknown_fields)]` schemas and use
//! [`config::Source::error`] to report semantic errors at the offending key.
//!
//! ```
//! # use std::path::Path;
//! #[derive(serde::Deserialize)]
//! #[serde(deny_unknown_fields)]
//! struct Rate { hz: f64 }
//! let (rate, src): (Rate, _) = runtime::config::parse(Path::new("rate.toml"), "hz = -1.0").unwrap();
//! if rate.hz <= 0.0 {
//!     let err = src.error("hz", "must be positive");
//!     assert_eq!(err.to_string(), "rate.toml:1: key `hz`: must be positive");
//! }
//! ```

pub mod clock;
pub mod config;
pub mod drive;
pub mod host;
pub mod late;
pub mod lifeline;
pub mod ports;
pub mod rt;
pub mod samples;
pub mod signals;
pub mod telemetry;
pub mod timing;
pub mod wait;
