//! The CoE object dictionary of the emulated drive (the contract's, CiA 301 / CiA 402):
//!
//! | index:sub | type | access | PDO | meaning |
//! |---|---|---|---|---|
//! | 0x1000:00 | UDINT | ro | | device type 0x00020192 (CiA 402 servo) |
//! | 0x1008:00 | VISIBLE_STRING | ro | | device name |
//! | 0x1018:01-04 | UDINT | ro | | vendor, product, revision, serial |
//! | 0x1C00:01-04 | USINT | ro | | SM types (1 mbx out, 2 mbx in, 3 outputs, 4 inputs) |
//! | 0x1C12:00-01 | USINT, UINT | rw PRE-OP | | RxPDO assign (0x1600) |
//! | 0x1C13:00-01 | USINT, UINT | rw PRE-OP | | TxPDO assign (0x1A00) |
//! | 0x1600:00-16 | USINT, UDINT | rw PRE-OP | | RxPDO mapping `index<<16 \| sub<<8 \| bits` |
//! | 0x1A00:00-16 | USINT, UDINT | rw PRE-OP | | TxPDO mapping |
//! | 0x6040:00 | UINT | rw | rx | controlword |
//! | 0x6041:00 | UINT | ro | tx | statusword |
//! | 0x6060:00 | SINT | rw | rx | modes of operation (10 = CST only) |
//! | 0x6061:00 | SINT | ro | tx | modes display |
//! | 0x6064:00 | DINT | ro | tx | position actual [increments, 0x608F] (motor angle) |
//! | 0x606C:00 | DINT | ro | tx | velocity actual [increments/s] (motor velocity) |
//! | 0x6071:00 | INT | rw | rx | target torque [per mille of 0x6076] |
//! | 0x6076:00 | UDINT | rw | | rated torque [mN m] |
//! | 0x6077:00 | INT | ro | tx | torque actual [per mille of 0x6076] |
//! | 0x603F:00 | UINT | ro | tx | error code (0x8130 after a watchdog trip) |
//! | 0x60E4:01 | DINT | ro | tx | additional position actual: load side (link angle) [increments] |
//! | 0x60E5:01 | DINT | ro | tx | additional velocity actual: link velocity [increments/s] |
//! | 0x608F:01-02 | UDINT | ro | | encoder increments per motor revolution (2^22), 1 |
//! | 0x2000:00 | REAL64 | rw | rx | target torque [N m] (applied instead of 0x6071 when mapped) |
//! | 0x2001:00 | ULINT | rw | rx | setpoint tick |
//! | 0x2010:01-04 | REAL64 | ro | tx | plant state x in SI units |
//! | 0x2011:00 | ULINT | ro | tx | state tick |
//!
//! 0x2000-0x2011 are manufacturer-specific: exact values for lockstep byte-identity; a real
//! drive has none of them. Mapping writes follow CiA 301: entries only while sub 0 is 0, each
//! entry checked when written (an object this dictionary lacks: 0x06020000; one not mappable
//! in this direction: 0x06040041; a bit length other than the object's: 0x06070010), sub 0
//! checked against the buffer (0x06040042).

use drive_emulator::server::Axis;

use crate::coe::{abort, Dictionary};
use crate::drive::{increments_per_rad, DriveApp, ENCODER_INCREMENTS, MODE_CST};
use crate::esc::AlState;
use crate::identity::*;
use crate::layout::MAX_PDO_BYTES;

/// The PDO-mappable objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Object {
    Controlword,
    ModesOfOperation,
    TargetTorque,
    TargetTorqueNm,
    SetpointTick,
    Statusword,
    ModesDisplay,
    PositionActual,
    VelocityActual,
    TorqueActual,
    ErrorCode,
    /// 0x60E4:01 additional position actual (the load side: link angle) [increments].
    LoadPosition,
    /// 0x60E5:01 additional velocity actual (link velocity) [increments/s].
    LoadVelocity,
    /// 0x2010:01..04.
    PlantState(u8),
    StateTick,
}

impl Object {
    pub fn of(index: u16, sub: u8) -> Option<Object> {
        use Object::*;
        Some(match (index, sub) {
            (0x6040, 0) => Controlword,
            (0x6060, 0) => ModesOfOperation,
            (0x6071, 0) => TargetTorque,
            (0x2000, 0) => TargetTorqueNm,
            (0x2001, 0) => SetpointTick,
            (0x6041, 0) => Statusword,
            (0x6061, 0) => ModesDisplay,
            (0x6064, 0) => PositionActual,
            (0x606C, 0) => VelocityActual,
            (0x6077, 0) => TorqueActual,
            (0x603F, 0) => ErrorCode,
            (0x60E4, 1) => LoadPosition,
            (0x60E5, 1) => LoadVelocity,
            (0x2010, s @ 1..=4) => PlantState(s),
            (0x2011, 0) => StateTick,
            _ => return None,
        })
    }

