//! Every injected link fault counted exactly as injected, seen from a real MainDevice
//! (ethercrab, in process): what the emulator drops, cuts or fails the frame check of is a
//! lost frame for ethercrab; what it corrupts is a wrong working counter; what it delays
//! arrives late and whole (or, after its exchange gave up, counted as a late reply and a lost
//! frame). No torque the MainDevice did not send is applied.

mod common;

use std::time::Duration;

use common::*;
use drive::cia402::cw;
use drive_emulator::server::LinkFaults;
use ethercrab::error::Error;
use ethercrab::std::ethercat_now;
use ethercrab::{MainDevice, MainDeviceConfig, PduStorage, RetryBehaviour, Timeouts};
use futures_lite::future::block_on;

#[test]
fn every_injected_fault_is_one_lost_frame_or_one_wrong_working_counter() {
    static PDU: PduStorage<16, { PduStorage::element_size(1100) }> = PduStorage::new();
    let (tx, rx, pdu_loop) = PDU.try_split().expect("split once");
    let faults = LinkFaults {
        drop: 0.05,
        delay: 0.05,
        delay_ns: 200_000,
        corrupt: 0.05,
        rx_drop: 0.05,
        rx_corrupt: 0.05,
        seed: 7,
        cut_after_tick: Some(150),
        cut_ns: 30_000_000,
        ..LinkFaults::default()
    };
    let wire = Wire::start_with_faults(tx, rx, subdevice(), faults);
    let md = MainDevice::new(
        pdu_loop,
        Timeouts {
            pdu: Duration::from_millis(10),
            wait_loop_delay: Duration::from_millis(1),
            mailbox_response: Duration::from_millis(1000),
            ..Timeouts::default()
        },
        MainDeviceConfig {
            dc_static_sync_iterations: 10,
            retry_behaviour: RetryBehaviour::None,
        },
    );
    const CYCLES: u64 = 400;
    let (mut ok, mut lost, mut wrong_wkc) = (0u64, 0u64, 0u64);
    let mut picked = 0u64;
    block_on(async {
        let group = md.init_single_group::<2, 256>(ethercat_now).await.unwrap();
        let group = group.into_op(&md).await.expect("OP");
        let picked_before = wire.picked.load(std::sync::atomic::Ordering::Relaxed);
        for k in 0..CYCLES {
            {
                let sd = group.subdevice(&md, 0).unwrap();
                let mut o = sd.outputs_raw_mut();
                let word = match k {
                    0 => cw::SHUTDOWN,
                    1 => cw::SWITCH_ON,
                    _ => cw::ENABLE_OPERATION,
                };
                o[0..2].copy_from_slice(&word.to_le_bytes());
                o[4..12].copy_from_slice(&1.5f64.to_le_bytes());
                o[12..20].copy_from_slice(&k.to_le_bytes());
            }
            match group.tx_rx(&md).await {
                Ok(r) if r.working_counter == 3 => ok += 1,
                Ok(_) => wrong_wkc += 1,
                Err(Error::Timeout(_)) => lost += 1,
                Err(e) => panic!("cycle {k}: {e:?}"),
            }
        }
        picked = wire.picked.load(std::sync::atomic::Ordering::Relaxed) - picked_before;
    });
    let inj = wire.faults.lock().unwrap().injected.clone();
    let esc = wire.esc.lock().unwrap();
    let late = wire.late.load(std::sync::atomic::Ordering::Relaxed);
    let late_corrupted = wire
        .late_corrupted
        .load(std::sync::atomic::Ordering::Relaxed);
    eprintln!(
        "injected {inj:?}; late replies {late} ({late_corrupted} corrupted); picked {picked}; \
         ok {ok} lost {lost} wrong wkc {wrong_wkc}"
    );
    assert!(inj.dropped > 0 && inj.delayed > 0 && inj.corrupted > 0);
    assert!(inj.rx_dropped > 0 && inj.rx_corrupted > 0 && inj.cut > 1);
    // A reply that came after its exchange gave up is lost too (on a busy machine), counted;
    // so is a frame ethercrab gave up on before the wire's thread, starved, picked it up.
    // The cut frames are picked up and vanish.
    let unpicked = CYCLES - picked;
    assert_eq!(
        lost,
        inj.dropped + inj.rx_dropped + inj.rx_corrupted + inj.cut + late + unpicked
    );
    // A corrupted answer that came late was never read: lost, not a wrong working counter.
    assert_eq!(wrong_wkc + late_corrupted, inj.corrupted);
    assert_eq!(ok + lost + wrong_wkc, CYCLES);
    // A frame that failed its frame check is counted by the ESC (0x0300) and never used.
    assert_eq!(
        u64::from(esc.peek(0x0300).unwrap()),
        inj.rx_corrupted.min(255)
    );
    // Only the MainDevice's torque was applied: 1.5 N m or nothing.
    assert!(esc.app.applied_torque() == 1.5 || esc.app.applied_torque() == 0.0);
    assert_eq!(esc.app.counters.setpoints_saturated, 0);
    assert_eq!(esc.app.counters.setpoints_non_finite, 0);
}
