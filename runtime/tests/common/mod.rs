//! Test payloads: the runtime knows no application, so its tests bring their own. They have
//! the shape of a cyclic loop's streams (a state out, a command, a torque back) and names of
//! their own, so they never meet the application's services.

#![allow(dead_code)]

use runtime::ports::ZeroCopySend;

pub const MAX_CANDIDATES: usize = 16;
pub const FLAG_STALE_COMMAND: u32 = 1 << 0;
pub const FLAG_LAST: u32 = 1 << 3;
pub const FLAG_DEGRADED: u32 = 1 << 4;
pub const EVENT_DETECTED: u32 = 1;
pub const EVENT_SWITCHED: u32 = 2;

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("runtime-test::StateSample.v1")]
pub struct StateSample {
    pub seq: u64,
    pub t_pub_ns: u64,
    pub t_grid_ns: u64,
    pub x: [f64; 4],
    pub flags: u32,
    pub _pad: u32,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("runtime-test::Command.v1")]
pub struct Command {
    pub seq: u64,
    pub t_state_ns: u64,
    pub t_recv_ns: u64,
    pub t_pub_ns: u64,
    pub x: [f64; 4],
    pub active: u32,
    pub event: u32,
    pub flags: u32,
    pub _pad: u32,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("runtime-test::TorqueSample.v1")]
pub struct TorqueSample {
    pub seq: u64,
    pub t_state_ns: u64,
    pub t_cmd_pub_ns: u64,
    pub t_cmd_recv_ns: u64,
    pub t_pub_ns: u64,
    pub torque: f64,
    pub active: u32,
    pub n_candidates: u32,
    pub candidates: [f64; MAX_CANDIDATES],
    pub flags: u32,
    pub _pad: u32,
}

/// Claims [`StateSample`]'s type name with another layout: iceoryx2 must refuse it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("runtime-test::StateSample.v1")]
pub struct Impostor {
    pub seq: u32,
}
