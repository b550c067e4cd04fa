//! The scenario's `[runtime]` and `[budget]` tables: how the three processes run, and the
//! budget the run summary's verdict checks. Both are optional; the defaults are the
//! configuration measured best under load on a 2-core machine (SCHED_FIFO, time-triggered
//! polling windows; see README, "Performance").

use std::net::SocketAddr;

use drive_emulator::server::LinkFaults;
use protocol::timing::{Mode, Timing};
use runtime::rt::RtSettings;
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
    /// Unset: [`RuntimeSettings::command_deadline_at`]'s default, which depends on the rate.
    pub command_deadline: Option<f64>,
    /// The grid's ticks this fraction of a period past multiples of the period (0: on them,
    /// where the kernel's own tick falls). Unset: [`RuntimeSettings::grid_phase_at`]'s
    /// default, which depends on the rate.
    pub grid_phase: Option<f64>,
    /// Consecutive late ticks that latch the plant's safe state (overrides `safe_state_after_ms`).
    pub safe_state_after: Option<u32>,
    /// How long torque may be missing before the plant latches its safe state [ms]: a time, so
    /// a loaded machine's stalls (vCPU stalls of up to ~8 ms here) do not latch it at any rate.
    #[serde(default = "d_safe_after_ms")]
    pub safe_state_after_ms: f64,
    #[serde(default = "d_peer_timeout")]
    pub peer_timeout_ms: f64,
    /// How long a process waits for its peers to appear (every process started by hand
    /// waits for the other two).
    #[serde(default = "d_connect_timeout")]
    pub connect_timeout_ms: f64,
    /// Lockstep only: run at most this fast, as a fraction of real time (1: a tick per
    /// period, 0.25: four times slower; 0, the default: as fast as the processes go).
    #[serde(default)]
    pub lockstep_pace: f64,
    #[serde(default = "d_true")]
    pub lock_memory: bool,
    #[serde(default = "d_slack")]
    pub timer_slack_ns: u64,
    /// Realtime: keep the loop's CPUs out of the idle loop for the run (`runtime::awake`: a
    /// nice-19 spinner per loop CPU, run by `hil run`; the CPU latency request is `pm_qos`'s). Off by
    /// default: on a VM with a CPU quota it spends the quota (README, "Keeping the loop's
    /// CPUs awake").
    #[serde(default)]
    pub keep_awake: bool,
    /// Realtime: hold a CPU latency QoS request of 0 us for the run (`runtime::awake::
    /// CpuLatency`: an idle CPU polls instead of halting, taking no CPU time from any task).
    /// On by default; refused without root (README, "Keeping the loop's CPUs awake").
    #[serde(default = "d_true")]
    pub pm_qos: bool,
    /// Where the three cyclic threads run when no role names its core: `auto` (realtime:
    /// plant and bank on the first CPU this process may use, the supervisor on the second,
    /// [`Placement::Auto`]) or `free` (left to the scheduler).
    #[serde(default = "d_placement")]
    pub placement: String,
    /// Scheduling of the three cyclic threads: `fifo` (SCHED_FIFO at `priority`) or `other`.
    pub sched: Option<String>,
    /// SCHED_FIFO priority of the three cyclic threads (a role's own `priority` wins).
    pub priority: Option<i32>,
    #[serde(default)]
    pub plant: RawRole,
    #[serde(default)]
    pub bank: RawRole,
    #[serde(default)]
    pub supervisor: RawRole,
    /// `[runtime.drive]`: which drive the plant process talks to (docs/drive.md).
    #[serde(default)]
    pub drive: RawDrive,
}

/// `[runtime.drive]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawDrive {
    /// `emulator` (in process), `udp` (a drive speaking the UDP cyclic protocol) or
    /// `ethercat` (a CiA 402 drive on an EtherCAT segment, docs/ethercat.md).
    #[serde(default = "d_backend")]
    pub backend: String,
    /// udp: the drive's address, `ip:port`.
    pub address: Option<String>,
    /// udp: this side's address (default `0.0.0.0:0`).
    pub local: Option<String>,
    /// The drive removes torque after this many periods without a setpoint (overrides
    /// `watchdog_ms`; a tick count a loaded machine's stall can reach at high rates).
    pub watchdog_periods: Option<u32>,
    /// The drive removes torque after this long without a setpoint [ms] (default 50).
    pub watchdog_ms: Option<f64>,
    /// udp: the link's key file (64 hex digits, user-only), relative to the scenario file.
    pub key_file: Option<String>,
    /// udp: lab only, no MAC (both sides must opt in).
    #[serde(default)]
    pub plaintext: bool,
    /// udp: frames whose tick is further than this from the receiver's are dropped (default:
    /// one second of ticks).
    pub max_tick_jump: Option<u64>,
    /// The actuator's torque limit [N·m] (saturated beyond, counted).
    pub torque_limit: Option<f64>,
    /// udp: `hil run` starts the drive emulator (listening on `address`) and waits for it.
    #[serde(default)]
    pub spawn_emulator: bool,
    /// udp: the network namespace the spawned drive emulator runs in (`ip netns exec`).
    pub emulator_netns: Option<String>,
    /// udp, ethercat: link faults the drive emulator injects.
    #[serde(default)]
    pub faults: RawLinkFaults,
    /// ethercat: the network interface of the EtherCAT segment (this side).
    pub interface: Option<String>,
    /// ethercat: the SubDevice's index on the bus (default 0, the first).
    pub position: Option<u16>,
    /// ethercat: the spawned emulator's interface (the other end of the link).
    pub emulator_interface: Option<String>,
    /// ethercat: `exact` (the emulator's REAL64 objects, bit-identical lockstep; default) or
    /// `integer` (a real drive's integer objects only, scaled).
    pub objects: Option<String>,
    /// ethercat: the identity required of the SubDevice (default: the emulator's).
    pub vendor_id: Option<u32>,
    pub product_code: Option<u32>,
    /// ethercat, integer objects: encoder increments per revolution of the motor and the load
    /// encoder (default: read 0x608F, the load encoder alike).
    pub counts_per_rev: Option<f64>,
    pub load_counts_per_rev: Option<f64>,
}