    pub fn bits(self) -> u8 {
        use Object::*;
        match self {
            ModesOfOperation | ModesDisplay => 8,
            Controlword | Statusword | TargetTorque | TorqueActual | ErrorCode => 16,
            PositionActual | VelocityActual | LoadPosition | LoadVelocity => 32,
            TargetTorqueNm | SetpointTick | PlantState(_) | StateTick => 64,
        }
    }

    /// RxPDO (MainDevice -> drive) objects.
    pub fn is_rx(self) -> bool {
        use Object::*;
        matches!(
            self,
            Controlword | ModesOfOperation | TargetTorque | TargetTorqueNm | SetpointTick
        )
    }
}

/// Whether `index:sub` exists at all (mappable or not).
fn exists(index: u16, sub: u8) -> bool {
    matches!(
        (index, sub),
        (0x1000 | 0x1008 | 0x6076, 0)
            | (0x1018, 0..=4)
            | (0x1C00, 0..=4)
            | (0x1C12 | 0x1C13, 0..=1)
            | (0x1600 | 0x1A00, 0..=16)
            | (0x608F, 0..=2)
            | (0x2010 | 0x60E4 | 0x60E5, 0)
    ) || Object::of(index, sub).is_some()
}

/// Does `index` exist with some sub-index (for the right abort code)?
fn index_exists(index: u16) -> bool {
    (0..=16).any(|s| exists(index, s))
}

pub const MAX_ENTRIES: usize = 16;

/// A PDO mapping (0x1600 or 0x1A00): sub 0 and the entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mapping {
    pub count: u8,
    pub entries: [u32; MAX_ENTRIES],
}

fn entry(index: u16, sub: u8, bits: u8) -> u32 {
    (u32::from(index) << 16) | (u32::from(sub) << 8) | u32::from(bits)
}

impl Mapping {
    fn of(list: &[(u16, u8)]) -> Mapping {
        let mut m = Mapping {
            count: list.len() as u8,
            entries: [0; MAX_ENTRIES],
        };
        for (i, &(ix, s)) in list.iter().enumerate() {
            let bits = Object::of(ix, s).map_or(0, Object::bits);
            m.entries[i] = entry(ix, s, bits);
        }
        m
    }

    /// The contract's default RxPDO: 0x6040, 0x6071, 0x2000, 0x2001.
    pub fn default_rx() -> Mapping {
        Mapping::of(&[(0x6040, 0), (0x6071, 0), (0x2000, 0), (0x2001, 0)])
    }

    /// The contract's default TxPDO: 0x6041, 0x6064, 0x606C, 0x6077, 0x603F, 0x2010:01-04,
    /// 0x2011.
    pub fn default_tx() -> Mapping {
        Mapping::of(&[
            (0x6041, 0),
            (0x6064, 0),
            (0x606C, 0),
            (0x6077, 0),
            (0x603F, 0),
            (0x2010, 1),
            (0x2010, 2),
            (0x2010, 3),
            (0x2010, 4),
            (0x2011, 0),
        ])
    }

    fn objects(&self) -> impl Iterator<Item = Object> + '_ {
        self.entries[..usize::from(self.count).min(MAX_ENTRIES)]
            .iter()
            .filter_map(|&e| Object::of((e >> 16) as u16, (e >> 8) as u8))
    }

    pub fn contains(&self, o: Object) -> bool {
        self.objects().any(|x| x == o)
    }

    pub fn bytes(&self) -> usize {
        self.objects().map(|o| usize::from(o.bits()) / 8).sum()
    }

    /// The RxPDO image into the drive's values.
    pub(crate) fn unpack<X: Axis>(&self, d: &mut DriveApp<X>, data: &[u8]) {
        let mut at = 0;
        for o in self.objects() {
            let n = usize::from(o.bits()) / 8;
            let Some(b) = data.get(at..at + n) else {
                return;
            };
            let mut v = [0u8; 8];
            v[..n].copy_from_slice(b);
            match o {
                Object::Controlword => d.controlword = u16::from_le_bytes([v[0], v[1]]),
                Object::ModesOfOperation => d.mode = v[0] as i8,
                Object::TargetTorque => d.target_torque = i16::from_le_bytes([v[0], v[1]]),
                Object::TargetTorqueNm => d.target_torque_nm = f64::from_le_bytes(v),
                Object::SetpointTick => d.setpoint_tick = u64::from_le_bytes(v),
                _ => {}
            }
            at += n;
        }
    }

    /// The drive's values into the TxPDO image.
    pub(crate) fn pack<X: Axis>(&self, d: &DriveApp<X>, out: &mut [u8]) {
        let mut at = 0;
        for o in self.objects() {
            let n = usize::from(o.bits()) / 8;
            let v = d.value(o);
            let Some(b) = out.get_mut(at..at + n) else {
                return;
            };
            b.copy_from_slice(&v[..n]);
            at += n;
        }
    }
}

