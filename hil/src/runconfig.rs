//! The scenario's `[runtime]` and `[budget]` tables: how the three processes run, and the
//! budget the run summary's verdict checks. Both are optional; the defaults are the
//! configuration measured best on a 2-core machine (all three processes polling with
//! `sched_yield`; see docs/performance.md).

use runtime::rt::RtSettings;
use runtime::timing::{Mode, Timing};
use runtime::wait::Wait;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawRole {
    pub core: Option<usize>,
    pub priority: Option<i32>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawRuntime {
    #[serde(default = "d_mode")]
    pub mode: String,
    #[serde(default = "d_wait")]
    pub wait: String,
    #[serde(default)]
    pub clock_spin_us: f64,
    #[serde(default = "d_torque_deadline")]
    pub torque_deadline: f64,
    #[serde(default = "d_command_deadline")]
    pub command_deadline: f64,
    #[serde(default = "d_safe_after")]
    pub safe_state_after: u32,
    #[serde(default = "d_peer_timeout")]
    pub peer_timeout_ms: f64,
    #[serde(default = "d_true")]
    pub lock_memory: bool,
    #[serde(default = "d_slack")]
    pub timer_slack_ns: u64,
    #[serde(default)]
    pub plant: RawRole,
    #[serde(default)]
    pub bank: RawRole,
    #[serde(default)]
    pub supervisor: RawRole,
}

impl Default for RawRuntime {
    fn default() -> Self {
        RawRuntime {
            mode: d_mode(),
            wait: d_wait(),
            clock_spin_us: 0.0,
            torque_deadline: d_torque_deadline(),
            command_deadline: d_command_deadline(),
            safe_state_after: d_safe_after(),
            peer_timeout_ms: d_peer_timeout(),
            lock_memory: true,
            timer_slack_ns: d_slack(),
            plant: RawRole::default(),
            bank: RawRole::default(),
            supervisor: RawRole::default(),
        }
    }
}

fn d_mode() -> String {
    "realtime".into()
}
fn d_wait() -> String {
    "yield".into()
}
fn d_torque_deadline() -> f64 {
    0.5
}
fn d_command_deadline() -> f64 {
    0.4
}
fn d_safe_after() -> u32 {
    5
}
fn d_peer_timeout() -> f64 {
    1000.0
}
fn d_true() -> bool {
    true
}
fn d_slack() -> u64 {
    1
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawBudget {
    #[serde(default = "d_rt_p99")]
    pub round_trip_p99_us: f64,
    pub round_trip_max_us: Option<f64>,
    #[serde(default = "d_sup_p99")]
    pub supervisor_p99_us: f64,
    #[serde(default)]
    pub max_deadline_misses: u64,
}

impl Default for RawBudget {
    fn default() -> Self {
        RawBudget {
            round_trip_p99_us: d_rt_p99(),
            round_trip_max_us: None,
            supervisor_p99_us: d_sup_p99(),
            max_deadline_misses: 0,
        }
    }
}

fn d_rt_p99() -> f64 {
    50.0
}
fn d_sup_p99() -> f64 {
    1.0
}

/// Which of the three processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Plant,
    Bank,
    Supervisor,
}

impl Role {
    pub const ALL: [Role; 3] = [Role::Plant, Role::Bank, Role::Supervisor];

    /// The binary (and telemetry file stem) of the role.
    pub fn binary(self) -> &'static str {
        match self {
            Role::Plant => "plant-emulator",
            Role::Bank => "controller-bank",
            Role::Supervisor => "supervisor",
        }
    }
}

/// Resolved `[runtime]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeSettings {
    pub mode: Mode,
    pub wait: Wait,
    pub clock_spin_ns: u64,
    /// Fractions of the period.
    pub torque_deadline: f64,
    pub command_deadline: f64,
    pub safe_state_after: u32,
    pub peer_timeout_ns: u64,
    pub lock_memory: bool,
    pub timer_slack_ns: u64,
    pub cores: [Option<usize>; 3],
    pub priorities: [Option<i32>; 3],
}

impl RuntimeSettings {
    /// The timing every process agrees on, for `ticks` ticks at `rate_hz`.
    pub fn timing(&self, rate_hz: f64, ticks: u64) -> Timing {
        let period = 1e9 / rate_hz;
        Timing {
            mode: self.mode,
            rate_hz,
            ticks,
            wait: self.wait,
            clock_spin_ns: self.clock_spin_ns,
            torque_deadline_ns: (self.torque_deadline * period) as u64,
            command_deadline_ns: (self.command_deadline * period) as u64,
            safe_state_after: self.safe_state_after,
            degraded_after: self.safe_state_after.div_ceil(2).max(1),
            peer_timeout_ns: self.peer_timeout_ns,
            connect_timeout_ns: 10_000_000_000,
        }
    }