impl Default for RawDrive {
    fn default() -> Self {
        RawDrive {
            backend: d_backend(),
            address: None,
            local: None,
            watchdog_periods: None,
            watchdog_ms: None,
            key_file: None,
            plaintext: false,
            max_tick_jump: None,
            torque_limit: None,
            spawn_emulator: false,
            emulator_netns: None,
            faults: RawLinkFaults::default(),
            interface: None,
            position: None,
            emulator_interface: None,
            objects: None,
            vendor_id: None,
            product_code: None,
            counts_per_rev: None,
            load_counts_per_rev: None,
        }
    }
}

/// `[runtime.drive.faults]`: rates in [0, 1].
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawLinkFaults {
    #[serde(default)]
    pub drop: f64,
    #[serde(default)]
    pub delay: f64,
    #[serde(default)]
    pub delay_us: f64,
    #[serde(default)]
    pub duplicate: f64,
    #[serde(default)]
    pub reorder: f64,
    #[serde(default)]
    pub corrupt: f64,
    #[serde(default)]
    pub rx_drop: f64,
    #[serde(default)]
    pub rx_corrupt: f64,
    #[serde(default)]
    pub seed: u64,
    pub cut_after_tick: Option<u64>,
    #[serde(default)]
    pub cut_ms: f64,
}

fn d_backend() -> String {
    "emulator".into()
}
/// The drive watchdog's default [ms]: far above this host's stalls under load (~8 ms), in the
/// range of a real drive's (tens of ms). docs/drive.md.
pub const DEFAULT_WATCHDOG_MS: f64 = 50.0;

impl Default for RawRuntime {
    fn default() -> Self {
        RawRuntime {
            mode: d_mode(),
            wait: d_wait(),
            sched: None,
            priority: None,
            clock_spin_us: 0.0,
            torque_deadline: d_torque_deadline(),
            command_deadline: None,
            grid_phase: None,
            safe_state_after: None,
            safe_state_after_ms: d_safe_after_ms(),
            peer_timeout_ms: d_peer_timeout(),
            connect_timeout_ms: d_connect_timeout(),
            lockstep_pace: 0.0,
            lock_memory: true,
            timer_slack_ns: d_slack(),
            keep_awake: false,
            pm_qos: true,
            placement: d_placement(),
            plant: RawRole::default(),
            bank: RawRole::default(),
            supervisor: RawRole::default(),
            drive: RawDrive::default(),
        }
    }
}

/// The shipped scheduling of the cyclic threads (see README, "Performance").
pub const DEFAULT_SCHED: &str = "fifo";

fn d_mode() -> String {
    "realtime".into()
}
fn d_wait() -> String {
    "window".into()
}
fn d_torque_deadline() -> f64 {
    0.5
}
/// The bank's default command deadline, as a fraction of the period: a stale command (the
/// supervisor's vCPU stopped) then costs the round trip 0.15 T, inside the p99.9 budget of a
/// quarter period; the supervisor's longer window keeps its slack
/// ([`RuntimeSettings::wait_for`]). Measured against 0.4 T in README, "The command deadline".
pub const DEFAULT_COMMAND_DEADLINE: f64 = 0.15;

/// The default command deadline is never shorter than this, ns: the supervisor's own path
/// (the state's hop to its CPU, its step, the command's hop back) reaches 17 us at p99 and
/// 40-80 us at p99.9 on this 2-vCPU VM (`hop_*` histograms), so 0.15 T at 10 kHz (15 us)
/// made stale commands of ordinary ticks: 3-5x the late ticks of 0.4 T beside two hogs.
pub const MIN_COMMAND_DEADLINE_NS: f64 = 40_000.0;

/// The supervisor's slack on a CPU of its own, as a fraction of the period: from its window's
/// opening to the bank's command deadline ([`RuntimeSettings::wait_for`]).
pub const SUPERVISOR_SLACK: f64 = 0.6;
/// The plant's default safe-state delay: a drive's own watchdog is typically tens of ms; the
/// longest vCPU stall measured here under load is ~8 ms.
pub const DEFAULT_SAFE_STATE_AFTER_MS: f64 = 50.0;

fn d_safe_after_ms() -> f64 {
    DEFAULT_SAFE_STATE_AFTER_MS
}
fn d_peer_timeout() -> f64 {
    1000.0
}
/// Long enough to start three processes by hand in three terminals.
fn d_connect_timeout() -> f64 {
    10_000.0
}
fn d_placement() -> String {
    "auto".into()
}
fn d_true() -> bool {
    true
}
fn d_slack() -> u64 {
    1
}

/// `[budget]`: every key optional; what is not given follows from the period (see
/// [`Budget::resolve`]).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawBudget {
    pub round_trip_p99_us: Option<f64>,
    pub round_trip_p999_us: Option<f64>,
    pub round_trip_max_us: Option<f64>,
    pub supervisor_p99_us: Option<f64>,
    /// Late ticks of every kind the run may have (default 0).
    #[serde(alias = "max_deadline_misses")]
    pub max_late_ticks: Option<u64>,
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

