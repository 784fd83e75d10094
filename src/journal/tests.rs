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

fn event(i: u64) -> Value {
    json!({"t_s": i as f64 * 0.5, "state": "PickUp/Grasp", "kind": "note",
        "message": format!("record {i}"), "data": {"i": i}})
}

#[test]
fn create_layout_and_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let id = run_id(1_700_000_000, "lab mock-up");
    assert_eq!(id, "20231114T221320Z-lab_mock-up");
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
    let (mut j, path) = Journal::create_with_fsync(dir.path(), "r1", Box::new(rec)).unwrap();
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
    let (mut j, path) = Journal::create_with_fsync(dir.path(), "r1", Box::new(rec)).unwrap();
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
    let (mut j, path) = Journal::create(dir.path(), "r1").unwrap();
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
    for bad in ["", "..", ".hidden", "a/b", "a b", "a\\b"] {
        assert!(
            matches!(
                Journal::create(dir.path(), bad),
                Err(JournalError::InvalidRunId(_))
            ),
            "{bad:?}"
        );
    }
    Journal::create(dir.path(), "r1").unwrap();
    assert!(matches!(
        Journal::create(dir.path(), "r1"),
        Err(JournalError::Io { .. })
    ));
}

#[test]
fn runs_are_listed_oldest_first() {
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(latest_run(dir.path()).unwrap(), None);
    for id in [
        run_id(1_700_000_100, "b"),
        run_id(1_700_000_000, "a"),
        run_id(1_800_000_000, "a"),
    ] {
        Journal::create(dir.path(), &id).unwrap();
    }
    fs::create_dir(dir.path().join("runs").join("no-journal")).unwrap();
    let ids: Vec<_> = list_runs(dir.path())
        .unwrap()
        .into_iter()
        .map(|r| r.run_id)
        .collect();
    assert_eq!(
        ids,
        [
            "20231114T221320Z-a",
            "20231114T221500Z-b",
            "20270115T080000Z-a"
        ]
    );
    let latest = latest_run(dir.path()).unwrap().unwrap();
    assert_eq!(latest.run_id, "20270115T080000Z-a");
    assert_eq!(latest.journal, journal_path(dir.path(), &latest.run_id));
}

#[test]
fn stamps() {
    assert_eq!(utc_stamp(0), "19700101T000000Z");
    assert_eq!(utc_iso_ms(951_782_400_123), "2000-02-29T00:00:00.123Z");
}

/// A journal of `n` records on disk, and each record's offset.
fn written(n: u64) -> (tempfile::TempDir, PathBuf, Vec<u64>) {
    let dir = tempfile::tempdir().unwrap();
    let (mut j, path) = Journal::create(dir.path(), "r").unwrap();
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
