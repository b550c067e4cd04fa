//! The EtherCAT backend's tests' SubDevice: `ethercat_emulator::server::Server` on one end of
//! a veth pair (in this network namespace, created per test process, removed on drop), in a
//! thread of its own, over a unit inertia whose every step the test can replay. Needs root.
#![allow(dead_code)]

use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use drive_emulator::server::{Axis, LinkFaults};
use ethercat_emulator::drive::{Clock, DriveCounters, DriveSettings};
use ethercat_emulator::new_subdevice;
use ethercat_emulator::server::{RawSocket, Server, ServerReport, ServerSettings};

pub const DT: f64 = 1e-3;

/// A unit inertia, x = [angle, velocity, angle, velocity]; the test replays it bit for bit.
#[derive(Debug, Clone, Default)]
pub struct Inertia {
    pub x: [f64; 2],
}

impl Axis for Inertia {
    fn state(&self) -> [f64; 4] {
        [self.x[0], self.x[1], self.x[0], self.x[1]]
    }
    fn step(&mut self, torque: f64) {
        self.x[0] += self.x[1] * DT + 0.5 * torque * DT * DT;
        self.x[1] += torque * DT;
    }
}

/// The veth pair and the emulator serving its far end.
pub struct Bus {
    pub ours: String,
    theirs: String,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<(ServerReport, DriveCounters, f64)>>,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| e.to_string())?;
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
    }
}

impl Bus {
    /// A veth pair with the emulator on its far end, or why not (not root, no `ip`).
    pub fn start(tag: &str, clock: Clock, faults: LinkFaults) -> Result<Bus, String> {
        if unsafe { libc::geteuid() } != 0 {
            return Err("not root".into());
        }
        let pid = std::process::id();
        let (ours, theirs) = (format!("e{tag}a{pid}"), format!("e{tag}b{pid}"));
        ip(&[
            "link", "add", &ours, "type", "veth", "peer", "name", &theirs,
        ])?;
        ip(&["link", "set", &ours, "up"])?;
        ip(&["link", "set", &theirs, "up"])?;
        let stop = Arc::new(AtomicBool::new(false));
        let (st, dev) = (stop.clone(), theirs.clone());
        let thread = std::thread::spawn(move || {
            let sock = RawSocket::open(&dev).expect("the emulator's raw socket");
            let settings = DriveSettings {
                clock,
                torque_limit: 10.0,
                rated_torque_mnm: 10_000,
                max_tick_jump: 1000,
            };
            let mut srv = Server::new(
                sock,
                new_subdevice(Inertia::default(), settings),
                ServerSettings {
                    faults,
                    idle_exit_ns: 60_000_000_000,
                },
            );
            let report = srv
                .run(&|| st.load(Ordering::Relaxed))
                .expect("serve")
                .clone();
            let torque = srv.esc.app.applied_torque();
            (report, srv.esc.app.counters.clone(), torque)
        });
        Ok(Bus {
            ours,
            theirs,
            stop,
            thread: Some(thread),
        })
    }

    /// Stops the emulator; what it counted and the torque it applied last.
    pub fn stop(mut self) -> (ServerReport, DriveCounters, f64) {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .unwrap()
            .join()
            .expect("the emulator thread")
    }
}

impl Drop for Bus {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = ip(&["link", "delete", &self.ours]);
        let _ = &self.theirs;
    }
}
