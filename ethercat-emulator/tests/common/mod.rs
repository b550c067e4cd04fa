//! The test side of the wire: a network driver that hands ethercrab's frames to an in-process
//! emulator through its `PduTx`/`PduRx` (what ethercrab offers for custom drivers), and a
//! plant axis with a closed-form solution.
#![allow(dead_code)]

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Wake, Waker};
use std::thread::{self, JoinHandle, Thread};
use std::time::Duration;

use drive_emulator::server::{Axis, LinkFaults};
use ethercat_emulator::drive::{Clock, DriveSettings};
use ethercat_emulator::esc::{AlState, Verdict};
use ethercat_emulator::server::{is_process_data, LinkFaultInjector, TxAction};
use ethercat_emulator::{new_subdevice, SubDevice};
use ethercrab::{PduRx, PduTx};

/// A unit inertia driven by the torque: x = [angle, velocity, angle, velocity], exact for a
/// torque held over each period (the closed form of a double integrator).
#[derive(Debug, Clone, Default)]
pub struct Inertia {
    pub x: [f64; 2],
    pub dt: f64,
}

impl Axis for Inertia {
    fn state(&self) -> [f64; 4] {
        [self.x[0], self.x[1], self.x[0], self.x[1]]
    }
    fn step(&mut self, torque: f64) {
        self.x[0] += self.x[1] * self.dt + 0.5 * torque * self.dt * self.dt;
        self.x[1] += torque * self.dt;
    }
}

pub const DT: f64 = 1e-3;

pub fn settings() -> DriveSettings {
    DriveSettings {
        clock: Clock::Lockstep,
        torque_limit: 10.0,
        rated_torque_mnm: 10_000,
        max_tick_jump: 1000,
    }
}

pub fn subdevice() -> SubDevice<Inertia> {
    new_subdevice(
        Inertia {
            x: [0.0; 2],
            dt: DT,
        },
        settings(),
    )
}

pub fn now_ns() -> u64 {
    runtime::clock::monotonic_ns()
}

struct Unpark(Thread);
impl Wake for Unpark {
    fn wake(self: Arc<Self>) {
        self.0.unpark();
    }
}

/// The emulator on the other end of ethercrab's PDU loop, in a thread of its own.
pub struct Wire {
    pub esc: Arc<Mutex<SubDevice<Inertia>>>,
    stop: Arc<AtomicBool>,
    /// Deliver frames (false: the wire is cut, frames vanish).
    pub connected: Arc<AtomicBool>,
    pub faults: Arc<Mutex<LinkFaultInjector>>,
    /// Replies that came after ethercrab gave up on their exchange (a delayed frame, or this
    /// thread starved on a busy machine): each one is a timeout there, not an injected fault.
    pub late: Arc<AtomicU64>,
    /// Of the late replies, the ones whose working counters this wire had altered (a
    /// corrupted answer ethercrab never read: not a working counter error there).
    pub late_corrupted: Arc<AtomicU64>,
    /// Frames this thread picked up from ethercrab's queue (one it had not picked up when
    /// ethercrab gave up on it, this thread starved, never reached the wire).
    pub picked: Arc<AtomicU64>,
    handle: Option<JoinHandle<()>>,
}

impl Wire {
    pub fn start(tx: PduTx<'static>, rx: PduRx<'static>, esc: SubDevice<Inertia>) -> Wire {
        Wire::start_with_faults(tx, rx, esc, LinkFaults::default())
    }

    /// The wire with the emulator's link faults between ethercrab and the ESC.
    pub fn start_with_faults(
        mut tx: PduTx<'static>,
        mut rx: PduRx<'static>,
        esc: SubDevice<Inertia>,
        faults: LinkFaults,
    ) -> Wire {
        let esc = Arc::new(Mutex::new(esc));
        let stop = Arc::new(AtomicBool::new(false));
        let connected = Arc::new(AtomicBool::new(true));
        let inj = Arc::new(Mutex::new(LinkFaultInjector::new(faults)));
        let late = Arc::new(AtomicU64::new(0));
        let (e, s, c, f) = (esc.clone(), stop.clone(), connected.clone(), inj.clone());
        let late_corrupted = Arc::new(AtomicU64::new(0));
        let picked = Arc::new(AtomicU64::new(0));
        let (l, lc, p) = (late.clone(), late_corrupted.clone(), picked.clone());
        let handle = thread::spawn(move || {
            let waker = Waker::from(Arc::new(Unpark(thread::current())));
            let mut delayed: Vec<(u64, Vec<u8>)> = Vec::new();
            while !s.load(Ordering::Acquire) {
                tx.replace_waker(&waker);
                let mut sent = false;
                let now = now_ns();
                delayed.retain(|(at, b)| {
                    if *at <= now {
                        // Too late for ethercrab: it counts a timeout, we count the reply.
                        if rx.receive_frame(b).is_err() {
                            l.fetch_add(1, Ordering::Relaxed);
                        }
                        false
                    } else {
                        true
                    }
                });
                while let Some(frame) = tx.next_sendable_frame() {
                    let mut buf = Vec::new();
                    frame
                        .send_blocking(|data| {
                            buf.extend_from_slice(data);
                            Ok(data.len())
                        })
                        .expect("send");
                    sent = true;
                    p.fetch_add(1, Ordering::Relaxed);
                    if !c.load(Ordering::Acquire) {
                        continue;
                    }
                    let now = now_ns();
                    let mut esc = e.lock().unwrap();
                    let mut inj = f.lock().unwrap();
                    let cyclic = esc.al_state() == AlState::Op && is_process_data(&buf);
                    if !inj.rx(&mut esc, cyclic, now) {
                        continue;
                    }
                    if esc.process(&mut buf, now) != Verdict::Reply {
                        continue;
                    }
                    let corrupted = inj.injected.corrupted;
                    match inj.tx(&esc, &mut buf, cyclic, now) {
                        TxAction::Send => {
                            if rx.receive_frame(&buf).is_err() {
                                l.fetch_add(1, Ordering::Relaxed);
                                if inj.injected.corrupted > corrupted {
                                    lc.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                        }
                        TxAction::Discard => {}
                        TxAction::Delay(at) => delayed.push((at, buf)),
                    }
                }
                if !sent {
                    if c.load(Ordering::Acquire) {
                        e.lock().unwrap().poll(now_ns());
                    }
                    thread::park_timeout(Duration::from_micros(200));
                }
            }
        });
        Wire {
            esc,
            stop,
            connected,
            faults: inj,
            late,
            late_corrupted,
            picked,
            handle: Some(handle),
        }
    }
}

impl Drop for Wire {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            h.thread().unpark();
            let _ = h.join();
        }
    }
}
