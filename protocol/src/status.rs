//! The live status of a run: a small fixed-size sample every process of `hil run` publishes at
//! a low rate ([`STATUS_RATE_HZ`]) for `hil top`, from a non-real-time thread.
//!
//! Two halves, so the loop never waits for telemetry:
//! - [`StatusBoard`]: the loop writes its numbers ([`LoopStatus`]) once per tick into a
//!   single-writer sequence lock ([`runtime::seqlock::SeqLock`]): a dozen atomic stores, no
//!   lock, no allocation, no I/O (tested: `tests/status_no_alloc.rs`). The status thread reads
//!   a whole snapshot whenever it wants one; the loop never knows.
//! - [`StatusSample`]: what the status thread publishes on the keyed service
//!   `hil::StatusSample.v1/<process>` (one stream per process): the snapshot, the
//!   percentiles of the last interval of the process's two main latency streams (taken from
//!   the per-second histograms the loop already hands to its `.hlog` writer), the budget the
//!   verdict so far is judged against, and the phase (starting, running, ended).
//!
//! **Interface boundary.** [`StatusSample`] is laid out in shared memory like the other
//! samples: changing a field, its order or its meaning bumps the `.vN` of its type name.

use runtime::ports::ZeroCopySend;
use runtime::seqlock::SeqLock;

use crate::late::LateKind;

/// How often each process publishes its status (wall clock, in lockstep too).
pub const STATUS_RATE_HZ: f64 = 10.0;

/// [`StatusSample::role`]: the plant process.
pub const ROLE_PLANT: u32 = 0;
/// [`StatusSample::role`]: the controller bank.
pub const ROLE_BANK: u32 = 1;
/// [`StatusSample::role`]: the supervisor.
pub const ROLE_SUPERVISOR: u32 = 2;

/// [`StatusSample::phase`]: set up, waiting for the peers (no tick yet).
pub const PHASE_STARTING: u32 = 0;
/// [`StatusSample::phase`]: the loop runs.
pub const PHASE_RUNNING: u32 = 1;
/// [`StatusSample::phase`]: the loop ended normally (the process's last status sample).
pub const PHASE_ENDED: u32 = 2;
/// [`StatusSample::phase`]: the loop ended in an error (the process's last status sample).
pub const PHASE_FAILED: u32 = 3;

/// No controller yet / no tick yet (`active`, `safe_state_at`, `drive_fault_at`).
pub const NONE_U32: u32 = u32::MAX;
pub const NONE_U64: u64 = u64::MAX;

/// What a loop hands its status thread, every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopStatus {
    /// Ticks done (the next tick's index).
    pub tick: u64,
    /// The active controller (0-based) as this process knows it; [`NONE_U32`] before the
    /// first tick.
    pub active: u32,
    /// Fault episodes opened so far (supervisor; 0 elsewhere).
    pub episodes: u32,
    /// A fault episode is open (supervisor).
    pub in_episode: bool,
    /// The `FLAG_*` bits this process last set or saw (`FLAG_DEGRADED`, `FLAG_SAFE_STATE`).
    pub flags: u32,
    /// `V_active(x̂_k)` of the last judged tick (supervisor; NaN elsewhere).
    pub v_active: f64,
    /// The detector's threshold of law (6) on that tick (supervisor; NaN elsewhere).
    pub threshold: f64,
    /// This process's late ticks so far, by kind, in [`LateKind::ALL`] order.
    pub late: [u64; 4],
    /// Tick at which the plant latched its safe state ([`NONE_U64`]: not latched).
    pub safe_state_at: u64,
    /// Tick at which the drive was first seen in fault ([`NONE_U64`]: never).
    pub drive_fault_at: u64,
}

impl Default for LoopStatus {
    fn default() -> Self {
        LoopStatus {
            tick: 0,
            active: NONE_U32,
            episodes: 0,
            in_episode: false,
            flags: 0,
            v_active: f64::NAN,
            threshold: f64::NAN,
            late: [0; 4],
            safe_state_at: NONE_U64,
            drive_fault_at: NONE_U64,
        }
    }
}

