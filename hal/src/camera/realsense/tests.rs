//! The recording reader on bags written here: every compression, the
//! librealsense layout, bad input of every kind, and fuzzing.

use std::io::Cursor;

use proptest::prelude::*;

use super::bag::Compression;
use super::recording::{BagError, Recording};
use super::testbag::{Frame, Layout, librealsense_bag};

fn frames(layout: &Layout, numbers: &[u32]) -> Vec<Frame> {
    let n = (layout.width * layout.height) as usize;
    numbers
        .iter()
        .enumerate()
        .map(|(i, &number)| Frame {
            number,
            stamp_ns: 1_000_000_000 + i as u64 * 33_333_333,
            z16: (0..n).map(|p| ((p * 37 + i * 11) % 9000) as u16).collect(),
        })
        .collect()
}

fn open(bytes: Vec<u8>) -> Result<Recording<Cursor<Vec<u8>>>, BagError> {
    Recording::from_reader("test.bag", Cursor::new(bytes))
}

#[test]
fn every_compression_reads_back_every_pixel_number_and_timestamp() {
    let layout = Layout::default();
    let written = frames(&layout, &[5, 6, 9]);
    for compression in [Compression::None, Compression::Lz4, Compression::Bz2] {
        let mut r = open(librealsense_bag(&layout, &written, compression)).unwrap();
        assert_eq!(r.file_version, 4);
        assert_eq!(r.device("Serial Number"), Some("f0000001"));
        assert_eq!(r.stream.sensor_name.as_deref(), Some("L500 Depth Sensor"));
        assert_eq!(r.stream.fps, 30);
        assert_eq!(r.stream.depth_scale_m, 0.00025);
        let i = r.stream.intrinsics;
        assert_eq!((i.width_px, i.height_px), (8, 6));
        assert_eq!(
            (i.fx_px, i.ppx_px, i.fy_px, i.ppy_px),
            (6.5, 3.5, 6.25, 2.5)
        );
        assert_eq!(i.model, super::Distortion::BrownConrady);
        assert_eq!(r.frames.len(), 3);
        assert_eq!(r.dropped_frames(), 2, "9 follows 6");
        let mut z = Vec::new();
        for (k, w) in written.iter().enumerate() {
            let f = r.read_depth(k, &mut z).unwrap();
            assert_eq!(f.number, u64::from(w.number));
            let expected =
                (w.stamp_ns / 1_000_000_000) as f64 + 1e-9 * (w.stamp_ns % 1_000_000_000) as f64;
            assert_eq!(f.timestamp_ms, expected * 1000.0);
            assert_eq!(z, w.z16, "{compression:?} frame {k}");
        }
        // Out of order reads go back to an earlier chunk.
        r.read_depth(0, &mut z).unwrap();
        assert_eq!(z, written[0].z16);
        assert!(r.read_depth(3, &mut z).is_err());
    }
}

