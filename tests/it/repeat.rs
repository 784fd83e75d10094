//! Mission after mission on one carrier: three missions in a row through
//! one daemon (its library loop, on paused time), each completing, the arm
//! back at rest and the run folder complete; three `run`s in one
//! process; and a hold with the arm away from rest and no map to plan in,
//! which stays.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;

use mavlaunch::config::{self, Carrier};
use mavlaunch::daemon::Phase;
use mavlaunch::daemon::protocol::{ConfirmWhat, Request};
use mavlaunch::devices::CarrierDevices;
use mavlaunch::harness;
use mavlaunch::local_run::run_local;
use mavlaunch::supervisor::StateId;

/// The files every completed run leaves in its folder.
const RUN_FILES: [&str; 8] = [
    "events.jsonl",
    "run.mcap",
    "map.bt",
    "plan.json",
    "launch-region.png",
    "launch-region.json",
    "scout.h264",
    "summary.json",
];

fn assert_complete(dir: &Path) {
    for f in RUN_FILES {
        let p = dir.join(f);
        let len = std::fs::metadata(&p).map_or(0, |m| m.len());
        assert!(len > 0, "{} is missing or empty", p.display());
    }
    let summary: Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"], "completed", "{summary}");
}

async fn ask(socket: &Path, request: &Request) -> Value {
    let mut stream = UnixStream::connect(socket).await.unwrap();
    stream
        .write_all(request.to_line().as_bytes())
        .await
        .unwrap();
    let mut line = String::new();
    BufReader::new(stream).read_line(&mut line).await.unwrap();
    serde_json::from_str(&line).unwrap()
}

#[tokio::test(start_paused = true)]
async fn three_missions_in_a_row_in_one_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let carrier = Carrier::builtin();
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    let CarrierDevices {
        devices,
        sim,
        simulators,
    } = harness::start_carrier(&carrier, scene, 3).await.unwrap();
    let world = sim.world();
    let daemon = harness::serve(
        dir.path(),
        carrier,
        devices,
        Phase::Idle,
        Some(Box::new(move || {
            assert!(world.redock(), "the MAV is back on its dock");
        })),
        3,
    )
    .await
    .unwrap();
    let (socket, state_dir) = (daemon.socket.clone(), daemon.state_dir.clone());
    let mission = std::fs::canonicalize("missions/lab-mockup.toml")
        .unwrap()
        .display()
        .to_string();
    let mut folders: Vec<PathBuf> = Vec::new();
    for n in 1..=3 {
        let started = ask(
            &socket,
            &Request::Start {
                mission: mission.clone(),
            },
        )
        .await;
        assert_eq!(started["ok"], true, "mission {n}: {started}");
        let run_dir = PathBuf::from(started["run_dir"].as_str().unwrap());
        // Confirm the release gate, then wait for the mission's end.
        let end = loop {
            let s = ask(&socket, &Request::Status).await;
            let holding = s["holding"].as_str().unwrap_or("");
            match s["phase"].as_str() {
                Some("running") if holding.starts_with("waiting for the operator") => {
                    let c = Request::Confirm {
                        what: Some(ConfirmWhat::Gate),
                        custody: None,
                    };
                    assert_eq!(ask(&socket, &c).await["ok"], true);
                }
                Some("running") => {}
                _ => break s,
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        // The MAV landed away from its dock: the daemon holds for the person
        // who puts it back, with the arm at rest (the next preflight needs it).
        assert_eq!(end["phase"], "holding", "mission {n}: {end}");
        assert!(
            end["holding"]
                .as_str()
                .unwrap()
                .contains("put it back on the dock"),
            "mission {n}: {end}"
        );
        let joints = sim.world().joints_rad();
        let rest = mavlaunch::launch::REST_JOINTS;
        assert!(
            (0..6).all(|j| (joints[j] - rest[j]).abs() < 1e-6),
            "mission {n}: the arm is at {joints:?}, not at rest"
        );
        let release = Request::Confirm {
            what: Some(ConfirmWhat::Hold),
            custody: None,
        };
        assert_eq!(ask(&socket, &release).await["ok"], true);
        assert_eq!(ask(&socket, &Request::Status).await["phase"], "idle");
        // The run's folder, beside its journal, under the state directory.
        assert!(run_dir.starts_with(&state_dir), "{}", run_dir.display());
        assert!(run_dir.join("journal.mlj").is_file());
        assert_complete(&run_dir);
        folders.push(run_dir);
    }
    folders.dedup();
    assert_eq!(folders.len(), 3, "each mission has its own folder");
    daemon.stop("the test is done").await.unwrap();
    simulators.shutdown().await;
}

#[tokio::test(start_paused = true)]
async fn three_runs_in_one_process() {
    let dir = tempfile::tempdir().unwrap();
    for n in 1..=3 {
        let out = dir.path().join(format!("run-{n}"));
        let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
        let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
        let outcome = run_local(Carrier::builtin(), mission, scene, &out, n, |_, _| {})
            .await
            .unwrap();
        assert_eq!(outcome.state, StateId::Done, "run {n}: {:?}", outcome.fault);
        assert_complete(&out);
    }
}

/// Issue 24, section 6: a hold whose arm is away from rest, with no map
/// of the site to plan in (as after a restart), is not released: the
/// answer says to move the arm by hand, and the daemon keeps holding.
#[tokio::test(start_paused = true)]
async fn a_hold_with_the_arm_out_and_no_map_stays_and_says_what_to_do() {
    use mavlaunch_hal::device::{JointTrajectory, Progress};
    let dir = tempfile::tempdir().unwrap();
    let carrier = Carrier::builtin();
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    let CarrierDevices {
        mut devices,
        sim,
        simulators,
    } = harness::start_carrier(&carrier, scene, 3).await.unwrap();
    // The arm turned 0.3 rad at its base, away from rest.
    let rest = devices
        .arm
        .named_configuration("rest")
        .unwrap_or(mavlaunch::launch::REST_JOINTS);
    let samples: Vec<[f64; 6]> = (0..=500)
        .map(|i| {
            let mut q = rest;
            q[0] += 0.3 * f64::from(i) / 500.0;
            q
        })
        .collect();
    let away = JointTrajectory::new(0.002, samples).unwrap();
    devices.arm.execute(&away, &Progress::none()).await.unwrap();
    let held = Phase::Holding {
        reason: "run 1 was cut off in ExecuteLaunch (crash, kill or power loss); the MAV was last gripped".into(),
        custody: Some(mavlaunch::supervisor::Custody::Gripped),
        run_dir: None,
        damaged: None,
    };
    let daemon = harness::serve(dir.path(), carrier, devices, held, None, 3)
        .await
        .unwrap();
    let socket = daemon.socket.clone();
    let release = Request::Confirm {
        what: Some(ConfirmWhat::Hold),
        custody: Some(mavlaunch::supervisor::Custody::Docked),
    };
    let refused = ask(&socket, &release).await;
    assert_eq!(refused["error"]["code"], "arm_away", "{refused}");
    let why = refused["error"]["message"].as_str().unwrap();
    assert!(why.contains("away from rest"), "{why}");
    assert!(why.contains("move the arm to rest by hand"), "{why}");
    let s = ask(&socket, &Request::Status).await;
    assert_eq!(s["phase"], "holding", "{s}");
    assert!((sim.world().joints_rad()[0] - (rest[0] + 0.3)).abs() < 1e-6);
    daemon.stop("the test is done").await.unwrap();
    simulators.shutdown().await;
}
