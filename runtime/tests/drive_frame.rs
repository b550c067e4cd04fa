//! The UDP drive protocol's frame codec: round trip of every field, and every corruption
//! (each single byte with every xor mask, random multi-byte, truncation, extension) rejected.

use proptest::prelude::*;
use runtime::drive::frame::{crc32, Frame, FrameError, Kind, FRAME_LEN, MAGIC, VERSION};

fn frame_strategy() -> impl Strategy<Value = Frame> {
    (
        prop::bool::ANY,
        any::<u16>(),
        any::<u64>(),
        any::<u64>(),
        any::<u64>(),
        any::<u64>(),
        any::<u8>(),
        any::<u8>(),
        any::<u16>(),
        prop::array::uniform4(any::<u64>()),
    )
        .prop_map(
            |(state, word, seq, tick, ts, te, mode, flags, err, bits)| Frame {
                kind: if state { Kind::State } else { Kind::Setpoint },
                word,
                seq,
                tick,
                t_send_ns: ts,
                t_echo_ns: te,
                mode,
                flags,
                error_code: err,
                payload: bits.map(f64::from_bits),
            },
        )
}

fn bits(f: &Frame) -> [u64; 4] {
    f.payload.map(f64::to_bits)
}

fn encoded(f: &Frame) -> [u8; FRAME_LEN] {
    let mut b = [0u8; FRAME_LEN];
    f.encode(&mut b);
    b
}

#[test]
fn crc32_matches_the_ieee_check_value() {
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    assert_eq!(
        crc32(b"The quick brown fox jumps over the lazy dog"),
        0x414F_A339
    );
}

#[test]
fn header_constants() {
    assert_eq!(MAGIC.to_le_bytes(), *b"FTCD");
    assert_eq!(VERSION, 1);
    assert_eq!(FRAME_LEN, 84);
}

#[test]
fn every_single_byte_corruption_is_rejected() {
    let f = Frame::setpoint(41, 40, 0x000F, 10, -0.75);
    let good = encoded(&f);
    assert_eq!(Frame::decode(&good), Ok(f));
    for i in 0..FRAME_LEN {
        for mask in 1..=255u8 {
            let mut b = good;
            b[i] ^= mask;
            let r = Frame::decode(&b);
            assert!(r.is_err(), "byte {i} ^ {mask:#04x} accepted: {r:?}");
        }
    }
}

#[test]
fn wrong_lengths_and_versions_are_rejected() {
    let good = encoded(&Frame::setpoint(1, 1, 0x0F, 10, 1.0));
    for n in 0..FRAME_LEN {
        assert_eq!(Frame::decode(&good[..n]), Err(FrameError::Length(n)));
    }
    let mut long = good.to_vec();
    long.push(0);
    assert_eq!(Frame::decode(&long), Err(FrameError::Length(FRAME_LEN + 1)));
    // A version-2 frame with a correct CRC is still refused (by its version).
    let mut v2 = good;
    v2[4] = 2;
    let crc = crc32(&v2[..80]);
    v2[80..].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(Frame::decode(&v2), Err(FrameError::Version(2)));
    let mut kind = good;
    kind[5] = 9;
    let crc = crc32(&kind[..80]);
    kind[80..].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(Frame::decode(&kind), Err(FrameError::Kind(9)));
}

proptest! {
    #[test]
    fn round_trip(f in frame_strategy()) {
        let d = Frame::decode(&encoded(&f)).expect("a fresh frame decodes");
        prop_assert_eq!(bits(&d), bits(&f));
        let (mut a, mut b) = (d, f);
        a.payload = [0.0; 4];
        b.payload = [0.0; 4];
        prop_assert_eq!(a, b);
    }

    #[test]
    fn random_multi_byte_corruption_is_rejected(
        f in frame_strategy(),
        hits in prop::collection::btree_map(0..FRAME_LEN, 1..=255u8, 1..12),
    ) {
        let mut b = encoded(&f);
        for (i, mask) in &hits {
            b[*i] ^= mask;
        }
        prop_assert!(Frame::decode(&b).is_err(), "corruption {:?} accepted", hits);
    }

    #[test]
    fn single_byte_corruption_of_any_frame_is_rejected(
        f in frame_strategy(),
        i in 0..FRAME_LEN,
        mask in 1..=255u8,
    ) {
        let mut b = encoded(&f);
        b[i] ^= mask;
        prop_assert!(Frame::decode(&b).is_err());
    }
}
