//! CoE SDO over the mailbox (ETG.1000.6 5.6): the mailbox header (length, address, priority,
//! type 3 = CoE, counter), the CoE header (service 2 = SDO request, 3 = SDO response), and the
//! SDO services this SubDevice serves: expedited and normal upload, expedited and normal
//! download, abort. Segmented transfers and complete access are answered with an abort (no
//! object of this dictionary is longer than one mailbox; see [`crate::od`]).
//!
//! Every length comes from the peer and is checked against the mailbox before use; a request
//! that does not parse is counted and not answered.

use serde::Serialize;

pub const MBX_HEADER_LEN: usize = 6;
const TYPE_COE: u8 = 0x03;
const TYPE_ERR: u8 = 0x00;
const SERVICE_SDO_REQUEST: u8 = 0x02;
const SERVICE_SDO_RESPONSE: u8 = 0x03;

/// SDO abort codes (ETG.1000.6 Table 41, CiA 301).
pub mod abort {
    pub const COMMAND: u32 = 0x0504_0001;
    pub const UNSUPPORTED_ACCESS: u32 = 0x0601_0000;
    pub const READ_ONLY: u32 = 0x0601_0002;
    pub const NO_OBJECT: u32 = 0x0602_0000;
    pub const NOT_MAPPABLE: u32 = 0x0604_0041;
    pub const PDO_LENGTH: u32 = 0x0604_0042;
    pub const LENGTH_MISMATCH: u32 = 0x0607_0010;
    pub const NO_SUBINDEX: u32 = 0x0609_0011;
    pub const VALUE_RANGE: u32 = 0x0609_0030;
    pub const GENERAL: u32 = 0x0800_0000;
    pub const DEVICE_STATE: u32 = 0x0800_0022;
}

/// What the mailbox server counted.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MailboxCounters {
    pub uploads: u64,
    pub downloads: u64,
    pub aborts_sent: u64,
    /// Requests shorter than their headers say, or with a length beyond the mailbox.
    pub malformed: u64,
    /// Mailbox types other than CoE (answered with a mailbox error).
    pub unsupported_type: u64,
    /// CoE services other than SDO requests (not answered).
    pub unsupported_service: u64,
}

/// The object dictionary the SDO server reads and writes.
pub trait Dictionary {
    /// The value of `index:sub`, little endian, into `out`; its length, or an abort code.
    fn upload(&self, index: u16, sub: u8, out: &mut [u8]) -> Result<usize, u32>;
    /// Writes `data` into `index:sub`, or an abort code.
    fn download(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), u32>;
}

fn header(resp: &mut [u8], data_len: usize, ty: u8, counter: u8) {
    resp[0..2].copy_from_slice(&(data_len as u16).to_le_bytes());
    resp[2..4].fill(0);
    resp[4] = 0;
    resp[5] = ty | (counter << 4);
}

fn sdo_abort(resp: &mut [u8], counter: u8, index: u16, sub: u8, code: u32) -> usize {
    header(resp, 10, TYPE_COE, counter);
    resp[6..8].copy_from_slice(&(u16::from(SERVICE_SDO_REQUEST) << 12).to_le_bytes());
    resp[8] = 0x80;
    resp[9..11].copy_from_slice(&index.to_le_bytes());
    resp[11] = sub;
    resp[12..16].copy_from_slice(&code.to_le_bytes());
    MBX_HEADER_LEN + 10
}

