//! Record framing: encoding one record and scanning a journal's bytes.
//!
//! A record is a 16-byte header followed by its payload:
//!
//! | bytes  | field                                              |
//! |--------|----------------------------------------------------|
//! | 0..2   | magic `0xA7 0x4A`                                  |
//! | 2      | format version, `1`                                |
//! | 3      | flags, `0` (reserved)                              |
//! | 4..8   | payload length in bytes, u32 little-endian         |
//! | 8..12  | CRC-32 (IEEE) of the payload, u32 little-endian    |
//! | 12..16 | CRC-32 (IEEE) of bytes 0..12, u32 little-endian    |
//!
//! The payload is one JSON object (UTF-8) carrying `seq` (0, 1, 2, … in
//! file order) and `wall_ms` (unix milliseconds when it was appended).
//!
//! The header has its own CRC so that a damaged length is never trusted:
//! without it a flipped bit in a length field in the middle of the file
//! could point past the end and pass for a torn tail.

use serde_json::Value;

/// The first two bytes of every record.
pub const MAGIC: [u8; 2] = [0xA7, 0x4A];
/// The format version this code writes and reads.
pub const VERSION: u8 = 1;
/// Header length in bytes.
pub const HEADER_LEN_BYTES: usize = 16;
/// The largest payload accepted (a record is a few hundred bytes; anything
/// near this is damage, and refusing it bounds allocation).
pub const MAX_PAYLOAD_BYTES: u32 = 16 * 1024 * 1024;

/// The whole framed record for `payload`, or `None` if it is too large.
pub fn encode(payload: &[u8]) -> Option<Vec<u8>> {
    let len = u32::try_from(payload.len())
        .ok()
        .filter(|&l| l <= MAX_PAYLOAD_BYTES)?;
    let mut out = Vec::with_capacity(HEADER_LEN_BYTES + payload.len());
    out.extend_from_slice(&MAGIC);
    out.push(VERSION);
    out.push(0);
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    let header_crc = crc32fast::hash(&out[..12]);
    out.extend_from_slice(&header_crc.to_le_bytes());
    out.extend_from_slice(payload);
    Some(out)
}

/// Why the bytes at an offset are not a good record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Damage {
    #[error("fewer than {HEADER_LEN_BYTES} bytes left for a header")]
    ShortHeader,
    #[error("no record magic")]
    BadMagic,
    #[error("header checksum mismatch")]
    HeaderCrc,
    #[error("unsupported format version {0}")]
    Version(u8),
    #[error("unknown header flags {0:#04x}")]
    Flags(u8),
    #[error("payload length {0} bytes over the limit")]
    TooLong(u32),
    #[error("payload of {0} bytes runs past the end of the file")]
    PastEof(u32),
    #[error("payload checksum mismatch")]
    PayloadCrc,
    #[error("payload is not a JSON object")]
    NotJson,
    #[error("sequence number {found:?} where {expected} was due")]
    Sequence { expected: u64, found: Option<u64> },
}

/// One good record and where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    pub offset_bytes: u64,
    pub value: Value,
}

/// How the scan ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// Every byte belongs to a good record.
    Clean,
    /// The bytes from `offset_bytes` to the end are damaged and no good
    /// record starts anywhere after `offset_bytes`: an interrupted append.
    /// The records before it are all there is; the tail can be cut off.
    Torn { offset_bytes: u64, damage: Damage },
    /// The record at `offset_bytes` is damaged, yet a good record starts
    /// after it: the file was damaged, not torn. Never repaired
    /// automatically: cutting would throw away good records.
    Corrupt { offset_bytes: u64, damage: Damage },
}

/// A journal's bytes, read.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// The good records before the first damage, in order.
    pub records: Vec<Record>,
    pub ending: Ending,
    /// The length of the good prefix in bytes (where a torn tail starts).
    pub good_len_bytes: u64,
    pub file_len_bytes: u64,
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&bytes[at..at + 4]);
    u32::from_le_bytes(b)
}

