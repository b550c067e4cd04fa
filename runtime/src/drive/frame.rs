//! The UDP cyclic drive protocol's frame: one fixed-size, versioned, CRC-protected datagram in
//! each direction per tick (layout in docs/drive.md).
//!
//! All fields little-endian. A frame that fails any check (length, magic, version, kind,
//! reserved bytes, CRC32) is rejected whole: no field of it is ever used.

/// `b"FTCD"` read as a little-endian u32.
pub const MAGIC: u32 = u32::from_le_bytes(*b"FTCD");
/// Protocol version; a drive or runtime speaking another version rejects the frame.
pub const VERSION: u8 = 1;
/// Bytes on the wire.
pub const FRAME_LEN: usize = 84;
/// Bytes covered by the CRC (everything before it).
const CRC_AT: usize = 80;

/// CiA 402 mode of operation: cyclic synchronous torque.
pub const MODE_CST: u8 = 10;
/// No operation mode: a command-only frame (power state machine, no setpoint to apply).
pub const MODE_NONE: u8 = 0;

/// Frame flag: the runtime's last frame of the run; the drive emulator answers and exits.
pub const FLAG_END: u8 = 1 << 0;

/// Which way a frame goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Runtime → drive: controlword and torque setpoint for tick `tick`.
    Setpoint = 1,
    /// Drive → runtime: status word and the state x at tick `tick`.
    State = 2,
}

/// One frame, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub kind: Kind,
    /// Controlword (setpoint frames) or status word (state frames), CiA 402 bits.
    pub word: u16,
    /// Per-sender frame counter, +1 per frame sent (a duplicate repeats it).
    pub seq: u64,
    /// The control tick the payload belongs to.
    pub tick: u64,
    /// Sender's CLOCK_MONOTONIC at send [ns].
    pub t_send_ns: u64,
    /// State frames: the `t_send_ns` of the setpoint they answer (round trip); else 0.
    pub t_echo_ns: u64,
    /// CiA 402 mode of operation (`MODE_CST`, `MODE_NONE`).
    pub mode: u8,
    /// `FLAG_*` bits.
    pub flags: u8,
    /// State frames: the drive's error code (0 = none); setpoint frames: 0.
    pub error_code: u16,
    /// Setpoint: `[torque N·m, 0, 0, 0]`; state: `[theta_m, omega_m, theta_l, omega_l]`.
    pub payload: [f64; 4],
}

/// Why a datagram was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    Length(usize),
    Magic,
    Version(u8),
    Kind(u8),
    Reserved,
    Crc,
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameError::Length(n) => write!(f, "frame of {n} bytes, expected {FRAME_LEN}"),
            FrameError::Magic => write!(f, "bad magic"),
            FrameError::Version(v) => write!(f, "protocol version {v}, expected {VERSION}"),
            FrameError::Kind(k) => write!(f, "unknown frame kind {k}"),
            FrameError::Reserved => write!(f, "reserved bytes not zero"),
            FrameError::Crc => write!(f, "CRC32 mismatch"),
        }
    }
}

impl std::error::Error for FrameError {}

/// CRC-32/IEEE 802.3 (reflected, polynomial 0xEDB88320, init and final xor 0xFFFFFFFF), the
/// table built at compile time. `crc32(b"123456789") == 0xCBF43926`.
pub fn crc32(bytes: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut b = 0;
            while b < 8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
                b += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    };
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c = TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    c ^ 0xFFFF_FFFF
}

impl Frame {
    /// A setpoint frame (payload `[torque, 0, 0, 0]`).
    pub fn setpoint(seq: u64, tick: u64, controlword: u16, mode: u8, torque: f64) -> Frame {
        Frame {
            kind: Kind::Setpoint,
            word: controlword,
            seq,
            tick,
            t_send_ns: 0,
            t_echo_ns: 0,
            mode,
            flags: 0,
            error_code: 0,
            payload: [torque, 0.0, 0.0, 0.0],
        }
    }

    /// Writes the frame into `buf`, CRC included. Does not allocate.
    pub fn encode(&self, buf: &mut [u8; FRAME_LEN]) {
        buf[0..4].copy_from_slice(&MAGIC.to_le_bytes());
        buf[4] = VERSION;
        buf[5] = self.kind as u8;
        buf[6..8].copy_from_slice(&self.word.to_le_bytes());
        buf[8..16].copy_from_slice(&self.seq.to_le_bytes());
        buf[16..24].copy_from_slice(&self.tick.to_le_bytes());
        buf[24..32].copy_from_slice(&self.t_send_ns.to_le_bytes());
        buf[32..40].copy_from_slice(&self.t_echo_ns.to_le_bytes());
        buf[40] = self.mode;
        buf[41] = self.flags;
        buf[42..44].copy_from_slice(&self.error_code.to_le_bytes());
        buf[44..48].fill(0);
        for (i, v) in self.payload.iter().enumerate() {
            buf[48 + 8 * i..56 + 8 * i].copy_from_slice(&v.to_bits().to_le_bytes());
        }
        let crc = crc32(&buf[..CRC_AT]);
        buf[CRC_AT..FRAME_LEN].copy_from_slice(&crc.to_le_bytes());
    }

    /// Checks and decodes a datagram. Every check runs before any field is read out.
    pub fn decode(buf: &[u8]) -> Result<Frame, FrameError> {
        if buf.len() != FRAME_LEN {
            return Err(FrameError::Length(buf.len()));
        }
        let u16_at = |i: usize| u16::from_le_bytes([buf[i], buf[i + 1]]);
        let u32_at = |i: usize| u32::from_le_bytes(buf[i..i + 4].try_into().unwrap_or([0; 4]));
        let u64_at = |i: usize| u64::from_le_bytes(buf[i..i + 8].try_into().unwrap_or([0; 8]));
        if u32_at(0) != MAGIC {
            return Err(FrameError::Magic);
        }
        if buf[4] != VERSION {
            return Err(FrameError::Version(buf[4]));
        }
        if crc32(&buf[..CRC_AT]) != u32_at(CRC_AT) {
            return Err(FrameError::Crc);
        }
        let kind = match buf[5] {
            1 => Kind::Setpoint,
            2 => Kind::State,
            k => return Err(FrameError::Kind(k)),
        };
        if u32_at(44) != 0 {
            return Err(FrameError::Reserved);
        }
        let mut payload = [0.0; 4];
        for (i, v) in payload.iter_mut().enumerate() {
            *v = f64::from_bits(u64_at(48 + 8 * i));
        }
        Ok(Frame {
            kind,
            word: u16_at(6),
            seq: u64_at(8),
            tick: u64_at(16),
            t_send_ns: u64_at(24),
            t_echo_ns: u64_at(32),
            mode: buf[40],
            flags: buf[41],
            error_code: u16_at(42),
            payload,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn layout_is_fixed() {
        let mut b = [0u8; FRAME_LEN];
        Frame::setpoint(7, 9, 0x0F, MODE_CST, 1.5).encode(&mut b);
        assert_eq!(&b[0..4], b"FTCD");
        assert_eq!(b[4], VERSION);
        assert_eq!(b[5], 1);
        assert_eq!(u64::from_le_bytes(b[8..16].try_into().unwrap()), 7);
        assert_eq!(u64::from_le_bytes(b[16..24].try_into().unwrap()), 9);
        assert_eq!(f64::from_le_bytes(b[48..56].try_into().unwrap()), 1.5);
    }
}
