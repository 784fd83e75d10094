//! `mavlaunch journal show`: a journal written through the library, shown
//! readable and as JSON lines, torn and corrupted.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mavlaunch::journal::{Durability, Journal};
use mavlaunch::supervisor::events::{Event, EventKind};
use mavlaunch::supervisor::graph::StateId;
use mavlaunch::supervisor::{AbortCause, Custody, Severity};
use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_mavlaunch");
const RUN: &str = "000001-20240501T120000Z-lab-mockup";

fn events() -> Vec<Event> {
    let e = |t_s: f64, state: &str, what| Event {
        t_s,
        state: state.to_owned(),
        what,
    };
    vec![
        e(
            0.0,
            "Init",
            EventKind::Note {
                message: "run started".into(),
                data: json!({"seed": 3}),
            },
        ),
        e(
            1.25,
            "PickUp/Grasp",
            EventKind::Transition {
                from: StateId::PlanLaunch,
                to: StateId::PickUp,
                duration_s: 1.25,
                reason: "at the dock".into(),
            },
        ),
        e(
            1.5,
            "PickUp/Grasp",
            EventKind::Command {
                device: mavlaunch_hal::Device::Gripper,
                command: "grasp".into(),
                result: "ok".into(),
            },
        ),
        e(
            1.6,
            "PickUp/Grasp",
            EventKind::Custody {
                from: Custody::Docked,
                to: Custody::Gripped,
            },
        ),
        e(
            2.0,
            "Hover",
            EventKind::Operator {
                request: "pause".into(),
            },
        ),
        e(
            2.5,
            "Hover",
            EventKind::Fault {
                cause: AbortCause::DeviceFault { arm_stopped: false },
                action: "retry".into(),
                attempt: 2,
                error_kind: None,
                error: "timeout".into(),
            },
        ),
        e(
            3.0,
            "Hover",
            EventKind::Abort {
                actions: vec!["stop arm".into(), "land".into()],
                severity: Severity::Land,
                holds: true,
            },
        ),
    ]
}

/// A state directory with one run's journal, and the journal's path.
fn state_dir() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let (mut j, path) = Journal::create(dir.path(), RUN).unwrap();
    for e in events() {
        j.append(&serde_json::to_value(&e).unwrap(), Durability::Sync)
            .unwrap();
    }
    (dir, path)
}

/// Flips the bits `mask` of one byte in the payload (30 bytes in) of
/// record `index` of the journal at `path`; that record's offset.
pub(crate) fn flip_payload_bits(path: &Path, index: usize, mask: u8) -> u64 {
    let offsets: Vec<u64> = mavlaunch::journal::scan_file(path)
        .unwrap()
        .records
        .iter()
        .map(|r| r.offset_bytes)
        .collect();
    let mut bytes = std::fs::read(path).unwrap();
    bytes[usize::try_from(offsets[index]).unwrap() + 30] ^= mask;
    std::fs::write(path, &bytes).unwrap();
    offsets[index]
}

