//! The process data image of the EtherCAT backend: which CiA 402 objects the RxPDO 0x1600
//! (outputs, MainDevice → SubDevice) and the TxPDO 0x1A00 (inputs) map, their byte layout in
//! the SubDevice's slice of the PDI (little-endian, packed in mapping order, as ETG.1000 lays
//! out process data), and the scaling between the integer objects and SI units. Pure: no I/O,
//! no allocation.
//!
//! Two object sets ([`Objects`]):
//! - [`Objects::Exact`]: the integer objects plus the manufacturer-specific exact ones of the
//!   emulator (0x2000 torque and 0x2010:01..04 state as REAL64, 0x2001 / 0x2011 setpoint and
//!   state ticks): the torque applied and the state read are the plant model's own f64s, so a
//!   lockstep run equals `hil sim` bit for bit.
//! - [`Objects::Integer`]: only what a real CiA 402 drive has (0x6040, 0x6071 out; 0x6041,
//!   0x6064, 0x606C, 0x6077, 0x603F and the load-side encoder 0x60E4:01 / 0x60E5:01 in), scaled
//!   with [`Scaling`]: the torque is quantized to 1/1000 of the rated torque.

/// One mapped object: index, subindex, length in bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Entry {
    pub index: u16,
    pub sub: u8,
    pub bits: u8,
}

impl Entry {
    const fn new(index: u16, sub: u8, bits: u8) -> Entry {
        Entry { index, sub, bits }
    }

    /// The mapping object's entry: `index << 16 | sub << 8 | bits` (CiA 301).
    pub const fn word(self) -> u32 {
        (self.index as u32) << 16 | (self.sub as u32) << 8 | self.bits as u32
    }

    pub const fn bytes(self) -> usize {
        self.bits as usize / 8
    }
}

pub const CONTROLWORD: Entry = Entry::new(0x6040, 0, 16);
/// Per mille of the rated torque 0x6076.
pub const TARGET_TORQUE: Entry = Entry::new(0x6071, 0, 16);
/// Manufacturer-specific: the torque [N·m] as REAL64 (when mapped it is the torque applied).
pub const TARGET_TORQUE_EXACT: Entry = Entry::new(0x2000, 0, 64);
/// Manufacturer-specific: the control tick k the setpoint belongs to.
pub const SETPOINT_TICK: Entry = Entry::new(0x2001, 0, 64);
pub const STATUSWORD: Entry = Entry::new(0x6041, 0, 16);
/// Motor position [increments].
pub const POSITION_ACTUAL: Entry = Entry::new(0x6064, 0, 32);
/// Motor velocity [increments/s].
pub const VELOCITY_ACTUAL: Entry = Entry::new(0x606C, 0, 32);
/// Per mille of the rated torque.
pub const TORQUE_ACTUAL: Entry = Entry::new(0x6077, 0, 16);
pub const ERROR_CODE: Entry = Entry::new(0x603F, 0, 16);
/// Manufacturer-specific: the plant state x in SI units, REAL64, subindex 1..=4.
pub const STATE_EXACT: [Entry; 4] = [
    Entry::new(0x2010, 1, 64),
    Entry::new(0x2010, 2, 64),
    Entry::new(0x2010, 3, 64),
    Entry::new(0x2010, 4, 64),
];
/// Manufacturer-specific: the tick k of the state x_k.
pub const STATE_TICK: Entry = Entry::new(0x2011, 0, 64);
/// Additional position actual value 1 (the load-side encoder) [increments].
pub const LOAD_POSITION: Entry = Entry::new(0x60E4, 1, 32);
/// Additional velocity actual value 1 [increments/s].
pub const LOAD_VELOCITY: Entry = Entry::new(0x60E5, 1, 32);

/// The RxPDO mapping object and the assignment objects.
pub const RXPDO: u16 = 0x1600;
pub const TXPDO: u16 = 0x1A00;
pub const RXPDO_ASSIGN: u16 = 0x1C12;
pub const TXPDO_ASSIGN: u16 = 0x1C13;
/// Modes of operation / its display; 10 = cyclic synchronous torque.
pub const MODES_OF_OPERATION: u16 = 0x6060;
pub const MODES_DISPLAY: u16 = 0x6061;
pub const MODE_CST: i8 = 10;
/// Rated torque [mN·m] (UDINT): the unit of 0x6071 / 0x6077 is 1/1000 of it.
pub const RATED_TORQUE: u16 = 0x6076;
/// Position encoder resolution: :01 encoder increments, :02 motor revolutions.
pub const ENCODER_RESOLUTION: u16 = 0x608F;

