//! puj's serial valve frame and its acknowledgement (`docs/serial-protocol.md`), both sides:
//! the host encodes [`SetPoints`] and decodes [`Ack`]s; the board (or a test double) the reverse.
//!
//! All integers little-endian. Set-point frame, `10 + 2n` bytes:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 2 | sync `0xA5 0x5A` |
//! | 2 | 1 | type `0x01` |
//! | 3 | 2 | sequence number (u16, +1 per frame, wrapping) |
//! | 5 | 2 | vent timeout (ms): the board vents when no valid frame came for this long |
//! | 7 | 1 | channel count `n`, 1..=64 |
//! | 8 | 2n | set-points (u16, device units) |
//! | 8 + 2n | 2 | CRC-16/IBM-3740 of bytes 2 .. 8 + 2n |
//!
//! Acknowledgement, 8 bytes: sync, type `0x81`, the sequence number, a status byte
//! ([`status`] bits), CRC-16/IBM-3740 of bytes 2..6.

use crc::{CRC_16_IBM_3740, Crc};

/// CRC-16/IBM-3740 (a.k.a. CRC-16/CCITT-FALSE): polynomial 0x1021, initial value 0xFFFF, no
/// reflection, no final XOR; check value (of `"123456789"`) 0x29B1.
pub const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// The two sync bytes that start every frame.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// Type byte of a set-point frame.
pub const TYPE_SETPOINTS: u8 = 0x01;
/// Type byte of an acknowledgement.
pub const TYPE_ACK: u8 = 0x81;
/// Most channels in a frame.
pub const MAX_CHANNELS: usize = 64;
/// Length of an acknowledgement (bytes).
pub const ACK_LEN: usize = 8;

/// Bits of an acknowledgement's status byte.
pub mod status {
    /// Frames were missing since the previous one (a sequence gap); the frame was applied.
    pub const GAP: u8 = 0x01;
    /// The board's vent timeout fired since the previous frame; the frame was applied.
    pub const VENTED: u8 = 0x02;
    /// The frame was not applied: its channel count differs from the board's.
    pub const REJECTED: u8 = 0x04;
    /// The frame was not applied: its sequence number is not newer than the last applied.
    pub const STALE: u8 = 0x08;
}

/// Length of a set-point frame of `n` channels (bytes).
pub const fn setpoints_len(n: usize) -> usize {
    10 + 2 * n
}

/// A set-point frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetPoints {
    pub seq: u16,
    pub vent_timeout_ms: u16,
    pub values: Vec<u16>,
}

/// An acknowledgement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    pub seq: u16,
    pub status: u8,
}

/// Why bytes are not a frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("bad CRC: frame says {got:#06x}, bytes give {expected:#06x}")]
    Crc { got: u16, expected: u16 },
    #[error("unexpected frame type {0:#04x}")]
    Type(u8),
    #[error("channel count {0} outside 1..=64")]
    Channels(usize),
}

