//! The camera's `bag` backend: the lab mock-up mission run on a
//! librealsense recording of its own views (missions/recordings/, made by
//! benches/peers/realsense/check.sh from the simulated camera at the
//! mission's viewpoints, seed 1), and `map --bag` on it.

use std::sync::{Arc, Mutex};

use async_trait::async_trait;
use mavlaunch::config::{self, CameraBackend};
use mavlaunch::devices;
use mavlaunch::supervisor::context::Ctx;
use mavlaunch::supervisor::events::Recorder;
use mavlaunch::supervisor::{StateId, run_mission};
use mavlaunch_hal::camera::realsense::Recording;
use mavlaunch_hal::device::{DepthCamera, DepthFrame, Intrinsics};
use mavlaunch_hal::sim::SimWorld;
use mavlaunch_hal::{Pose, pose_from_xyz_rpy};

const CARRIER: &str = "missions/carriers/lab-mockup-bag.toml";
const RECORDING: &str = "missions/recordings/lab-mockup.bag";
const POSES: &str = "missions/recordings/lab-mockup.poses.txt";

/// The camera under test, each frame noted with where the simulated arm
/// held the camera when it was captured.
struct Witness {
    inner: Box<dyn DepthCamera>,
    world: SimWorld,
    seen: Arc<Mutex<Vec<(u64, Pose, usize)>>>,
}

#[async_trait]
impl DepthCamera for Witness {
    async fn capture(&mut self) -> mavlaunch_hal::Result<DepthFrame> {
        let pose = self.world.world_from_camera();
        let f = self.inner.capture().await?;
        let finite = f
            .points_in_camera
            .points
            .iter()
            .filter(|p| p.z.is_finite())
            .count();
        self.seen.lock().unwrap().push((f.sequence, pose, finite));
        Ok(f)
    }
    fn intrinsics(&self) -> Intrinsics {
        self.inner.intrinsics()
    }
    fn range_m(&self) -> (f64, f64) {
        self.inner.range_m()
    }
    fn frames_dropped(&self) -> u64 {
        self.inner.frames_dropped()
    }
}

/// `FRAME X Y Z ROLL PITCH YAW` lines.
fn recorded_poses() -> Vec<(u64, Pose)> {
    std::fs::read_to_string(POSES)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            (
                v[0] as u64,
                pose_from_xyz_rpy([v[1], v[2], v[3]], v[4], v[5], v[6]),
            )
        })
        .collect()
}

#[tokio::test(start_paused = true)]
async fn the_lab_mission_runs_on_a_recording_of_its_views() {
    let carrier = config::load_carrier(CARRIER).unwrap();
    assert_eq!(carrier.camera.backend, CameraBackend::Bag);
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    let mut started = devices::start(&carrier, scene, Pose::identity(), 1)
        .await
        .unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let camera = started.devices.camera;
    started.devices.camera = Box::new(Witness {
        inner: camera,
        world: started.sim.world(),
        seen: seen.clone(),
    });
    let (_control_tx, control_rx) = tokio::sync::mpsc::unbounded_channel();
    let (_abort_tx, abort_rx) = tokio::sync::mpsc::unbounded_channel();
    let (ctx, _status) = Ctx::new(
        started.devices,
        Arc::new(carrier),
        Arc::new(mission),
        Recorder::in_memory(),
        control_rx,
        1,
    );
    let mut ctx = ctx.confirming_itself();
    let outcome = run_mission(&mut ctx, abort_rx).await;
    started.simulators.shutdown().await;
    assert_eq!(outcome.state, StateId::Done, "{:?}", outcome.fault);

    // Every recorded frame was served once, in order, each where it was
    // recorded: the arm stood at the recording's viewpoint.
    let seen = seen.lock().unwrap().clone();
    let recorded = recorded_poses();
    let numbers: Vec<u64> = seen.iter().map(|s| s.0).collect();
    let expected: Vec<u64> = recorded.iter().map(|r| r.0).collect();
    assert_eq!(numbers, expected);
    for ((number, at, finite), (_, want)) in seen.iter().zip(&recorded) {
        let moved = (at.translation.vector - want.translation.vector).norm();
        let turned = at.rotation.angle_to(&want.rotation);
        assert!(
            moved < 1e-6 && turned < 1e-6,
            "frame {number}: the camera was {moved} m and {turned} rad from where it was recorded"
        );
        assert!(*finite > 1000, "frame {number}: only {finite} points");
    }
    let r = Recording::open(RECORDING).unwrap();
    assert_eq!(r.frames.len(), seen.len());
}

#[test]
fn map_bag_maps_the_recording_at_its_poses() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.bt");
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_mavlaunch"))
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&[
        "map",
        "--bag",
        RECORDING,
        "--camera-poses",
        POSES,
        "--res",
        "0.05",
        "--maxrange",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["frames"], recorded_poses().len());
    assert_eq!(summary["dropped_frames"], 0);
    assert!(
        summary["occupied_voxels"].as_u64().unwrap() > 100,
        "{summary}"
    );
    assert!(std::fs::metadata(&out).unwrap().len() > 0);

    // A frame without a pose, a bad pose, a missing input.
    let poses = dir.path().join("p.txt");
    std::fs::write(&poses, "1 0 0 0 0 0 0\n").unwrap();
    let o = run(&[
        "map",
        "--bag",
        RECORDING,
        "--camera-poses",
        poses.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no pose for frame"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = run(&[
        "map",
        "--bag",
        RECORDING,
        "--camera-pose",
        "1 2 3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("6 numbers (X Y Z ROLL PITCH YAW), got 3"));
    let o = run(&[
        "map",
        "--bag",
        "Cargo.toml",
        "--camera-pose",
        "0 0 0 0 0 0",
        "--out",
        out.to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("Cargo.toml: byte 0: not a ROS bag 2.0 file"),
        "{e}"
    );
    let o = run(&[
        "map",
        "--camera-pose",
        "0 0 0 0 0 0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
}