/// 0x2001 before the first cyclic setpoint: "no setpoint", never integrated.
pub const NO_SETPOINT: u64 = u64::MAX;

/// Which objects the PDOs map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objects {
    /// The integer objects and the emulator's exact ones (bit-identical lockstep).
    Exact,
    /// A real drive's integer objects only, scaled.
    Integer,
}

const RX_EXACT: [Entry; 4] = [
    CONTROLWORD,
    TARGET_TORQUE,
    TARGET_TORQUE_EXACT,
    SETPOINT_TICK,
];
const RX_INTEGER: [Entry; 2] = [CONTROLWORD, TARGET_TORQUE];
const TX_EXACT: [Entry; 10] = [
    STATUSWORD,
    POSITION_ACTUAL,
    VELOCITY_ACTUAL,
    TORQUE_ACTUAL,
    ERROR_CODE,
    STATE_EXACT[0],
    STATE_EXACT[1],
    STATE_EXACT[2],
    STATE_EXACT[3],
    STATE_TICK,
];
const TX_INTEGER: [Entry; 7] = [
    STATUSWORD,
    POSITION_ACTUAL,
    VELOCITY_ACTUAL,
    TORQUE_ACTUAL,
    ERROR_CODE,
    LOAD_POSITION,
    LOAD_VELOCITY,
];

impl Objects {
    /// The RxPDO 0x1600 entries, in order.
    pub fn rx(self) -> &'static [Entry] {
        match self {
            Objects::Exact => &RX_EXACT,
            Objects::Integer => &RX_INTEGER,
        }
    }

    /// The TxPDO 0x1A00 entries, in order.
    pub fn tx(self) -> &'static [Entry] {
        match self {
            Objects::Exact => &TX_EXACT,
            Objects::Integer => &TX_INTEGER,
        }
    }

    /// Bytes of the outputs (RxPDO).
    pub fn rx_len(self) -> usize {
        self.rx().iter().map(|e| e.bytes()).sum()
    }

    /// Bytes of the inputs (TxPDO).
    pub fn tx_len(self) -> usize {
        self.tx().iter().map(|e| e.bytes()).sum()
    }
}

/// The process image is not the length the mapping gives: the SubDevice did not take the
/// mapping (or another one is on the bus).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LenMismatch {
    pub expected: usize,
    pub got: usize,
}

impl std::fmt::Display for LenMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "process image of {} bytes where the mapping gives {}",
            self.got, self.expected
        )
    }
}

/// The outputs of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs {
    pub controlword: u16,
    /// 0x6071, per mille of the rated torque.
    pub torque_permille: i16,
    /// 0x2000 [N·m] (exact objects only).
    pub torque: f64,
    /// 0x2001 (exact objects only); [`NO_SETPOINT`] before the first cyclic one.
    pub setpoint_tick: u64,
}

impl Default for Outputs {
    fn default() -> Self {
        Outputs {
            controlword: 0,
            torque_permille: 0,
            torque: 0.0,
            setpoint_tick: NO_SETPOINT,
        }
    }
}

impl Outputs {
    /// Writes the outputs into the SubDevice's output image (exactly `objects.rx_len()` bytes).
    pub fn encode(&self, objects: Objects, buf: &mut [u8]) -> Result<(), LenMismatch> {
        check_len(objects.rx_len(), buf.len())?;
        buf[0..2].copy_from_slice(&self.controlword.to_le_bytes());
        buf[2..4].copy_from_slice(&self.torque_permille.to_le_bytes());
        if objects == Objects::Exact {
            buf[4..12].copy_from_slice(&self.torque.to_bits().to_le_bytes());
            buf[12..20].copy_from_slice(&self.setpoint_tick.to_le_bytes());
        }
        Ok(())
    }
}