/// Which drive the plant process talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Emulator,
    Udp,
    Ethercat,
}

impl Backend {
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Emulator => "emulator",
            Backend::Udp => "udp",
            Backend::Ethercat => "ethercat",
        }
    }
}

/// Resolved `[runtime.drive]`.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveSettings {
    pub backend: Backend,
    /// udp: the drive.
    pub address: Option<SocketAddr>,
    /// udp: this side.
    pub local: SocketAddr,
    /// `watchdog_periods` if given (else `watchdog_ms` decides).
    pub watchdog_periods: Option<u32>,
    pub watchdog_ms: f64,
    /// udp: the key file (resolved against the scenario's directory by the scenario loader;
    /// `None` with `spawn_emulator`: the launcher makes one in the run directory).
    pub key_file: Option<std::path::PathBuf>,
    pub plaintext: bool,
    pub max_tick_jump: Option<u64>,
    pub torque_limit: Option<f64>,
    pub spawn_emulator: bool,
    pub emulator_netns: Option<String>,
    pub faults: LinkFaults,
    /// ethercat: the segment's interface, the SubDevice's position and what it must be.
    pub ethercat: Option<EthercatKeys>,
}

/// Resolved ethercat keys of `[runtime.drive]`.
#[derive(Debug, Clone, PartialEq)]
pub struct EthercatKeys {
    pub interface: String,
    pub position: u16,
    /// The spawned emulator's interface (`spawn_emulator` only).
    pub emulator_interface: Option<String>,
    pub objects: drive::ethercat::pdo::Objects,
    pub vendor_id: u32,
    pub product_code: u32,
    /// Motor and load encoder increments per revolution (integer objects).
    pub counts_per_rev: Option<(f64, f64)>,
}

impl Default for DriveSettings {
    fn default() -> Self {
        DriveSettings {
            backend: Backend::Emulator,
            address: None,
            local: SocketAddr::from(([0, 0, 0, 0], 0)),
            watchdog_periods: None,
            watchdog_ms: DEFAULT_WATCHDOG_MS,
            key_file: None,
            plaintext: false,
            max_tick_jump: None,
            torque_limit: None,
            spawn_emulator: false,
            emulator_netns: None,
            faults: LinkFaults::default(),
            ethercat: None,
        }
    }
}

/// The longest sync-manager watchdog an ESC holds: 65535 units of 100 µs.
pub const ETHERCAT_MAX_WATCHDOG_MS: f64 = 6553.5;

impl DriveSettings {
    /// The drive's watchdog time [ns]: `watchdog_ms` (or `watchdog_periods` control periods);
    /// in lockstep (no clock) at least the contract's peer timeout.
    pub fn watchdog_ns(&self, timing: &Timing) -> u64 {
        let t = match self.watchdog_periods {
            Some(n) => u64::from(n) * timing.period_ns(),
            None => (self.watchdog_ms * 1e6) as u64,
        };
        match timing.mode {
            Mode::Realtime => t,
            Mode::Lockstep => t.max(timing.peer_timeout_ns),
        }
    }

    /// The EtherCAT sync-manager watchdog [ns]: [`Self::watchdog_ns`], at most what the
    /// ESC's register holds (a lockstep peer timeout beyond it is cut to 6553.5 ms).
    pub fn ethercat_watchdog_ns(&self, timing: &Timing) -> u64 {
        self.watchdog_ns(timing)
            .min((ETHERCAT_MAX_WATCHDOG_MS * 1e6) as u64)
    }

    /// The tick-jump bound: `max_tick_jump`, else one second of ticks.
    pub fn max_tick_jump(&self, timing: &Timing) -> u64 {
        self.max_tick_jump
            .unwrap_or_else(|| (timing.rate_hz.round() as u64).max(1))
    }
}

/// Where the cyclic threads run when no role names its core (`[runtime] placement`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// Realtime: plant and bank share the first CPU this process may use, the supervisor
    /// runs on the second (`0,0,1` on a 2-CPU machine); nothing is pinned with one CPU, or in
    /// lockstep (time-shared, whatever the placement). Why: on one CPU every hop of the round
    /// trip is a process switch; across two, the state and the command hops are polled cache
    /// lines, and the last hop (bank -> plant) a hand-over on one CPU. Measured against the
    /// scheduler's own placement, the main command at 1 and 10 kHz, quiet and beside two
    /// hogs: README, "Performance".
    Auto,
    /// Left to the scheduler.
    Free,
}

impl Placement {
    pub fn parse(s: &str) -> Result<Placement, String> {
        match s {
            "auto" => Ok(Placement::Auto),
            "free" => Ok(Placement::Free),
            other => Err(format!(
                "unknown placement `{other}`; expected auto or free"
            )),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Placement::Auto => "auto",
            Placement::Free => "free",
        }
    }

    /// The cores of plant, bank and supervisor [`Placement::Auto`] picks from the CPUs
    /// `allowed` (ascending): `None` with fewer than two.
    pub fn auto_cores(allowed: &[usize]) -> Option<[usize; 3]> {
        match allowed {
            [first, second, ..] => Some([*first, *first, *second]),
            _ => None,
        }
    }
}

/// How the cyclic threads are scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sched {
    /// SCHED_FIFO at this priority (a role's own `priority` wins).
    Fifo(i32),
    /// SCHED_OTHER (a role's own `priority` still makes that role SCHED_FIFO).
    Other,
}

impl Sched {
    /// The SCHED_FIFO priority of `sched = "fifo"` without `priority`.
    pub const DEFAULT_PRIORITY: i32 = 80;

