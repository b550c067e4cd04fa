//! The EtherCAT SubDevice emulator binary on one end of a veth pair, in its own network
//! namespace, and ethercrab (a real MainDevice, on raw sockets) on the other: the bus scan
//! finds the SubDevice with the contract's identity, configures it and reaches OP; the process
//! data flows with the right working counter. Skipped with a message where root or `ip netns`
//! is missing.

mod common;

use std::os::fd::AsRawFd;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::netns::Netns;
use common::{config, read, TempDir};
use ethercat_emulator::identity::*;
use ethercrab::std::{ethercat_now, tx_rx_task};
use ethercrab::{MainDevice, MainDeviceConfig, PduStorage, Timeouts};
use futures_lite::future;

fn enter_netns(name: &str) {
    let f = std::fs::File::open(format!("/var/run/netns/{name}")).expect("netns file");
    // SAFETY: setns on an fd we hold; it moves only this thread.
    let r = unsafe { libc::setns(f.as_raw_fd(), libc::CLONE_NEWNET) };
    assert_eq!(r, 0, "setns {name}: {}", std::io::Error::last_os_error());
}

#[test]
fn ethercrab_over_veth_finds_the_emulator_and_reaches_op() {
    let ns = match Netns::create() {
        Ok(n) => n,
        Err(e) => {
            eprintln!("SKIPPED ethercat_veth: cannot create network namespaces ({e}); needs root and `ip netns`");
            return;
        }
    };
    let tmp = TempDir::new("ecat-veth");
    let mut emu = Command::new("ip")
        .args([
            "netns",
            "exec",
            &ns.b,
            env!("CARGO_BIN_EXE_ethercat-emulator"),
        ])
        .arg("--scenario")
        .arg(config("scenarios/paper-case1.toml"))
        .args(["--interface", &ns.vb, "--mode", "lockstep", "--out"])
        .arg(tmp.path())
        .stdin(Stdio::null())
        .spawn()
        .expect("spawn ethercat-emulator");
    // The emulator's socket is bound before the first frame matters: the bus scan retries the
    // count until it answers.
    let va = ns.va.clone();
    let a = ns.a.clone();
    let md_thread = std::thread::spawn(move || {
        enter_netns(&a);
        static PDU: PduStorage<16, { PduStorage::element_size(1100) }> = PduStorage::new();
        let (tx, rx, pdu_loop) = PDU.try_split().expect("split once");
        let md = MainDevice::new(
            pdu_loop,
            Timeouts {
                wait_loop_delay: Duration::from_millis(1),
                mailbox_response: Duration::from_millis(1000),
                ..Timeouts::default()
            },
            MainDeviceConfig {
                dc_static_sync_iterations: 100,
                ..MainDeviceConfig::default()
            },
        );
        let wire = tx_rx_task(&va, tx, rx).expect("raw socket");
        let work = async {
            let mut found = 0;
            for attempt in 0..50 {
                // Until the emulator's socket is bound, the scan's frames are lost (a timeout)
                // or find nobody: ask again.
                let group = match md.init_single_group::<2, 256>(ethercat_now).await {
                    Ok(g) => g,
                    Err(e) if attempt < 49 => {
                        eprintln!("scan {attempt}: {e}");
                        std::thread::sleep(Duration::from_millis(100));
                        continue;
                    }
                    Err(e) => panic!("init: {e}"),
                };
                found = group.len();
                if found == 0 {
                    std::thread::sleep(Duration::from_millis(100));
                    continue;
                }
                let sd = group.subdevice(&md, 0).unwrap();
                let id = sd.identity();
                assert_eq!(
                    (id.vendor_id, id.product_id, id.revision, id.serial),
                    (VENDOR_ID, PRODUCT_CODE, REVISION, SERIAL)
                );
                assert_eq!(sd.name(), NAME);
                assert_eq!(sd.sdo_read::<u32>(0x1000, 0).await.unwrap(), DEVICE_TYPE);
                let group = group.into_op(&md).await.expect("OP");
                let mut wkcs = Vec::new();
                for _ in 0..20 {
                    wkcs.push(group.tx_rx(&md).await.expect("tx_rx").working_counter);
                }
                assert!(wkcs.iter().all(|&w| w == 3), "{wkcs:?}");
                return found;
            }
            found
        };
        future::block_on(future::or(
            async {
                let _ = wire.await;
                0
            },
            work,
        ))
    });
    let found = md_thread.join().expect("MainDevice thread");
    // SIGTERM to the emulator (through `ip netns exec`, which execs it).
    unsafe { libc::kill(emu.id() as i32, libc::SIGTERM) };
    let status = emu.wait().expect("emulator exit");
    assert_eq!(found, 1, "one SubDevice found");
    assert!(status.success(), "emulator exit {status:?}");
    let report: serde_json::Value =
        serde_json::from_str(&read(&tmp.path().join("ethercat-emulator.json"))).unwrap();
    assert_eq!(report["counters"]["al_state"], "op", "{report:#}");
    assert!(report["counters"]["esc"]["replies"].as_u64().unwrap() > 20);
    assert_eq!(report["counters"]["esc"]["malformed_length"], 0);
    drop(ns);
}