/// The record framed at the start of `bytes`: its payload and its total
/// length, or why it is not one. Checks only the framing.
fn frame_at(bytes: &[u8]) -> Result<(&[u8], usize), Damage> {
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        // Fewer than two bytes that match the magic so far are an
        // interrupted header, not foreign bytes.
        if bytes.len() < MAGIC.len() && MAGIC.starts_with(bytes) {
            return Err(Damage::ShortHeader);
        }
        return Err(Damage::BadMagic);
    }
    if bytes.len() < HEADER_LEN_BYTES {
        return Err(Damage::ShortHeader);
    }
    if crc32fast::hash(&bytes[..12]) != u32_at(bytes, 12) {
        return Err(Damage::HeaderCrc);
    }
    if bytes[2] != VERSION {
        return Err(Damage::Version(bytes[2]));
    }
    if bytes[3] != 0 {
        return Err(Damage::Flags(bytes[3]));
    }
    let len = u32_at(bytes, 4);
    if len > MAX_PAYLOAD_BYTES {
        return Err(Damage::TooLong(len));
    }
    let end = HEADER_LEN_BYTES + len as usize;
    if end > bytes.len() {
        return Err(Damage::PastEof(len));
    }
    let payload = &bytes[HEADER_LEN_BYTES..end];
    if crc32fast::hash(payload) != u32_at(bytes, 8) {
        return Err(Damage::PayloadCrc);
    }
    Ok((payload, end))
}

/// Whether a well-framed record (header and payload checksums good) starts
/// at any offset in `bytes`.
fn any_frame_in(bytes: &[u8]) -> bool {
    (0..bytes.len()).any(|i| bytes[i] == MAGIC[0] && frame_at(&bytes[i..]).is_ok())
}

/// Reads every record of a journal held in memory. Never panics.
///
/// The first damaged record ends the scan. It is a torn tail if no
/// well-framed record starts after its first byte (whatever the damage:
/// a short header, a length past the end, a checksum mismatch), and
/// corruption otherwise.
pub fn scan(bytes: &[u8]) -> Scan {
    let mut records = Vec::new();
    let mut at = 0usize;
    let file_len_bytes = bytes.len() as u64;
    let ending = loop {
        if at == bytes.len() {
            break Ending::Clean;
        }
        let damage = match frame_at(&bytes[at..]) {
            Ok((payload, len)) => match check_payload(payload, records.len() as u64) {
                Ok(value) => {
                    records.push(Record {
                        offset_bytes: at as u64,
                        value,
                    });
                    at += len;
                    continue;
                }
                Err(d) => d,
            },
            Err(d) => d,
        };
        let offset_bytes = at as u64;
        break if any_frame_in(&bytes[at + 1..]) {
            Ending::Corrupt {
                offset_bytes,
                damage,
            }
        } else {
            Ending::Torn {
                offset_bytes,
                damage,
            }
        };
    };
    Scan {
        records,
        ending,
        good_len_bytes: at as u64,
        file_len_bytes,
    }
}