    pub fn rt(&self, role: Role) -> RtSettings {
        let i = role as usize;
        RtSettings {
            core: self.cores[i],
            fifo_priority: self.priorities[i],
            lock_memory: self.lock_memory,
            timer_slack_ns: Some(self.timer_slack_ns),
        }
    }
}

/// Resolved `[budget]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Budget {
    pub round_trip_p99_us: f64,
    pub round_trip_max_us: Option<f64>,
    pub supervisor_p99_us: f64,
    pub max_deadline_misses: u64,
}

pub(crate) fn resolve_runtime(raw: &RawRuntime) -> Result<RuntimeSettings, (&'static str, String)> {
    let mode = raw.mode.parse::<Mode>().map_err(|e| ("runtime.mode", e))?;
    let wait = raw
        .wait
        .parse::<Wait>()
        .map_err(|e| ("runtime.wait", e.to_string()))?;
    if !(raw.clock_spin_us.is_finite() && raw.clock_spin_us >= 0.0) {
        return Err(("runtime.clock_spin_us", "must be >= 0".into()));
    }
    for (key, v) in [
        ("runtime.torque_deadline", raw.torque_deadline),
        ("runtime.command_deadline", raw.command_deadline),
    ] {
        if !(v.is_finite() && v > 0.0 && v < 1.0) {
            return Err((key, format!("a fraction of the period in (0, 1), got {v}")));
        }
    }
    if raw.command_deadline >= raw.torque_deadline {
        return Err((
            "runtime.command_deadline",
            format!(
            "must be below torque_deadline ({}): the bank must answer before the plant gives up",
            raw.torque_deadline
        ),
        ));
    }
    if raw.safe_state_after == 0 {
        return Err((
            "runtime.safe_state_after",
            "must be at least 1 missed tick".into(),
        ));
    }
    if !(raw.peer_timeout_ms.is_finite() && raw.peer_timeout_ms > 0.0) {
        return Err(("runtime.peer_timeout_ms", "must be positive".into()));
    }
    let cores_available = runtime::rt::core_count();
    let roles = [
        ("runtime.plant.core", &raw.plant),
        ("runtime.bank.core", &raw.bank),
        ("runtime.supervisor.core", &raw.supervisor),
    ];
    let mut cores = [None; 3];
    let mut priorities = [None; 3];
    for (i, (key, role)) in roles.iter().enumerate() {
        if let Some(c) = role.core {
            if c >= cores_available {
                return Err((
                    key,
                    format!(
                        "core {c} does not exist: this machine has cores 0..{}",
                        cores_available - 1
                    ),
                ));
            }
        }
        if let Some(p) = role.priority {
            if !(1..=99).contains(&p) {
                return Err((
                    [
                        "runtime.plant.priority",
                        "runtime.bank.priority",
                        "runtime.supervisor.priority",
                    ][i],
                    format!("SCHED_FIFO priority must be in 1..=99, got {p}"),
                ));
            }
        }
        cores[i] = role.core;
        priorities[i] = role.priority;
    }
    Ok(RuntimeSettings {
        mode,
        wait,
        clock_spin_ns: (raw.clock_spin_us * 1e3) as u64,
        torque_deadline: raw.torque_deadline,
        command_deadline: raw.command_deadline,
        safe_state_after: raw.safe_state_after,
        peer_timeout_ns: (raw.peer_timeout_ms * 1e6) as u64,
        lock_memory: raw.lock_memory,
        timer_slack_ns: raw.timer_slack_ns,
        cores,
        priorities,
    })
}

pub(crate) fn resolve_budget(raw: &RawBudget) -> Result<Budget, (&'static str, String)> {
    for (key, v) in [
        ("budget.round_trip_p99_us", raw.round_trip_p99_us),
        ("budget.supervisor_p99_us", raw.supervisor_p99_us),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err((key, format!("a budget must be positive, got {v}")));
        }
    }
    if let Some(v) = raw.round_trip_max_us {
        if !(v.is_finite() && v > 0.0) {
            return Err((
                "budget.round_trip_max_us",
                format!("a budget must be positive, got {v}"),
            ));
        }
    }
    Ok(Budget {
        round_trip_p99_us: raw.round_trip_p99_us,
        round_trip_max_us: raw.round_trip_max_us,
        supervisor_p99_us: raw.supervisor_p99_us,
        max_deadline_misses: raw.max_deadline_misses,
    })
}
