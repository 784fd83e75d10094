//! The replay records kept as fixtures (`tests/fixtures/replay/`),
//! recorded by an earlier build: `mavlaunch replay` reproduces each, so a
//! change that should not change a decision has not.

use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_mavlaunch");

fn replays(name: &str) {
    let dir = Path::new("tests/fixtures/replay").join(name);
    let events = std::fs::read_to_string(dir.join("events.jsonl")).unwrap();
    let n = events.lines().count();
    assert!(n > 50, "{name}: {n} events");
    let out = Command::new(BIN).arg("replay").arg(&dir).output().unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.status.code(), Some(0), "{name}: {said}");
    assert!(
        said.contains(&format!("reproduced: {n} events matched")),
        "{name}: {said}"
    );
}

#[test]
fn the_lab_mission_recorded_by_an_earlier_build_replays() {
    replays("lab");
}

#[test]
fn a_grasp_miss_recorded_by_an_earlier_build_replays() {
    replays("grasp-miss");
}

#[test]
fn an_abort_at_the_release_recorded_by_an_earlier_build_replays() {
    let summary =
        std::fs::read_to_string("tests/fixtures/replay/release-timeout/summary.json").unwrap();
    assert!(
        summary.contains("\"outcome\": \"aborted on a fault\""),
        "{summary}"
    );
    replays("release-timeout");
}
