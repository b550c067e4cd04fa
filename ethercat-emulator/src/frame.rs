//! The EtherCAT frame as ETG.1000.4 publishes it: an Ethernet II frame of EtherType 0x88A4,
//! a 2-byte EtherCAT header (length in bits 0-10, type in bits 12-15, type 1 = DLPDU), then
//! datagrams, each `cmd u8, idx u8, address u32, len u16 (bits 0-10 length, bit 14
//! circulating, bit 15 more follows), irq u16, data[len], wkc u16`, little endian.
//!
//! [`Datagrams::parse`] checks the whole frame before anything of it is used: a length that
//! does not fit the frame, a chain that does not end exactly at the header's length, a wrong
//! EtherType or header type is [`Malformed`], and the caller drops the frame. The number of
//! datagrams is bounded by the frame (each takes at least 12 bytes), never by a count the peer
//! sends.

/// EtherType of EtherCAT.
pub const ETHERTYPE: u16 = 0x88A4;
/// Destination, source, EtherType.
pub const ETH_HEADER_LEN: usize = 14;
/// The EtherCAT header.
pub const ECAT_HEADER_LEN: usize = 2;
/// cmd, idx, address, len, irq.
pub const DATAGRAM_HEADER_LEN: usize = 10;
pub const WKC_LEN: usize = 2;
/// The largest Ethernet frame without FCS (1500 bytes of payload).
pub const MAX_FRAME_LEN: usize = 1514;
/// The 11-bit length fields.
pub const LEN_MASK: u16 = 0x07FF;
const MORE_FOLLOWS: u16 = 1 << 15;
/// At most this many datagrams fit one frame.
pub const MAX_DATAGRAMS: usize =
    (MAX_FRAME_LEN - ETH_HEADER_LEN - ECAT_HEADER_LEN) / (DATAGRAM_HEADER_LEN + WKC_LEN);

/// The datagram commands of ETG.1000.4 Table 20.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Command {
    Nop,
    Aprd,
    Apwr,
    Aprw,
    Fprd,
    Fpwr,
    Fprw,
    Brd,
    Bwr,
    Brw,
    Lrd,
    Lwr,
    Lrw,
    Armw,
    Frmw,
}

impl Command {
    pub fn from_code(code: u8) -> Option<Command> {
        use Command::*;
        Some(match code {
            0 => Nop,
            1 => Aprd,
            2 => Apwr,
            3 => Aprw,
            4 => Fprd,
            5 => Fpwr,
            6 => Fprw,
            7 => Brd,
            8 => Bwr,
            9 => Brw,
            10 => Lrd,
            11 => Lwr,
            12 => Lrw,
            13 => Armw,
            14 => Frmw,
            _ => return None,
        })
    }

    pub fn code(self) -> u8 {
        self as u8
    }
}

/// Why a frame was dropped before any of it was used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Malformed {
    /// Shorter than the Ethernet and EtherCAT headers, or longer than [`MAX_FRAME_LEN`].
    Length,
    /// The EtherCAT header's type is not 1 (DLPDU).
    HeaderType,
    /// The EtherCAT header's length exceeds the frame.
    HeaderLength,
    /// A datagram's header, data or working counter exceeds the header's length, or the chain
    /// does not end exactly there (more-follows clear).
    DatagramLength,
}

/// Where one datagram lies in the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    /// Offset of the datagram header in the frame.
    pub start: usize,
    /// Data length.
    pub len: usize,
}

impl Span {
    pub fn data(&self) -> std::ops::Range<usize> {
        let d = self.start + DATAGRAM_HEADER_LEN;
        d..d + self.len
    }
    pub fn wkc_at(&self) -> usize {
        self.start + DATAGRAM_HEADER_LEN + self.len
    }
}

/// The datagrams of a checked frame (fixed capacity, no allocation).
pub struct Datagrams {
    spans: [Span; MAX_DATAGRAMS],
    n: usize,
}

impl Datagrams {
    /// The EtherType of an Ethernet II frame, if it has one.
    pub fn ethertype(frame: &[u8]) -> Option<u16> {
        frame.get(12..14).map(|b| u16::from_be_bytes([b[0], b[1]]))
    }

