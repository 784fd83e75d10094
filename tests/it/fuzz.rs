//! Fuzz targets, one per parser of outside input, as proptest properties
//! (so they run, bounded, in `cargo test`: 2048 cases each;
//! `PROPTEST_CASES=100000 cargo test --test it fuzz::` runs longer). Each starts from valid inputs (the missions in
//! `missions/`, a written `.bt`, a journal, request lines, a scan log)
//! and mutates them, besides arbitrary bytes: mutations of a valid input
//! reach far deeper into a parser than noise does.
//!
//! Elsewhere: configuration text from fragments (`config.rs`), journal
//! frames (`src/journal/frame.rs`), the Tello state string
//! (`hal/src/mav/tello/state_tests.rs`), ROS bags (`hal/src/camera/realsense/tests.rs`),
//! URCap lines (`hal/src/gripper/robotiq/urcap.rs`).

use std::path::{Path, PathBuf};

use mavlaunch::config::{Format, carrier_from_str, mission_from_str, scene_from_str};
use mavlaunch::daemon::protocol::{self, Request};
use mavlaunch::journal::frame;
use mavlaunch::map::{OccupancyMap, ScanLogError, read_bt, read_scan_log, write_bt};
use nalgebra::Point3;
use proptest::prelude::*;

/// One edit of a byte string: at a position (modulo its length), replace
/// a byte, insert one, delete one, or duplicate a run.
#[derive(Debug, Clone)]
enum Edit {
    Replace(usize, u8),
    Insert(usize, u8),
    Delete(usize),
    Repeat(usize, usize, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    // Bytes a parser cares about, as often as any.
    let byte = prop_oneof![
        any::<u8>(),
        proptest::sample::select(b"\n\r\t \"'#&*!:-[]{},.=0123456789eE+nai\\\x00\xff".to_vec()),
    ];
    prop_oneof![
        (any::<usize>(), byte.clone()).prop_map(|(at, b)| Edit::Replace(at, b)),
        (any::<usize>(), byte).prop_map(|(at, b)| Edit::Insert(at, b)),
        any::<usize>().prop_map(Edit::Delete),
        (any::<usize>(), 1..64usize, 1..20usize).prop_map(|(at, len, n)| Edit::Repeat(at, len, n)),
    ]
}

fn apply(bytes: &mut Vec<u8>, edits: &[Edit]) {
    for e in edits {
        let n = bytes.len().max(1);
        match *e {
            Edit::Replace(at, b) if !bytes.is_empty() => bytes[at % n] = b,
            Edit::Insert(at, b) => bytes.insert(at % (bytes.len() + 1), b),
            Edit::Delete(at) if !bytes.is_empty() => {
                bytes.remove(at % n);
            }
            Edit::Repeat(at, len, times) if !bytes.is_empty() => {
                let start = at % n;
                let end = (start + len).min(bytes.len());
                let run = bytes[start..end].to_vec();
                for _ in 0..times {
                    bytes.splice(end..end, run.iter().copied());
                }
            }
            _ => {}
        }
    }
}

fn config_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            config_files(&path, out);
        } else if Format::from_path(&path).is_some() {
            out.push(path);
        }
    }
}

/// The example files: (format, text).
fn seeds() -> Vec<(Format, String)> {
    let mut files = Vec::new();
    config_files(Path::new("missions"), &mut files);
    assert!(files.len() >= 4, "{files:?}");
    files
        .iter()
        .map(|p| {
            (
                Format::from_path(p).unwrap(),
                std::fs::read_to_string(p).unwrap(),
            )
        })
        .collect()
}

/// Every error is located inside the text (a line at most one past its
/// last break) and names the file.
fn check_config(text: &str, format: Format) {
    // YAML counts a lone carriage return as a line break too.
    let breaks = text.matches('\n').count() + text.matches('\r').count();
    let lines = breaks + 1;
    let results = [
        mission_from_str(text, "fuzz", format).map(|_| ()),
        carrier_from_str(text, "fuzz", format).map(|_| ()),
        scene_from_str(text, "fuzz", format).map(|_| ()),
    ];
    for errors in results.into_iter().filter_map(Result::err) {
        for e in errors.iter() {
            assert!(e.to_string().starts_with("fuzz"), "{e}");
            if let Some(at) = e.location {
                assert!(at.line >= 1 && at.line <= lines, "{e} in {lines} lines");
                assert!(at.column >= 1, "{e}");
            }
        }
    }
}

/// A small map of two scans, written as `.bt`.
fn bt_seed() -> Vec<u8> {
    let mut map = OccupancyMap::new(0.1).unwrap();
    let points: Vec<Point3<f32>> = (0..40)
        .map(|i| Point3::new(1.0 + 0.05 * (i % 7) as f32, 0.1 * (i / 7) as f32, 0.3))
        .collect();
    map.insert_point_cloud(&points, Point3::origin(), None);
    map.insert_point_cloud(&points[..10], Point3::new(0.0, 0.5, 0.0), Some(2.0));
    let mut bytes = Vec::new();
    write_bt(&map, &mut bytes).unwrap();
    bytes
}

const SCAN_LOG: &str =
    "# two scans\nNODE 0 0 0 0 0 0\n1 0 0\n0.5 0.25 -1\nNODE 1 2 3 0.1 0.2 0.3\n1e-3 2 3\n 9 9 9\n";

