use std::fs;
use std::sync::{Arc, Mutex};

use proptest::prelude::*;
use serde_json::json;

use super::*;

/// Records every flush; fails the nth file sync (counting from 1).
#[derive(Debug, Clone, Default)]
struct Recording {
    calls: Arc<Mutex<Vec<String>>>,
    fail_file_sync: Option<usize>,
}

impl Fsync for Recording {
    fn sync_file(&mut self, _file: &File) -> io::Result<()> {
        let mut calls = self.calls.lock().unwrap();
        calls.push("file".into());
        let n = calls.iter().filter(|c| *c == "file").count();
        if Some(n) == self.fail_file_sync {
            return Err(io::Error::other("simulated EIO"));
        }
        Ok(())
    }
    fn sync_dir(&mut self, dir: &Path) -> io::Result<()> {
        self.calls
            .lock()
            .unwrap()
            .push(format!("dir {}", dir.display()));
        Ok(())
    }
}

/// A run id in the format [`run_id`] makes.
const R1: &str = "000001-20240501T120000Z-r1";

fn event(i: u64) -> Value {
    json!({"t_s": i as f64 * 0.5, "state": "PickUp/Grasp", "kind": "note",
        "message": format!("record {i}"), "data": {"i": i}})
}

#[test]
fn create_layout_and_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let id = run_id(42, 1_700_000_000, "lab mock-up");
    assert_eq!(id, "000042-20231114T221320Z-lab_mock-up");
    let (mut j, path) = Journal::create(dir.path(), &id).unwrap();
    assert_eq!(path, dir.path().join("runs").join(&id).join("journal.mlj"));
    assert_eq!(path, journal_path(dir.path(), &id));
    for i in 0..10 {
        let d = if i % 3 == 0 {
            Durability::Sync
        } else {
            Durability::Buffered
        };
        assert_eq!(j.append(&event(i), d).unwrap(), i);
    }
    j.sync().unwrap();
    let records = read_records(&path).unwrap();
    assert_eq!(records.len(), 10);
    for (i, r) in records.iter().enumerate() {
        assert_eq!(r["seq"], i as u64);
        assert!(r["wall_ms"].as_u64().unwrap() > 1_600_000_000_000);
        assert_eq!(r["message"], format!("record {i}"));
        assert_eq!(r["data"]["i"], i as u64);
    }
    let report = verify(&path).unwrap();
    assert_eq!(report.records, 10);
    assert_eq!(report.torn, None);
}

#[test]
fn create_fsyncs_the_directories_and_sync_appends_fsync_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let rec = Recording::default();
    let calls = rec.calls.clone();
    let (mut j, path) = Journal::create_with_fsync(dir.path(), R1, Box::new(rec)).unwrap();
    let run_dir = path.parent().unwrap();
    assert_eq!(
        *calls.lock().unwrap(),
        [
            format!("dir {}", run_dir.display()),
            format!("dir {}", dir.path().join("runs").display()),
            format!("dir {}", dir.path().display()),
        ]
    );
    j.append(&event(0), Durability::Buffered).unwrap();
    assert_eq!(calls.lock().unwrap().len(), 3, "buffered does not fsync");
    j.append(&event(1), Durability::Sync).unwrap();
    assert_eq!(calls.lock().unwrap().last().unwrap(), "file");
}

#[test]
fn a_failed_fsync_poisons_the_journal_for_good() {
    let dir = tempfile::tempdir().unwrap();
    let rec = Recording {
        fail_file_sync: Some(2),
        ..Recording::default()
    };
    let calls = rec.calls.clone();
    let (mut j, path) = Journal::create_with_fsync(dir.path(), R1, Box::new(rec)).unwrap();
    j.append(&event(0), Durability::Sync).unwrap();
    let err = j.append(&event(1), Durability::Sync).unwrap_err();
    assert!(matches!(err, JournalError::Fsync { .. }), "{err}");
    assert!(j.poisoned().is_some());
    let syncs_then = calls.lock().unwrap().len();
    for d in [Durability::Buffered, Durability::Sync] {
        let err = j.append(&event(2), d).unwrap_err();
        assert!(matches!(err, JournalError::Poisoned { .. }), "{err}");
    }
    assert!(matches!(j.sync(), Err(JournalError::Poisoned { .. })));
    // Never retried: no fsync after the failed one.
    assert_eq!(calls.lock().unwrap().len(), syncs_then);
    // Nothing was written after the failure.
    assert_eq!(read_records(&path).unwrap().len(), 2);
}