    /// Parses `fifo` or `other`; `priority` applies to `fifo`.
    pub fn parse(s: &str, priority: Option<i32>) -> Result<Sched, String> {
        let p = priority.unwrap_or(Sched::DEFAULT_PRIORITY);
        if !(1..=99).contains(&p) {
            return Err(format!("SCHED_FIFO priority must be in 1..=99, got {p}"));
        }
        match s {
            "fifo" => Ok(Sched::Fifo(p)),
            "other" => Ok(Sched::Other),
            other => Err(format!(
                "unknown scheduling `{other}`; expected fifo or other"
            )),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Sched::Fifo(_) => "fifo",
            Sched::Other => "other",
        }
    }
}

/// The default `[runtime] grid_phase` at 2 kHz and slower
/// ([`RuntimeSettings::grid_phase_at`]).
pub const DEFAULT_GRID_PHASE: f64 = 0.75;

/// The grid's phase a run takes at a period of `period_ns` when its scenario names none, a
/// fraction of the period ([`RuntimeSettings::grid_phase_at`]).
pub fn default_grid_phase(period_ns: f64) -> f64 {
    // At 1 and 2 kHz the kernel's 4 ms tick then comes 250 or 125 us after a grid instant,
    // past the round trip (at periods that do not divide 4 ms it drifts through the period).
    if period_ns >= 5e5 {
        DEFAULT_GRID_PHASE
    } else {
        0.0
    }
}

/// Resolved `[runtime]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeSettings {
    pub sched: Sched,
    /// Priorities set per role (`[runtime.<role>] priority`).
    pub role_priorities: [Option<i32>; 3],
    pub mode: Mode,
    pub wait: Wait,
    pub clock_spin_ns: u64,
    /// Fractions of the period (`command_deadline`: the scenario's; unset, see
    /// [`command_deadline_at`](Self::command_deadline_at)).
    pub torque_deadline: f64,
    pub command_deadline: Option<f64>,
    /// `[runtime] grid_phase`, a fraction of the period in [0, 1) (unset: see
    /// [`grid_phase_at`](Self::grid_phase_at)).
    pub grid_phase: Option<f64>,
    /// Consecutive late ticks (`Some`), or a time [ms] turned into ticks at the run's rate.
    pub safe_state_after: Option<u32>,
    pub safe_state_after_ms: f64,
    pub peer_timeout_ns: u64,
    pub connect_timeout_ns: u64,
    /// `[runtime] lockstep_pace` (0: unpaced).
    pub lockstep_pace: f64,
    pub lock_memory: bool,
    pub timer_slack_ns: u64,
    /// `[runtime] keep_awake`: `hil run` keeps the loop's CPUs awake (`runtime::awake`).
    pub keep_awake: bool,
    /// `[runtime] pm_qos`: a real-time run holds a CPU latency request of 0 us
    /// (`runtime::awake::CpuLatency`).
    pub pm_qos: bool,
    /// `[runtime] placement`; [`place`](Self::place) turns it into `cores`.
    pub placement: Placement,
    /// The roles' cores (`[runtime.<role>] core`, `--cores`, or [`place`](Self::place)).
    pub cores: [Option<usize>; 3],
    pub priorities: [Option<i32>; 3],
    pub drive: DriveSettings,
}

impl RuntimeSettings {
    /// The timing every process agrees on, for `ticks` ticks at `rate_hz`.
    pub fn timing(&self, rate_hz: f64, ticks: u64) -> Timing {
        let period = 1e9 / rate_hz;
        let safe_after = self
            .safe_state_after
            .unwrap_or_else(|| ((self.safe_state_after_ms * 1e6 / period).ceil() as u32).max(1));
        Timing {
            mode: self.mode,
            rate_hz,
            ticks,
            // A polling window never opens more than a quarter period early.
            wait: self.wait.clamped_to_period(period as u64),
            clock_spin_ns: self.clock_spin_ns,
            torque_deadline_ns: (self.torque_deadline * period) as u64,
            command_deadline_ns: (self.command_deadline_at(period) * period).round() as u64,
            safe_state_after: safe_after,
            degraded_after: safe_after.div_ceil(2).max(1),
            peer_timeout_ns: self.peer_timeout_ns,
            connect_timeout_ns: self.connect_timeout_ns,
            lockstep_tick_ns: if self.lockstep_pace > 0.0 {
                (period / self.lockstep_pace) as u64
            } else {
                0
            },
            first_tick_after_ns: Timing::first_tick_after_for(
                period as u64,
                self.drive_watchdog_ns(period),
            ),
            grid_phase_ns: ((self.grid_phase_at(period) * period) as u64).min(period as u64 - 1),
        }
    }

    /// The grid's phase at a period of `period_ns`, a fraction of the period: the scenario's
    /// `grid_phase`, or [`DEFAULT_GRID_PHASE`] at 2 kHz and slower, 0 faster.
    ///
    /// Why: Linux puts its scheduler tick (4 ms here) on multiples of its period on
    /// CLOCK_MONOTONIC, so a grid at phase 0 meets it every fourth tick at 1 kHz, in the
    /// microseconds in which the supervisor picks up the state. 80-91 % of the supervisor's
    /// pickups late by 20 us or more fell on one tick in four (2026-12-25), and the round
    /// trip's p99 was made of them. At 0.75 the kernel's tick falls a quarter period after a
    /// grid instant, where the loop sleeps. A/B at 1 kHz beside two hogs, three rounds of
    /// 20 000 ticks: p99 35.0, 40.5, 33.0 us at 0 against 24.8, 25.8, 19.1 at 0.75, late ticks
    /// alike; at 10 kHz beside the hogs 0.75 lost (late 171-301 against 350-445). At 2 kHz
    /// (the kernel's tick 125 us after a grid instant) 0.75 won quiet and beside the hogs (p99
    /// 15.4-20.0 us against 26.4-32.6 beside the hogs; unexplained ticks 2 in six runs against 18); at
    /// 5 kHz (50 us after) it lost beside the hogs (late 135-148 against 53-112).
    pub fn grid_phase_at(&self, period_ns: f64) -> f64 {
        self.grid_phase
            .unwrap_or_else(|| default_grid_phase(period_ns))
    }

