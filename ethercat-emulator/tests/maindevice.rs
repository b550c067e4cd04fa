//! The emulator against a real MainDevice: ethercrab, in process, through its PDU loop.

mod common;

use std::time::Duration;

use common::*;
use drive::cia402::{cw, PowerState};
use ethercat_emulator::coe::abort;
use ethercat_emulator::esc::{al_code, AlState};
use ethercat_emulator::identity::*;
use ethercrab::error::{Error, MailboxError};
use ethercrab::std::ethercat_now;
use ethercrab::{MainDevice, MainDeviceConfig, PduStorage, RetryBehaviour, Timeouts};
use futures_lite::future::block_on;

const MAX_FRAMES: usize = 16;
const MAX_PDU_DATA: usize = PduStorage::element_size(1100);
const MAX_PDI: usize = 256;

fn timeouts() -> Timeouts {
    Timeouts {
        wait_loop_delay: Duration::from_millis(1),
        mailbox_response: Duration::from_millis(1000),
        ..Timeouts::default()
    }
}

fn config() -> MainDeviceConfig {
    MainDeviceConfig {
        dc_static_sync_iterations: 100,
        retry_behaviour: RetryBehaviour::None,
    }
}

fn abort_code(e: Error) -> u32 {
    match e {
        Error::Mailbox(MailboxError::Aborted { code, .. }) => u32::from(code),
        e => panic!("expected an SDO abort, got {e:?}"),
    }
}

/// Outputs of the default RxPDO: controlword, target torque (per mille), torque [N m],
/// setpoint tick.
fn outputs(out: &mut [u8], controlword: u16, torque_nm: f64, tick: u64) {
    out[0..2].copy_from_slice(&controlword.to_le_bytes());
    out[2..4].copy_from_slice(&((torque_nm / 10.0 * 1000.0) as i16).to_le_bytes());
    out[4..12].copy_from_slice(&torque_nm.to_le_bytes());
    out[12..20].copy_from_slice(&tick.to_le_bytes());
}

struct Inputs {
    statusword: u16,
    x: [f64; 4],
    tick: u64,
}

fn inputs(i: &[u8]) -> Inputs {
    let f = |a: usize| f64::from_le_bytes(i[a..a + 8].try_into().unwrap());
    Inputs {
        statusword: u16::from_le_bytes([i[0], i[1]]),
        x: [f(14), f(22), f(30), f(38)],
        tick: u64::from_le_bytes(i[46..54].try_into().unwrap()),
    }
}

#[test]
fn ethercrab_finds_the_identity_configures_over_sdo_and_runs_cyclic_torque_in_op() {
    static PDU: PduStorage<MAX_FRAMES, MAX_PDU_DATA> = PduStorage::new();
    let (tx, rx, pdu_loop) = PDU.try_split().expect("split once");
    let wire = Wire::start(tx, rx, subdevice());
    let md = MainDevice::new(pdu_loop, timeouts(), config());
    block_on(async {
        let group = md
            .init_single_group::<2, MAX_PDI>(ethercat_now)
            .await
            .expect("init");
        assert_eq!(group.len(), 1);
        let sd = group.subdevice(&md, 0).unwrap();
        let id = sd.identity();
        assert_eq!(
            (id.vendor_id, id.product_id, id.revision, id.serial),
            (VENDOR_ID, PRODUCT_CODE, REVISION, SERIAL)
        );
        assert_eq!(sd.name(), NAME);
        assert_eq!(sd.sdo_read::<u32>(0x1000, 0).await.unwrap(), DEVICE_TYPE);
        assert_eq!(sd.sdo_read::<u32>(0x1018, 1).await.unwrap(), VENDOR_ID);
        // Longer than 4 bytes: a normal (not expedited) upload.
        let name: [u8; 13] = sd.sdo_read(0x1008, 0).await.unwrap();
        assert_eq!(&name, NAME.as_bytes());
        // The contract's PDO configuration, written and read back.
        sd.sdo_write_array(
            0x1600,
            [0x6040_0010u32, 0x6071_0010, 0x2000_0040, 0x2001_0040],
        )
        .await
        .unwrap();
        sd.sdo_write_array(0x1C12, [0x1600u16]).await.unwrap();
        let rxmap = sd.sdo_read_array::<u32, 16>(0x1600).await.unwrap();
        assert_eq!(
            &rxmap[..],
            &[0x6040_0010, 0x6071_0010, 0x2000_0040, 0x2001_0040]
        );
        sd.sdo_write(0x6060, 0, 10i8).await.unwrap();
        assert_eq!(sd.sdo_read::<i8>(0x6060, 0).await.unwrap(), 10);
        assert_eq!(
            abort_code(sd.sdo_write(0x6060, 0, 8i8).await.unwrap_err()),
            abort::VALUE_RANGE
        );
        sd.sdo_write(0x6076, 0, 10_000u32).await.unwrap();

        let group = group.into_op(&md).await.expect("OP");
        {
            let esc = wire.esc.lock().unwrap();
            assert_eq!(esc.al_state(), AlState::Op);
        }
        // CiA 402: shutdown, switch on, enable operation; then torque 2 N m for 10 ticks.
        let mut tick = 0u64;
        for word in [cw::SHUTDOWN, cw::SWITCH_ON, cw::ENABLE_OPERATION] {
            let sd = group.subdevice(&md, 0).unwrap();
            outputs(&mut sd.outputs_raw_mut(), word, 0.0, tick);
            let r = group.tx_rx(&md).await.unwrap();
            assert_eq!(r.working_counter, 3, "LRW: read +1, write +2");
            tick += 1;
        }
        let sd = group.subdevice(&md, 0).unwrap();
        let before = inputs(&sd.inputs_raw());
        assert_eq!(
            before.tick,
            tick - 1,
            "the LRW reads the state before its outputs apply"
        );
        for _ in 0..10 {
            let sd = group.subdevice(&md, 0).unwrap();
            outputs(&mut sd.outputs_raw_mut(), cw::ENABLE_OPERATION, 2.0, tick);
            assert_eq!(group.tx_rx(&md).await.unwrap().working_counter, 3);
            tick += 1;
        }
        // One more exchange with the same tick (no new period) reads the state after it.
        let r = group.tx_rx(&md).await.unwrap();
        assert_eq!(r.working_counter, 3);
        let sd = group.subdevice(&md, 0).unwrap();
        let s = inputs(&sd.inputs_raw());
        assert_eq!(
            PowerState::from_status_word(s.statusword),
            Some(PowerState::OperationEnabled)
        );
        assert_eq!(s.tick, tick);
        // 10 periods of 2 N m on a unit inertia: v = 2 * 10 dt, x = 0.5 * 2 * (10 dt)^2.
        let t = 10.0 * DT;
        assert!((s.x[1] - 2.0 * t).abs() < 1e-12, "{:?}", s.x);
        assert!((s.x[0] - t * t).abs() < 1e-12, "{:?}", s.x);
        let esc = wire.esc.lock().unwrap();
        // The enabling cycle (torque 0) and the 10 cycles of 2 N m.
        assert_eq!(esc.app.counters.setpoints_applied, 11);
        assert_eq!(esc.app.counters.setpoints_repeated, 1);
    });
}