/// Words of a [`LoopStatus`] in its sequence lock.
const WORDS: usize = 11;

impl LoopStatus {
    /// The late-tick counts of a [`crate::late::LateLog`], in [`LateKind::ALL`] order.
    #[inline]
    pub fn late_of(log: &crate::late::LateLog) -> [u64; 4] {
        LateKind::ALL.map(|k| log.kind(k).count)
    }

    fn encode(&self) -> [u64; WORDS] {
        [
            self.tick,
            u64::from(self.active) | u64::from(self.episodes) << 32,
            u64::from(self.in_episode) | u64::from(self.flags) << 32,
            self.v_active.to_bits(),
            self.threshold.to_bits(),
            self.late[0],
            self.late[1],
            self.late[2],
            self.late[3],
            self.safe_state_at,
            self.drive_fault_at,
        ]
    }

    fn decode(w: &[u64; WORDS]) -> LoopStatus {
        LoopStatus {
            tick: w[0],
            active: w[1] as u32,
            episodes: (w[1] >> 32) as u32,
            in_episode: w[2] & 1 != 0,
            flags: (w[2] >> 32) as u32,
            v_active: f64::from_bits(w[3]),
            threshold: f64::from_bits(w[4]),
            late: [w[5], w[6], w[7], w[8]],
            safe_state_at: w[9],
            drive_fault_at: w[10],
        }
    }
}

/// Where a loop leaves its [`LoopStatus`] for the status thread (share it in an `Arc`).
#[derive(Debug, Default)]
pub struct StatusBoard {
    lock: SeqLock<WORDS>,
}

impl StatusBoard {
    pub const fn new() -> StatusBoard {
        StatusBoard {
            lock: SeqLock::new(),
        }
    }

    /// The loop's hand-over, once per tick: atomic stores only (one writer: the loop).
    #[inline]
    pub fn publish(&self, status: &LoopStatus) {
        self.lock.write(&status.encode());
    }

    /// The last status the loop published whole, and how many it published (`None`: none
    /// yet, or the reader raced the writer for too long).
    pub fn snapshot(&self) -> Option<(u64, LoopStatus)> {
        match self.lock.read()? {
            (0, _) => None,
            (n, w) => Some((n, LoopStatus::decode(&w))),
        }
    }
}

/// Percentiles of one latency stream over the last interval its histogram covered (about a
/// second of ticks), in µs.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct LatencyWindow {
    /// Values in the interval (0: no interval yet, the rest is 0).
    pub count: u64,
    /// CLOCK_MONOTONIC ns at which the interval ended.
    pub end_ns: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// The stream's name (`round_trip`, `supervisor_compute`, ...), NUL-padded ASCII.
    pub stream: [u8; 24],
}

/// One process's status, published at [`STATUS_RATE_HZ`] on `hil::StatusSample.v1/<process>`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil::StatusSample.v1")]
pub struct StatusSample {
    /// Status samples this process published before this one (contiguous from 0).
    pub seq: u64,
    /// CLOCK_MONOTONIC ns at publication (the age of a process's last sample is its liveness).
    pub t_pub_ns: u64,
    /// The run's period count and how many ticks it will have.
    pub tick: u64,
    pub ticks_total: u64,
    pub rate_hz: f64,
    /// See [`LoopStatus`].
    pub v_active: f64,
    pub threshold: f64,
    /// Late ticks of this process by kind ([`LateKind::ALL`] order).
    pub late: [u64; 4],
    pub safe_state_at: u64,
    pub drive_fault_at: u64,
    /// The budget of the run's verdict (`[budget] max_late_ticks`, `round_trip_p999_us`).
    pub max_late_ticks: u64,
    pub round_trip_p999_budget_us: f64,
    /// The process's two main latency streams over their last interval (plant: round trip,
    /// clock lateness; bank: compute, plant → bank hop; supervisor: compute, plant →
    /// supervisor hop).
    pub latency: [LatencyWindow; 2],
    /// `ROLE_*`.
    pub role: u32,
    /// `PHASE_*`.
    pub phase: u32,
    /// 0 lockstep, 1 realtime.
    pub realtime: u32,
    pub active: u32,
    pub controllers: u32,
    pub episodes: u32,
    pub in_episode: u32,
    pub flags: u32,
    /// The run id (NUL-padded ASCII, at most 40 bytes) and the active controller's name
    /// (`u5`; NUL-padded, empty when unknown).
    pub run_id: [u8; 40],
    pub active_name: [u8; 16],
}

