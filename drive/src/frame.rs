//! The UDP cyclic drive protocol's frame (version 2): one fixed-size, versioned, authenticated
//! datagram in each direction per tick (layout in docs/drive.md).
//!
//! All fields little-endian. Every frame carries the session id and ends in a 16-byte tag:
//! HMAC-SHA256 of bytes 0..88 under the link's key, truncated to 128 bits ([`Auth::Mac`]), or,
//! only in the lab-only plaintext mode both sides must opt into ([`Auth::Plaintext`]), a
//! CRC-32 (no secret: anyone can forge it) and 12 zero bytes. A frame that fails any check
//! (length, magic, version, kind, reserved bytes, tag) is rejected whole: no field of it is
//! ever used. Neither encoding nor decoding allocates.

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

/// `b"FTCD"` read as a little-endian u32.
pub const MAGIC: u32 = u32::from_le_bytes(*b"FTCD");
/// Protocol version; a drive or runtime speaking another version rejects the frame.
/// Version 1 (84 bytes, CRC only, no session) is refused.
pub const VERSION: u8 = 2;
/// Bytes on the wire.
pub const FRAME_LEN: usize = 104;
/// Bytes covered by the tag (everything before it).
const TAG_AT: usize = 88;
/// Bytes of the truncated HMAC-SHA256 tag.
pub const TAG_LEN: usize = 16;
/// Bytes of a link key.
pub const KEY_LEN: usize = 32;

/// CiA 402 mode of operation: cyclic synchronous torque.
pub const MODE_CST: u8 = 10;
/// No operation mode: a command-only frame (power state machine, no setpoint to apply).
pub const MODE_NONE: u8 = 0;

/// Frame flag: the runtime's last frame of the run; the drive emulator answers and exits.
pub const FLAG_END: u8 = 1 << 0;
/// Frame flag: the frame is in the lab-only plaintext mode (CRC, no MAC).
pub const FLAG_PLAINTEXT: u8 = 1 << 1;

/// What a frame is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Runtime → drive: controlword and torque setpoint for tick `tick`.
    Setpoint = 1,
    /// Drive → runtime: status word and the state x at tick `tick`.
    State = 2,
    /// Runtime → drive: open a session; `session` carries the master's random nonce.
    Hello = 3,
    /// Drive → runtime: the session is open; `session` is the new session id, `payload[0]`
    /// the master's nonce echoed and `payload[1]` the drive's nonce (as f64 bits).
    Welcome = 4,
}

/// One frame, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub kind: Kind,
    /// Controlword (setpoint frames) or status word (state frames), CiA 402 bits.
    pub word: u16,
    /// The session the frame belongs to (hello: the master's nonce).
    pub session: u64,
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
    /// `FLAG_*` bits (`FLAG_PLAINTEXT` is set by the encoder).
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
    /// The MAC (or, in plaintext mode, the CRC) does not match, or the frame's mode (plaintext
    /// or authenticated) is not this side's.
    Tag,
}

impl FrameError {
    /// The frame is not even well formed (as opposed to well formed but not authentic).
    pub fn malformed(self) -> bool {
        !matches!(self, FrameError::Tag)
    }
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameError::Length(n) => write!(f, "frame of {n} bytes, expected {FRAME_LEN}"),
            FrameError::Magic => write!(f, "bad magic"),
            FrameError::Version(v) => write!(f, "protocol version {v}, expected {VERSION}"),
            FrameError::Kind(k) => write!(f, "unknown frame kind {k}"),
            FrameError::Reserved => write!(f, "reserved bytes not zero"),
            FrameError::Tag => write!(f, "authentication tag mismatch"),
        }
    }
}

impl std::error::Error for FrameError {}

/// CRC-32/IEEE 802.3 (`crc32fast`). `crc32(b"123456789") == 0xCBF43926`.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// How frames are authenticated on a link.
#[derive(Clone)]
pub enum Auth {
    /// HMAC-SHA256 under a shared key, truncated to [`TAG_LEN`] bytes. The keyed state is
    /// computed once; each frame clones it (no allocation).
    Mac(Box<Hmac<Sha256>>),
    /// Lab only: a CRC-32, forgeable by anyone who can send to the port.
    Plaintext,
}

impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Auth::Mac(_) => write!(f, "Auth::Mac(<key>)"),
            Auth::Plaintext => write!(f, "Auth::Plaintext"),
        }
    }
}

impl Auth {
    /// HMAC-SHA256 under `key`.
    pub fn mac(key: &[u8; KEY_LEN]) -> Auth {
        // HMAC accepts keys of any length: this cannot fail.
        let m = <Hmac<Sha256> as KeyInit>::new_from_slice(key).expect("HMAC takes any key length");
        Auth::Mac(Box::new(m))
    }

    pub fn is_plaintext(&self) -> bool {
        matches!(self, Auth::Plaintext)
    }

    fn tag(&self, body: &[u8]) -> [u8; TAG_LEN] {
        let mut t = [0u8; TAG_LEN];
        match self {
            Auth::Mac(m) => {
                let mut m = (**m).clone();
                m.update(body);
                let full = m.finalize().into_bytes();
                t.copy_from_slice(&full[..TAG_LEN]);
            }
            Auth::Plaintext => t[..4].copy_from_slice(&crc32(body).to_le_bytes()),
        }
        t
    }

