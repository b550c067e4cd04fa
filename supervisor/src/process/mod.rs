//! The two processes of this crate, one cycle file each: [`bank`] (the controller bank) and
//! [`supervise`] (the supervisor), and the input [`guard`] both run every state sample through.
//! The binaries in `hil/src/bin/` load the configuration and call these.
pub mod bank;
pub mod guard;
pub mod supervise;