    /// The setpoint watchdog of the run's drive, ns (`None`: the plant emulated in-process).
    fn drive_watchdog_ns(&self, period_ns: f64) -> Option<u64> {
        let d = &self.drive;
        (d.backend != Backend::Emulator).then(|| match d.watchdog_periods {
            Some(n) => (f64::from(n) * period_ns) as u64,
            None => (d.watchdog_ms * 1e6) as u64,
        })
    }

    /// Applies [`Placement::Auto`] once every override is in (mode, cores): in realtime, when
    /// no role names its core, pins the roles to [`Placement::auto_cores`] of `allowed` (the
    /// CPUs this process may use). True when it pinned them.
    pub fn place(&mut self, allowed: &[usize]) -> bool {
        if self.placement != Placement::Auto
            || self.mode != Mode::Realtime
            || self.cores.iter().any(Option::is_some)
        {
            return false;
        }
        match Placement::auto_cores(allowed) {
            Some(c) => {
                self.cores = c.map(Some);
                true
            }
            None => false,
        }
    }

    /// Applies a scheduling override (`--sched`, `--priority`): the per-role priorities
    /// follow it, a role's own priority still wins.
    pub fn set_sched(&mut self, sched: Sched) {
        self.sched = sched;
        for (p, own) in self.priorities.iter_mut().zip(self.role_priorities) {
            *p = own.or(match sched {
                Sched::Fifo(p) => Some(p),
                Sched::Other => None,
            });
        }
    }

    /// The bank's command deadline for a period of `period_ns`, as a fraction of it: the
    /// scenario's `command_deadline`, or [`DEFAULT_COMMAND_DEADLINE`] but at least
    /// [`MIN_COMMAND_DEADLINE_NS`] (0.4 T at 10 kHz), and never past 0.8 of the torque
    /// deadline (the bank must answer before the plant gives up; above 12.5 kHz that cap is
    /// below 40 us).
    pub fn command_deadline_at(&self, period_ns: f64) -> f64 {
        self.command_deadline.unwrap_or_else(|| {
            DEFAULT_COMMAND_DEADLINE
                .max(MIN_COMMAND_DEADLINE_NS / period_ns)
                .min(0.8 * self.torque_deadline)
        })
    }

    /// The wait `role`'s process uses: the timing's (`timing.wait`, a window clamped to a
    /// quarter period), except the supervisor's window in real time on a CPU of its own, which
    /// opens at least [`SUPERVISOR_SLACK`] of the period before the bank's command deadline
    /// (at most half a period before the tick). Its slack is what absorbs a late wake-up of
    /// its window (a vCPU the host woke late, a kernel thread that held its CPU): 0.6 T at the
    /// old deadline of 0.4 T, which a shorter deadline would have cut. A longer window only
    /// where its polling delays no other role; on a shared CPU the clamp stands. (A window
    /// polls until the state comes, or to the torque deadline when it does not: late states
    /// keep the supervisor polling most of the period, alone on its CPU.)
    pub fn wait_for(&self, role: Role, timing: &Timing) -> Wait {
        let period = timing.period_ns();
        let Wait::Window { lead_ns } = timing.wait else {
            return timing.wait;
        };
        if role != Role::Supervisor || timing.mode != Mode::Realtime || !self.own_cpu(role) {
            return timing.wait;
        }
        let slack = (SUPERVISOR_SLACK * period as f64) as u64;
        Wait::Window {
            lead_ns: lead_ns
                .max(slack.saturating_sub(timing.command_deadline_ns))
                .min(period / 2),
        }
    }

    /// Whether `role` is pinned to a CPU that no other role may run on (every role pinned,
    /// none to its CPU, and no drive emulator spawned beside them: `hil run` leaves that one
    /// unpinned at the plant's priority).
    pub fn own_cpu(&self, role: Role) -> bool {
        let emulator = self.drive.spawn_emulator && self.drive.backend != Backend::Emulator;
        !emulator
            && self.cores[role as usize].is_some_and(|c| {
                Role::ALL
                    .iter()
                    .filter(|&&r| r != role)
                    .all(|&r| self.cores[r as usize].is_some_and(|o| o != c))
            })
    }

    pub fn rt(&self, role: Role) -> RtSettings {
        let i = role as usize;
        RtSettings {
            core: self.cores[i],
            // Lockstep has no deadline: it runs time-shared, whatever the scheduling asks.
            fifo_priority: match self.mode {
                Mode::Realtime => self.priorities[i],
                Mode::Lockstep => None,
            },
            lock_memory: self.lock_memory,
            loop_cores: self.cores.iter().flatten().copied().collect(),
            timer_slack_ns: Some(self.timer_slack_ns),
        }
    }
}

/// Resolved `[budget]`: what the scenario set; [`Budget::resolve`] fills the rest from the
/// period.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Budget {
    pub round_trip_p99_us: Option<f64>,
    pub round_trip_p999_us: Option<f64>,
    pub round_trip_max_us: Option<f64>,
    pub supervisor_p99_us: Option<f64>,
    pub max_late_ticks: Option<u64>,
}