#[test]
fn bad_records_are_refused_without_harm() {
    let dir = tempfile::tempdir().unwrap();
    let (mut j, path) = Journal::create(dir.path(), R1).unwrap();
    assert!(matches!(
        j.append(&json!([1, 2]), Durability::Sync),
        Err(JournalError::NotAnObject)
    ));
    assert!(matches!(
        j.append(&json!({"seq": 5}), Durability::Sync),
        Err(JournalError::ReservedField(f)) if f == "seq"
    ));
    assert_eq!(j.poisoned(), None);
    assert_eq!(j.append(&event(0), Durability::Sync).unwrap(), 0);
    assert_eq!(read_records(&path).unwrap().len(), 1);
}

#[test]
fn run_ids_are_checked_and_not_reused() {
    let dir = tempfile::tempdir().unwrap();
    for bad in [
        "",
        "..",
        ".hidden",
        "a/b",
        "a b",
        "a\\b",
        "r1",
        // The old format, without a sequence number.
        "20240501T120000Z-lab-mockup",
        // Too few digits, a needless leading zero, no digits.
        "00042-20240501T120000Z-m",
        "0000042-20240501T120000Z-m",
        "-20240501T120000Z-m",
        "00004x-20240501T120000Z-m",
        // A bad time, no mission, a bad mission.
        "000042-20240501120000Z-m",
        "000042-20240501T1200000-m",
        "000042-20240501T120000Z-",
        "000042-20240501T120000Z",
        "000042-20240501T120000Z-a.b",
        "000042-20240501T120000Z-../x",
        // Past u64.
        "99999999999999999999999-20240501T120000Z-m",
    ] {
        assert!(
            matches!(
                Journal::create(dir.path(), bad),
                Err(JournalError::InvalidRunId(_))
            ),
            "{bad:?}"
        );
        assert_eq!(run_seq(bad), None, "{bad:?}");
    }
    assert_eq!(run_seq(R1), Some(1));
    assert_eq!(run_seq("1234567-20240501T120000Z-a-b_c"), Some(1_234_567));
    assert_eq!(run_id(1_234_567, 0, ""), "1234567-19700101T000000Z-_");
    let long = run_id(u64::MAX, u64::MAX, &"m".repeat(500));
    assert_eq!(run_seq(&long), Some(u64::MAX), "{long}");
    assert_eq!(run_seq("000001-100000101T000000Z-m"), Some(1));
    Journal::create(dir.path(), R1).unwrap();
    assert!(matches!(
        Journal::create(dir.path(), R1),
        Err(JournalError::Io { .. })
    ));
}

proptest! {
    #[test]
    fn every_made_run_id_is_valid(seq in any::<u64>(), unix_s in any::<u64>(), mission in ".{0,300}") {
        let id = run_id(seq, unix_s, &mission);
        prop_assert_eq!(run_seq(&id), Some(seq), "{}", id);
        prop_assert!(validate_run_id(&id).is_ok());
    }
}

/// The run ids under `dir`, in [`list_runs`]' order.
fn listed(dir: &Path) -> Vec<String> {
    list_runs(dir)
        .unwrap()
        .into_iter()
        .map(|r| r.run_id)
        .collect()
}

#[test]
fn runs_are_listed_by_sequence_number() {
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(latest_run(dir.path()).unwrap(), None);
    for (unix_s, mission) in [
        (1_700_000_100, "b"),
        (1_700_000_000, "a"),
        (1_800_000_000, "a"),
    ] {
        Journal::create_next(dir.path(), unix_s, mission).unwrap();
    }
    let runs = dir.path().join("runs");
    // Ignored: not run ids, or without a journal.
    fs::create_dir(runs.join("no-journal")).unwrap();
    fs::create_dir(runs.join("20990101T000000Z-old-format")).unwrap();
    fs::write(runs.join("20990101T000000Z-old-format/journal.mlj"), b"").unwrap();
    fs::create_dir(runs.join("000009-20231114T221320Z-empty")).unwrap();
    assert_eq!(
        listed(dir.path()),
        [
            "000001-20231114T221500Z-b",
            "000002-20231114T221320Z-a",
            "000003-20270115T080000Z-a"
        ]
    );
    let latest = latest_run(dir.path()).unwrap().unwrap();
    assert_eq!(latest.run_id, "000003-20270115T080000Z-a");
    assert_eq!(latest.seq, 3);
    assert_eq!(latest.journal, journal_path(dir.path(), &latest.run_id));
    // A run directory without a journal still used its number.
    let (_, next) = Journal::create_next(dir.path(), 1_700_000_000, "c").unwrap();
    assert_eq!(next.run_id, "000010-20231114T221320Z-c");
}