impl Default for StatusSample {
    fn default() -> Self {
        StatusSample {
            seq: 0,
            t_pub_ns: 0,
            tick: 0,
            ticks_total: 0,
            rate_hz: 0.0,
            v_active: f64::NAN,
            threshold: f64::NAN,
            late: [0; 4],
            safe_state_at: NONE_U64,
            drive_fault_at: NONE_U64,
            max_late_ticks: 0,
            round_trip_p999_budget_us: 0.0,
            latency: [LatencyWindow::default(); 2],
            role: ROLE_PLANT,
            phase: PHASE_STARTING,
            realtime: 0,
            active: NONE_U32,
            controllers: 0,
            episodes: 0,
            in_episode: 0,
            flags: 0,
            run_id: [0; 40],
            active_name: [0; 16],
        }
    }
}

/// `s` as NUL-padded ASCII in `N` bytes (truncated; non-ASCII bytes become `?`).
pub fn fixed_str<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    for (o, b) in out.iter_mut().zip(s.bytes()) {
        *o = if b.is_ascii() && b != 0 { b } else { b'?' };
    }
    out
}

/// The text of a NUL-padded field written by [`fixed_str`] (a peer's bytes: anything that is
/// not printable ASCII shows as `?`).
pub fn text_of(bytes: &[u8]) -> String {
    bytes
        .iter()
        .take_while(|&&b| b != 0)
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '?'
            }
        })
        .collect()
}

impl StatusSample {
    /// Late ticks of this process, every kind (a tick late in two ways counted twice).
    pub fn late_total(&self) -> u64 {
        self.late.iter().fold(0u64, |a, &b| a.saturating_add(b))
    }

    /// The process ended (normally or not): its last status sample.
    pub fn ended(&self) -> bool {
        self.phase == PHASE_ENDED || self.phase == PHASE_FAILED
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_status_round_trips_through_the_board() {
        let board = StatusBoard::new();
        assert_eq!(board.snapshot(), None);
        let s = LoopStatus {
            tick: 1234,
            active: 4,
            episodes: 2,
            in_episode: true,
            flags: crate::samples::FLAG_DEGRADED,
            v_active: 0.125,
            threshold: -3.5e-7,
            late: [1, 2, 3, 4],
            safe_state_at: 99,
            drive_fault_at: NONE_U64,
        };
        board.publish(&LoopStatus::default());
        board.publish(&s);
        assert_eq!(board.snapshot(), Some((2, s)));
        let (_, d) = {
            board.publish(&LoopStatus::default());
            board.snapshot().unwrap()
        };
        assert!(d.v_active.is_nan() && d.active == NONE_U32);
    }

    #[test]
    fn fixed_strings() {
        let b: [u8; 4] = fixed_str("u5");
        assert_eq!(b, [b'u', b'5', 0, 0]);
        assert_eq!(text_of(&b), "u5");
        let long: [u8; 4] = fixed_str("abcdef");
        assert_eq!(text_of(&long), "abcd");
        assert_eq!(text_of(&[b'a', 0x1b, b'[', 0]), "a?[");
        assert_eq!(
            runtime::ports::service_name_of::<StatusSample>(),
            "hil::StatusSample.v1"
        );
    }
}
