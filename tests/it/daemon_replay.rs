//! A daemon's run replays: its record (`replay.mlr`) is written as `run`
//! writes one, and `mavlaunch replay` reproduces its decisions with the
//! operator's part (the start, the confirmation at the release gate, an
//! abort) played back where the supervisor took it.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use serde_json::{Value, json};

use crate::daemon::{BIN, ask, req, spawn, start, wait_at_release_gate, wait_run_end, wait_status};

/// `mavlaunch replay` of `run_dir`: its exit code and what it said.
fn replay(run_dir: &Path) -> (Option<i32>, String) {
    let out = tempfile::tempdir().unwrap();
    let o = Command::new(BIN)
        .arg("replay")
        .arg(run_dir)
        .arg("--out")
        .arg(out.path().join("replayed"))
        .output()
        .unwrap();
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.code(), said)
}

fn summary(run_dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn a_daemon_run_confirmed_by_its_operator_replays() {
    let d = spawn();
    let started = start(&d);
    assert_eq!(started["ok"], true, "{started}");
    wait_at_release_gate(&d, Duration::from_secs(180));
    assert_eq!(ask(&d.socket, req("confirm"))["ok"], true);
    let end = wait_run_end(&d, "the mission's end", Duration::from_secs(180));
    assert_eq!(end["state_path"], "Done", "{end}");
    let run_dir = std::path::PathBuf::from(end["run_dir"].as_str().unwrap());
    let s = summary(&run_dir);
    assert_eq!(s["replay"]["file"], "replay.mlr", "{}", s["replay"]);
    assert_eq!(s["replay"]["error"], Value::Null);
    let (code, said) = replay(&run_dir);
    assert_eq!(code, Some(0), "{said}");
    assert!(said.contains("reproduced"), "{said}");
}

#[test]
fn a_daemon_run_its_operator_aborted_mid_motion_replays() {
    let d = spawn();
    let started = start(&d);
    assert_eq!(started["ok"], true, "{started}");
    wait_status(&d, "the mapping", Duration::from_secs(120), |s| {
        s["state"] == "reconstruct"
    });
    let aborted = ask(
        &d.socket,
        json!({ "v": 1, "type": "abort", "reason": "test: a person nearby" }),
    );
    assert_eq!(aborted["ok"], true, "{aborted}");
    let end = wait_run_end(&d, "the abort", Duration::from_secs(120));
    assert_eq!(end["state_path"], "Aborted", "{end}");
    let run_dir = std::path::PathBuf::from(started["run_dir"].as_str().unwrap());
    let (code, said) = replay(&run_dir);
    assert_eq!(code, Some(0), "{said}");
    assert!(said.contains("reproduced"), "{said}");
}
