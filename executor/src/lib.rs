//! The process executor: one cycle file per OS process of `hil run`, each readable top to
//! bottom (setup, the loop around its node, teardown).
//!
//! **For:** [`plant::run`] (the plant process: the clock, the drive, deadlines, held torque,
//! safe state, re-enable, the actuator node), [`bank::run`] (the controller-bank process:
//! every candidate torque, stale commands, the degraded flag), [`supervise::run`] (the
//! supervisor process: strategy, observer, costs, skipped ticks), and the input [`guard`]
//! every state sample passes before the bank or the supervisor uses it. The process binaries
//! in `hil/src/bin/` load the configuration and call these.
//!
//! **Not for:** deciding anything: the per-tick logic is in the nodes
//! (`plant_emulator::node::Actuator`, `supervisor::node::{BankNode, SupervisorNode}`), which the
//! in-process executor (`hil sim`) drives too. The loops allocate nothing, take no locks and do
//! no I/O: telemetry goes to preallocated histograms and bounded channels.
//!
//! Layering: this is where the application meets the runtime: [`runtime`] (ports, clock,
//! waits, telemetry), [`protocol`] (the samples and the timing contract), [`drive`] (the plant's
//! drive), and the nodes of `plant-emulator` and `supervisor`, which themselves know no IPC.

pub mod bank;
pub mod guard;
pub mod plant;
pub mod supervise;

use protocol::late::LateWakeLog;
use protocol::timing::{Mode, Timing};
use runtime::offcpu::{OffCpu, Switches};
use runtime::wait::Wait;

/// The bank's and the supervisor's window: sleeps until the window for the state due at
/// `next_grid_ns` (tick `tick`) opens, starts `meter`'s span, and logs the sleep in `wakes`
/// with whether the thread did nothing but sleep in it (checked only when it came late: one
/// system call before the sleep, one after a late one).
fn open_window_logged(
    wait: &Wait,
    next_grid_ns: u64,
    tick: u64,
    meter: &mut OffCpu,
    wakes: &mut LateWakeLog,
) {
    let before = Switches::now();
    let opened = wait.open_window(next_grid_ns);
    meter.woke(opened.woke_ns);
    if let Some(s) = opened.sleep() {
        let only = s.late_ns() < wakes.threshold_ns || before.only_slept(&Switches::now());
        wakes.record(tick, s.due_ns, s.woke_ns, only);
    }
}

/// Right after the bank or the supervisor sent its sample, in real time at SCHED_FIFO (`fifo`:
/// the policy the kernel reports for the thread): hand the CPU to the peer that polls for it.
/// Peers at one SCHED_FIFO priority on one core run only when the running thread yields or
/// sleeps, so without this the sender's bookkeeping after the send (rows, status, the span's
/// meters, the window's sleep) lay on the round trip: 9-15 us of a 28 us round trip in a
/// `perf sched` trace (2026-12-24). On another core the yield returns at once. Costs one
/// `sched_yield` (about 1 us here); a yield may hand the CPU away, so it is booked as blocking
/// where it can (`runtime::offcpu::poll_yield`). Not at SCHED_OTHER, where a yield beside CPU
/// load can hand a hog a whole time slice.
fn hand_over(timing: &Timing, fifo: bool) {
    if fifo && timing.mode == Mode::Realtime {
        runtime::offcpu::poll_yield();
    }
}