fn request_lines() -> Vec<String> {
    [
        Request::Status,
        Request::Watch,
        Request::Start {
            mission: "/srv/missions/lab-mockup.toml".into(),
        },
        Request::Abort {
            reason: "operator request".into(),
        },
        Request::Pause,
        Request::Resume,
        Request::Confirm {
            what: None,
            custody: None,
        },
    ]
    .iter()
    .map(Request::to_line)
    .collect()
}

/// Any line parses to a request that survives a round trip, or to an
/// error; never a panic.
fn check_request_line(line: &[u8]) {
    let (_, parsed) = protocol::parse(line);
    if let Ok(request) = parsed {
        let (_, again) = protocol::parse(request.to_line().trim_end().as_bytes());
        assert_eq!(again, Ok(request));
    }
}

/// Errors of a scan log name a line of it and a column on that line.
fn check_scan_log(text: &str) {
    match read_scan_log(text) {
        Ok(scans) => assert!(!scans.is_empty()),
        Err(ScanLogError::Line { line, column, .. }) => {
            let lines: Vec<&str> = text.split('\n').collect();
            assert!(line >= 1 && line <= lines.len(), "line {line}");
            let width = lines[line - 1].chars().count();
            assert!(
                column >= 1 && column <= width + 1,
                "column {column} of {width}"
            );
        }
        Err(ScanLogError::NoScans) => {}
    }
}

/// 2048 cases a target (a second or two each on two cores), or
/// `PROPTEST_CASES`.
fn cases() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2048);
    ProptestConfig::with_cases(cases)
}

proptest! {
    #![proptest_config(cases())]

    /// Mission, carrier and scene files, YAML and TOML, mutated.
    #[test]
    fn config_files_mutated(seed in any::<proptest::sample::Index>(),
                            edits in proptest::collection::vec(edit(), 1..12)) {
        let seeds = seeds();
        let (format, text) = &seeds[seed.index(seeds.len())];
        let mut bytes = text.clone().into_bytes();
        apply(&mut bytes, &edits);
        check_config(&String::from_utf8_lossy(&bytes), *format);
    }

    /// YAML built from anchors, aliases and collections: bounded however
    /// they nest (the budgets refuse, the parser never panics).
    #[test]
    fn yaml_anchors_and_aliases(pieces in proptest::collection::vec(proptest::sample::select(vec![
        "a: &a [1, 2, 3]\n", "b: &b {x: *a, y: *a}\n", "c: [*b, *b, *b, *b]\n",
        "d: &d [*c, *c, *c, *c, *c]\n", "e: [*d, *d, *d, *d, *d, *d]\n",
        "s: &s \"xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx\"\n", "t: [*s, *s, *s, *s]\n",
        "- *a\n", "? *s\n", ": *s\n", "&z\n", "*z\n", "[", "]", "{", "}", ",",
    ]), 0..40)) {
        check_config(&pieces.concat(), Format::Yaml);
    }

    /// The socket's request lines: valid ones mutated, and arbitrary bytes.
    #[test]
    fn request_lines_mutated(which in any::<proptest::sample::Index>(),
                             edits in proptest::collection::vec(edit(), 1..8)) {
        let lines = request_lines();
        let mut bytes = lines[which.index(lines.len())].trim_end().as_bytes().to_vec();
        apply(&mut bytes, &edits);
        check_request_line(&bytes);
    }

    #[test]
    fn request_lines_arbitrary(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        check_request_line(&bytes);
    }

    /// Scan logs, mutated and arbitrary.
    #[test]
    fn scan_logs_mutated(edits in proptest::collection::vec(edit(), 1..16)) {
        let mut bytes = SCAN_LOG.as_bytes().to_vec();
        apply(&mut bytes, &edits);
        check_scan_log(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn scan_logs_arbitrary(text in any::<String>()) {
        check_scan_log(&text);
    }

    /// `.bt` maps: a written one mutated (header and tree), within a
    /// voxel budget.
    #[test]
    fn bt_maps_mutated(edits in proptest::collection::vec(edit(), 1..10)) {
        let mut bytes = bt_seed();
        apply(&mut bytes, &edits);
        if let Ok(map) = read_bt(&bytes, 1 << 16) {
            let counts = map.counts();
            prop_assert!(counts.occupied + counts.free <= 1 << 16);
        }
    }

    /// Journals: a run of records mutated; the scan never reads past the
    /// damage nor more records than there were bytes for.
    #[test]
    fn journals_mutated(edits in proptest::collection::vec(edit(), 1..10)) {
        let mut bytes = Vec::new();
        for i in 0..6 {
            let record = serde_json::json!({"seq": i, "wall_ms": 1_700_000_000_000u64 + i,
                "type": "event", "event": {"kind": "note", "message": format!("record {i}")}});
            bytes.extend(frame::encode(record.to_string().as_bytes()).unwrap());
        }
        apply(&mut bytes, &edits);
        let scan = frame::scan(&bytes);
        prop_assert!(scan.good_len_bytes <= bytes.len() as u64);
        prop_assert_eq!(scan.file_len_bytes, bytes.len() as u64);
        prop_assert!(scan.records.len() <= 6 + bytes.len() / 8);
    }
}
