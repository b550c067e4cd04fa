//! The SII EEPROM image (ETG.1000.6 5.4, ETG2010): the fixed words (identity, mailbox
//! defaults, checksum), then the categories strings, general, FMMU, sync managers, end.
//!
//! Identity (shared with the MainDevice backend, see [`crate::identity`]): vendor id 0x00000E7C
//! (not an ETG-assigned vendor id: this emulator is nobody's product), product code 1, revision
//! 0x00010000, serial 1, name "hil-flexjoint".

use crate::identity::*;
use crate::layout::*;

/// Bytes of the image (8 kbit).
pub const EEPROM_BYTES: usize = 1024;

/// ETG.1000.6 Table 19 category types used here.
const CAT_STRINGS: u16 = 10;
const CAT_GENERAL: u16 = 30;
const CAT_FMMU: u16 = 40;
const CAT_SYNC_MANAGER: u16 = 41;
const CAT_END: u16 = 0xFFFF;

/// CRC-8 of the first 14 bytes (polynomial 0x07, initial 0xFF), stored in word 7.
pub fn checksum(bytes: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x07
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// The EEPROM image of the emulated drive.
pub fn image() -> Vec<u8> {
    let mut e = vec![0u8; EEPROM_BYTES];
    let put16 = |e: &mut Vec<u8>, word: usize, v: u16| {
        e[word * 2..word * 2 + 2].copy_from_slice(&v.to_le_bytes())
    };
    let put32 = |e: &mut Vec<u8>, word: usize, v: u32| {
        e[word * 2..word * 2 + 4].copy_from_slice(&v.to_le_bytes())
    };
    // Word 0: PDI control (none: the PDI is this process); word 4: station alias 0.
    let crc = checksum(&e[0..14]);
    put16(&mut e, 7, u16::from(crc));
    put32(&mut e, 0x08, VENDOR_ID);
    put32(&mut e, 0x0A, PRODUCT_CODE);
    put32(&mut e, 0x0C, REVISION);
    put32(&mut e, 0x0E, SERIAL);
    // Standard mailbox: receive (MainDevice -> SubDevice) SM0, send SM1.
    put16(&mut e, 0x18, MBX_OUT_START);
    put16(&mut e, 0x19, MBX_LEN);
    put16(&mut e, 0x1A, MBX_IN_START);
    put16(&mut e, 0x1B, MBX_LEN);
    put16(&mut e, 0x1C, 0x0004); // CoE
    put16(&mut e, 0x3E, (EEPROM_BYTES * 8 / 1024 - 1) as u16);
    put16(&mut e, 0x3F, 1);
    let mut w = 0x40usize;
    let mut category = |e: &mut Vec<u8>, kind: u16, data: &[u8]| {
        let words = data.len().div_ceil(2);
        put16(e, w, kind);
        put16(e, w + 1, words as u16);
        e[(w + 2) * 2..(w + 2) * 2 + data.len()].copy_from_slice(data);
        w += 2 + words;
    };
    // Strings: 1 = order/name, 2 = group, 3 = description.
    let strings: [&str; 3] = [NAME, "hil", DESCRIPTION];
    let mut s = vec![strings.len() as u8];
    for t in strings {
        s.push(t.len() as u8);
        s.extend_from_slice(t.as_bytes());
    }
    category(&mut e, CAT_STRINGS, &s);
    // General (32 bytes): group 2, image 0, order 1, name 3, CoE: SDO, PDO assign, PDO config;
    // port 0 MII.
    let mut g = [0u8; 32];
    g[0] = 2;
    g[2] = 1;
    g[3] = 3;
    g[5] = 0x01 | 0x04 | 0x08;
    g[14] = 0x01;
    category(&mut e, CAT_GENERAL, &g);
    // FMMU usage: 0 outputs, 1 inputs, 2 mailbox state; padded with unused.
    category(&mut e, CAT_FMMU, &[0x01, 0x02, 0x03, 0xFF]);
    let mut sm = Vec::new();
    for (start, len, control, kind) in [
        (MBX_OUT_START, MBX_LEN, SM_CONTROL_MBX_OUT, 1u8),
        (MBX_IN_START, MBX_LEN, SM_CONTROL_MBX_IN, 2),
        (OUTPUTS_START, 0, SM_CONTROL_OUTPUTS, 3),
        (INPUTS_START, 0, SM_CONTROL_INPUTS, 4),
    ] {
        sm.extend_from_slice(&start.to_le_bytes());
        sm.extend_from_slice(&len.to_le_bytes());
        sm.extend_from_slice(&[control, 0, 0x01, kind]);
    }
    category(&mut e, CAT_SYNC_MANAGER, &sm);
    put16(&mut e, w, CAT_END);
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksum_matches_the_etg_check_value() {
        // The CRC-8 of "123456789" with this polynomial and init is 0xFB.
        assert_eq!(checksum(b"123456789"), 0xFB);
    }

    #[test]
    fn the_image_carries_the_identity() {
        let e = image();
        assert_eq!(u32::from_le_bytes(e[16..20].try_into().unwrap()), VENDOR_ID);
        assert_eq!(u16::from_le_bytes([e[0x80], e[0x81]]), CAT_STRINGS);
    }
}
