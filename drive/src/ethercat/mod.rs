//! The EtherCAT backend: the plant process as an EtherCAT MainDevice (on `ethercrab`) talking
//! CiA 402 over CoE to one servo drive, a SubDevice on the segment. See docs/ethercat.md.
//!
//! [`EthercatDrive::open`] scans the bus, checks the SubDevice's identity (a foreign one is
//! refused before anything is written to it), configures it in PRE-OP over CoE SDOs (the PDO
//! assignment 0x1C12/0x1C13 and mapping 0x1600/0x1A00, modes of operation 0x6060 = 10 (cyclic
//! synchronous torque), each read back and checked; the sync-manager watchdog, ESC registers
//! 0x0400/0x0420) and brings it through SAFE-OP to OP. Then one LRW of the process data per
//! exchange ([`pdo`]): controlword and target torque out, status word, positions, velocities
//! (and the exact state objects) in; the working counter of every exchange is checked, a wrong
//! one counted (`DriveHealth::working_counter_errors`) and treated like a lost frame. The CiA
//! 402 power sequence is the controlword in those exchanges, the status word checked.
//!
//! **Per tick** (the `Drive` contract): `write_torque(k, u)` sends one LRW with setpoint k
//! (0x2001 = k); `read_state(k+1)` uses the inputs that LRW brought back when they carry state
//! tick k+1 (0x2011), else exchanges again (same outputs, so the SubDevice does not apply
//! anything twice) until they do or the deadline passes. Without the exact objects
//! ([`pdo::Objects::Integer`], a real drive) `read_state` always exchanges once: the freshest
//! inputs, scaled. The exchanges run on the calling thread ([`bus`]): no extra thread hop.
//! Neither call allocates (tested).

pub mod bus;
pub mod pdo;
pub mod socket;

use std::time::Duration;

use ethercrab::subdevice_group::Op;
use ethercrab::{
    DefaultLock, MainDevice, MainDeviceConfig, PduStorage, RetryBehaviour, SubDeviceGroup,
    SubDeviceState, Timeouts,
};
use runtime::clock::monotonic_ns;

use crate::cia402::{cw, sw, PowerState};
use crate::{Drive, DriveError, DriveHealth};
use bus::Bus;
use pdo::{Inputs, Objects, Outputs, Scaling};

/// SubDevices a bus may have (ethercrab: a power of two).
const MAX_SUBDEVICES: usize = 16;
/// Bytes of the whole process image of the bus.
const PDI_LEN: usize = 512;
const MAX_FRAMES: usize = 16;
const MAX_PDU_DATA: usize = PduStorage::element_size(1100);

/// ethercrab's frame storage: one per process (hence one EtherCAT drive per process).
static PDU_STORAGE: PduStorage<MAX_FRAMES, MAX_PDU_DATA> = PduStorage::new();

type Group = SubDeviceGroup<MAX_SUBDEVICES, PDI_LEN, DefaultLock, Op>;

/// The contract's identity of the emulator (vendor id not ETG-assigned).
pub const EMULATOR_VENDOR_ID: u32 = 0x0000_0E7C;
pub const EMULATOR_PRODUCT_CODE: u32 = 0x0000_0001;

/// The ESC's watchdog divider (0x0400) written: (2498 + 2) x 40 ns = 100 µs per unit of the
/// process-data watchdog time (0x0420).
pub const WATCHDOG_DIVIDER: u16 = 2498;
pub const WATCHDOG_UNIT_NS: u64 = 100_000;
const REG_WATCHDOG_DIVIDER: u16 = 0x0400;
const REG_WATCHDOG_PDI_TIME: u16 = 0x0420;
const REG_AL_CONTROL: u16 = 0x0120;
const AL_OP_ACK: u16 = 0x0018;