fn error_of(bytes: Vec<u8>) -> String {
    match open(bytes) {
        Ok(_) => panic!("read a bad bag"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_input_names_the_file_and_the_offset() {
    let layout = Layout::default();
    let good = librealsense_bag(&layout, &frames(&layout, &[1, 2, 3]), Compression::Lz4);

    assert_eq!(
        error_of(b"P6\n640 480\n255\n".repeat(4)),
        "test.bag: byte 0: not a ROS bag 2.0 file: it starts with \"P6\\n640 480\\n25\""
    );
    assert!(error_of(b"#ROSBAG V1.2\nxxxxxxxx".to_vec()).contains("another version"));
    assert!(error_of(b"#RO".to_vec()).contains("shorter than"));

    let cut = error_of(good[..good.len() - 100].to_vec());
    assert!(cut.starts_with("test.bag: byte "), "{cut}");
    assert!(cut.contains("truncated"), "{cut}");

    // A chunk whose lz4 data is damaged.
    let chunk_at = find(&good, b"compression=lz4").unwrap();
    let mut damaged = good.clone();
    for b in &mut damaged[chunk_at + 40..chunk_at + 60] {
        *b ^= 0x5a;
    }
    let e = error_of(damaged);
    assert!(e.contains("byte "), "{e}");

    // An unknown compression.
    let mut other = good.clone();
    other[chunk_at + 12..chunk_at + 15].copy_from_slice(b"zst");
    assert!(error_of(other).contains("\"zst\""));

    let no_depth = Layout {
        with_depth_stream: false,
        ..Layout::default()
    };
    let e = error_of(librealsense_bag(
        &no_depth,
        &frames(&layout, &[1]),
        Compression::None,
    ));
    assert_eq!(
        e,
        "test.bag: byte 0: no depth stream: the recording has no /device_0/sensor_N/Depth_M/info topic"
    );
    let no_scale = Layout {
        with_depth_units: false,
        ..Layout::default()
    };
    let e = error_of(librealsense_bag(
        &no_scale,
        &frames(&layout, &[1]),
        Compression::None,
    ));
    assert!(e.contains("no depth scale"), "{e}");
    let not_realsense = Layout {
        file_version: None,
        ..Layout::default()
    };
    let e = error_of(librealsense_bag(&not_realsense, &[], Compression::None));
    assert!(e.contains("no /file_version"), "{e}");
}

#[test]
fn an_index_that_does_not_match_its_chunk_is_refused() {
    let layout = Layout::default();
    let mut bytes = librealsense_bag(&layout, &frames(&layout, &[1, 2]), Compression::None);
    // The first index record's first entry's offset.
    let at = find(&bytes, b"op=\x04").unwrap();
    let header_len = u32::from_le_bytes(bytes[at - 8..at - 4].try_into().unwrap()) as usize;
    let entry = at - 4 + header_len + 4 + 8;
    bytes[entry] ^= 0x01;
    let e = error_of(bytes);
    assert!(e.contains("names no message"), "{e}");
}

#[test]
fn frames_play_in_time_order_however_they_are_chunked() {
    let layout = Layout::default();
    let written = frames(&layout, &[1, 2, 3, 4, 5, 6, 7]);
    for per_chunk in [1, 2, 3, 100] {
        let layout = Layout {
            per_chunk,
            ..Layout::default()
        };
        let bytes = librealsense_bag(&layout, &written, Compression::Bz2);
        let r = open(bytes).unwrap();
        let numbers: Vec<u64> = r.frames.iter().map(|f| f.number).collect();
        assert_eq!(numbers, [1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(r.dropped_frames(), 0);
    }
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

fn small_bag(compression: Compression) -> Vec<u8> {
    let layout = Layout {
        width: 4,
        height: 3,
        ..Layout::default()
    };
    librealsense_bag(&layout, &frames(&layout, &[1, 3]), compression)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// Any byte changed, any cut, any insertion: an error or a recording,
    /// never a panic; and an error always names the file and an offset
    /// inside it.
    #[test]
    fn damaged_bags_never_panic(
        which in 0usize..3,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in proptest::option::of(any::<prop::sample::Index>()),
    ) {
        let compression = [Compression::None, Compression::Lz4, Compression::Bz2][which];
        let mut bytes = small_bag(compression);
        for (at, v) in &edits {
            let i = at.index(bytes.len());
            bytes[i] = *v;
        }
        if let Some(c) = cut {
            bytes.truncate(c.index(bytes.len()));
        }
        let len = bytes.len() as u64;
        match open(bytes) {
            Ok(mut r) => {
                let mut z = Vec::new();
                for i in 0..r.frames.len() {
                    let _ = r.read_depth(i, &mut z);
                }
            }
            Err(e) => {
                prop_assert_eq!(e.file.as_str(), "test.bag");
                prop_assert!(e.offset.is_some_and(|o| o <= len), "{}", e);
            }
        }
    }

    /// Random bytes after the magic line.
    #[test]
    fn random_bytes_are_refused(tail in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut bytes = super::bag::MAGIC.to_vec();
        bytes.extend_from_slice(&tail);
        prop_assert!(open(bytes).is_err());
    }
}

/// A recording in a file of its own, removed when dropped.
struct TempBag(std::path::PathBuf);

impl TempBag {
    fn new(bytes: &[u8]) -> Self {
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let path = std::env::temp_dir().join(format!(
            "mavlaunch-bag-{}-{}.bag",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::write(&path, bytes).unwrap();
        Self(path)
    }
}

impl Drop for TempBag {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

#[tokio::test(start_paused = true)]
async fn the_bag_camera_serves_frames_in_order_then_ends() {
    use super::{BagCamera, Pace};
    use crate::device::DepthCamera;
    use tokio::time::{Duration, Instant};

    let layout = Layout::default();
    let written = frames(&layout, &[10, 11, 13, 14]);
    let file = TempBag::new(&librealsense_bag(&layout, &written, Compression::Lz4));
    for pace in [Pace::AsFastAsAsked, Pace::Recorded] {
        let mut cam = BagCamera::open(&file.0, (0.25, 9.0), pace).unwrap();
        assert_eq!(cam.intrinsics().fx_px, 6.5);
        assert_eq!(cam.range_m(), (0.25, 9.0));
        let start = Instant::now();
        let mut numbers = Vec::new();
        for _ in 0..4 {
            let f = cam.capture().await.unwrap();
            assert_eq!(f.points_in_camera.len(), 48);
            numbers.push(f.sequence);
        }
        assert_eq!(numbers, [10, 11, 13, 14]);
        assert_eq!(cam.frames_dropped(), 1, "12 is missing");
        let took = start.elapsed();
        match pace {
            Pace::AsFastAsAsked => assert_eq!(took, Duration::ZERO),
            // The frames are 33.3 ms apart: the fourth comes 100 ms after the first.
            Pace::Recorded => assert!(
                took >= Duration::from_millis(99) && took <= Duration::from_millis(101),
                "{took:?}"
            ),
        }
        let end = cam.capture().await.unwrap_err();
        assert_eq!(end.kind(), crate::ErrorKind::Disconnected);
        assert!(
            end.to_string().contains("ended after its 4 frames"),
            "{end}"
        );
    }
    // Pixel 1 of frame 0 is 37 units of 0.25 mm: short of the range, NaN;
    // in range, the shared conversion.
    let mut cam = BagCamera::open(&file.0, (0.0, 9.0), Pace::AsFastAsAsked).unwrap();
    let f = cam.capture().await.unwrap();
    let p = f.points_in_camera.points[1];
    let z = 37.0f32 * 0.00025;
    assert_eq!(
        p,
        nalgebra::Point3::new(z * ((1.0 - 3.5) / 6.5), z * ((0.0 - 2.5) / 6.25), z)
    );
    assert!(
        f.points_in_camera.points[0].z.is_nan(),
        "a zero is no return"
    );

    let missing = BagCamera::open("/nonexistent/x.bag", (0.25, 9.0), Pace::Recorded).unwrap_err();
    assert!(
        missing
            .to_string()
            .starts_with("/nonexistent/x.bag: cannot open"),
        "{missing}"
    );
}
