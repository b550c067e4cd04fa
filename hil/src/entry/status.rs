//! The status thread of a process: publishes its [`StatusSample`] at [`STATUS_RATE_HZ`] on
//! `hil::StatusSample.v1/<process>` for `hil top`, off the cyclic path.
//!
//! The loop only writes a [`StatusBoard`] (atomic stores, once per tick). This thread, at
//! SCHED_OTHER whatever the loop runs at, reads a snapshot of it, adds the percentiles of the
//! last interval of two latency streams (the `.hlog` writer keeps them: the loop hands its
//! per-second histograms to that writer anyway, so the live view costs the loop nothing more),
//! the budget and the controller's name, and publishes through its own iceoryx2 node
//! (`<process>-status`). A subscriber that does not read cannot slow it (safe overflow), and
//! nothing this thread does can slow the loop: if it stalls, the board is just read later.
//! When the loop ends, [`StatusThread::finish`] publishes one last sample with the phase
//! `ended` (or `failed`), which tells `hil top` the process is done.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use protocol::status::{
    fixed_str, LatencyWindow, StatusBoard, StatusSample, NONE_U32, PHASE_ENDED, PHASE_FAILED,
    PHASE_RUNNING, PHASE_STARTING, ROLE_BANK, ROLE_PLANT, ROLE_SUPERVISOR, STATUS_RATE_HZ,
};
use protocol::timing::Mode;
use runtime::clock::monotonic_ns;
use runtime::ports::Ports;
use runtime::telemetry::LastIntervals;

use plant_emulator::PlantFile;

use super::Setup;
use crate::runconfig::Role;

/// The running status thread of one process.
pub struct StatusThread {
    /// 0 while the loop runs, then the final phase (`PHASE_ENDED`, `PHASE_FAILED`).
    end: Arc<AtomicU32>,
    thread: Option<JoinHandle<()>>,
}

/// How long the last sample's publisher stays up for subscribers to read it.
const LINGER: Duration = Duration::from_millis(250);

/// Starts the status thread of `setup`'s process: `board` is the loop's, `intervals` its
/// `.hlog` writer's, `streams` the two latency streams shown (index into the writer's tags,
/// name).
pub fn start<const N: usize, M: PlantFile<N>>(
    setup: &Setup<N, M>,
    board: Arc<StatusBoard>,
    intervals: Arc<LastIntervals>,
    streams: [(usize, &'static str); 2],
) -> StatusThread {
    let role = setup.role;
    let sc = &setup.scenario;
    let limits = sc.budget.resolve(1e6 / setup.timing.rate_hz);
    let names: Vec<[u8; 16]> = sc
        .bank
        .controllers
        .iter()
        .map(|c| fixed_str(&c.name))
        .collect();
    let base = StatusSample {
        ticks_total: setup.timing.ticks,
        rate_hz: setup.timing.rate_hz,
        max_late_ticks: limits.max_late_ticks,
        round_trip_p999_budget_us: limits.round_trip_p999_us,
        role: match role {
            Role::Plant => ROLE_PLANT,
            Role::Bank => ROLE_BANK,
            Role::Supervisor => ROLE_SUPERVISOR,
        },
        realtime: u32::from(setup.timing.mode == Mode::Realtime),
        controllers: names.len() as u32,
        run_id: fixed_str(setup.run.as_str()),
        ..StatusSample::default()
    };
    let run = setup.run.clone();
    let end = Arc::new(AtomicU32::new(0));
    let thread_end = end.clone();
    let thread = runtime::rt::spawn_other("status", move || {
        let key = role.binary();
        let ports = match Ports::open(&run, &format!("{key}-status")) {
            Ok(p) => p,
            Err(e) => return eprintln!("{key}: warning: no live status: {e}"),
        };
        let mut publisher = match ports.keyed_publisher::<StatusSample>(key) {
            Ok(p) => p,
            Err(e) => return eprintln!("{key}: warning: no live status: {e}"),
        };
        let period_ns = (1e9 / STATUS_RATE_HZ) as u64;
        let mut next = monotonic_ns();
        let mut seq = 0u64;
        loop {
            let phase_end = thread_end.load(Ordering::Acquire);
            let mut s = base;
            s.phase = PHASE_STARTING;
            if let Some((_, l)) = board.snapshot() {
                s.phase = PHASE_RUNNING;
                s.tick = l.tick;
                s.active = l.active;
                s.episodes = l.episodes;
                s.in_episode = u32::from(l.in_episode);
                s.flags = l.flags;
                s.v_active = l.v_active;
                s.threshold = l.threshold;
                s.late = l.late;
                s.safe_state_at = l.safe_state_at;
                s.drive_fault_at = l.drive_fault_at;
                if l.active != NONE_U32 {
                    if let Some(n) = names.get(l.active as usize) {
                        s.active_name = *n;
                    }
                }
            }
            for (w, (tag, name)) in s.latency.iter_mut().zip(streams) {
                *w = LatencyWindow {
                    stream: fixed_str(name),
                    ..LatencyWindow::default()
                };
                if let Some(i) = intervals.get(tag) {
                    let p = i.percentiles;
                    w.count = p.count;
                    w.end_ns = i.end_ns;
                    w.p50_us = p.p50_us;
                    w.p99_us = p.p99_us;
                    w.p999_us = p.p999_us;
                    w.max_us = p.max_us;
                }
            }
            if phase_end != 0 {
                s.phase = phase_end;
            }
            s.seq = seq;
            s.t_pub_ns = monotonic_ns();
            // A failed send (the service gone at shutdown) costs this sample only.
            let _ = publisher.send(&s);
            seq += 1;
            if phase_end != 0 {
                if publisher.subscriber_count() > 0 {
                    std::thread::sleep(LINGER);
                }
                return;
            }
            // Sleep to the next sample, waking early when the loop ends.
            next += period_ns;
            while monotonic_ns() < next && thread_end.load(Ordering::Acquire) == 0 {
                std::thread::sleep(Duration::from_millis(5));
            }
            next = next.max(monotonic_ns().saturating_sub(period_ns));
        }
    });
    let thread = match thread {
        Ok(t) => Some(t),
        Err(e) => {
            eprintln!("{}: warning: no live status: {e}", role.binary());
            None
        }
    };
    StatusThread { end, thread }
}

impl StatusThread {
    /// Publishes the last sample (`ok`: the loop ended normally) and joins the thread.
    pub fn finish(mut self, ok: bool) {
        let phase = if ok { PHASE_ENDED } else { PHASE_FAILED };
        self.end.store(phase, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