/// The inputs of one cycle, as the SubDevice sent them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Inputs {
    pub statusword: u16,
    pub position: i32,
    pub velocity: i32,
    pub torque_actual: i16,
    pub error_code: u16,
    /// 0x2010:01..04 (exact objects; zeros otherwise).
    pub state: [f64; 4],
    /// 0x2011 (exact objects).
    pub state_tick: Option<u64>,
    pub load_position: i32,
    pub load_velocity: i32,
}

impl Inputs {
    /// Reads the SubDevice's input image (exactly `objects.tx_len()` bytes).
    pub fn decode(objects: Objects, buf: &[u8]) -> Result<Inputs, LenMismatch> {
        check_len(objects.tx_len(), buf.len())?;
        let u16_at = |o: usize| u16::from_le_bytes([buf[o], buf[o + 1]]);
        let i32_at = |o: usize| i32::from_le_bytes([buf[o], buf[o + 1], buf[o + 2], buf[o + 3]]);
        let u64_at = |o: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&buf[o..o + 8]);
            u64::from_le_bytes(b)
        };
        let mut inputs = Inputs {
            statusword: u16_at(0),
            position: i32_at(2),
            velocity: i32_at(6),
            torque_actual: u16_at(10) as i16,
            error_code: u16_at(12),
            ..Inputs::default()
        };
        match objects {
            Objects::Exact => {
                for (i, x) in inputs.state.iter_mut().enumerate() {
                    *x = f64::from_bits(u64_at(14 + 8 * i));
                }
                inputs.state_tick = Some(u64_at(46));
            }
            Objects::Integer => {
                inputs.load_position = i32_at(14);
                inputs.load_velocity = i32_at(18);
            }
        }
        Ok(inputs)
    }
}

fn check_len(expected: usize, got: usize) -> Result<(), LenMismatch> {
    if expected == got {
        Ok(())
    } else {
        Err(LenMismatch { expected, got })
    }
}

/// The integer objects' units: encoder increments per radian (motor side 0x6064/0x606C, load
/// side 0x60E4/0x60E5; velocities in increments/s) and the rated torque 0x6076.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scaling {
    pub motor_counts_per_rad: f64,
    pub load_counts_per_rad: f64,
    /// 0x6076 [N·m] (the object is in mN·m).
    pub rated_torque: f64,
}

impl Scaling {
    /// Increments per radian of an encoder with `increments` per `revolutions` (0x608F).
    pub fn counts_per_rad(increments: u32, revolutions: u32) -> Option<f64> {
        (increments > 0 && revolutions > 0)
            .then(|| f64::from(increments) / (f64::from(revolutions) * std::f64::consts::TAU))
    }

    /// 0x6071 for a torque [N·m]: per mille of the rated torque, rounded, saturated at the
    /// INT16 range (the caller limits the torque far below it).
    pub fn torque_permille(&self, torque: f64) -> i16 {
        let p = (torque / self.rated_torque * 1000.0).round();
        if p.is_nan() {
            0
        } else {
            p.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
        }
    }

    /// The torque [N·m] a per-mille value stands for.
    pub fn torque(&self, permille: i16) -> f64 {
        f64::from(permille) * self.rated_torque / 1000.0
    }