#[test]
fn a_run_after_the_clock_stepped_back_is_the_latest() {
    let dir = tempfile::tempdir().unwrap();
    // Started while the clock was years ahead, then NTP set it right.
    let (_, ahead) = Journal::create_next(dir.path(), 4_000_000_000, "m").unwrap();
    let (_, after) = Journal::create_next(dir.path(), 1_700_000_000, "m").unwrap();
    assert_eq!(ahead.seq, 1);
    assert_eq!(after.seq, 2);
    let latest = latest_run(dir.path()).unwrap().unwrap();
    assert_eq!(latest, after);
    assert_eq!(listed(dir.path()), [ahead.run_id, after.run_id]);
}

#[test]
fn ten_runs_in_one_second_sort_by_number() {
    let dir = tempfile::tempdir().unwrap();
    let made: Vec<RunInfo> = (0..10)
        .map(|_| {
            Journal::create_next(dir.path(), 1_700_000_000, "m")
                .unwrap()
                .1
        })
        .collect();
    for (n, run) in (1..=10).zip(&made) {
        assert_eq!(run.seq, n);
        assert_eq!(run.run_id, format!("{n:06}-20231114T221320Z-m"));
    }
    let ids: Vec<String> = made.iter().map(|r| r.run_id.clone()).collect();
    assert_eq!(listed(dir.path()), ids);
    assert_eq!(latest_run(dir.path()).unwrap().unwrap().seq, 10);
    // Past six digits the number, not the string, still orders the runs.
    let runs = dir.path().join("runs");
    fs::create_dir(runs.join("999999-20231114T221320Z-m")).unwrap();
    let (_, big) = Journal::create_next(dir.path(), 1_700_000_000, "m").unwrap();
    assert_eq!(big.run_id, "1000000-20231114T221320Z-m");
    assert_eq!(latest_run(dir.path()).unwrap().unwrap(), big);
}

#[test]
fn an_existing_run_directory_takes_the_next_number() {
    let dir = tempfile::tempdir().unwrap();
    // Runs 1 and 2 made after the listing said the next number is 1.
    for seq in [1, 2] {
        Journal::create(dir.path(), &run_id(seq, 1_700_000_000, "m")).unwrap();
    }
    let rec = Recording::default();
    let calls = rec.calls.clone();
    let (_, run) = Journal::create_from(dir.path(), 1, 1_700_000_000, "m", Box::new(rec)).unwrap();
    assert_eq!(run.run_id, "000003-20231114T221320Z-m");
    assert_eq!(
        calls.lock().unwrap().len(),
        3,
        "the new entries are fsynced"
    );
    assert_eq!(latest_run(dir.path()).unwrap().unwrap(), run);
    // A taken last number is an error, not a wrap-around.
    Journal::create(dir.path(), &run_id(u64::MAX, 1_700_000_000, "m")).unwrap();
    assert!(matches!(
        Journal::create_next(dir.path(), 1_700_000_000, "m"),
        Err(JournalError::NoFreeSeq { .. })
    ));
}

#[test]
fn stamps() {
    assert_eq!(utc_stamp(0), "19700101T000000Z");
    assert_eq!(utc_iso_ms(951_782_400_123), "2000-02-29T00:00:00.123Z");
}

/// A journal of `n` records on disk, and each record's offset.
fn written(n: u64) -> (tempfile::TempDir, PathBuf, Vec<u64>) {
    let dir = tempfile::tempdir().unwrap();
    let (mut j, path) = Journal::create(dir.path(), R1).unwrap();
    for i in 0..n {
        j.append(&event(i), Durability::Buffered).unwrap();
    }
    j.sync().unwrap();
    let offsets = scan_file(&path)
        .unwrap()
        .records
        .iter()
        .map(|r| r.offset_bytes)
        .collect();
    (dir, path, offsets)
}

#[test]
fn recover_cuts_a_torn_tail_and_keeps_it_aside() {
    let (_dir, path, offsets) = written(5);
    let full = fs::read(&path).unwrap();
    let cut = usize::try_from(offsets[4]).unwrap() + 7;
    fs::write(&path, &full[..cut]).unwrap();
    let report = verify(&path).unwrap();
    assert_eq!(report.records, 4);
    let torn = report.torn.clone().unwrap();
    assert_eq!(torn.offset_bytes, offsets[4]);
    assert_eq!(torn.len_bytes, 7);
    assert_eq!(torn.damage, Damage::ShortHeader);
    // verify and read_records change nothing.
    assert_eq!(read_records(&path).unwrap().len(), 4);
    assert_eq!(fs::read(&path).unwrap().len(), cut);

    let rec = recover(&path).unwrap();
    assert_eq!(rec.verify, report);
    let aside = rec.aside.unwrap();
    assert!(
        aside
            .to_string_lossy()
            .ends_with(&format!(".torn-{}", offsets[4]))
    );
    assert_eq!(
        fs::read(&aside).unwrap(),
        &full[usize::try_from(offsets[4]).unwrap()..cut]
    );
    assert_eq!(
        fs::read(&path).unwrap(),
        &full[..usize::try_from(offsets[4]).unwrap()]
    );
    let again = recover(&path).unwrap();
    assert_eq!(again.aside, None);
    assert_eq!(again.verify.torn, None);

    // Appending continues the sequence after recovery.
    let (mut j, _) = Journal::open_append(&path).unwrap();
    assert_eq!(j.next_seq(), 4);
    j.append(&event(4), Durability::Sync).unwrap();
    assert_eq!(read_records(&path).unwrap().len(), 5);
}