impl<X: Axis> DriveApp<X> {
    /// A mappable object's value, little endian, 8 bytes (the first `bits/8` used).
    pub(crate) fn value(&self, o: Object) -> [u8; 8] {
        let x = self.axis.state();
        let mut v = [0u8; 8];
        let put = |v: &mut [u8; 8], b: &[u8]| v[..b.len()].copy_from_slice(b);
        let rated_nm = f64::from(self.rated_torque_mnm) * 1e-3;
        match o {
            Object::Controlword => put(&mut v, &self.controlword.to_le_bytes()),
            Object::ModesOfOperation | Object::ModesDisplay => put(&mut v, &[self.mode as u8]),
            Object::TargetTorque => put(&mut v, &self.target_torque.to_le_bytes()),
            Object::TargetTorqueNm => put(&mut v, &self.target_torque_nm.to_le_bytes()),
            Object::SetpointTick => put(&mut v, &self.setpoint_tick.to_le_bytes()),
            Object::Statusword => put(&mut v, &self.statusword().to_le_bytes()),
            // `as` saturates: a state beyond the DINT range reads as its bound.
            Object::PositionActual => put(
                &mut v,
                &((x[0] * increments_per_rad()).round() as i32).to_le_bytes(),
            ),
            Object::VelocityActual => put(
                &mut v,
                &((x[1] * increments_per_rad()).round() as i32).to_le_bytes(),
            ),
            Object::LoadPosition => put(
                &mut v,
                &((x[2] * increments_per_rad()).round() as i32).to_le_bytes(),
            ),
            Object::LoadVelocity => put(
                &mut v,
                &((x[3] * increments_per_rad()).round() as i32).to_le_bytes(),
            ),
            Object::TorqueActual => put(
                &mut v,
                &((self.held / rated_nm * 1000.0).round() as i16).to_le_bytes(),
            ),
            Object::ErrorCode => put(&mut v, &self.error_code.to_le_bytes()),
            Object::PlantState(s) => put(&mut v, &x[usize::from(s - 1)].to_le_bytes()),
            Object::StateTick => put(&mut v, &self.next_tick.to_le_bytes()),
        }
        v
    }

    fn pre_op(&self) -> Result<(), u32> {
        if self.al == AlState::PreOp {
            Ok(())
        } else {
            Err(abort::DEVICE_STATE)
        }
    }

    fn write_mapping(&mut self, rx: bool, sub: u8, data: &[u8]) -> Result<(), u32> {
        self.pre_op()?;
        let m = if rx { self.rx } else { self.tx };
        if sub == 0 {
            let &[n] = data else {
                return Err(abort::LENGTH_MISMATCH);
            };
            if usize::from(n) > MAX_ENTRIES {
                return Err(abort::VALUE_RANGE);
            }
            let mut next = m;
            next.count = n;
            for e in &next.entries[..usize::from(n)] {
                check_entry(rx, *e)?;
            }
            if next.bytes() > MAX_PDO_BYTES {
                return Err(abort::PDO_LENGTH);
            }
            if rx {
                self.rx = next;
            } else {
                self.tx = next;
            }
            return Ok(());
        }
        if usize::from(sub) > MAX_ENTRIES {
            return Err(abort::NO_SUBINDEX);
        }
        let Ok(raw) = <[u8; 4]>::try_from(data) else {
            return Err(abort::LENGTH_MISMATCH);
        };
        if m.count != 0 {
            // CiA 301: entries change only while the mapping is switched off (sub 0 = 0).
            return Err(abort::UNSUPPORTED_ACCESS);
        }
        let e = u32::from_le_bytes(raw);
        check_entry(rx, e)?;
        let mut next = m;
        next.entries[usize::from(sub) - 1] = e;
        if rx {
            self.rx = next;
        } else {
            self.tx = next;
        }
        Ok(())
    }
}

fn check_entry(rx: bool, e: u32) -> Result<(), u32> {
    let (index, sub, bits) = ((e >> 16) as u16, (e >> 8) as u8, e as u8);
    let Some(o) = Object::of(index, sub) else {
        return Err(if exists(index, sub) {
            abort::NOT_MAPPABLE
        } else {
            abort::NO_OBJECT
        });
    };
    if o.is_rx() != rx {
        return Err(abort::NOT_MAPPABLE);
    }
    if o.bits() != bits {
        return Err(abort::LENGTH_MISMATCH);
    }
    Ok(())
}