/// The budget a verdict checks, for one period.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Limits {
    /// Round trip p99.9 (default: a quarter of the period: the torque still lands in the
    /// first quarter of its tick in all but one tick in a thousand).
    pub round_trip_p999_us: f64,
    /// Round trip p99 (no default).
    pub round_trip_p99_us: Option<f64>,
    pub round_trip_max_us: Option<f64>,
    /// Supervisor compute p99 (default: 1 % of the period).
    pub supervisor_p99_us: f64,
    /// Late ticks of every kind (default 0: every tick on time).
    pub max_late_ticks: u64,
}

impl Budget {
    /// The limits for a period of `period_us`: the scenario's values, else the defaults.
    pub fn resolve(&self, period_us: f64) -> Limits {
        Limits {
            round_trip_p999_us: self.round_trip_p999_us.unwrap_or(period_us / 4.0),
            round_trip_p99_us: self.round_trip_p99_us,
            round_trip_max_us: self.round_trip_max_us,
            supervisor_p99_us: self.supervisor_p99_us.unwrap_or(period_us / 100.0),
            max_late_ticks: self.max_late_ticks.unwrap_or(0),
        }
    }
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
        ("runtime.torque_deadline", Some(raw.torque_deadline)),
        ("runtime.command_deadline", raw.command_deadline),
    ] {
        match v {
            Some(v) if !(v.is_finite() && v > 0.0 && v < 1.0) => {
                return Err((key, format!("a fraction of the period in (0, 1), got {v}")));
            }
            _ => {}
        }
    }
    if let Some(p) = raw
        .grid_phase
        .filter(|p| !(p.is_finite() && (0.0..1.0).contains(p)))
    {
        return Err((
            "runtime.grid_phase",
            format!("a fraction of the period in [0, 1), got {p}"),
        ));
    }
    if raw
        .command_deadline
        .is_some_and(|c| c >= raw.torque_deadline)
    {
        return Err((
            "runtime.command_deadline",
            format!(
            "must be below torque_deadline ({}): the bank must answer before the plant gives up",
            raw.torque_deadline
        ),
        ));
    }
    if !(raw.safe_state_after_ms.is_finite()
        && raw.safe_state_after_ms > 0.0
        && raw.safe_state_after_ms <= 60_000.0)
    {
        return Err((
            "runtime.safe_state_after_ms",
            format!("a time in (0, 60000] ms, got {}", raw.safe_state_after_ms),
        ));
    }
    if raw.safe_state_after == Some(0) {
        return Err((
            "runtime.safe_state_after",
            "must be at least 1 missed tick".into(),
        ));
    }
    if !(raw.lockstep_pace.is_finite() && (0.0..=1000.0).contains(&raw.lockstep_pace)) {
        return Err((
            "runtime.lockstep_pace",
            format!(
                "a fraction of real time in [0, 1000] (0: unpaced), got {}",
                raw.lockstep_pace
            ),
        ));
    }
    if !(raw.peer_timeout_ms.is_finite() && raw.peer_timeout_ms > 0.0) {
        return Err(("runtime.peer_timeout_ms", "must be positive".into()));
    }
    if !(raw.connect_timeout_ms.is_finite() && raw.connect_timeout_ms > 0.0) {
        return Err(("runtime.connect_timeout_ms", "must be positive".into()));
    }
    let placement = Placement::parse(&raw.placement).map_err(|e| ("runtime.placement", e))?;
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
    let sched =
        Sched::parse(raw.sched.as_deref().unwrap_or(DEFAULT_SCHED), raw.priority).map_err(|e| {
            (
                if raw.sched.is_some() && e.starts_with("unknown") {
                    "runtime.sched"
                } else {
                    "runtime.priority"
                },
                e,
            )
        })?;
    let mut settings = RuntimeSettings {
        sched,
        role_priorities: priorities,
        mode,
        wait,
        clock_spin_ns: (raw.clock_spin_us * 1e3) as u64,
        torque_deadline: raw.torque_deadline,
        command_deadline: raw.command_deadline,
        grid_phase: raw.grid_phase,
        safe_state_after: raw.safe_state_after,
        safe_state_after_ms: raw.safe_state_after_ms,
        peer_timeout_ns: (raw.peer_timeout_ms * 1e6) as u64,
        connect_timeout_ns: (raw.connect_timeout_ms * 1e6) as u64,
        lockstep_pace: raw.lockstep_pace,
        lock_memory: raw.lock_memory,
        timer_slack_ns: raw.timer_slack_ns,
        keep_awake: raw.keep_awake,
        pm_qos: raw.pm_qos,
        placement,
        cores,
        priorities,
        drive: resolve_drive(&raw.drive)?,
    };
    settings.set_sched(sched);
    Ok(settings)
}

