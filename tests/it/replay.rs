//! `mavlaunch replay`: a run's decisions re-run from its replay record.
//! The lab mission run for real (real time, its Tello over UDP) replays
//! to the same events and launch pose; a changed planner parameter makes
//! replay name the first event that differs; a paused-time run replays
//! too; a damaged, truncated or missing record is a clear error naming
//! the file, never a panic.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

use mavlaunch::config::{self, Carrier};
use mavlaunch::local_run::run_local_with;
use mavlaunch::replay::{self, REPLAY_FILE, ReplayOptions, RunSource};
use mavlaunch::run_folder::Record;
use mavlaunch::supervisor::StateId;

const BIN: &str = env!("CARGO_BIN_EXE_mavlaunch");

fn replay_cli(dir: &Path, extra: &[&str]) -> Output {
    Command::new(BIN)
        .arg("replay")
        .arg(dir)
        .args(extra)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn events(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn the_lab_run_replays_to_the_same_decisions_and_a_changed_parameter_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let out = Command::new(BIN)
        .args(["run", "missions/lab-mockup.toml", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let recorded = events(&run);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["replay"]["cut"], false, "{summary}");
    assert!(summary["replay"]["error"].is_null(), "{summary}");

    // Reproduced: every event, and the launch pose of the summary.
    let same = replay_cli(&run, &[]);
    let said = text(&same);
    assert_eq!(same.status.code(), Some(0), "{said}");
    assert!(
        said.contains(&format!("reproduced: {} events matched", recorded.len())),
        "{said}"
    );
    let xyz = summary["launch"]["xyz_m"].as_array().unwrap();
    let pose = format!(
        "launch ({:.3}, {:.3}, {:.3}) m, yaw {:.1}° matched",
        xyz[0].as_f64().unwrap(),
        xyz[1].as_f64().unwrap(),
        xyz[2].as_f64().unwrap(),
        summary["launch"]["yaw_deg"].as_f64().unwrap()
    );
    assert!(said.contains(&pose), "{said}");

    // Only the yaws the run did not choose: the launch search decides
    // differently, and the first difference is the launch's note.
    let chosen = summary["launch"]["yaw_deg"].as_f64().unwrap();
    let others: Vec<String> = [0.0, 90.0, 180.0, 270.0]
        .iter()
        .filter(|y| (**y - chosen).abs() > 1.0)
        .map(|y| format!("{y:.1}"))
        .collect();
    let set = format!("launch.yaw_candidates_deg=[{}]", others.join(", "));
    let changed = replay_cli(&run, &["--set", &set]);
    let said = text(&changed);
    assert_eq!(changed.status.code(), Some(1), "{said}");
    let launch_note = recorded
        .iter()
        .position(|e| e["state"] == "PlanLaunch" && e["kind"] == "note")
        .unwrap();
    assert!(
        said.contains(&format!("first difference at event {launch_note} ")),
        "{said}"
    );
    let expected = replay::comparable(recorded[launch_note].clone()).to_string();
    assert!(said.contains(&format!("expected: {expected}")), "{said}");

    // A key the mission schema does not have is refused as bad input.
    let typo = replay_cli(&run, &["--set", "launch.voxel=0.1"]);
    assert_eq!(typo.status.code(), Some(2), "{}", text(&typo));
    assert!(text(&typo).contains("voxel"), "{}", text(&typo));
}

#[tokio::test(start_paused = true)]
async fn a_paused_time_run_replays_and_a_damaged_record_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let path = Path::new("missions/lab-mockup.toml");
    let mission = config::load_mission(path).unwrap();
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    let source = RunSource::read(path, None).unwrap();
    let outcome = run_local_with(
        Carrier::builtin(),
        mission,
        scene,
        &run,
        5,
        Record::Off,
        Some(source),
        |_, _| {},
    )
    .await
    .unwrap();
    assert_eq!(outcome.state, StateId::Done, "{:?}", outcome.fault);

    // The library's replay, on this test's paused clock.
    let loaded = replay::load(&run).unwrap();
    assert_eq!(loaded.header.seed, 5);
    let replayed = replay::replay(loaded, &tmp.path().join("again"), ReplayOptions::default())
        .await
        .unwrap();
    assert!(
        replayed.reproduced(),
        "{:?} {:?}",
        replayed.first_difference,
        replayed.divergence
    );
    assert_eq!(replayed.events_got, events(&run).len());
    assert_eq!(replayed.launch_got.map(|l| l.xyz_m), outcome.launch_xyz_m);

    // Damaged copies of the record: each refused with the file named.
    let bytes = std::fs::read(run.join(REPLAY_FILE)).unwrap();
    let damaged = tmp.path().join("damaged");
    std::fs::create_dir(&damaged).unwrap();
    for f in ["events.jsonl", "summary.json"] {
        std::fs::copy(run.join(f), damaged.join(f)).unwrap();
    }
    let record = damaged.join(REPLAY_FILE);
    let mut flipped = bytes.clone();
    let middle = flipped.len() / 2;
    flipped[middle] ^= 0x5a;
    let cases: [(&str, Vec<u8>); 4] = [
        ("truncated", bytes[..bytes.len() * 2 / 3].to_vec()),
        ("without its last bytes", bytes[..bytes.len() - 3].to_vec()),
        ("a flipped byte", flipped),
        ("empty", Vec::new()),
    ];
    for (what, content) in cases {
        std::fs::write(&record, &content).unwrap();
        let out = replay_cli(&damaged, &[]);
        let said = text(&out);
        assert_eq!(out.status.code(), Some(2), "{what}: {said}");
        assert!(
            said.contains(&record.display().to_string()),
            "{what}: {said}"
        );
        assert!(!said.contains("panicked"), "{what}: {said}");
    }
    std::fs::remove_file(&record).unwrap();
    let out = replay_cli(&damaged, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains(REPLAY_FILE), "{}", text(&out));
}