/// Where the drive is, what it must be, and the bounds of what is accepted.
#[derive(Debug, Clone)]
pub struct EthercatSettings {
    /// The network interface of the EtherCAT segment.
    pub interface: String,
    /// The SubDevice's index on the bus (0 = the first after the MainDevice).
    pub position: u16,
    /// The identity required (SII and 0x1018): vendor id, product code.
    pub vendor_id: u32,
    pub product_code: u32,
    /// The sync-manager watchdog: the SubDevice removes torque after this long without process
    /// data (rounded to 100 µs, at most 6553.5 ms).
    pub watchdog_ns: u64,
    pub objects: Objects,
    /// Integer objects: encoder increments per revolution of the motor and the load encoder;
    /// `None`: read 0x608F (the load encoder then has the motor's resolution).
    pub counts_per_rev: Option<(f64, f64)>,
    /// Bus scan, configuration, enable, disable, fault reset give up after this long.
    pub handshake_timeout_ns: u64,
    /// `finish` waits at most this long.
    pub finish_timeout_ns: u64,
    /// A single exchange is lost after this long without its reply.
    pub exchange_timeout_ns: u64,
    /// A wait for a state of at least this long (less 10 %) that ends without one is a lost
    /// link; shorter waits (realtime deadlines) are misses.
    pub lost_after_ns: u64,
    /// Physical bounds of |x_i|: a state beyond them (or non-finite) is rejected.
    pub state_bounds: [f64; 4],
    /// Lockstep: x_k is the inputs whose state tick (0x2011) is k (exact objects only).
    /// Realtime: x_k is the inputs of the exchange at t_k (the SubDevice runs on its own clock;
    /// a state tick going backwards is rejected).
    pub lockstep: bool,
}

impl EthercatSettings {
    /// The emulator's identity, exact objects, no state bounds, 10 s handshakes.
    pub fn new(interface: &str, position: u16, watchdog_ns: u64) -> EthercatSettings {
        EthercatSettings {
            interface: interface.to_string(),
            position,
            vendor_id: EMULATOR_VENDOR_ID,
            product_code: EMULATOR_PRODUCT_CODE,
            watchdog_ns,
            objects: Objects::Exact,
            counts_per_rev: None,
            handshake_timeout_ns: 10_000_000_000,
            finish_timeout_ns: 500_000_000,
            exchange_timeout_ns: 20_000_000,
            lost_after_ns: 2_000_000_000,
            state_bounds: [f64::INFINITY; 4],
            lockstep: false,
        }
    }

    /// The value of 0x0420 for the watchdog time, or why it does not fit.
    pub fn watchdog_units(&self) -> Result<u16, String> {
        let units = self.watchdog_ns.div_ceil(WATCHDOG_UNIT_NS);
        u16::try_from(units).ok().filter(|u| *u > 0).ok_or_else(|| {
            format!(
                "a sync-manager watchdog of {} ms does not fit the ESC's 16-bit register \
                     (100 µs units: 0.1 to 6553.5 ms)",
                self.watchdog_ns as f64 / 1e6
            )
        })
    }
}

/// The outcome of one exchange.
enum Exchange {
    Inputs(Inputs),
    /// No reply, a wrong working counter, a rejected frame or image: nothing used.
    Failed,
}

/// An EtherCAT CiA 402 drive.
pub struct EthercatDrive {
    md: &'static MainDevice<'static>,
    group: Option<Group>,
    bus: Bus,
    s: EthercatSettings,
    scaling: Scaling,
    outputs: Outputs,
    /// Inputs a `write_torque` exchange brought back: x_(k+1) when its state tick says so.
    fresh: Option<Inputs>,
    expected_wkc: u16,
    health: DriveHealth,
    rtt: Option<u64>,
    last_read: Option<u64>,
    last_ok_ns: u64,
    last_inputs: Option<Inputs>,
    /// The state tick of the last state accepted (realtime: it must not go backwards).
    last_state_tick: Option<u64>,
    /// The last valid exchange saw a SubDevice outside OP (its watchdog went to SAFE-OP).
    not_op: bool,
}

fn bus_error(what: &str, e: impl std::fmt::Display) -> DriveError {
    DriveError::Power(format!("ethercat: {what}: {e}"))
}

