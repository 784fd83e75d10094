//! The MAV's H.264 Annex B stream, as it arrives in pieces, cut into
//! access units: Foxglove's `CompressedVideo` holds one per message.
//!
//! A new access unit starts at an access unit delimiter (NAL type 9), at a
//! parameter set or SEI (6, 7, 8) that follows a picture's slices, or at a
//! slice (1, 5) whose `first_mb_in_slice` is 0 (the slice header's first
//! Exp-Golomb code; 0 is the single bit `1`) after a picture's slices.
//! The units, laid end to end, are the stream byte for byte.

/// Splits a byte stream fed in arbitrary pieces into access units.
#[derive(Debug, Default)]
pub struct AccessUnits {
    /// The stream not yet handed out: the current unit so far.
    pending: Vec<u8>,
    /// Where in `pending` the scan goes on.
    scanned: usize,
    /// Whether the current unit has a picture's slice yet.
    has_slice: bool,
}

/// Where each start code (`00 00 01`, the zeros before it included up to
/// one more) in `bytes[from..]` begins, with the index of its NAL header.
fn start_codes(bytes: &[u8], from: usize) -> Vec<(usize, usize)> {
    let mut found = Vec::new();
    let mut i = from;
    while i + 3 < bytes.len() {
        if bytes[i] == 0 && bytes[i + 1] == 0 && bytes[i + 2] == 1 {
            let begin = if i > 0 && bytes[i - 1] == 0 { i - 1 } else { i };
            found.push((begin, i + 3));
            i += 3;
        } else {
            i += 1;
        }
    }
    found
}

impl AccessUnits {
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds the next piece; returns the access units it completed.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Vec<u8>> {
        self.pending.extend_from_slice(bytes);
        let mut units = Vec::new();
        // A NAL header needs its byte and, for a slice, the next one.
        let codes = start_codes(&self.pending, self.scanned);
        let mut cut_at = None::<usize>;
        let mut resume = self.scanned;
        for (begin, header) in codes {
            if header + 1 >= self.pending.len() {
                break;
            }
            resume = header;
            let nal_type = self.pending[header] & 0x1f;
            let first_slice = matches!(nal_type, 1 | 5) && self.pending[header + 1] & 0x80 != 0;
            let starts_unit = nal_type == 9 || matches!(nal_type, 6..=8) || first_slice;
            if starts_unit && self.has_slice {
                let from = cut_at.unwrap_or(0);
                units.push(self.pending[from..begin].to_vec());
                cut_at = Some(begin);
                self.has_slice = false;
            }
            if matches!(nal_type, 1 | 5) {
                self.has_slice = true;
            }
        }
        if let Some(cut) = cut_at {
            self.pending.drain(..cut);
            resume -= cut;
        }
        self.scanned = resume;
        units
    }

    /// What remains at the end of the stream, as the last unit.
    pub fn finish(&mut self) -> Option<Vec<u8>> {
        self.scanned = 0;
        self.has_slice = false;
        (!self.pending.is_empty()).then(|| std::mem::take(&mut self.pending))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nal(kind: u8, first: bool) -> Vec<u8> {
        vec![
            0,
            0,
            0,
            1,
            kind,
            if first { 0x88 } else { 0x08 },
            0xAB,
            0xCD,
        ]
    }

    #[test]
    fn units_end_to_end_are_the_stream_whatever_the_pieces() {
        let mut stream = Vec::new();
        for _ in 0..3 {
            stream.extend(nal(0x67, false)); // SPS
            stream.extend(nal(0x68, false)); // PPS
            stream.extend(nal(0x65, true)); // IDR slice
            stream.extend(nal(0x41, true)); // a P picture
            stream.extend(nal(0x41, false)); // its second slice
        }
        for piece in [1, 2, 3, 5, 7, 1460] {
            let mut split = AccessUnits::new();
            let mut units = Vec::new();
            for chunk in stream.chunks(piece) {
                units.extend(split.feed(chunk));
            }
            units.extend(split.finish());
            assert_eq!(units.concat(), stream, "pieces of {piece}");
            // Two pictures per group: the IDR with its parameter sets, the P.
            assert_eq!(units.len(), 6, "pieces of {piece}");
            assert_eq!(
                units.iter().map(|u| hal_frames(u)).collect::<Vec<_>>(),
                vec![1; 6]
            );
        }
    }

    fn hal_frames(bytes: &[u8]) -> u64 {
        mavlaunch_hal::mav::tello::FrameCounter::count(bytes)
    }
}