fn resolve_drive(raw: &RawDrive) -> Result<DriveSettings, (&'static str, String)> {
    let backend = match raw.backend.as_str() {
        "emulator" => Backend::Emulator,
        "udp" => Backend::Udp,
        "ethercat" => Backend::Ethercat,
        other => {
            return Err((
                "runtime.drive.backend",
                format!(
                    "unknown drive backend `{other}`; expected \"emulator\", \"udp\" or \
                     \"ethercat\""
                ),
            ))
        }
    };
    let ethercat = crate::ecatlink::resolve_ethercat(raw, backend)?;
    let addr = |key: &'static str, v: &str| {
        v.parse::<SocketAddr>()
            .map_err(|e| (key, format!("`{v}` is not an ip:port address: {e}")))
    };
    let address = match &raw.address {
        Some(a) => Some(addr("runtime.drive.address", a)?),
        None if backend == Backend::Udp => {
            return Err((
                "runtime.drive.backend",
                "the udp backend needs `address = \"ip:port\"` (the drive)".into(),
            ))
        }
        None => None,
    };
    let local = match &raw.local {
        Some(a) => addr("runtime.drive.local", a)?,
        None => SocketAddr::from(([0, 0, 0, 0], 0)),
    };
    if raw.watchdog_periods == Some(0) {
        return Err((
            "runtime.drive.watchdog_periods",
            "must be at least 1 period".into(),
        ));
    }
    crate::drivelink::check_drive_keys(raw)?;
    if let Some(l) = raw.torque_limit {
        if !(l.is_finite() && l > 0.0) {
            return Err((
                "runtime.drive.torque_limit",
                format!("a torque limit must be positive [N·m], got {l}"),
            ));
        }
    }
    if raw.spawn_emulator && backend == Backend::Emulator {
        return Err((
            "runtime.drive.spawn_emulator",
            "the emulator backend runs the model in the plant process: there is no drive \
             emulator to spawn (udp and ethercat have one)"
                .into(),
        ));
    }
    let f = &raw.faults;
    for (key, v) in [
        ("runtime.drive.faults.drop", f.drop),
        ("runtime.drive.faults.delay", f.delay),
        ("runtime.drive.faults.duplicate", f.duplicate),
        ("runtime.drive.faults.reorder", f.reorder),
        ("runtime.drive.faults.corrupt", f.corrupt),
        ("runtime.drive.faults.rx_drop", f.rx_drop),
        ("runtime.drive.faults.rx_corrupt", f.rx_corrupt),
    ] {
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            return Err((key, format!("a rate in [0, 1], got {v}")));
        }
    }
    if f.drop + f.delay + f.duplicate + f.reorder + f.corrupt > 1.0 {
        return Err((
            "runtime.drive.faults",
            "the rates of drop, delay, duplicate, reorder and corrupt add up to more than 1".into(),
        ));
    }
    if f.rx_drop + f.rx_corrupt > 1.0 {
        return Err((
            "runtime.drive.faults",
            "the rates of rx_drop and rx_corrupt add up to more than 1".into(),
        ));
    }
    for (key, v) in [
        ("runtime.drive.faults.delay_us", f.delay_us),
        ("runtime.drive.faults.cut_ms", f.cut_ms),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err((key, format!("must be >= 0, got {v}")));
        }
    }
    Ok(DriveSettings {
        backend,
        address,
        local,
        watchdog_periods: raw.watchdog_periods,
        watchdog_ms: raw.watchdog_ms.unwrap_or(DEFAULT_WATCHDOG_MS),
        key_file: raw.key_file.as_ref().map(std::path::PathBuf::from),
        plaintext: raw.plaintext,
        max_tick_jump: raw.max_tick_jump,
        torque_limit: raw.torque_limit,
        spawn_emulator: raw.spawn_emulator,
        emulator_netns: raw.emulator_netns.clone(),
        ethercat,
        faults: LinkFaults {
            drop: f.drop,
            delay: f.delay,
            delay_ns: (f.delay_us * 1e3) as u64,
            duplicate: f.duplicate,
            reorder: f.reorder,
            corrupt: f.corrupt,
            rx_drop: f.rx_drop,
            rx_corrupt: f.rx_corrupt,
            seed: f.seed,
            cut_after_tick: f.cut_after_tick,
            cut_ns: (f.cut_ms * 1e6) as u64,
        },
    })
}