    /// Checks an EtherCAT frame (EtherType already known to be 0x88A4).
    pub fn parse(frame: &[u8]) -> Result<Datagrams, Malformed> {
        if frame.len() < ETH_HEADER_LEN + ECAT_HEADER_LEN || frame.len() > MAX_FRAME_LEN {
            return Err(Malformed::Length);
        }
        let h = u16::from_le_bytes([frame[ETH_HEADER_LEN], frame[ETH_HEADER_LEN + 1]]);
        if h >> 12 != 1 {
            return Err(Malformed::HeaderType);
        }
        let body = ETH_HEADER_LEN + ECAT_HEADER_LEN;
        let end = body + usize::from(h & LEN_MASK);
        if end > frame.len() {
            return Err(Malformed::HeaderLength);
        }
        let mut d = Datagrams {
            spans: [Span { start: 0, len: 0 }; MAX_DATAGRAMS],
            n: 0,
        };
        let mut at = body;
        loop {
            // Each iteration consumes at least 12 bytes of a bounded frame.
            if at + DATAGRAM_HEADER_LEN + WKC_LEN > end || d.n == MAX_DATAGRAMS {
                return Err(Malformed::DatagramLength);
            }
            let lf = u16::from_le_bytes([frame[at + 6], frame[at + 7]]);
            let len = usize::from(lf & LEN_MASK);
            let next = at + DATAGRAM_HEADER_LEN + len + WKC_LEN;
            if next > end {
                return Err(Malformed::DatagramLength);
            }
            d.spans[d.n] = Span { start: at, len };
            d.n += 1;
            at = next;
            if lf & MORE_FOLLOWS == 0 {
                break;
            }
        }
        if at != end {
            return Err(Malformed::DatagramLength);
        }
        Ok(d)
    }

    pub fn spans(&self) -> &[Span] {
        &self.spans[..self.n]
    }
}

/// One datagram's header fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub code: u8,
    pub index: u8,
    /// ADP (position or station address) for the physical commands.
    pub adp: u16,
    /// ADO (register offset).
    pub ado: u16,
    /// The 32-bit logical address of LRD/LWR/LRW.
    pub logical: u32,
}

impl Header {
    pub fn read(frame: &[u8], s: &Span) -> Header {
        let b = &frame[s.start..s.start + DATAGRAM_HEADER_LEN];
        Header {
            code: b[0],
            index: b[1],
            adp: u16::from_le_bytes([b[2], b[3]]),
            ado: u16::from_le_bytes([b[4], b[5]]),
            logical: u32::from_le_bytes([b[2], b[3], b[4], b[5]]),
        }
    }
}

/// Builds a frame from the MainDevice's side (for tests and tools): `(cmd, idx, address, data,
/// wkc)` datagrams after an Ethernet header from `src`.
pub fn build(src: [u8; 6], datagrams: &[(Command, u8, u32, &[u8], u16)]) -> Vec<u8> {
    let mut f = Vec::with_capacity(MAX_FRAME_LEN);
    f.extend_from_slice(&[0xFF; 6]);
    f.extend_from_slice(&src);
    f.extend_from_slice(&ETHERTYPE.to_be_bytes());
    f.extend_from_slice(&[0, 0]);
    for (i, (c, idx, addr, data, wkc)) in datagrams.iter().enumerate() {
        let more = if i + 1 < datagrams.len() {
            MORE_FOLLOWS
        } else {
            0
        };
        f.push(c.code());
        f.push(*idx);
        f.extend_from_slice(&addr.to_le_bytes());
        f.extend_from_slice(&((data.len() as u16 & LEN_MASK) | more).to_le_bytes());
        f.extend_from_slice(&[0, 0]);
        f.extend_from_slice(data);
        f.extend_from_slice(&wkc.to_le_bytes());
    }
    let len = (f.len() - ETH_HEADER_LEN - ECAT_HEADER_LEN) as u16;
    f[ETH_HEADER_LEN..ETH_HEADER_LEN + 2]
        .copy_from_slice(&((len & LEN_MASK) | 0x1000).to_le_bytes());
    f
}

/// A physical address `adp << 16 | ado` as the datagram's 32-bit address field.
pub fn physical(adp: u16, ado: u16) -> u32 {
    u32::from(adp) | (u32::from(ado) << 16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_built_frame_parses_back() {
        let f = build(
            [2; 6],
            &[
                (Command::Brd, 1, 0, &[0; 2], 0),
                (Command::Nop, 2, 0, &[], 0),
            ],
        );
        let d = Datagrams::parse(&f).unwrap();
        assert_eq!(d.spans().len(), 2);
        assert_eq!(d.spans()[0].len, 2);
        assert_eq!(Header::read(&f, &d.spans()[1]).index, 2);
    }

    #[test]
    fn a_datagram_longer_than_the_frame_is_malformed() {
        let mut f = build([2; 6], &[(Command::Brd, 1, 0, &[0; 2], 0)]);
        f[ETH_HEADER_LEN + ECAT_HEADER_LEN + 6] = 0xFF;
        assert_eq!(Datagrams::parse(&f).err(), Some(Malformed::DatagramLength));
        let mut f = build([2; 6], &[(Command::Brd, 1, 0, &[0; 2], 0)]);
        f[ETH_HEADER_LEN] = 0xFF;
        assert_eq!(Datagrams::parse(&f).err(), Some(Malformed::HeaderLength));
        f[ETH_HEADER_LEN + 1] = 0x20;
        assert_eq!(Datagrams::parse(&f).err(), Some(Malformed::HeaderType));
    }
}
