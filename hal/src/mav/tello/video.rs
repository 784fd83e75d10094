//! Counting coded pictures in an H.264 Annex B byte stream as it arrives.
//!
//! The Tello sends its camera as a raw H.264 byte stream (Annex B: NAL
//! units after `00 00 01` or `00 00 00 01` start codes) cut into UDP
//! datagrams of at most 1460 bytes, with no regard for NAL boundaries. A
//! picture starts with a slice NAL unit (type 1, non-IDR, or 5, IDR)
//! whose `first_mb_in_slice` is 0; that field is the first Exp-Golomb
//! code of the slice header, and 0 is coded as the single bit `1`, so the
//! byte after the one-byte NAL header has its top bit set.
//!
//! [`FrameCounter`] keeps its state between calls, so start codes and
//! headers split across datagrams are counted once.

/// Counts pictures in a byte stream fed in arbitrary pieces.
#[derive(Debug, Clone, Default)]
pub struct FrameCounter {
    /// Consecutive zero bytes just seen (capped at 3).
    zeros: u8,
    expect: Expect,
    frames: u64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
enum Expect {
    /// Inside a NAL unit's payload (or before the first start code).
    #[default]
    Payload,
    /// The next byte is a NAL header.
    Header,
    /// The next byte starts a slice header.
    SliceHeader,
}

impl FrameCounter {
    pub fn new() -> Self {
        Self::default()
    }

    /// Pictures counted so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Feeds the next piece of the stream.
    pub fn feed(&mut self, bytes: &[u8]) {
        for &b in bytes {
            match self.expect {
                Expect::Header => {
                    let nal_type = b & 0x1f;
                    self.expect = if nal_type == 1 || nal_type == 5 {
                        Expect::SliceHeader
                    } else {
                        Expect::Payload
                    };
                }
                Expect::SliceHeader => {
                    if b & 0x80 != 0 {
                        self.frames += 1;
                    }
                    self.expect = Expect::Payload;
                }
                Expect::Payload => {}
            }
            if b == 0 {
                self.zeros = (self.zeros + 1).min(3);
            } else {
                if b == 1 && self.zeros >= 2 {
                    self.expect = Expect::Header;
                }
                self.zeros = 0;
            }
        }
    }

    /// Pictures in a whole stream.
    pub fn count(bytes: &[u8]) -> u64 {
        let mut counter = Self::new();
        counter.feed(bytes);
        counter.frames
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CLIP: &[u8] = include_bytes!("../../../fixtures/tello-clip.h264");

    #[test]
    fn counts_the_fixtures_twenty_pictures() {
        assert_eq!(FrameCounter::count(CLIP), 20);
    }

    #[test]
    fn counts_the_same_however_the_stream_is_cut() {
        for chunk in [1, 2, 3, 5, 7, 1460] {
            let mut counter = FrameCounter::new();
            for piece in CLIP.chunks(chunk) {
                counter.feed(piece);
            }
            assert_eq!(counter.frames(), 20, "chunks of {chunk}");
        }
    }

    #[test]
    fn counts_only_first_slices_of_pictures() {
        // SPS, IDR first slice, a second slice of the same picture
        // (first_mb_in_slice != 0: top bit clear), a non-IDR first slice.
        let stream = [
            0, 0, 0, 1, 0x67, 0x42, 0, 0, 1, 0x65, 0x88, 0x10, 0, 0, 1, 0x65, 0x40, 0x20, 0, 0, 1,
            0x41, 0x9a, 0x00,
        ];
        assert_eq!(FrameCounter::count(&stream), 2);
        assert_eq!(FrameCounter::count(&[]), 0);
        assert_eq!(FrameCounter::count(&[0, 0, 1]), 0);
    }
}
