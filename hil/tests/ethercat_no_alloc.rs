//! The EtherCAT backend's cyclic calls allocate nothing: `EthercatDrive::write_torque` and
//! `read_state` (each an LRW on the raw socket through ethercrab) against the
//! `ethercat-emulator` binary on the other end of a veth pair (its end in a network namespace
//! the test creates, ours in this one), counted by the workspace's counting allocator after a
//! warm-up. Skipped with a message without root, `ip netns` or the emulator binary.

mod common;

use std::process::{Child, Command};

use common::link::{ip, path, scenario_copy};
use common::TempDir;
use drive::ethercat::{EthercatDrive, EthercatSettings};
use drive::Drive;
use runtime::clock::monotonic_ns;

#[global_allocator]
static GLOBAL: test_support::CountingAllocator = test_support::CountingAllocator;

struct Peer {
    ns: String,
    child: Option<Child>,
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Some(c) = &mut self.child {
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let _ = c.wait();
        }
        // Deleting the namespace deletes its end of the veth pair, and with it ours.
        let _ = ip(&["netns", "delete", &self.ns]);
    }
}

#[test]
fn the_cyclic_exchange_allocates_nothing() {
    let emulator =
        std::path::Path::new(env!("CARGO_BIN_EXE_hil")).with_file_name("ethercat-emulator");
    if !emulator.is_file() || unsafe { libc::geteuid() } != 0 {
        eprintln!("SKIPPED the_cyclic_exchange_allocates_nothing: needs root and the ethercat-emulator binary");
        return;
    }
    assert!(test_support::counter_sees_allocations());
    let pid = std::process::id();
    let (ns, ours, theirs) = (
        format!("hilt-na-{pid}"),
        format!("hna{pid}"),
        format!("hnb{pid}"),
    );
    if let Err(e) = ip(&["netns", "add", &ns]) {
        eprintln!("SKIPPED the_cyclic_exchange_allocates_nothing: {e}");
        return;
    }
    let mut peer = Peer {
        ns: ns.clone(),
        child: None,
    };
    ip(&[
        "link", "add", &ours, "type", "veth", "peer", "name", &theirs, "netns", &ns,
    ])
    .unwrap();
    ip(&["link", "set", &ours, "up"]).unwrap();
    ip(&["-n", &ns, "link", "set", &theirs, "up"]).unwrap();
    let tmp = TempDir::new("ecat-noalloc");
    let scn = scenario_copy(&tmp, "paper-case1.toml", "30.0", "", "noalloc.toml");
    peer.child = Some(
        Command::new("ip")
            .args(["netns", "exec", &ns])
            .arg(&emulator)
            .args([
                "--scenario",
                path(&scn),
                "--interface",
                &theirs,
                "--mode",
                "lockstep",
            ])
            .args(["--out", path(&tmp.join("emu"))])
            .spawn()
            .expect("the emulator starts"),
    );
    let mut s = EthercatSettings::new(&ours, 0, 2_000_000_000);
    s.lockstep = true;
    s.exchange_timeout_ns = 50_000_000;
    let mut drive = EthercatDrive::open(s).expect("the bus comes up");
    drive.enable().expect("operation enabled");
    let deadline = || monotonic_ns() + 2_000_000_000;
    let x0 = drive.read_state(0, deadline()).unwrap().expect("x_0");
    assert!(x0.iter().all(|v| v.is_finite()), "{x0:?}");
    let mut worst = 0;
    for k in 0..400u64 {
        let ((), n) = test_support::counted(|| {
            drive.write_torque(k, 0.5).unwrap();
            let x = drive.read_state(k + 1, deadline()).unwrap();
            assert!(x.is_some(), "no state for tick {}", k + 1);
        });
        // The first ticks may touch lazily initialised upstream state (async-io's reactor).
        if k >= 10 {
            worst = worst.max(n);
        }
    }
    assert_eq!(
        worst, 0,
        "allocations in one cyclic write_torque + read_state"
    );
    let h = drive.health();
    assert_eq!(
        h.frames_lost + h.working_counter_errors + h.states_missed,
        0,
        "{h:?}"
    );
    drive.finish().expect("finish");
    drop(peer);
}
