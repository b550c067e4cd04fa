//! What every cyclic process shares, and nothing of this application.
//!
//! **For:** loading configuration files with errors that name the file, line and key
//! ([`config::load`], [`config::Source`], [`config::ConfigError`]); typed iceoryx2 ports over
//! any zero-copy payload, the service named after the payload's type ([`ports::Ports`],
//! [`ports::Publisher`], [`ports::Subscriber`], [`ports::RunId`], `cleanup_run`); the cyclic
//! clock on absolute deadlines ([`clock::CyclicClock`]) and the wait strategies
//! ([`wait::Wait`], with the time-triggered [`wait::Wait::Window`]); real-time setup and SCHED_FIFO permission ([`rt`]);
//! SIGINT/SIGTERM as a stop flag ([`signals`]); a single-writer sequence lock through which a
//! loop hands a snapshot of its numbers to a non-real-time thread ([`seqlock::SeqLock`]) and its records through a ring whose producer never waits ([`spsc`]); latency histograms recorded in the loop and
//! written by a thread ([`telemetry::LatencyHistogram`], [`telemetry::HlogWriter`]); the
//! parent-death signal and the sweep of dead runs ([`lifeline`]); the machine's facts a run
//! records, sampled off the cyclic path ([`host`]: steal time, run-queue wait, preemption
//! model, RT throttling; [`stall`]: a probe thread per CPU that sees the vCPU stop; [`offcpu`]: the
//! time a loop thread wanted to run and did not, per tick); keeping the loop's CPUs out of the idle
//! loop for a run ([`awake`]).
//!
//! **Not for:** anything about the plant, the controllers, the supervisor or their protocol;
//! this crate knows no paper symbol, no sample type and no topic. The application's samples,
//! flags, timing contract and late-tick kinds are the `protocol` crate's, the drive link the `drive` crate's;
//! `tests/layering.rs` fails if this crate ever depends on them, on the control crates or on
//! nalgebra. Crates define their own `#[serde(deny_unknown_fields)]` schemas and use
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

pub mod awake;
pub mod clock;
pub mod config;
pub mod host;
pub mod lifeline;
pub mod offcpu;
pub mod ports;
pub mod rt;
pub mod seqlock;
pub mod signals;
pub mod spsc;
pub mod stall;
pub mod telemetry;
pub mod wait;