#[test]
fn mid_file_corruption_is_refused_with_its_offset() {
    let (_dir, path, offsets) = written(5);
    let mut bytes = fs::read(&path).unwrap();
    bytes[usize::try_from(offsets[2]).unwrap() + 20] ^= 0x01;
    fs::write(&path, &bytes).unwrap();
    for err in [
        verify(&path).unwrap_err(),
        recover(&path).unwrap_err(),
        read_records(&path).unwrap_err(),
    ] {
        match err {
            JournalError::Corrupt { offset_bytes, .. } => assert_eq!(offset_bytes, offsets[2]),
            other => panic!("{other}"),
        }
    }
    assert!(Journal::open_append(&path).is_err());
    // Nothing was changed or put aside.
    assert_eq!(fs::read(&path).unwrap(), bytes);
    assert_eq!(fs::read_dir(path.parent().unwrap()).unwrap().count(), 1);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// On disk: cut anywhere, recover, and exactly the complete records
    /// before the cut remain, in a file that verifies clean.
    #[test]
    fn recover_after_any_truncation(cut_frac in 0.0f64..=1.0) {
        let (_dir, path, offsets) = written(12);
        let full = fs::read(&path).unwrap();
        let cut = ((full.len() as f64) * cut_frac) as usize;
        fs::write(&path, &full[..cut]).unwrap();
        let complete = offsets.iter().skip(1).map(|&o| usize::try_from(o).unwrap())
            .chain(std::iter::once(full.len())).filter(|&end| end <= cut).count();
        let rec = recover(&path).unwrap();
        prop_assert_eq!(rec.verify.records as usize, complete);
        let after = verify(&path).unwrap();
        prop_assert_eq!(after.torn, None);
        prop_assert_eq!(read_records(&path).unwrap(), read_back(&full, complete));
    }

    /// On disk: flip any bit; recover cuts only a damaged last record and
    /// refuses anything else, and never accepts the flipped record.
    #[test]
    fn recover_after_any_bit_flip(pos_frac in 0.0f64..1.0, bit in 0u8..8) {
        let (_dir, path, offsets) = written(12);
        let mut bytes = fs::read(&path).unwrap();
        let pos = (((bytes.len() as f64) * pos_frac) as usize).min(bytes.len() - 1);
        bytes[pos] ^= 1 << bit;
        fs::write(&path, &bytes).unwrap();
        let k = offsets.iter().rposition(|&o| o <= pos as u64).unwrap();
        match recover(&path) {
            Ok(rec) => {
                prop_assert_eq!(k, 11);
                prop_assert_eq!(rec.verify.records, 11);
                prop_assert_eq!(fs::read(&path).unwrap().len() as u64, offsets[11]);
            }
            Err(JournalError::Corrupt { offset_bytes, .. }) => {
                prop_assert!(k < 11);
                prop_assert_eq!(offset_bytes, offsets[k]);
            }
            Err(other) => prop_assert!(false, "{}", other),
        }
    }
}

fn read_back(full: &[u8], n: usize) -> Vec<Value> {
    frame::scan(full)
        .records
        .into_iter()
        .take(n)
        .map(|r| r.value)
        .collect()
}

#[test]
fn runs_and_journals_are_private_to_the_service() {
    use std::os::unix::fs::PermissionsExt as _;
    let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    crate::state_fs::create_dir_all(&state).unwrap();
    let (_, run) = Journal::create_next(&state, 1_700_000_000, "m").unwrap();
    let run_dir = run.journal.parent().unwrap();
    assert_eq!(mode(&state), 0o750);
    assert_eq!(mode(&state.join(RUNS_DIR)), 0o750);
    assert_eq!(mode(run_dir), 0o750);
    assert_eq!(mode(&run.journal), 0o640);
    let (_, path) = Journal::create(&state, "000007-20231114T221320Z-x").unwrap();
    assert_eq!(mode(path.parent().unwrap()), 0o750);
    assert_eq!(mode(&path), 0o640);
}
