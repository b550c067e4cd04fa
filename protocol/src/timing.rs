//! The timing contract shared by the three processes (see ARCHITECTURE.md, "Timing contract").

use runtime::wait::Wait;

/// How the plant side keeps time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The plant waits for torque k before integrating; no wall clock; deterministic.
    Lockstep,
    /// The plant runs at the configured rate whatever happens; late peers are deadline misses.
    Realtime,
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Mode, String> {
        match s {
            "lockstep" => Ok(Mode::Lockstep),
            "realtime" => Ok(Mode::Realtime),
            other => Err(format!(
                "unknown mode `{other}`; expected lockstep or realtime"
            )),
        }
    }
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

/// The least time from the handshake to the grid's first tick, ns: the peers' first work
/// after it (first-touch page faults, the first telemetry hand-over, the writers' start) must
/// not make tick 1 late. With the grid a period after it, tick 1's command was stale in most
/// 10 kHz runs (2026-12-25: sent 17.6 us after its deadline, nothing lost off the CPU).
pub const FIRST_TICK_AFTER_NS: u64 = 2_000_000;

/// Deadlines and counts every process of a run agrees on. `wait` is each process's own: the
/// launcher's is the run's, and the supervisor alone on its CPU may open its window earlier
/// (`hil::runconfig::RuntimeSettings::wait_for`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    pub mode: Mode,
    pub rate_hz: f64,
    /// Ticks the plant runs.
    pub ticks: u64,
    /// How a process waits for a peer's sample.
    pub wait: Wait,
    /// The clock spins this long before each deadline instead of sleeping.
    pub clock_spin_ns: u64,
    /// Realtime: the plant waits for torque k until `t_k + torque_deadline_ns`.
    pub torque_deadline_ns: u64,
    /// Realtime: the bank waits for command k until `t_k + command_deadline_ns`.
    pub command_deadline_ns: u64,
    /// Consecutive torque misses after which the plant goes to its safe state.
    pub safe_state_after: u32,
    /// Consecutive late commands after which the bank flags its torque samples degraded.
    pub degraded_after: u32,
    /// No sample from a peer for this long: the peer is gone (also the lockstep watchdog).
    pub peer_timeout_ns: u64,
    /// Wait this long at start for every peer to connect.
    pub connect_timeout_ns: u64,
    /// Lockstep: the plant starts tick k no earlier than `k * lockstep_tick_ns` after tick 0
    /// (0: as fast as the peers answer). Slows a deterministic run down to watch it
    /// (`hil top`); what it computes does not change.
    pub lockstep_tick_ns: u64,
    /// Realtime: how long after the handshake (the plant's receipt of torque 0) the plant
    /// begins the grid at the earliest, ns (`RuntimeSettings::timing`: a period, and
    /// [`FIRST_TICK_AFTER_NS`] where no drive's watchdog is shorter than twice that).
    pub first_tick_after_ns: u64,
    /// Realtime: the grid's ticks sit this far past multiples of the period, ns (0: on them;
    /// `runtime::clock::grid_start_at_phase`).
    pub grid_phase_ns: u64,
}

impl Timing {
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }

    /// The grid's first tick after the handshake, for a run whose drive (if any) has a
    /// setpoint watchdog of `watchdog_ns`: [`FIRST_TICK_AFTER_NS`], but no more than half the
    /// watchdog (the drive holds setpoint 0 until then), and never less than a period.
    pub fn first_tick_after_for(period_ns: u64, watchdog_ns: Option<u64>) -> u64 {
        let wanted = watchdog_ns.map_or(FIRST_TICK_AFTER_NS, |w| FIRST_TICK_AFTER_NS.min(w / 2));
        wanted.max(period_ns)
    }

    /// Realtime: how long a peer polls for tick 1's state once the handshake is served
    /// before it blocks, ns: twice the plant's
    /// `first_tick_after_ns` (the peer may begin before the
    /// plant's receipt of torque 0, the plant's first wake-up may be late), and two periods
    /// (the grid's next multiple, slack). With one `first_tick_after_ns` the window ended
    /// before tick 1's state in some 10 kHz runs.
    pub fn first_tick_within_ns(&self) -> u64 {
        2 * self.first_tick_after_ns + 2 * self.period_ns()
    }

    /// How long a reader of the plant's states waits for the next one after the sample of
    /// tick `last_seq` (`None`: none yet) before it calls the plant gone. Until tick 0's
    /// handshake is over (the first state, and the one after it) the plant may itself be
    /// waiting up to the connect timeout for the bank's first torque, so the readers wait as
    /// long; after that the peer timeout.
    pub fn state_timeout_ns(&self, last_seq: Option<u64>) -> u64 {
        match last_seq {
            None | Some(0) => self.connect_timeout_ns.max(self.peer_timeout_ns),
            Some(_) => self.peer_timeout_ns,
        }
    }

    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first state and the one after tick 0's handshake may take the connect timeout
    /// (the plant waits that long for the bank's first torque); later gaps the peer timeout.
    #[test]
    fn the_handshake_gets_the_connect_timeout_then_the_peer_timeout() {
        let t = Timing {
            mode: Mode::Realtime,
            rate_hz: 1000.0,
            ticks: 100,
            wait: Wait::Yield,
            clock_spin_ns: 0,
            torque_deadline_ns: 500_000,
            command_deadline_ns: 400_000,
            safe_state_after: 50,
            degraded_after: 25,
            peer_timeout_ns: 1_000_000_000,
            connect_timeout_ns: 10_000_000_000,
            lockstep_tick_ns: 0,
            first_tick_after_ns: 2_000_000,
            grid_phase_ns: 0,
        };
        assert_eq!(t.state_timeout_ns(None), 10_000_000_000);
        assert_eq!(t.state_timeout_ns(Some(0)), 10_000_000_000);
        assert_eq!(t.state_timeout_ns(Some(1)), 1_000_000_000);
        assert_eq!(t.state_timeout_ns(Some(5_000)), 1_000_000_000);
        // A connect timeout shorter than the peer timeout never shortens the wait.
        let short = Timing {
            connect_timeout_ns: 100_000_000,
            ..t
        };
        assert_eq!(short.state_timeout_ns(Some(0)), 1_000_000_000);
        // The grid begins 2 ms after the handshake at least, a period at the slowest rates,
        // within half a drive's watchdog.
        let ms = 1_000_000;
        assert_eq!(Timing::first_tick_after_for(ms, None), FIRST_TICK_AFTER_NS);
        assert_eq!(Timing::first_tick_after_for(10 * ms, None), 10 * ms);
        assert_eq!(Timing::first_tick_after_for(100_000, Some(ms / 2)), 250_000);
        assert_eq!(Timing::first_tick_after_for(ms, Some(ms)), ms);
        assert_eq!(
            Timing::first_tick_after_for(ms, Some(50 * ms)),
            FIRST_TICK_AFTER_NS
        );
        assert_eq!(t.first_tick_within_ns(), 2 * 2 * ms + 2 * ms);
    }
}