fn show(args: &[&str], state: &Path) -> Output {
    Command::new(BIN)
        .args(["journal", "show"])
        .args(args)
        .arg("--state-dir")
        .arg(state)
        .output()
        .unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn journal_show_prints_one_readable_line_per_record() {
    let (dir, path) = state_dir();
    let run_dir = path.parent().unwrap().to_str().unwrap();
    for run in [RUN, "latest", path.to_str().unwrap(), run_dir] {
        let out = show(&[run], dir.path());
        let stdout = text(&out.stdout);
        assert_eq!(out.status.code(), Some(0), "{stdout}{}", text(&out.stderr));
        let lines: Vec<&str> = stdout.lines().collect();
        assert_eq!(lines.len(), 7, "{stdout}");
        for (line, want) in lines.iter().zip([
            "note        run started {\"seed\":3}",
            "transition  PlanLaunch -> PickUp after 1.250 s: at the dock",
            "command     gripper grasp: ok",
            "custody     docked -> gripped",
            "operator    pause",
            "fault       device_fault (arm_stopped: false): retry (attempt 2): timeout",
            "abort       land, holds: stop arm, land",
        ]) {
            assert!(line.ends_with(want), "{line:?} should end with {want:?}");
            assert!(line.contains("Z "), "a UTC time: {line}");
        }
        assert!(lines[1].contains("1.250s") && lines[1].contains("PickUp/Grasp"));
    }
}

#[test]
fn journal_show_json_prints_the_records() {
    let (dir, _) = state_dir();
    let out = show(&[RUN, "--json"], dir.path());
    assert_eq!(out.status.code(), Some(0));
    let records: Vec<Value> = text(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 7);
    for (i, (r, e)) in records.iter().zip(events()).enumerate() {
        assert_eq!(r["seq"], i as u64);
        assert!(r["wall_ms"].as_u64().is_some());
        let want = serde_json::to_value(&e).unwrap();
        let mut got = r.clone();
        got.as_object_mut().unwrap().remove("seq");
        got.as_object_mut().unwrap().remove("wall_ms");
        assert_eq!(got, want);
    }
}

#[test]
fn journal_show_reports_a_torn_tail_and_changes_nothing() {
    let (dir, path) = state_dir();
    let mut bytes = std::fs::read(&path).unwrap();
    bytes.truncate(bytes.len() - 5);
    std::fs::write(&path, &bytes).unwrap();
    let out = show(&[RUN], dir.path());
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(text(&out.stdout).lines().count(), 6);
    let stderr = text(&out.stderr);
    assert!(stderr.contains("torn tail at byte"), "{stderr}");
    assert_eq!(std::fs::read(&path).unwrap(), bytes, "show is read-only");
    assert_eq!(
        std::fs::read_dir(path.parent().unwrap()).unwrap().count(),
        1
    );
}

#[test]
fn journal_show_refuses_mid_file_corruption_with_its_offset() {
    let (dir, path) = state_dir();
    let corrupt_at = flip_payload_bits(&path, 3, 0x04);
    for json in [false, true] {
        let mut args = vec![RUN];
        if json {
            args.push("--json");
        }
        let out = show(&args, dir.path());
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(&format!("corrupt at byte {corrupt_at}")),
            "{stderr}"
        );
        // The good records before the damage are still shown.
        assert_eq!(text(&out.stdout).lines().count(), 3);
    }
}

#[test]
fn journal_show_exits_2_for_a_missing_or_invalid_path() {
    let (dir, _) = state_dir();
    let foreign = dir.path().join("notes.txt");
    std::fs::write(&foreign, "not a journal\n").unwrap();
    let empty = tempfile::tempdir().unwrap();
    for (run, state) in [
        ("000099-20990101T000000Z-none", dir.path()),
        // The format before sequence numbers, and a bare name.
        ("20240501T120000Z-lab-mockup", dir.path()),
        ("lab-mockup", dir.path()),
        ("no/such/file.mlj", dir.path()),
        (foreign.to_str().unwrap(), dir.path()),
        ("latest", empty.path()),
        (dir.path().to_str().unwrap(), dir.path()),
    ] {
        let out = show(&[run], state);
        assert_eq!(out.status.code(), Some(2), "{run}: {}", text(&out.stderr));
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn journal_show_latest_is_the_highest_sequence_number_not_the_newest_time() {
    let dir = tempfile::tempdir().unwrap();
    // The first run's clock was years ahead; the second's was set right.
    let mut made = Vec::new();
    for (unix_s, message) in [(4_000_000_000, "ahead"), (1_700_000_000, "after")] {
        let (mut j, run) = Journal::create_next(dir.path(), unix_s, "m").unwrap();
        j.append(
            &json!({"kind": "note", "message": message}),
            Durability::Sync,
        )
        .unwrap();
        made.push(run);
    }
    assert_eq!(made[1].run_id, "000002-20231114T221320Z-m");
    let out = show(&["latest"], dir.path());
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.trim_end().ends_with("after"), "{stdout}");
    for (run, message) in made.iter().zip(["ahead", "after"]) {
        let out = show(&[&run.run_id], dir.path());
        assert!(text(&out.stdout).trim_end().ends_with(message));
    }
}