#[test]
fn pdo_mapping_refusals_carry_their_abort_codes() {
    static PDU: PduStorage<MAX_FRAMES, MAX_PDU_DATA> = PduStorage::new();
    let (tx, rx, pdu_loop) = PDU.try_split().expect("split once");
    let wire = Wire::start(tx, rx, subdevice());
    let md = MainDevice::new(pdu_loop, timeouts(), config());
    block_on(async {
        let group = md
            .init_single_group::<2, MAX_PDI>(ethercat_now)
            .await
            .unwrap();
        let sd = group.subdevice(&md, 0).unwrap();
        // Entries change only while sub 0 is 0.
        assert_eq!(
            abort_code(sd.sdo_write(0x1600, 1, 0x6040_0010u32).await.unwrap_err()),
            abort::UNSUPPORTED_ACCESS
        );
        sd.sdo_write(0x1600, 0, 0u8).await.unwrap();
        // An object this drive does not have.
        assert_eq!(
            abort_code(sd.sdo_write(0x1600, 1, 0x7000_0010u32).await.unwrap_err()),
            abort::NO_OBJECT
        );
        // An object that exists but is not mappable, and a TxPDO object in the RxPDO.
        assert_eq!(
            abort_code(sd.sdo_write(0x1600, 1, 0x1000_0020u32).await.unwrap_err()),
            abort::NOT_MAPPABLE
        );
        assert_eq!(
            abort_code(sd.sdo_write(0x1600, 1, 0x6041_0010u32).await.unwrap_err()),
            abort::NOT_MAPPABLE
        );
        // A wrong bit length.
        assert_eq!(
            abort_code(sd.sdo_write(0x1600, 1, 0x6040_0020u32).await.unwrap_err()),
            abort::LENGTH_MISMATCH
        );
        // Read-only objects and missing ones.
        assert_eq!(
            abort_code(sd.sdo_write(0x6041, 0, 0u16).await.unwrap_err()),
            abort::READ_ONLY
        );
        assert_eq!(
            abort_code(sd.sdo_read::<u16>(0x7777, 0).await.unwrap_err()),
            abort::NO_OBJECT
        );
        assert_eq!(
            abort_code(sd.sdo_read::<u16>(0x1018, 9).await.unwrap_err()),
            abort::NO_SUBINDEX
        );
        // A mapping left empty: 0 output bytes, so the group maps no outputs.
        assert_eq!(sd.sdo_read::<u8>(0x1600, 0).await.unwrap(), 0);
        let group = group.into_safe_op(&md).await.expect("SAFE-OP");
        let sd = group.subdevice(&md, 0).unwrap();
        assert_eq!(sd.outputs_raw().len(), 0);
        assert_eq!(sd.inputs_raw().len(), 54);
        // Outside PRE-OP the mapping cannot change.
        assert_eq!(
            abort_code(sd.sdo_write(0x1600, 0, 0u8).await.unwrap_err()),
            abort::DEVICE_STATE
        );
        let esc = wire.esc.lock().unwrap();
        assert_eq!(esc.al_status_code(), al_code::NONE);
        assert_eq!(esc.app.counters.mailbox.aborts_sent, 9);
    });
}