pub(crate) fn resolve_budget(raw: &RawBudget) -> Result<Budget, (&'static str, String)> {
    for (key, v) in [
        ("budget.round_trip_p99_us", raw.round_trip_p99_us),
        ("budget.round_trip_p999_us", raw.round_trip_p999_us),
        ("budget.round_trip_max_us", raw.round_trip_max_us),
        ("budget.supervisor_p99_us", raw.supervisor_p99_us),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                return Err((key, format!("a budget must be positive, got {v}")));
            }
        }
    }
    Ok(Budget {
        round_trip_p99_us: raw.round_trip_p99_us,
        round_trip_p999_us: raw.round_trip_p999_us,
        round_trip_max_us: raw.round_trip_max_us,
        supervisor_p99_us: raw.supervisor_p99_us,
        max_late_ticks: raw.max_late_ticks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(mode: Mode, placement: Placement) -> RuntimeSettings {
        let mut s = resolve_runtime(&RawRuntime::default()).unwrap();
        s.mode = mode;
        s.placement = placement;
        s
    }

    /// Auto: plant and bank on the first allowed CPU, the supervisor on the second, in
    /// realtime only, never over a core the scenario or the command line named, and not at
    /// all with one CPU or with `free`.
    #[test]
    fn auto_placement_pins_plant_and_bank_together_and_the_supervisor_apart() {
        assert_eq!(Placement::auto_cores(&[0, 1]), Some([0, 0, 1]));
        assert_eq!(Placement::auto_cores(&[2, 5, 7]), Some([2, 2, 5]));
        assert_eq!(Placement::auto_cores(&[3]), None);
        assert_eq!(Placement::auto_cores(&[]), None);

        let mut s = settings(Mode::Realtime, Placement::Auto);
        assert!(s.place(&[0, 1]));
        assert_eq!(s.cores, [Some(0), Some(0), Some(1)]);
        assert_eq!(s.rt(Role::Supervisor).core, Some(1));
        assert_eq!(s.rt(Role::Plant).loop_cores, vec![0, 0, 1]);
        // Placed once: a second call changes nothing.
        assert!(!s.place(&[4, 5]));
        assert_eq!(s.cores, [Some(0), Some(0), Some(1)]);

        let mut s = settings(Mode::Realtime, Placement::Auto);
        s.cores[1] = Some(1);
        assert!(!s.place(&[0, 1]));
        assert_eq!(s.cores, [None, Some(1), None]);

        for (mode, placement, allowed) in [
            (Mode::Lockstep, Placement::Auto, &[0, 1][..]),
            (Mode::Realtime, Placement::Free, &[0, 1][..]),
            (Mode::Realtime, Placement::Auto, &[0][..]),
        ] {
            let mut s = settings(mode, placement);
            assert!(!s.place(allowed), "{mode:?} {placement:?} {allowed:?}");
            assert_eq!(s.cores, [None; 3]);
        }
    }

    /// The grid sits a quarter period before the kernel's tick (0.75) at 2 kHz and slower,
    /// on it (0) faster, unless the scenario says; the timing carries it in ns.
    #[test]
    fn the_grid_phase_defaults_by_rate() {
        let mut s = settings(Mode::Realtime, Placement::Auto);
        assert_eq!(s.grid_phase_at(1e6), DEFAULT_GRID_PHASE);
        assert_eq!(s.grid_phase_at(2e6), DEFAULT_GRID_PHASE);
        assert_eq!(s.grid_phase_at(5e5), DEFAULT_GRID_PHASE);
        assert_eq!(s.grid_phase_at(2e5), 0.0);
        assert_eq!(s.timing(1000.0, 10).grid_phase_ns, 750_000);
        assert_eq!(s.timing(2000.0, 10).grid_phase_ns, 375_000);
        assert_eq!(s.timing(5000.0, 10).grid_phase_ns, 0);
        assert_eq!(s.timing(10_000.0, 10).grid_phase_ns, 0);
        s.grid_phase = Some(0.5);
        assert_eq!(s.timing(10_000.0, 10).grid_phase_ns, 50_000);
        s.grid_phase = Some(0.0);
        assert_eq!(s.timing(1000.0, 10).grid_phase_ns, 0);
    }

    /// The supervisor's window on a CPU of its own opens 0.6 T before the command deadline
    /// (0.45 T before the tick at the default 0.15 T); everyone else keeps the timing's
    /// window, and so does the supervisor on a shared or unpinned CPU, in lockstep, or with
    /// another wait.
    #[test]
    fn the_supervisor_on_its_own_cpu_opens_its_window_before_its_slack() {
        let lead = |s: &RuntimeSettings, role: Role, rate_hz: f64| match s
            .wait_for(role, &s.timing(rate_hz, 10))
        {
            Wait::Window { lead_ns } => Some(lead_ns),
            _ => None,
        };
        let mut s = settings(Mode::Realtime, Placement::Auto);
        assert_eq!(s.command_deadline, None);
        assert_eq!(s.command_deadline_at(1e6), 0.15);
        assert!(s.place(&[0, 1]));
        assert_eq!(lead(&s, Role::Supervisor, 1000.0), Some(450_000));
        // At 10 kHz the default deadline is 40 us (0.4 T): the timing's 25 us lead keeps
        // more than the slack.
        assert_eq!(s.command_deadline_at(1e5), 0.4);
        assert_eq!(lead(&s, Role::Supervisor, 10_000.0), Some(25_000));
        // At 4 kHz the floor too (40 us, 0.16 T): 0.6 T before it is 110 us before the tick.
        assert_eq!(lead(&s, Role::Supervisor, 4000.0), Some(110_000));
        assert_eq!(lead(&s, Role::Bank, 1000.0), Some(200_000));
        assert_eq!(lead(&s, Role::Plant, 10_000.0), Some(25_000));
        // A deadline that leaves the slack keeps the timing's lead; the lead never passes
        // half a period.
        s.command_deadline = Some(0.4);
        assert_eq!(lead(&s, Role::Supervisor, 1000.0), Some(200_000));
        s.command_deadline = Some(0.01);
        assert_eq!(lead(&s, Role::Supervisor, 1000.0), Some(500_000));
        s.command_deadline = None;
        for cores in [
            [Some(0), Some(1), Some(1)],
            [Some(0), Some(0), None],
            [Some(1), Some(0), Some(1)],
        ] {
            s.cores = cores;
            assert_eq!(
                lead(&s, Role::Supervisor, 1000.0),
                Some(200_000),
                "{cores:?}"
            );
        }
        s.cores = [Some(0), Some(0), Some(1)];
        s.wait = Wait::Event;
        assert_eq!(lead(&s, Role::Supervisor, 1000.0), None);
        s.wait = Wait::Window { lead_ns: 200_000 };
        s.mode = Mode::Lockstep;
        assert_eq!(lead(&s, Role::Supervisor, 1000.0), Some(200_000));
    }

    #[test]
    fn placement_parses_auto_and_free_only() {
        assert_eq!(
            resolve_runtime(&RawRuntime::default()).unwrap().placement,
            Placement::Auto
        );
        for p in [Placement::Auto, Placement::Free] {
            assert_eq!(Placement::parse(p.as_str()), Ok(p));
        }
        let raw = RawRuntime {
            placement: "spread".into(),
            ..RawRuntime::default()
        };
        let (key, e) = resolve_runtime(&raw).unwrap_err();
        assert_eq!(key, "runtime.placement");
        assert!(e.contains("unknown placement `spread`"), "{e}");
    }
}
