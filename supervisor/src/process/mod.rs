//! The two processes of this crate, one cycle file each: [`bank`] (the controller bank) and
//! [`supervise`] (the supervisor). The binaries in `hil/src/bin/` load the configuration and
//! call these.
pub mod bank;
pub mod supervise;