/// Appends the set-point frame of `values` (1..=64 of them) to `out`.
pub fn encode_setpoints(seq: u16, vent_timeout_ms: u16, values: &[u16], out: &mut Vec<u8>) {
    debug_assert!((1..=MAX_CHANNELS).contains(&values.len()));
    let start = out.len();
    out.extend_from_slice(&SYNC);
    out.push(TYPE_SETPOINTS);
    out.extend_from_slice(&seq.to_le_bytes());
    out.extend_from_slice(&vent_timeout_ms.to_le_bytes());
    out.push(values.len() as u8);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let crc = CRC16.checksum(&out[start + 2..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// Appends an acknowledgement to `out`.
pub fn encode_ack(ack: Ack, out: &mut Vec<u8>) {
    let start = out.len();
    out.extend_from_slice(&SYNC);
    out.push(TYPE_ACK);
    out.extend_from_slice(&ack.seq.to_le_bytes());
    out.push(ack.status);
    let crc = CRC16.checksum(&out[start + 2..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

fn crc_ok(body: &[u8], tail: &[u8]) -> Result<(), FrameError> {
    let got = u16::from_le_bytes([tail[0], tail[1]]);
    let expected = CRC16.checksum(body);
    if got == expected {
        Ok(())
    } else {
        Err(FrameError::Crc { got, expected })
    }
}

/// A frame found at the start of a byte stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Frame {
    SetPoints(SetPoints),
    Ack(Ack),
}

/// Looks for the next frame in `buf`: skips bytes before the first sync pair, returns
/// `(bytes consumed, Some(frame or error))`, or `(bytes skipped, None)` when the frame is not
/// complete yet. A bad frame consumes its sync bytes only, so the search resumes after them.
pub fn next_frame(buf: &[u8]) -> (usize, Option<Result<Frame, FrameError>>) {
    let Some(at) = buf.windows(2).position(|w| w == SYNC) else {
        // Keep a trailing first sync byte: its partner may still come.
        let keep = usize::from(buf.last() == Some(&SYNC[0]));
        return (buf.len() - keep, None);
    };
    let f = &buf[at..];
    if f.len() < 3 {
        return (at, None);
    }
    let bad = |e| (at + 2, Some(Err(e)));
    match f[2] {
        TYPE_ACK => {
            if f.len() < ACK_LEN {
                return (at, None);
            }
            if let Err(e) = crc_ok(&f[2..6], &f[6..8]) {
                return bad(e);
            }
            let ack = Ack {
                seq: u16::from_le_bytes([f[3], f[4]]),
                status: f[5],
            };
            (at + ACK_LEN, Some(Ok(Frame::Ack(ack))))
        }
        TYPE_SETPOINTS => {
            if f.len() < 8 {
                return (at, None);
            }
            let n = usize::from(f[7]);
            if n == 0 || n > MAX_CHANNELS {
                return bad(FrameError::Channels(n));
            }
            let len = setpoints_len(n);
            if f.len() < len {
                return (at, None);
            }
            if let Err(e) = crc_ok(&f[2..len - 2], &f[len - 2..len]) {
                return bad(e);
            }
            let values = f[8..len - 2]
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]))
                .collect();
            let sp = SetPoints {
                seq: u16::from_le_bytes([f[3], f[4]]),
                vent_timeout_ms: u16::from_le_bytes([f[5], f[6]]),
                values,
            };
            (at + len, Some(Ok(Frame::SetPoints(sp))))
        }
        t => bad(FrameError::Type(t)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

    #[test]
    fn crc_has_the_catalogued_check_value() {
        // The CRC catalogue's check value of CRC-16/IBM-3740 and two hand-computed values.
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
        assert_eq!(
            CRC16.checksum(b""),
            0xFFFF,
            "the initial value, no final XOR"
        );
        assert_eq!(CRC16.checksum(b"A"), 0xB915);
    }

    #[test]
    fn setpoint_frame_layout() {
        let mut out = Vec::new();
        encode_setpoints(0x0102, 250, &[1000, 0xBEEF], &mut out);
        assert_eq!(out.len(), setpoints_len(2));
        assert_eq!(
            &out[..12],
            &[
                0xA5, 0x5A, 0x01, 0x02, 0x01, 250, 0, 2, 0xE8, 0x03, 0xEF, 0xBE
            ]
        );
        let crc = CRC16.checksum(&out[2..12]);
        assert_eq!(&out[12..], &crc.to_le_bytes());
    }

    #[test]
    fn ack_layout() {
        let mut out = Vec::new();
        encode_ack(
            Ack {
                seq: 7,
                status: status::GAP,
            },
            &mut out,
        );
        assert_eq!(&out[..6], &[0xA5, 0x5A, 0x81, 7, 0, 1]);
        assert_eq!(out.len(), ACK_LEN);
    }

    #[test]
    fn frames_are_found_after_garbage_and_split_reads() {
        let mut s = vec![0x00, 0xA5, 0x13];
        encode_ack(Ack { seq: 9, status: 0 }, &mut s);
        encode_setpoints(10, 100, &[1, 2, 3], &mut s);
        let (used, f) = next_frame(&s);
        assert_eq!(f, Some(Ok(Frame::Ack(Ack { seq: 9, status: 0 }))));
        assert_eq!(used, 3 + ACK_LEN);
        let rest = &s[used..];
        for cut in 0..rest.len() {
            let (skip, f) = next_frame(&rest[..cut]);
            assert!(f.is_none() && skip == 0, "incomplete at {cut}");
        }
        let (used, f) = next_frame(rest);
        assert_eq!(used, rest.len());
        let Some(Ok(Frame::SetPoints(sp))) = f else {
            panic!("{f:?}")
        };
        assert_eq!(
            (sp.seq, sp.vent_timeout_ms, sp.values),
            (10, 100, vec![1, 2, 3])
        );
    }

    #[test]
    fn any_single_bit_flip_is_caught() {
        let mut runner = TestRunner::new_with_rng(
            Config::with_cases(3000),
            TestRng::from_seed(RngAlgorithm::ChaCha, &[3; 32]),
        );
        runner
            .run(
                &(
                    any::<u16>(),
                    any::<u16>(),
                    proptest::collection::vec(any::<u16>(), 1..=64),
                    any::<prop::sample::Index>(),
                ),
                |(seq, t, values, bit)| {
                    let mut f = Vec::new();
                    encode_setpoints(seq, t, &values, &mut f);
                    // Round trip.
                    let (used, got) = next_frame(&f);
                    prop_assert_eq!(used, f.len());
                    prop_assert_eq!(
                        got,
                        Some(Ok(Frame::SetPoints(SetPoints {
                            seq,
                            vent_timeout_ms: t,
                            values: values.clone()
                        })))
                    );
                    // Flip one bit after the sync bytes: never the same frame back.
                    let b = 16 + bit.index((f.len() - 2) * 8);
                    f[b / 8] ^= 1 << (b % 8);
                    let (_, got) = next_frame(&f);
                    let same = Frame::SetPoints(SetPoints {
                        seq,
                        vent_timeout_ms: t,
                        values,
                    });
                    prop_assert!(got.as_ref().is_none_or(|g| g.as_ref() != Ok(&same)));
                    if let Some(Ok(_)) = got {
                        prop_assert!(false, "a corrupted frame decoded: {got:?}");
                    }
                    Ok(())
                },
            )
            .unwrap();
    }
}