impl EthercatDrive {
    /// Scans the bus, checks and configures the SubDevice, brings it to OP. The drive's power
    /// stage stays off until [`Drive::enable`].
    pub fn open(s: EthercatSettings) -> Result<EthercatDrive, DriveError> {
        let wd_units = s.watchdog_units().map_err(DriveError::Power)?;
        if s.lockstep && s.objects != Objects::Exact {
            return Err(DriveError::Power(
                "ethercat: lockstep needs the exact objects (0x2001 / 0x2011 carry the tick); \
                 the integer objects run in realtime only"
                    .into(),
            ));
        }
        let sock = socket::RawSocket::open(&s.interface)?;
        let (tx, rx, pdu_loop) = PDU_STORAGE.try_split().map_err(|_| {
            DriveError::Power(
                "ethercat: one EtherCAT drive per process (frame storage taken)".into(),
            )
        })?;
        let md: &'static MainDevice<'static> = Box::leak(Box::new(MainDevice::new(
            pdu_loop,
            Timeouts {
                // Far above our own exchange timeout: ethercrab must never resend a cyclic
                // frame by itself (a resent frame's second reply would arrive unmatched).
                pdu: Duration::from_nanos((2 * s.exchange_timeout_ns).max(100_000_000)),
                state_transition: Duration::from_secs(5),
                mailbox_response: Duration::from_secs(1),
                wait_loop_delay: Duration::from_millis(1),
                ..Timeouts::default()
            },
            MainDeviceConfig {
                // Configuration frames are retried; cyclic ones are bounded by our deadline,
                // below the PDU timeout, so they are never retried.
                retry_behaviour: RetryBehaviour::Count(3),
                ..MainDeviceConfig::default()
            },
        )));
        let mut bus = Bus::new(sock, tx, rx);
        let deadline = monotonic_ns() + s.handshake_timeout_ns;
        // The scan is retried until the deadline: a SubDevice (an emulator started beside
        // this process) may come up after us.
        let group = loop {
            let scan =
                md.init_single_group::<MAX_SUBDEVICES, PDI_LEN>(ethercrab::std::ethercat_now);
            let e = match bus.run(scan, deadline)? {
                Some(Ok(g)) => break g,
                Some(Err(e)) => e.to_string(),
                None => "no answer".to_string(),
            };
            if monotonic_ns() + 20_000_000 >= deadline {
                return Err(bus_error(
                    &format!("bus scan on `{}`", s.interface),
                    format!(
                        "{e} within {} ms (is a SubDevice connected?)",
                        s.handshake_timeout_ns / 1_000_000
                    ),
                ));
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let scaling = configure(&mut bus, md, &group, &s, wd_units, deadline)?;
        let what = "PRE-OP -> SAFE-OP -> OP";
        let group = bus
            .run(group.into_op(md), deadline)?
            .ok_or_else(|| bus_error(what, "timeout"))?
            .map_err(|e| bus_error(what, e))?;
        // Each SubDevice with outputs adds 2 to an LRW's working counter, with inputs 1.
        let expected_wkc = group
            .iter(md)
            .map(|sd| {
                let io = sd.io_raw();
                2 * u16::from(!io.outputs().is_empty()) + u16::from(!io.inputs().is_empty())
            })
            .sum();
        {
            let sd = group
                .subdevice(md, usize::from(s.position))
                .map_err(|e| bus_error("the SubDevice", e))?;
            let io = sd.io_raw();
            let (i, o) = (io.inputs().len(), io.outputs().len());
            if i != s.objects.tx_len() || o != s.objects.rx_len() {
                return Err(DriveError::Power(format!(
                    "ethercat: the SubDevice's process image is {o} bytes out / {i} in where the \
                     mapping gives {} / {}",
                    s.objects.rx_len(),
                    s.objects.tx_len()
                )));
            }
        }
        Ok(EthercatDrive {
            md,
            group: Some(group),
            bus,
            s,
            scaling,
            outputs: Outputs::default(),
            fresh: None,
            expected_wkc,
            health: DriveHealth {
                backend: "ethercat",
                ..DriveHealth::default()
            },
            rtt: None,
            last_read: None,
            last_ok_ns: monotonic_ns(),
            last_inputs: None,
            last_state_tick: None,
            not_op: false,
        })
    }

    /// The working counter every cyclic LRW must come back with.
    pub fn expected_working_counter(&self) -> u16 {
        self.expected_wkc
    }

    /// One LRW: the outputs out, the inputs back, checked. Counts what failed.
    fn exchange(&mut self, deadline_ns: u64) -> Result<Exchange, DriveError> {
        let group = self
            .group
            .as_ref()
            .ok_or_else(|| DriveError::Power("ethercat: the bus was already released".into()))?;
        let objects = self.s.objects;
        {
            let sd = group
                .subdevice(self.md, usize::from(self.s.position))
                .map_err(|e| bus_error("the SubDevice", e))?;
            let mut out = sd.outputs_raw_mut();
            self.outputs
                .encode(objects, &mut out)
                .map_err(|e| bus_error("outputs", e))?;
        }
        self.health.frames_sent += 1;
        let t0 = monotonic_ns();
        let reply = self.bus.run(group.tx_rx(self.md), deadline_ns)?;
        // Replies ethercrab could match to no frame in flight: late ones (their exchange gave
        // up) or malformed ones. Never used.
        self.health.frames_late = self.bus.rejected;
        let resp = match reply {
            Some(Ok(r)) => r,
            Some(Err(_)) | None => {
                self.health.frames_lost += 1;
                return Ok(Exchange::Failed);
            }
        };
        self.rtt = Some(self.bus.last_reply_ns.saturating_sub(t0));
        if resp.working_counter != self.expected_wkc {
            self.health.working_counter_errors += 1;
            return Ok(Exchange::Failed);
        }
        self.not_op = resp
            .subdevice_states
            .iter()
            .any(|st| *st != SubDeviceState::Op);
        if self.not_op {
            self.health.subdevice_not_op += 1;
        }
        let sd = group
            .subdevice(self.md, usize::from(self.s.position))
            .map_err(|e| bus_error("the SubDevice", e))?;
        let inputs = match Inputs::decode(objects, &sd.inputs_raw()) {
            Ok(i) => i,
            Err(_) => {
                self.health.frames_corrupted += 1;
                return Ok(Exchange::Failed);
            }
        };
        self.last_ok_ns = monotonic_ns();
        self.health.status_word = inputs.statusword;
        self.health.power_state = PowerState::from_status_word(inputs.statusword);
        self.health.error_code = inputs.error_code;
        if inputs.statusword & sw::FAULT != 0 {
            self.health.fault_frames += 1;
            if let Some(k) = self.last_read {
                self.health.first_fault_tick.get_or_insert(k);
            }
        }
        self.last_inputs = Some(inputs);
        Ok(Exchange::Inputs(inputs))
    }

    /// Exchanges with the controlword `next` chooses for the reported state, once per
    /// millisecond, until `done` holds or `timeout_ns` passes.
    fn handshake(
        &mut self,
        what: &str,
        timeout_ns: u64,
        mut next: impl FnMut(Option<PowerState>) -> Result<u16, String>,
        done: impl Fn(Option<PowerState>) -> bool,
    ) -> Result<(), DriveError> {
        let t_end = monotonic_ns() + timeout_ns;
        let mut known: Option<PowerState> = self.health.power_state;
        loop {
            self.outputs.controlword = next(known).map_err(DriveError::Power)?;
            let now = monotonic_ns();
            let ex_end = (now + self.s.exchange_timeout_ns).min(t_end);
            if let Exchange::Inputs(i) = self.exchange(ex_end)? {
                known = PowerState::from_status_word(i.statusword);
                if done(known) {
                    self.fresh = Some(i);
                    return Ok(());
                }
            }
            if monotonic_ns() >= t_end {
                return Err(DriveError::Power(format!(
                    "{what}: the EtherCAT drive on `{}` (position {}) did not get there (last \
                     state {known:?}) within {} ms",
                    self.s.interface,
                    self.s.position,
                    timeout_ns / 1_000_000
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn in_bounds(&self, x: &[f64; 4]) -> bool {
        x.iter()
            .zip(self.s.state_bounds)
            .all(|(v, b)| v.is_finite() && v.abs() <= b)
    }

    /// The state an exchange's inputs give for tick `k`: lockstep, only inputs of state tick
    /// k; realtime, any whose state tick did not go backwards.
    fn state_of(&self, i: &Inputs, k: u64) -> Option<[f64; 4]> {
        match self.s.objects {
            Objects::Exact if self.s.lockstep => (i.state_tick == Some(k)).then_some(i.state),
            Objects::Exact => Some(i.state),
            Objects::Integer => Some(self.scaling.state(i)),
        }
    }

    fn describe_last(&self) -> Option<String> {
        self.last_inputs.map(|i| {
            format!(
                "status word 0x{:04x} ({:?}), error code 0x{:04x}, state tick {:?}, {} ms ago",
                i.statusword,
                PowerState::from_status_word(i.statusword),
                i.error_code,
                i.state_tick,
                monotonic_ns().saturating_sub(self.last_ok_ns) / 1_000_000
            )
        })
    }
}

/// PRE-OP: the identity check, the PDO assignment and mapping, the mode of operation, the
/// sync-manager watchdog, each written and read back; the integer objects' scaling.
fn configure(
    bus: &mut Bus,
    md: &'static MainDevice<'static>,
    group: &SubDeviceGroup<MAX_SUBDEVICES, PDI_LEN, DefaultLock>,
    s: &EthercatSettings,
    wd_units: u16,
    deadline: u64,
) -> Result<Scaling, DriveError> {
    let found: Vec<String> = group
        .iter(md)
        .enumerate()
        .map(|(i, sd)| format!("{i}: {}", sd.name()))
        .collect();
    let sd = group.subdevice(md, usize::from(s.position)).map_err(|_| {
        DriveError::Power(format!(
            "ethercat: no SubDevice at position {} on `{}` (found {}: [{}])",
            s.position,
            s.interface,
            found.len(),
            found.join(", ")
        ))
    })?;
    let id = sd.identity();
    if id.vendor_id != s.vendor_id || id.product_id != s.product_code {
        return Err(DriveError::Power(format!(
            "ethercat: the SubDevice at position {} is `{}` (vendor 0x{:08X}, product 0x{:08X}, \
             revision 0x{:08X}), not the drive configured (vendor 0x{:08X}, product 0x{:08X}): \
             refusing to configure it",
            s.position,
            sd.name(),
            id.vendor_id,
            id.product_id,
            id.revision,
            s.vendor_id,
            s.product_code
        )));
    }
    macro_rules! sdo {
        ($what:expr, $fut:expr) => {
            bus.run($fut, deadline)?
                .ok_or_else(|| bus_error(&$what, "timeout"))?
                .map_err(|e| bus_error(&$what, e))?
        };
    }
    // The identity object must agree with the SII.
    let vendor: u32 = sdo!("SDO upload 0x1018:01", sd.sdo_read(0x1018, 1));
    let product: u32 = sdo!("SDO upload 0x1018:02", sd.sdo_read(0x1018, 2));
    if (vendor, product) != (s.vendor_id, s.product_code) {
        return Err(DriveError::Power(format!(
            "ethercat: 0x1018 says vendor 0x{vendor:08X} product 0x{product:08X}, the SII \
             0x{:08X} / 0x{:08X}: refusing an inconsistent SubDevice",
            id.vendor_id, id.product_id
        )));
    }
    for (assign, pdo, entries) in [
        (pdo::RXPDO_ASSIGN, pdo::RXPDO, s.objects.rx()),
        (pdo::TXPDO_ASSIGN, pdo::TXPDO, s.objects.tx()),
    ] {
        let what = |what: &str| format!("SDO download 0x{pdo:04X} ({what})");
        sdo!(what("unassign"), sd.sdo_write(assign, 0, 0u8));
        sdo!(what("clear"), sd.sdo_write(pdo, 0, 0u8));
        for (i, e) in entries.iter().enumerate() {
            let sub = i as u8 + 1;
            let w = format!(
                "SDO download 0x{pdo:04X}:{sub:02X} = 0x{:08X} (object 0x{:04X}:{:02X})",
                e.word(),
                e.index,
                e.sub
            );
            sdo!(w, sd.sdo_write(pdo, sub, e.word()));
        }
        sdo!(what("count"), sd.sdo_write(pdo, 0, entries.len() as u8));
        sdo!(what("assign"), sd.sdo_write(assign, 1, pdo));
        sdo!(what("assign count"), sd.sdo_write(assign, 0, 1u8));
        // Read back: what the SubDevice holds is what was written.
        let n: u8 = sdo!(what("read back"), sd.sdo_read(pdo, 0));
        let mut back = Vec::with_capacity(entries.len());
        for sub in 1..=n.min(64) {
            let v: u32 = sdo!(what("read back"), sd.sdo_read(pdo, sub));
            back.push(v);
        }
        let want: Vec<u32> = entries.iter().map(|e| e.word()).collect();
        let a: u16 = sdo!(what("read back"), sd.sdo_read(assign, 1));
        let an: u8 = sdo!(what("read back"), sd.sdo_read(assign, 0));
        if back != want || (an, a) != (1, pdo) {
            return Err(DriveError::Power(format!(
                "ethercat: the SubDevice holds mapping 0x{pdo:04X} = {back:08X?} assigned \
                 {an} x 0x{a:04X} after writing {want:08X?} assigned 0x{pdo:04X}"
            )));
        }
    }
    sdo!(
        "SDO download 0x6060 = 10 (cyclic synchronous torque)",
        sd.sdo_write(pdo::MODES_OF_OPERATION, 0, pdo::MODE_CST)
    );
    let mode: i8 = sdo!("SDO upload 0x6060", sd.sdo_read(pdo::MODES_OF_OPERATION, 0));
    if mode != pdo::MODE_CST {
        return Err(DriveError::Power(format!(
            "ethercat: modes of operation 0x6060 reads {mode} after writing 10"
        )));
    }
    let rated: u32 = sdo!(
        "SDO upload 0x6076 (rated torque)",
        sd.sdo_read(pdo::RATED_TORQUE, 0)
    );
    if rated == 0 {
        return Err(DriveError::Power(
            "ethercat: rated torque 0x6076 is 0: the target torque 0x6071 has no unit".into(),
        ));
    }
    let (motor, load) = match s.counts_per_rev {
        Some((m, l)) => (m / std::f64::consts::TAU, l / std::f64::consts::TAU),
        None if s.objects == Objects::Integer => {
            let inc: u32 = sdo!(
                "SDO upload 0x608F:01",
                sd.sdo_read(pdo::ENCODER_RESOLUTION, 1)
            );
            let rev: u32 = sdo!(
                "SDO upload 0x608F:02",
                sd.sdo_read(pdo::ENCODER_RESOLUTION, 2)
            );
            let c = Scaling::counts_per_rad(inc, rev).ok_or_else(|| {
                DriveError::Power(format!(
                    "ethercat: encoder resolution 0x608F = {inc} increments / {rev} revolutions"
                ))
            })?;
            (c, c)
        }
        // Exact objects: the integer ones are telemetry only.
        None => (1.0, 1.0),
    };
    // The sync-manager watchdog: written, read back.
    let what = "ESC watchdog registers 0x0400 / 0x0420";
    sdo!(
        what,
        sd.register_write(REG_WATCHDOG_DIVIDER, WATCHDOG_DIVIDER)
    );
    sdo!(what, sd.register_write(REG_WATCHDOG_PDI_TIME, wd_units));
    let div: u16 = sdo!(what, sd.register_read(REG_WATCHDOG_DIVIDER));
    let time: u16 = sdo!(what, sd.register_read(REG_WATCHDOG_PDI_TIME));
    if (div, time) != (WATCHDOG_DIVIDER, wd_units) {
        return Err(DriveError::Power(format!(
            "ethercat: the watchdog registers read 0x0400 = {div}, 0x0420 = {time} after \
             writing {WATCHDOG_DIVIDER}, {wd_units}"
        )));
    }
    Ok(Scaling {
        motor_counts_per_rad: motor,
        load_counts_per_rad: load,
        rated_torque: f64::from(rated) / 1000.0,
    })
}

impl Drive for EthercatDrive {
    fn enable(&mut self) -> Result<(), DriveError> {
        if self.last_read.is_some()
            && matches!(
                self.health.power_state,
                Some(PowerState::OperationEnabled | PowerState::QuickStopActive)
            )
        {
            // During the run: the next cyclic exchange carries it (transition 16).
            self.outputs.controlword = cw::ENABLE_OPERATION;
            return Ok(());
        }
        self.handshake(
            "enable",
            self.s.handshake_timeout_ns,
            crate::cia402::enable_step,
            |s| s == Some(PowerState::OperationEnabled),
        )
    }

    fn disable(&mut self) -> Result<(), DriveError> {
        self.handshake(
            "disable",
            self.s.handshake_timeout_ns,
            |_| Ok(cw::DISABLE_VOLTAGE),
            crate::cia402::disabled,
        )
    }

    fn fault_reset(&mut self) -> Result<(), DriveError> {
        if self.not_op {
            // A watchdog took the SubDevice to SAFE-OP with an error: acknowledge it and
            // request OP again (AL control 0x0120 = OP | error acknowledge).
            let group = self.group.as_ref().ok_or_else(|| {
                DriveError::Power("ethercat: the bus was already released".into())
            })?;
            let sd = group
                .subdevice(self.md, usize::from(self.s.position))
                .map_err(|e| bus_error("the SubDevice", e))?;
            let deadline = monotonic_ns() + self.s.handshake_timeout_ns;
            let what = "AL control 0x0120 = 0x0018 (OP, error acknowledge)";
            self.bus
                .run(sd.register_write(REG_AL_CONTROL, AL_OP_ACK), deadline)?
                .ok_or_else(|| bus_error(what, "timeout"))?
                .map_err(|e| bus_error(what, e))?;
        }
        self.handshake(
            "fault reset",
            self.s.handshake_timeout_ns,
            crate::cia402::fault_reset_steps(),
            |s| matches!(s, Some(PowerState::SwitchOnDisabled)),
        )
    }

    fn safe_stop(&mut self) -> Result<(), DriveError> {
        self.outputs.controlword = cw::QUICK_STOP;
        Ok(())
    }

    fn read_state(&mut self, k: u64, deadline_ns: u64) -> Result<Option<[f64; 4]>, DriveError> {
        self.last_read = Some(k);
        let t_start = monotonic_ns();
        // Lockstep: the inputs `write_torque(k-1)` brought back may already be x_k.
        let fresh = self.fresh.take().filter(|_| self.s.lockstep);
        let mut candidate = fresh.and_then(|i| self.state_of(&i, k).map(|x| (x, i.state_tick)));
        while candidate.is_none() {
            let now = monotonic_ns();
            if now >= deadline_ns {
                break;
            }
            let ex_end = (now + self.s.exchange_timeout_ns).min(deadline_ns);
            if let Exchange::Inputs(i) = self.exchange(ex_end)? {
                match (i.state_tick, self.last_state_tick) {
                    // Lockstep: the SubDevice is past tick k: x_k is gone.
                    (Some(t), _) if self.s.lockstep && t > k => {
                        self.health.frames_skipped += 1;
                        break;
                    }
                    // Realtime: older than a state already used.
                    (Some(t), Some(last)) if !self.s.lockstep && t < last => {
                        self.health.frames_reordered += 1;
                    }
                    _ => candidate = self.state_of(&i, k).map(|x| (x, i.state_tick)),
                }
            }
        }
        if let Some((x, tick)) = candidate {
            if self.in_bounds(&x) {
                self.health.frames_ok += 1;
                if tick.is_some() {
                    self.last_state_tick = tick;
                }
                return Ok(Some(x));
            }
            self.health.states_out_of_bounds += 1;
        }
        self.health.states_missed += 1;
        let waited = deadline_ns.saturating_sub(t_start);
        let lost = self.s.lost_after_ns;
        if waited >= lost - lost / 10 && monotonic_ns() >= deadline_ns {
            return Err(DriveError::Power(format!(
                "drive link lost: the EtherCAT drive on `{}` (position {}) gave no state for \
                 tick {k} within {} ms; last inputs: {}",
                self.s.interface,
                self.s.position,
                waited / 1_000_000,
                self.describe_last()
                    .as_deref()
                    .unwrap_or("none (it never answered)")
            )));
        }
        Ok(None)
    }

    fn write_torque(&mut self, k: u64, torque: f64) -> Result<(), DriveError> {
        // Never a non-finite value on the wire (the caller limits it already).
        let u = if torque.is_finite() { torque } else { 0.0 };
        self.outputs.torque = u;
        self.outputs.torque_permille = self.scaling.torque_permille(u);
        self.outputs.setpoint_tick = k;
        let ex_end = monotonic_ns() + self.s.exchange_timeout_ns;
        self.fresh = match self.exchange(ex_end)? {
            Exchange::Inputs(i) => Some(i),
            Exchange::Failed => None,
        };
        Ok(())
    }

    fn health(&self) -> DriveHealth {
        self.health.clone()
    }

    fn faulted(&self) -> bool {
        matches!(
            self.health.power_state,
            Some(PowerState::Fault | PowerState::FaultReactionActive)
        )
    }

    fn take_round_trip_ns(&mut self) -> Option<u64> {
        self.rtt.take()
    }

    /// Disable voltage, then the SubDevice back through SAFE-OP and PRE-OP to INIT (the
    /// emulator exits there); at most `finish_timeout_ns`.
    fn finish(&mut self) -> Result<(), DriveError> {
        let t = self.s.finish_timeout_ns;
        let disabled = self.handshake("finish", t, |_| Ok(cw::DISABLE_VOLTAGE), |s| s.is_some());
        if let Some(group) = self.group.take() {
            let md = self.md;
            let deadline = monotonic_ns() + t;
            let down = async move {
                let g = group.into_safe_op(md).await?;
                let g = g.into_pre_op(md).await?;
                g.into_init(md).await.map(drop)
            };
            match self.bus.run(down, deadline)? {
                Some(Ok(())) => {}
                Some(Err(e)) => return Err(bus_error("OP -> INIT", e)),
                None => return Err(bus_error("OP -> INIT", "timeout")),
            }
        }
        disabled
    }
}
