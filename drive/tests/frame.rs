//! The UDP drive protocol's frame codec (version 2): round trip of every field under the MAC and
//! in plaintext mode; every corruption (each single byte with every xor mask, random
//! multi-byte, truncation, extension) rejected; a frame under another key, the other mode, or
//! of version 1 (valid CRC) rejected.

use drive::frame::{
    crc32, Auth, Frame, FrameError, Kind, FLAG_PLAINTEXT, FRAME_LEN, KEY_LEN, MAGIC, VERSION,
};
use proptest::prelude::*;

fn frame_strategy() -> impl Strategy<Value = Frame> {
    (
        0..4u8,
        any::<u16>(),
        (any::<u64>(), any::<u64>(), any::<u64>()),
        any::<u64>(),
        any::<u64>(),
        any::<u8>(),
        any::<u8>(),
        any::<u16>(),
        prop::array::uniform4(any::<u64>()),
    )
        .prop_map(
            |(kind, word, (session, seq, tick), ts, te, mode, flags, err, bits)| Frame {
                kind: [Kind::Setpoint, Kind::State, Kind::Hello, Kind::Welcome][kind as usize],
                word,
                session,
                seq,
                tick,
                t_send_ns: ts,
                t_echo_ns: te,
                mode,
                flags: flags & !FLAG_PLAINTEXT,
                error_code: err,
                payload: bits.map(f64::from_bits),
            },
        )
}

fn key() -> Auth {
    Auth::mac(&[0x5a; KEY_LEN])
}

fn bits(f: &Frame) -> [u64; 4] {
    f.payload.map(f64::to_bits)
}

fn encoded(auth: &Auth, f: &Frame) -> [u8; FRAME_LEN] {
    let mut b = [0u8; FRAME_LEN];
    f.encode(auth, &mut b);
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
    assert_eq!(VERSION, 2);
    assert_eq!(FRAME_LEN, 104);
}

#[test]
fn every_single_byte_corruption_is_rejected() {
    for auth in [key(), Auth::Plaintext] {
        let f = Frame::setpoint(9, 41, 40, 0x000F, 10, -0.75);
        let good = encoded(&auth, &f);
        assert_eq!(Frame::decode(&auth, &good), Ok(f));
        for i in 0..FRAME_LEN {
            for mask in 1..=255u8 {
                let mut b = good;
                b[i] ^= mask;
                let r = Frame::decode(&auth, &b);
                assert!(
                    r.is_err(),
                    "{auth:?}: byte {i} ^ {mask:#04x} accepted: {r:?}"
                );
            }
        }
    }
}

#[test]
fn another_key_or_mode_is_refused_as_unauthentic() {
    let f = Frame::setpoint(1, 2, 3, 0x0F, 10, 1.0);
    let other = Auth::mac(&[0x5b; KEY_LEN]);
    assert_eq!(
        Frame::decode(&other, &encoded(&key(), &f)),
        Err(FrameError::Tag)
    );
    // Plaintext frames on an authenticated link and the reverse.
    assert_eq!(
        Frame::decode(&key(), &encoded(&Auth::Plaintext, &f)),
        Err(FrameError::Tag)
    );
    assert_eq!(
        Frame::decode(&Auth::Plaintext, &encoded(&key(), &f)),
        Err(FrameError::Tag)
    );
}

/// A version 1 frame (84 bytes, CRC-32 at 80) as the old protocol wrote it.
fn v1_setpoint(seq: u64, tick: u64, word: u16, torque: f64) -> [u8; 84] {
    let mut b = [0u8; 84];
    b[0..4].copy_from_slice(&MAGIC.to_le_bytes());
    b[4] = 1;
    b[5] = 1;
    b[6..8].copy_from_slice(&word.to_le_bytes());
    b[8..16].copy_from_slice(&seq.to_le_bytes());
    b[16..24].copy_from_slice(&tick.to_le_bytes());
    b[40] = 10;
    b[48..56].copy_from_slice(&torque.to_le_bytes());
    let crc = crc32(&b[..80]);
    b[80..].copy_from_slice(&crc.to_le_bytes());
    b
}

#[test]
fn wrong_lengths_and_versions_are_rejected() {
    let auth = key();
    let good = encoded(&auth, &Frame::setpoint(1, 1, 1, 0x0F, 10, 1.0));
    for n in 0..FRAME_LEN {
        assert_eq!(Frame::decode(&auth, &good[..n]), Err(FrameError::Length(n)));
    }
    let mut long = good.to_vec();
    long.push(0);
    assert_eq!(
        Frame::decode(&auth, &long),
        Err(FrameError::Length(FRAME_LEN + 1))
    );
    // A version 1 frame with a valid CRC: refused by its length; padded, by its version.
    let v1 = v1_setpoint(1, 400, 0x0F, 1e6);
    assert_eq!(Frame::decode(&auth, &v1), Err(FrameError::Length(84)));
    let mut padded = [0u8; FRAME_LEN];
    padded[..84].copy_from_slice(&v1);
    assert_eq!(Frame::decode(&auth, &padded), Err(FrameError::Version(1)));
    let mut kind = good;
    kind[5] = 9;
    assert_eq!(Frame::decode(&auth, &kind), Err(FrameError::Kind(9)));
    assert!(!FrameError::Tag.malformed() && FrameError::Kind(9).malformed());
}

proptest! {
    #[test]
    fn round_trip(f in frame_strategy(), plain in any::<bool>()) {
        let auth = if plain { Auth::Plaintext } else { key() };
        let d = Frame::decode(&auth, &encoded(&auth, &f)).expect("a fresh frame decodes");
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
        let auth = key();
        let mut b = encoded(&auth, &f);
        for (i, mask) in &hits {
            b[*i] ^= mask;
        }
        prop_assert!(Frame::decode(&auth, &b).is_err(), "corruption {:?} accepted", hits);
    }

    #[test]
    fn random_datagrams_never_decode(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        prop_assert!(Frame::decode(&key(), &bytes).is_err());
    }
}
