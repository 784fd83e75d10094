//! `mavlaunch run`: a whole mission on the simulated carrier (real time),
//! its run folder and exit statuses.

use std::os::unix::fs::PermissionsExt as _;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_mavlaunch");

#[test]
fn the_lab_mission_completes_and_leaves_its_run_folder() {
    let tmp = tempfile::tempdir().unwrap();
    // A folder the run makes itself, with its own mode.
    let out = tmp.path().join("run");
    let status = Command::new(BIN)
        .args(["run", "missions/lab-mockup.toml", "--seed", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&status.stdout);
    assert_eq!(
        status.status.code(),
        Some(0),
        "{stdout}\n{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert!(stdout.contains("mission completed; MAV landed"), "{stdout}");
    for file in [
        "map.bt",
        "plan.json",
        "launch-region.png",
        "scout.h264",
        "run.mcap",
        "summary.json",
        "events.jsonl",
        "replay.mlr",
    ] {
        let len = std::fs::metadata(out.join(file))
            .map(|m| m.len())
            .unwrap_or(0);
        assert!(len > 0, "{file} is missing or empty");
        let mode = std::fs::metadata(out.join(file))
            .unwrap()
            .permissions()
            .mode()
            & 0o777;
        assert_eq!(mode, 0o640, "{file}");
    }
    let mode = std::fs::metadata(&out).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o750, "the run folder");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"], "completed");
    assert_eq!(summary["final_custody"], "landed");
    let history: Vec<&str> = summary["custody_history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["to"].as_str().unwrap())
        .collect();
    assert_eq!(
        history,
        ["unknown", "gripped", "released", "airborne", "landed"]
    );
    assert!(summary["dip_m"]["predicted"].as_f64().unwrap() > 0.0);
    assert!(summary["dip_m"]["observed"].as_f64().is_some());
    // The supervisor loop's own time: polled many times, some CPU in them,
    // never more CPU than the wall time the polls took.
    let supervisor = &summary["supervisor"];
    assert!(supervisor["polls"].as_u64().unwrap() > 10, "{supervisor}");
    let cpu_s = supervisor["poll_cpu_s"].as_f64().unwrap();
    let wall_s = supervisor["poll_wall_s"].as_f64().unwrap();
    assert!(cpu_s > 0.0 && cpu_s <= wall_s * 1.01 + 1e-3, "{supervisor}");
    assert_eq!(summary["durations_s"].as_array().unwrap().len(), 9);
    assert!(summary["video"]["frames"].as_u64().unwrap() > 0);
    // The H.264 stream starts with a start code.
    let video = std::fs::read(out.join("scout.h264")).unwrap();
    assert!(video.starts_with(&[0, 0, 0, 1]) || video.starts_with(&[0, 0, 1]));
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap();
    assert_eq!(plan["found"], true);
    // Every line of the event record is JSON with a kind.
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    for line in events.lines() {
        let e: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(e["kind"].is_string(), "{line}");
    }
}

#[test]
fn a_mission_without_a_scene_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let mission = dir.path().join("m.toml");
    std::fs::write(&mission, "name = \"m\"\n[site]\nworld_from_site = { x_m = 1.0, y_m = 0.0 }\n[launch]\nl0 = { xyz_m = [0.6, 0.0, 0.5] }\n").unwrap();
    let out = Command::new(BIN)
        .arg("run")
        .arg(&mission)
        .arg("--out")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("site.scene"), "{stderr}");
}