    fn verify(&self, body: &[u8], tag: &[u8]) -> bool {
        match self {
            Auth::Mac(m) => {
                let mut m = (**m).clone();
                m.update(body);
                // Constant time.
                m.verify_truncated_left(tag).is_ok()
            }
            Auth::Plaintext => {
                tag[..4] == crc32(body).to_le_bytes() && tag[4..].iter().all(|b| *b == 0)
            }
        }
    }
}

impl Frame {
    /// A setpoint frame (payload `[torque, 0, 0, 0]`).
    pub fn setpoint(
        session: u64,
        seq: u64,
        tick: u64,
        controlword: u16,
        mode: u8,
        torque: f64,
    ) -> Frame {
        Frame {
            kind: Kind::Setpoint,
            word: controlword,
            session,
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

    /// Writes the frame into `buf`, tag included. Does not allocate.
    pub fn encode(&self, auth: &Auth, buf: &mut [u8; FRAME_LEN]) {
        buf[0..4].copy_from_slice(&MAGIC.to_le_bytes());
        buf[4] = VERSION;
        buf[5] = self.kind as u8;
        buf[6..8].copy_from_slice(&self.word.to_le_bytes());
        buf[8..16].copy_from_slice(&self.session.to_le_bytes());
        buf[16..24].copy_from_slice(&self.seq.to_le_bytes());
        buf[24..32].copy_from_slice(&self.tick.to_le_bytes());
        buf[32..40].copy_from_slice(&self.t_send_ns.to_le_bytes());
        buf[40..48].copy_from_slice(&self.t_echo_ns.to_le_bytes());
        buf[48] = self.mode;
        let plain = if auth.is_plaintext() {
            FLAG_PLAINTEXT
        } else {
            0
        };
        buf[49] = (self.flags & !FLAG_PLAINTEXT) | plain;
        buf[50..52].copy_from_slice(&self.error_code.to_le_bytes());
        buf[52..56].fill(0);
        for (i, v) in self.payload.iter().enumerate() {
            buf[56 + 8 * i..64 + 8 * i].copy_from_slice(&v.to_bits().to_le_bytes());
        }
        let tag = auth.tag(&buf[..TAG_AT]);
        buf[TAG_AT..FRAME_LEN].copy_from_slice(&tag);
    }

    /// Checks and decodes a datagram. Every check runs before any field is read out; the tag
    /// is checked last, so that garbage costs no MAC computation.
    pub fn decode(auth: &Auth, buf: &[u8]) -> Result<Frame, FrameError> {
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
        let kind = match buf[5] {
            1 => Kind::Setpoint,
            2 => Kind::State,
            3 => Kind::Hello,
            4 => Kind::Welcome,
            k => return Err(FrameError::Kind(k)),
        };
        if u32_at(52) != 0 {
            return Err(FrameError::Reserved);
        }
        // A plaintext frame is never accepted by an authenticated side, nor the reverse.
        let plain = buf[49] & FLAG_PLAINTEXT != 0;
        if plain != auth.is_plaintext() || !auth.verify(&buf[..TAG_AT], &buf[TAG_AT..]) {
            return Err(FrameError::Tag);
        }
        let mut payload = [0.0; 4];
        for (i, v) in payload.iter_mut().enumerate() {
            *v = f64::from_bits(u64_at(56 + 8 * i));
        }
        Ok(Frame {
            kind,
            word: u16_at(6),
            session: u64_at(8),
            seq: u64_at(16),
            tick: u64_at(24),
            t_send_ns: u64_at(32),
            t_echo_ns: u64_at(40),
            mode: buf[48],
            flags: buf[49] & !FLAG_PLAINTEXT,
            error_code: u16_at(50),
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
        let auth = Auth::mac(&[7; KEY_LEN]);
        Frame::setpoint(3, 7, 9, 0x0F, MODE_CST, 1.5).encode(&auth, &mut b);
        assert_eq!(&b[0..4], b"FTCD");
        assert_eq!(b[4], VERSION);
        assert_eq!(b[5], 1);
        assert_eq!(u64::from_le_bytes(b[8..16].try_into().unwrap()), 3);
        assert_eq!(u64::from_le_bytes(b[16..24].try_into().unwrap()), 7);
        assert_eq!(u64::from_le_bytes(b[24..32].try_into().unwrap()), 9);
        assert_eq!(f64::from_le_bytes(b[56..64].try_into().unwrap()), 1.5);
        assert_eq!(b[49] & FLAG_PLAINTEXT, 0);
    }

    #[test]
    fn hmac_sha256_rfc4231_case_2() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?".
        let mut m = <Hmac<Sha256> as KeyInit>::new_from_slice(b"Jefe").unwrap();
        m.update(b"what do ya want for nothing?");
        let t = m.finalize().into_bytes();
        assert_eq!(t[..8], [0x5b, 0xdc, 0xc1, 0x46, 0xbf, 0x60, 0x75, 0x4e]);
    }
}