    /// x = [theta_m, omega_m, theta_l, omega_l] from the integer objects.
    pub fn state(&self, inputs: &Inputs) -> [f64; 4] {
        [
            f64::from(inputs.position) / self.motor_counts_per_rad,
            f64::from(inputs.velocity) / self.motor_counts_per_rad,
            f64::from(inputs.load_position) / self.load_counts_per_rad,
            f64::from(inputs.load_velocity) / self.load_counts_per_rad,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_mapping_is_the_contracts() {
        let rx: Vec<u32> = Objects::Exact.rx().iter().map(|e| e.word()).collect();
        assert_eq!(rx, [0x6040_0010, 0x6071_0010, 0x2000_0040, 0x2001_0040]);
        let tx: Vec<u32> = Objects::Exact.tx().iter().map(|e| e.word()).collect();
        assert_eq!(
            tx,
            [
                0x6041_0010,
                0x6064_0020,
                0x606C_0020,
                0x6077_0010,
                0x603F_0010,
                0x2010_0140,
                0x2010_0240,
                0x2010_0340,
                0x2010_0440,
                0x2011_0040
            ]
        );
        assert_eq!(Objects::Exact.rx_len(), 20);
        assert_eq!(Objects::Exact.tx_len(), 54);
        assert_eq!(Objects::Integer.rx_len(), 4);
        assert_eq!(Objects::Integer.tx_len(), 22);
    }

    #[test]
    fn outputs_are_laid_out_little_endian_in_mapping_order() {
        let o = Outputs {
            controlword: 0x000F,
            torque_permille: -2,
            torque: -1.5,
            setpoint_tick: 0x0102_0304_0506_0708,
        };
        let mut b = [0xAAu8; 20];
        o.encode(Objects::Exact, &mut b).unwrap();
        assert_eq!(&b[0..4], &[0x0F, 0x00, 0xFE, 0xFF]);
        assert_eq!(&b[4..12], &(-1.5f64).to_bits().to_le_bytes());
        assert_eq!(&b[12..20], &[8, 7, 6, 5, 4, 3, 2, 1]);
        let mut short = [0u8; 4];
        o.encode(Objects::Integer, &mut short).unwrap();
        assert_eq!(short, [0x0F, 0x00, 0xFE, 0xFF]);
        assert_eq!(
            o.encode(Objects::Exact, &mut short),
            Err(LenMismatch {
                expected: 20,
                got: 4
            })
        );
    }

    #[test]
    fn inputs_decode_what_a_subdevice_lays_out() {
        let x = [0.25, -3.5, f64::MIN_POSITIVE, 1e300];
        let mut b = Vec::new();
        b.extend(0x0027u16.to_le_bytes());
        b.extend((-7i32).to_le_bytes());
        b.extend(9i32.to_le_bytes());
        b.extend((-1000i16).to_le_bytes());
        b.extend(0x8130u16.to_le_bytes());
        for v in x {
            b.extend(v.to_bits().to_le_bytes());
        }
        b.extend(42u64.to_le_bytes());
        let i = Inputs::decode(Objects::Exact, &b).unwrap();
        assert_eq!(i.statusword, 0x0027);
        assert_eq!((i.position, i.velocity, i.torque_actual), (-7, 9, -1000));
        assert_eq!(i.error_code, 0x8130);
        assert_eq!(i.state.map(f64::to_bits), x.map(f64::to_bits));
        assert_eq!(i.state_tick, Some(42));
        assert!(Inputs::decode(Objects::Exact, &b[..53]).is_err());
        assert!(Inputs::decode(Objects::Integer, &b).is_err());

        let mut b = b[..14].to_vec();
        b.extend((-100i32).to_le_bytes());
        b.extend(200i32.to_le_bytes());
        let i = Inputs::decode(Objects::Integer, &b).unwrap();
        assert_eq!((i.load_position, i.load_velocity), (-100, 200));
        assert_eq!(i.state_tick, None);
    }

    #[test]
    fn the_integer_objects_scale_to_si_units() {
        // 2^20 increments per revolution on both encoders, rated torque 10 N·m.
        let cpr = Scaling::counts_per_rad(1 << 20, 1).unwrap();
        let s = Scaling {
            motor_counts_per_rad: cpr,
            load_counts_per_rad: cpr,
            rated_torque: 10.0,
        };
        let quarter = Inputs {
            position: 1 << 18,
            velocity: -(1 << 20),
            load_position: -(1 << 19),
            load_velocity: 0,
            ..Inputs::default()
        };
        let x = s.state(&quarter);
        let tau = std::f64::consts::TAU;
        assert!((x[0] - tau / 4.0).abs() < 1e-12);
        assert!((x[1] + tau).abs() < 1e-12);
        assert!((x[2] + tau / 2.0).abs() < 1e-12);
        assert_eq!(x[3], 0.0);
        assert_eq!(s.torque_permille(1.2345), 123);
        assert_eq!(s.torque_permille(-9.1), -910);
        assert_eq!(s.torque_permille(1e9), i16::MAX);
        assert_eq!(s.torque_permille(f64::NAN), 0);
        assert_eq!(s.torque(-910), -9.1);
        assert_eq!(Scaling::counts_per_rad(0, 1), None);
        assert_eq!(Scaling::counts_per_rad(1, 0), None);
    }
}