fn copy(out: &mut [u8], b: &[u8]) -> Result<usize, u32> {
    out.get_mut(..b.len())
        .ok_or(abort::GENERAL)?
        .copy_from_slice(b);
    Ok(b.len())
}

impl<X: Axis> Dictionary for DriveApp<X> {
    fn upload(&self, index: u16, sub: u8, out: &mut [u8]) -> Result<usize, u32> {
        if !exists(index, sub) {
            return Err(if index_exists(index) {
                abort::NO_SUBINDEX
            } else {
                abort::NO_OBJECT
            });
        }
        if let Some(o) = Object::of(index, sub) {
            let n = usize::from(o.bits()) / 8;
            return copy(out, &self.value(o)[..n]);
        }
        match (index, sub) {
            (0x1000, 0) => copy(out, &DEVICE_TYPE.to_le_bytes()),
            (0x1008, 0) => copy(out, NAME.as_bytes()),
            (0x1018, 0) => copy(out, &[4]),
            (0x1018, s) => copy(
                out,
                &[VENDOR_ID, PRODUCT_CODE, REVISION, SERIAL][usize::from(s) - 1].to_le_bytes(),
            ),
            (0x1C00, 0) => copy(out, &[4]),
            (0x1C00, s) => copy(out, &[s]),
            (0x1C12, 0) => copy(out, &[self.rx_assigned]),
            (0x1C13, 0) => copy(out, &[self.tx_assigned]),
            (0x1C12, 1) => copy(out, &0x1600u16.to_le_bytes()),
            (0x1C13, 1) => copy(out, &0x1A00u16.to_le_bytes()),
            (0x1600 | 0x1A00, s) => {
                let m = if index == 0x1600 { &self.rx } else { &self.tx };
                if s == 0 {
                    copy(out, &[m.count])
                } else {
                    copy(out, &m.entries[usize::from(s) - 1].to_le_bytes())
                }
            }
            (0x6076, 0) => copy(out, &self.rated_torque_mnm.to_le_bytes()),
            (0x608F, 0) => copy(out, &[2]),
            (0x608F, 1) => copy(out, &ENCODER_INCREMENTS.to_le_bytes()),
            (0x608F, 2) => copy(out, &1u32.to_le_bytes()),
            (0x2010, 0) => copy(out, &[4]),
            (0x60E4 | 0x60E5, 0) => copy(out, &[1]),
            _ => Err(abort::NO_OBJECT),
        }
    }

    fn download(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), u32> {
        if !exists(index, sub) {
            return Err(if index_exists(index) {
                abort::NO_SUBINDEX
            } else {
                abort::NO_OBJECT
            });
        }
        let len = |n: usize| {
            if data.len() == n {
                Ok(())
            } else {
                Err(abort::LENGTH_MISMATCH)
            }
        };
        match (index, sub) {
            (0x1600, s) => self.write_mapping(true, s, data),
            (0x1A00, s) => self.write_mapping(false, s, data),
            (0x1C12 | 0x1C13, 0) => {
                self.pre_op()?;
                len(1)?;
                if data[0] > 1 {
                    return Err(abort::VALUE_RANGE);
                }
                if index == 0x1C12 {
                    self.rx_assigned = data[0];
                } else {
                    self.tx_assigned = data[0];
                }
                Ok(())
            }
            (0x1C12 | 0x1C13, 1) => {
                self.pre_op()?;
                len(2)?;
                let want = if index == 0x1C12 { 0x1600 } else { 0x1A00 };
                if u16::from_le_bytes([data[0], data[1]]) == want {
                    Ok(())
                } else {
                    Err(abort::VALUE_RANGE)
                }
            }
            (0x6040, 0) => {
                len(2)?;
                self.controlword = u16::from_le_bytes([data[0], data[1]]);
                Ok(())
            }
            (0x6060, 0) => {
                len(1)?;
                if data[0] as i8 != MODE_CST {
                    return Err(abort::VALUE_RANGE);
                }
                self.mode = MODE_CST;
                Ok(())
            }
            (0x6071, 0) => {
                len(2)?;
                self.target_torque = i16::from_le_bytes([data[0], data[1]]);
                Ok(())
            }
            (0x6076, 0) => {
                len(4)?;
                let v = u32::from_le_bytes(data.try_into().unwrap());
                if v == 0 {
                    return Err(abort::VALUE_RANGE);
                }
                self.rated_torque_mnm = v;
                Ok(())
            }
            (0x2000, 0) => {
                len(8)?;
                self.target_torque_nm = f64::from_le_bytes(data.try_into().unwrap());
                Ok(())
            }
            (0x2001, 0) => {
                len(8)?;
                self.setpoint_tick = u64::from_le_bytes(data.try_into().unwrap());
                Ok(())
            }
            _ => Err(abort::READ_ONLY),
        }
    }
}