/// Serves one mailbox request; returns the answer's length in `resp` (0: none).
pub fn serve(
    d: &mut dyn Dictionary,
    c: &mut MailboxCounters,
    req: &[u8],
    resp: &mut [u8],
) -> usize {
    if req.len() < MBX_HEADER_LEN || resp.len() < MBX_HEADER_LEN + 16 {
        c.malformed += 1;
        return 0;
    }
    let len = usize::from(u16::from_le_bytes([req[0], req[1]]));
    let ty = req[5] & 0x0F;
    let counter = (req[5] >> 4) & 0x07;
    if MBX_HEADER_LEN + len > req.len() {
        c.malformed += 1;
        return 0;
    }
    let body = &req[MBX_HEADER_LEN..MBX_HEADER_LEN + len];
    if ty != TYPE_COE {
        c.unsupported_type += 1;
        // Mailbox error (ETG.1000.4 Table 30): type 1, detail 2 = unsupported protocol.
        header(resp, 4, TYPE_ERR, counter);
        resp[6..8].copy_from_slice(&1u16.to_le_bytes());
        resp[8..10].copy_from_slice(&2u16.to_le_bytes());
        return MBX_HEADER_LEN + 4;
    }
    if body.len() < 6 {
        c.malformed += 1;
        return 0;
    }
    let service = body[1] >> 4;
    if service != SERVICE_SDO_REQUEST {
        c.unsupported_service += 1;
        return 0;
    }
    let cmd = body[2];
    let index = u16::from_le_bytes([body[3], body[4]]);
    let sub = body[5];
    let abort_with = |c: &mut MailboxCounters, resp: &mut [u8], code: u32| {
        c.aborts_sent += 1;
        sdo_abort(resp, counter, index, sub, code)
    };
    if cmd & 0x10 != 0 {
        return abort_with(c, resp, abort::UNSUPPORTED_ACCESS);
    }
    match cmd >> 5 {
        // Initiate upload.
        2 => {
            let mut value = [0u8; 64];
            let n = match d.upload(index, sub, &mut value) {
                Ok(n) => n,
                Err(code) => return abort_with(c, resp, code),
            };
            c.uploads += 1;
            resp[6..8].copy_from_slice(&(u16::from(SERVICE_SDO_RESPONSE) << 12).to_le_bytes());
            resp[9..11].copy_from_slice(&index.to_le_bytes());
            resp[11] = sub;
            if n <= 4 {
                header(resp, 10, TYPE_COE, counter);
                resp[8] = 0x40 | 0x02 | 0x01 | (((4 - n) as u8) << 2);
                resp[12..16].fill(0);
                resp[12..12 + n].copy_from_slice(&value[..n]);
                MBX_HEADER_LEN + 10
            } else {
                if MBX_HEADER_LEN + 10 + n > resp.len() {
                    return abort_with(c, resp, abort::GENERAL);
                }
                header(resp, 10 + n, TYPE_COE, counter);
                resp[8] = 0x41;
                resp[12..16].copy_from_slice(&(n as u32).to_le_bytes());
                resp[16..16 + n].copy_from_slice(&value[..n]);
                MBX_HEADER_LEN + 10 + n
            }
        }
        // Initiate download.
        1 => {
            let data: &[u8] = if cmd & 0x02 != 0 {
                let n = if cmd & 0x01 != 0 {
                    4 - usize::from((cmd >> 2) & 0x03)
                } else {
                    4
                };
                match body.get(6..6 + n) {
                    Some(d) => d,
                    None => {
                        c.malformed += 1;
                        return 0;
                    }
                }
            } else {
                let Some(size) = body.get(6..10) else {
                    c.malformed += 1;
                    return 0;
                };
                let size = u32::from_le_bytes(size.try_into().unwrap()) as usize;
                match body.get(10..10usize.saturating_add(size)) {
                    Some(d) => d,
                    // More than this mailbox carries: a segmented download, not supported.
                    None => return abort_with(c, resp, abort::COMMAND),
                }
            };
            if let Err(code) = d.download(index, sub, data) {
                return abort_with(c, resp, code);
            }
            c.downloads += 1;
            header(resp, 10, TYPE_COE, counter);
            resp[6..8].copy_from_slice(&(u16::from(SERVICE_SDO_RESPONSE) << 12).to_le_bytes());
            resp[8] = 0x60;
            resp[9..11].copy_from_slice(&index.to_le_bytes());
            resp[11] = sub;
            resp[12..16].fill(0);
            MBX_HEADER_LEN + 10
        }
        // An abort from the MainDevice ends nothing here (no transfer spans requests).
        4 => 0,
        // Segments (0, 3): no transfer of this dictionary is segmented.
        _ => abort_with(c, resp, abort::COMMAND),
    }
}