/// A payload whose checksum matched: a JSON object with the due `seq`.
fn check_payload(payload: &[u8], expected: u64) -> Result<Value, Damage> {
    let value: Value = serde_json::from_slice(payload).map_err(|_| Damage::NotJson)?;
    if !value.is_object() {
        return Err(Damage::NotJson);
    }
    let found = value.get("seq").and_then(Value::as_u64);
    if found != Some(expected) {
        return Err(Damage::Sequence { expected, found });
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use serde_json::json;

    fn record(seq: u64, filler: &str) -> Vec<u8> {
        let v = json!({"seq": seq, "wall_ms": 1_700_000_000_000u64 + seq, "kind": "note",
            "message": filler, "data": null});
        encode(&serde_json::to_vec(&v).unwrap()).unwrap()
    }

    /// A journal of `n` records with varied lengths, and each record's offset.
    fn journal(n: usize) -> (Vec<u8>, Vec<usize>) {
        let mut bytes = Vec::new();
        let mut offsets = Vec::new();
        for i in 0..n {
            offsets.push(bytes.len());
            bytes.extend(record(i as u64, &"x".repeat(i * 7 % 40)));
        }
        (bytes, offsets)
    }

    #[test]
    fn round_trip() {
        let (bytes, offsets) = journal(5);
        let s = scan(&bytes);
        assert_eq!(s.ending, Ending::Clean);
        assert_eq!(s.records.len(), 5);
        for (i, r) in s.records.iter().enumerate() {
            assert_eq!(r.offset_bytes, offsets[i] as u64);
            assert_eq!(r.value["seq"], i as u64);
        }
        assert_eq!(s.good_len_bytes, bytes.len() as u64);
    }

    #[test]
    fn header_layout() {
        let framed = encode(b"{}").unwrap();
        assert_eq!(&framed[..4], &[0xA7, 0x4A, 1, 0]);
        assert_eq!(&framed[4..8], &2u32.to_le_bytes());
        assert_eq!(&framed[8..12], &crc32fast::hash(b"{}").to_le_bytes());
        assert_eq!(framed.len(), HEADER_LEN_BYTES + 2);
    }

    #[test]
    fn empty_is_clean() {
        let s = scan(&[]);
        assert_eq!(s.ending, Ending::Clean);
        assert!(s.records.is_empty());
    }

    #[test]
    fn foreign_bytes_are_a_torn_tail_at_zero() {
        let s = scan(b"hello, not a journal\n");
        assert_eq!(
            s.ending,
            Ending::Torn {
                offset_bytes: 0,
                damage: Damage::BadMagic
            }
        );
    }

    #[test]
    fn a_wrong_sequence_is_damage() {
        let mut bytes = record(0, "a");
        bytes.extend(record(2, "b"));
        let s = scan(&bytes);
        assert_eq!(s.records.len(), 1);
        assert!(matches!(
            s.ending,
            Ending::Torn {
                damage: Damage::Sequence {
                    expected: 1,
                    found: Some(2)
                },
                ..
            }
        ));
    }

    #[test]
    fn a_damaged_middle_record_is_corruption_at_its_offset() {
        let (mut bytes, offsets) = journal(4);
        bytes[offsets[1] + HEADER_LEN_BYTES + 3] ^= 0x10;
        let s = scan(&bytes);
        assert_eq!(
            s.ending,
            Ending::Corrupt {
                offset_bytes: offsets[1] as u64,
                damage: Damage::PayloadCrc
            }
        );
        assert_eq!(s.records.len(), 1);
    }

    #[test]
    fn a_length_past_the_end_in_the_middle_is_corruption() {
        let (mut bytes, offsets) = journal(3);
        // A bad length with a header checksum to match: still followed by
        // good records, so not a torn tail.
        let at = offsets[1];
        bytes[at + 4..at + 8].copy_from_slice(&9_999u32.to_le_bytes());
        let crc = crc32fast::hash(&bytes[at..at + 12]);
        bytes[at + 12..at + 16].copy_from_slice(&crc.to_le_bytes());
        assert!(matches!(
            scan(&bytes).ending,
            Ending::Corrupt { offset_bytes, damage: Damage::PastEof(9_999) } if offset_bytes == at as u64
        ));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Every cut is a clean end at a record boundary or a torn tail at
        /// the last boundary before it, with exactly the complete records.
        #[test]
        fn every_truncation_is_a_torn_tail(n in 1usize..40, cut_frac in 0.0f64..=1.0) {
            let (bytes, offsets) = journal(n);
            let cut = ((bytes.len() as f64) * cut_frac) as usize;
            let s = scan(&bytes[..cut]);
            let complete = offsets.iter().skip(1).chain(std::iter::once(&bytes.len()))
                .filter(|&&end| end <= cut).count();
            prop_assert_eq!(s.records.len(), complete);
            let boundary = if complete == 0 { 0 } else if complete == n { bytes.len() } else { offsets[complete] };
            prop_assert_eq!(s.good_len_bytes, boundary as u64);
            if cut == boundary {
                prop_assert_eq!(s.ending, Ending::Clean);
            } else {
                let torn = matches!(s.ending, Ending::Torn { offset_bytes, .. } if offset_bytes == boundary as u64);
                prop_assert!(torn, "{:?}", s.ending);
            }
        }

        /// Every flipped bit is caught: a torn tail in the last record,
        /// corruption at the damaged record's offset anywhere else.
        #[test]
        fn every_bit_flip_is_detected(n in 2usize..40, pos_frac in 0.0f64..1.0, bit in 0u8..8) {
            let (mut bytes, offsets) = journal(n);
            let pos = (((bytes.len() as f64) * pos_frac) as usize).min(bytes.len() - 1);
            bytes[pos] ^= 1 << bit;
            let s = scan(&bytes);
            let k = offsets.iter().rposition(|&o| o <= pos).unwrap();
            prop_assert_eq!(s.records.len(), k);
            if k == n - 1 {
                let torn = matches!(s.ending, Ending::Torn { offset_bytes, .. } if offset_bytes == offsets[k] as u64);
                prop_assert!(torn, "{:?}", s.ending);
            } else {
                let corrupt = matches!(s.ending, Ending::Corrupt { offset_bytes, .. } if offset_bytes == offsets[k] as u64);
                prop_assert!(corrupt, "{:?}", s.ending);
            }
        }

        /// Arbitrary bytes never panic the scanner.
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let s = scan(&bytes);
            prop_assert!(s.good_len_bytes <= bytes.len() as u64);
        }
    }
}
