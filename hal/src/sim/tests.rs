//! The simulated carrier, end to end and fault by fault, on paused time.

use std::f64::consts::FRAC_PI_2;
use std::time::Duration;

use nalgebra::{Point3, Vector3};
use tokio::time::Instant;

use super::*;
use crate::device::{
    Arm, DepthCamera, GraspOutcome, Gripper, JointTrajectory, MobileBase, Progress, SafetyStatus,
};
use crate::models::kinematics::{ArmKinematics, DhParams, JointLimits};
use crate::{ErrorKind, Pose, Scene, SceneBox, pose_from_xyz_rpy};

const REST: [f64; 6] = [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0];

fn scene() -> Scene {
    Scene {
        name: "yard".into(),
        bounds_min_m: Point3::new(-5.0, -5.0, -0.1),
        bounds_max_m: Point3::new(10.0, 5.0, 3.0),
        floor_z_m: Some(0.0),
        boxes: vec![
            SceneBox {
                name: "crate".into(),
                center_m: Point3::new(3.5, 0.0, 0.75),
                size_m: Vector3::new(0.6, 2.0, 1.5),
                yaw_rad: 0.0,
            },
            SceneBox {
                name: "shelf".into(),
                center_m: Point3::new(0.0, 3.0, 0.5),
                size_m: Vector3::new(1.0, 0.5, 1.0),
                yaw_rad: 0.3,
            },
        ],
    }
}

pub(crate) fn config() -> SimCarrierConfig {
    SimCarrierConfig {
        scene: scene(),
        world_from_base_start: Pose::identity(),
        kinematics: ArmKinematics::new(
            DhParams::ur5e(),
            JointLimits::ur_default(),
            Pose::translation(0.0, 0.0, 0.2),
        ),
        base_from_arm: Pose::translation(0.2, 0.0, 0.6),
        gripper_from_camera: Pose::translation(0.0, -0.085, -0.13),
        gripper_from_mav: pose_from_xyz_rpy([0.0; 3], 0.0, -FRAC_PI_2, 0.0),
        base_from_dock: Pose::translation(-0.25, 0.0, 0.45),
        mav_size_m: [0.098, 0.0925, 0.041],
        gripper_stroke_m: 0.14,
        max_velocity_rad_s: [1.0; 6],
        max_acceleration_rad_s2: [2.0; 6],
        rest_joints_rad: REST,
        base: SimBaseConfig::default(),
        camera: SimCameraConfig::default(),
        seed: 7,
        faults: Vec::new(),
    }
}

fn carrier() -> SimCarrier {
    SimCarrier::new(config()).expect("valid config")
}

fn carrier_with(faults: Vec<FaultSpec>) -> SimCarrier {
    SimCarrier::new(SimCarrierConfig { faults, ..config() }).expect("valid config")
}

fn fault(device: Device, call: &str, nth: u32, effect: FaultEffect) -> FaultSpec {
    FaultSpec {
        device,
        call: call.into(),
        nth,
        effect,
    }
}

/// A straight joint-space line at 500 Hz.
fn linear(from: [f64; 6], to: [f64; 6], duration_s: f64) -> JointTrajectory {
    let n = (duration_s * 500.0).ceil() as usize;
    let samples = (0..=n)
        .map(|k| {
            let u = k as f64 / n as f64;
            std::array::from_fn(|j| from[j] + u * (to[j] - from[j]))
        })
        .collect();
    JointTrajectory::new(duration_s / n as f64, samples).expect("valid trajectory")
}

/// The joints nearest `seed` that put the tool at `arm_from_tool`.
fn ik(c: &SimCarrier, arm_from_tool: &Pose, seed: &[f64; 6]) -> [f64; 6] {
    let solutions = c
        .world()
        .config()
        .kinematics
        .ik_tool(arm_from_tool, Some(seed))
        .expect("reachable");
    solutions[0]
}

/// The joints that put the gripper around the docked MAV:
/// `arm_from_gripper = arm_from_base · base_from_dock · mav_from_gripper`.
fn grasp_joints(c: &SimCarrier) -> [f64; 6] {
    let config = c.world().config().clone();
    let arm_from_gripper =
        config.base_from_arm.inverse() * config.base_from_dock * config.gripper_from_mav.inverse();
    ik(c, &arm_from_gripper, &REST)
}

/// A pose looking forward (the gripper's z along the base's x), lifted.
fn scan_joints(c: &SimCarrier, seed: &[f64; 6]) -> [f64; 6] {
    let arm_from_gripper = pose_from_xyz_rpy([0.6, 0.0, 0.3], 0.0, FRAC_PI_2, 0.0);
    ik(c, &arm_from_gripper, seed)
}

/// The arm along [`linear`] from `from` to `to` in `duration_s`.
async fn move_linear(
    c: &mut SimCarrier,
    from: [f64; 6],
    to: [f64; 6],
    duration_s: f64,
) -> crate::Result<()> {
    c.arm
        .execute(&linear(from, to, duration_s), &Progress::none())
        .await
}

fn max_diff(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    (0..6).map(|j| (a[j] - b[j]).abs()).fold(0.0, f64::max)
}

fn pose_close(a: &Pose, b: &Pose, tol: f64) -> bool {
    let (dt, dr) = crate::gripper::sim::pose_error(a, b);
    dt < tol && dr < tol
}

#[tokio::test(start_paused = true)]
async fn pick_up_scan_and_release() {
    let wall = std::time::Instant::now();
    let mut c = carrier();
    let world = c.world();
    let log = c.log();
    let mut held = c.mav_held();
    assert!(!*held.borrow());
    assert_eq!(world.mav_location(), MavLocation::Docked);

    // Drive 1 m forward: the docked MAV rides along.
    let (progress, watch_progress) = Progress::channel();
    let t0 = Instant::now();
    let goal = Pose::translation(1.0, 0.0, 0.0);
    let reached = c.base.navigate(&goal, &progress).await.expect("navigate");
    assert!(pose_close(&reached, &goal, 1e-9));
    assert!((Instant::now() - t0).as_secs_f64() >= 1.0 / 0.5 - 1e-9);
    assert_eq!(*watch_progress.borrow(), 1.0);
    assert!(!c.base.is_moving().await.expect("is_moving"));
    let dock = world.world_from_dock();
    assert!(pose_close(&world.world_from_mav(), &dock, 1e-12));
    assert!((dock.translation.vector.x - 0.75).abs() < 1e-9);
    assert!((world.mav_clearance_m() - 0.45).abs() < 1e-9);

    c.gripper.activate().await.expect("activate");

    // Reach the MAV in the dock.
    let grasp = grasp_joints(&c);
    let to_grasp = linear(REST, grasp, 3.0);
    let (progress, watch_progress) = Progress::channel();
    c.arm.execute(&to_grasp, &progress).await.expect("execute");
    assert_eq!(*watch_progress.borrow(), 1.0);
    assert!(max_diff(&world.joints_rad(), &grasp) < 1e-12);
    let state = c.arm.state().await.expect("state");
    assert!(!state.moving);
    assert_eq!(state.safety, SafetyStatus::Normal);

    // Close on it.
    let outcome = c.gripper.close(40.0, 0.05).await.expect("close");
    assert_eq!(outcome, GraspOutcome::Grasped { width_m: 0.0925 });
    assert!(*held.borrow_and_update());
    assert_eq!(world.mav_location(), MavLocation::Held);
    assert!((c.gripper.position_m().await.expect("position") - 0.0925).abs() < 1e-12);

    // Lift it to a scan pose: it moves with the gripper.
    let scan = scan_joints(&c, &grasp);
    let to_scan = linear(grasp, scan, 2.5);
    c.arm
        .execute(&to_scan, &Progress::none())
        .await
        .expect("execute to scan");
    let gripper_pose = world.world_from_gripper();
    let mav = world.world_from_mav();
    assert!(pose_close(
        &mav,
        &(gripper_pose * world.config().gripper_from_mav),
        1e-12
    ));
    assert!((mav.translation.vector - dock.translation.vector).norm() > 0.3);
    // Over open floor, what its time-of-flight sensor would read.
    assert!((world.mav_clearance_m() - mav.translation.vector.z).abs() < 1e-9);

    // Scan the crate ahead.
    let camera_pose = world.world_from_camera();
    let intrinsics = c.camera.intrinsics();
    let pixels = (intrinsics.width_px * intrinsics.height_px) as usize;
    for expected_sequence in 1..=3 {
        let started = Instant::now();
        let frame = c.camera.capture().await.expect("capture");
        assert_eq!(frame.sequence, expected_sequence);
        assert_eq!(frame.stamp, started);
        assert_eq!(frame.points_in_camera.len(), pixels);
        let finite: Vec<_> = frame
            .points_in_camera
            .points
            .iter()
            .filter(|p| p.coords.iter().all(|v| v.is_finite()))
            .collect();
        assert!(finite.len() > pixels / 2, "{} finite", finite.len());
        // Points on the crate's front face, x = 3.2 in the world.
        let on_crate = finite
            .iter()
            .map(|p| camera_pose * p.cast::<f64>())
            .filter(|p| (p.x - 3.2).abs() < 0.02 && p.y.abs() < 1.0 && p.z < 1.5)
            .count();
        assert!(on_crate > pixels / 10, "{on_crate} on the crate");
        assert!(finite.iter().all(|p| p.z >= 0.24 && p.z <= 9.01));
    }

    // Let go: the MAV stays where it was.
    c.gripper.open().await.expect("open");
    assert!(!*held.borrow_and_update());
    assert!(held.has_changed().is_ok());
    assert!(matches!(world.mav_location(), MavLocation::Free(p) if pose_close(&p, &mav, 1e-12)));
    assert!((world.gripper_opening_m() - 0.14).abs() < 1e-12);
    // Above the crate (top at 1.5 m) the surface below is the crate's.
    assert!(world.set_world_from_mav(Pose::translation(3.5, 0.0, 2.1)));
    assert!((world.mav_clearance_m() - 0.6).abs() < 1e-9);

    let lines = log.lines();
    assert_eq!(
        lines,
        vec![
            "base: navigate (1.00, 0.00, 0°)".to_string(),
            "gripper: activate".into(),
            "arm: execute 1501 samples 3.00 s".into(),
            "gripper: close 40 N 0.050 m/s".into(),
            "arm: execute 1251 samples 2.50 s".into(),
            "camera: capture".into(),
            "camera: capture".into(),
            "camera: capture".into(),
            "gripper: open".into(),
        ]
    );
    let records = log.snapshot();
    assert!(records.windows(2).all(|w| w[0].at <= w[1].at));
    assert_eq!(records[2].device, Device::Arm);
    assert_eq!(records[2].command, "execute");
    assert!(
        wall.elapsed() < Duration::from_secs(1),
        "{:?}",
        wall.elapsed()
    );
}

#[tokio::test(start_paused = true)]
async fn execute_rejects_a_trajectory_that_starts_elsewhere() {
    let mut c = carrier();
    let mut start = REST;
    start[2] += 0.02;
    let err = move_linear(&mut c, start, REST, 1.0)
        .await
        .expect_err("rejected");
    assert_eq!(err.kind(), ErrorKind::Rejected);
    // Within the tolerance is fine.
    start[2] = REST[2] + 0.005;
    move_linear(&mut c, start, REST, 0.2)
        .await
        .expect("within tolerance");
    // A hand-built invalid trajectory is rejected, not a panic.
    let empty = JointTrajectory {
        dt_s: 0.0,
        positions_rad: Vec::new(),
    };
    let err = c
        .arm
        .execute(&empty, &Progress::none())
        .await
        .expect_err("rejected");
    assert_eq!(err.kind(), ErrorKind::Rejected);
}

#[tokio::test(start_paused = true)]
async fn the_arm_follows_the_trajectory_timing_and_publishes_its_state() {
    let mut c = carrier();
    let mut goal = REST;
    goal[0] += 1.0;
    let trajectory = linear(REST, goal, 2.0);
    let mut watch = c.arm.watch_state();
    let world = c.world();
    let watcher = tokio::spawn(async move {
        let mut updates = 0u32;
        let mut max_speed: f64 = 0.0;
        while watch.changed().await.is_ok() {
            let s = *watch.borrow_and_update();
            updates += 1;
            max_speed = max_speed.max(s.velocities_rad_s[0].abs());
            if !s.moving && updates > 1 {
                break;
            }
        }
        (updates, max_speed)
    });
    let t0 = Instant::now();
    let none = Progress::none();
    let run = c.arm.execute(&trajectory, &none);
    tokio::pin!(run);
    tokio::select! {
        _ = &mut run => panic!("finished early"),
        () = tokio::time::sleep(Duration::from_millis(1000)) => {}
    }
    // Half way in time, half way in joints.
    assert!((world.joints_rad()[0] - (REST[0] + 0.5)).abs() < 0.01);
    assert!(world.arm_moving());
    run.await.expect("execute");
    let elapsed = (Instant::now() - t0).as_secs_f64();
    assert!((2.0..2.01).contains(&elapsed), "{elapsed}");
    let (updates, max_speed) = watcher.await.expect("watcher");
    // 250 Hz over 2 s.
    assert!(updates >= 2 * 125, "{updates}");
    assert!((max_speed - 0.5).abs() < 0.01, "{max_speed}");
}

#[tokio::test(start_paused = true)]
async fn a_dropped_execute_freezes_the_arm_and_logs_a_stop() {
    let mut c = carrier();
    let world = c.world();
    let mut goal = REST;
    goal[1] += 1.0;
    let trajectory = linear(REST, goal, 4.0);
    let none = Progress::none();
    tokio::select! {
        _ = c.arm.execute(&trajectory, &none) => panic!("finished early"),
        () = tokio::time::sleep(Duration::from_millis(1500)) => {}
    }
    let frozen = world.joints_rad();
    assert!(
        frozen[1] > REST[1] + 0.3 && frozen[1] < REST[1] + 0.45,
        "{frozen:?}"
    );
    assert!(!world.arm_moving());
    let state = c.arm.state().await.expect("state");
    assert!(!state.moving);
    assert_eq!(state.velocities_rad_s, [0.0; 6]);
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert_eq!(world.joints_rad(), frozen);
    let last = c.log().snapshot().last().cloned().expect("a record");
    assert_eq!(last.to_string(), "arm: stop (dropped execute)");
    // Stop is idempotent.
    c.arm.stop().await.expect("stop");
    c.arm.stop().await.expect("stop again");
    assert_eq!(c.log().count(Device::Arm, "stop"), 3);
    // And the arm goes on from where it froze.
    move_linear(&mut c, frozen, REST, 1.0)
        .await
        .expect("execute from the frozen joints");
}

#[tokio::test(start_paused = true)]
async fn the_stop_line_stops_a_motion_from_another_thread_at_once() {
    let mut c = carrier();
    let world = c.world();
    let line = c
        .arm
        .stop_line()
        .expect("the simulated arm has a stop line");
    let mut goal = REST;
    goal[1] += 1.0;
    let trajectory = linear(REST, goal, 4.0);
    let none = Progress::none();
    let stopper = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(1500)).await;
        // From a thread that is not the runtime's, as an operator's
        // request handler may be.
        std::thread::spawn(move || line.stop_now("test"))
            .join()
            .expect("stop line");
    });
    let error = c
        .arm
        .execute(&trajectory, &none)
        .await
        .expect_err("a stopped motion does not finish");
    assert_eq!(error.kind(), ErrorKind::Cancelled, "{error}");
    stopper.await.expect("stopper");
    let stop = c
        .log()
        .snapshot()
        .into_iter()
        .find(|r| r.device == Device::Arm && r.command == "stop")
        .expect("the stop is logged");
    assert_eq!(stop.to_string(), "arm: stop (stop line: test)");
    assert!(!world.arm_moving());
    let frozen = world.joints_rad();
    assert!(
        frozen[1] > REST[1] + 0.3 && frozen[1] < REST[1] + 0.45,
        "{frozen:?}"
    );
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert_eq!(world.joints_rad(), frozen, "it holds where it stopped");
    // A stop line on a still arm changes nothing; the arm goes on when told.
    move_linear(&mut c, frozen, REST, 1.0)
        .await
        .expect("execute from where it stopped");
}

#[tokio::test(start_paused = true)]
async fn a_protective_stop_halts_the_arm_and_clears_after_five_seconds() {
    let mut c = carrier_with(vec![fault(
        Device::Arm,
        "execute",
        1,
        FaultEffect::ProtectiveStop { at_fraction: 0.5 },
    )]);
    let world = c.world();
    let mut goal = REST;
    goal[0] += 1.0;
    let trajectory = linear(REST, goal, 2.0);
    let t0 = Instant::now();
    let err = c
        .arm
        .execute(&trajectory, &Progress::none())
        .await
        .expect_err("protective stop");
    assert_eq!(err.kind(), ErrorKind::Fault);
    assert!(((Instant::now() - t0).as_secs_f64() - 1.0).abs() < 0.01);
    assert!((world.joints_rad()[0] - (REST[0] + 0.5)).abs() < 1e-9);
    let state = c.arm.state().await.expect("state");
    assert_eq!(state.safety, SafetyStatus::ProtectiveStop);
    assert!(!state.moving);
    // Stop succeeds while stopped; motion is refused.
    c.arm.stop().await.expect("stop");
    let here = world.joints_rad();
    let err = move_linear(&mut c, here, REST, 1.0)
        .await
        .expect_err("refused");
    assert_eq!(err.kind(), ErrorKind::Rejected);
    let err = c
        .arm
        .move_to_named("rest", &Progress::none())
        .await
        .expect_err("refused");
    assert_eq!(err.kind(), ErrorKind::Rejected);
    // The controller refuses to clear for 5 s.
    tokio::time::sleep(Duration::from_millis(4900)).await;
    let err = c.arm.clear_protective_stop().await.expect_err("too early");
    assert_eq!(err.kind(), ErrorKind::Rejected);
    tokio::time::sleep(Duration::from_millis(100)).await;
    c.arm.clear_protective_stop().await.expect("cleared");
    assert_eq!(world.safety(), SafetyStatus::Normal);
    c.arm.clear_protective_stop().await.expect("idempotent");
    move_linear(&mut c, here, REST, 1.0)
        .await
        .expect("moves again");
}

#[tokio::test(start_paused = true)]
async fn move_to_named_respects_the_joint_limits() {
    let mut c = carrier();
    let world = c.world();
    let mut away = REST;
    away[0] += 1.5;
    away[3] -= 0.5;
    move_linear(&mut c, REST, away, 1.5).await.expect("execute");
    let mut watch = c.arm_state();
    let watcher = tokio::spawn(async move {
        let mut max_speed = [0.0f64; 6];
        while watch.changed().await.is_ok() {
            let s = *watch.borrow_and_update();
            for (m, v) in max_speed.iter_mut().zip(s.velocities_rad_s) {
                *m = m.max(v.abs());
            }
            if !s.moving {
                break;
            }
        }
        max_speed
    });
    assert_eq!(c.arm.named_configuration("rest"), Some(REST));
    assert_eq!(c.arm.named_configuration("home"), None);
    let t0 = Instant::now();
    c.arm
        .move_to_named("rest", &Progress::none())
        .await
        .expect("move");
    let elapsed = (Instant::now() - t0).as_secs_f64();
    assert!(max_diff(&world.joints_rad(), &REST) < 1e-12);
    // 1.5 rad at 1 rad/s and 2 rad/s²: at least 1.5 + 0.5 s for a
    // trapezoid, and this synchronized one is a little slower.
    assert!((2.0..2.5).contains(&elapsed), "{elapsed}");
    let max_speed = watcher.await.expect("watcher");
    assert!(max_speed.iter().all(|&v| v <= 1.0 + 1e-6), "{max_speed:?}");
    assert!(max_speed[0] > 0.9, "{max_speed:?}");
    let err = c
        .arm
        .move_to_named("home", &Progress::none())
        .await
        .expect_err("unknown");
    assert_eq!(err.kind(), ErrorKind::Rejected);
}

#[tokio::test(start_paused = true)]
async fn the_base_rejects_a_goal_inside_an_obstacle_and_stops_when_dropped() {
    let mut c = carrier();
    let world = c.world();
    // Beside the crate: the footprint's rim reaches into it.
    let err = c
        .base
        .navigate(&Pose::translation(2.9, 0.0, 0.0), &Progress::none())
        .await
        .expect_err("inside");
    assert_eq!(err.kind(), ErrorKind::Rejected);
    let err = c
        .base
        .navigate(&Pose::translation(20.0, 0.0, 0.0), &Progress::none())
        .await
        .expect_err("off the map");
    assert_eq!(err.kind(), ErrorKind::Rejected);
    assert_eq!(world.world_from_base(), Pose::identity());
    // Just clear of it is fine.
    let goal = pose_from_xyz_rpy([2.6, 0.0, 0.0], 0.0, 0.0, FRAC_PI_2);
    let (progress, watch_progress) = Progress::channel();
    tokio::select! {
        _ = c.base.navigate(&goal, &progress) => panic!("finished early"),
        () = tokio::time::sleep(Duration::from_millis(2000)) => {}
    }
    let p = world.world_from_base().translation.vector;
    let fraction = *watch_progress.borrow();
    assert!((p.x - 2.6 * fraction).abs() < 1e-9, "{p} at {fraction}");
    assert!(p.x > 0.9 && p.x < 1.1, "{p}");
    assert!(!world.base_moving());
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(world.world_from_base().translation.vector, p);
    c.base.stop().await.expect("stop");
    c.base.stop().await.expect("stop again");
    let lines = c.log().lines();
    assert_eq!(lines[3], "base: stop (dropped navigate)");
    assert_eq!(lines[4], "base: stop");
    let reached = c.base.navigate(&goal, &progress).await.expect("navigate");
    assert!(pose_close(&reached, &goal, 1e-9));
    assert_eq!(lines[2], "base: navigate (2.60, 0.00, 90°)");
}

#[tokio::test(start_paused = true)]
async fn the_gripper_needs_activation_and_misses_away_from_the_mav() {
    let mut c = carrier();
    let err = c.gripper.close(40.0, 0.05).await.expect_err("inactive");
    assert_eq!(err.kind(), ErrorKind::Rejected);
    let err = c.gripper.open().await.expect_err("inactive");
    assert_eq!(err.kind(), ErrorKind::Rejected);
    let t0 = Instant::now();
    c.gripper.activate().await.expect("activate");
    assert_eq!(Instant::now() - t0, ACTIVATION_TIME);
    c.gripper.activate().await.expect("idempotent");
    for (force, speed) in [(5.0, 0.05), (200.0, 0.05), (40.0, 1.0), (f64::NAN, 0.05)] {
        let err = c.gripper.close(force, speed).await.expect_err("range");
        assert_eq!(err.kind(), ErrorKind::Rejected);
    }
    // At rest, far from the dock: the fingers close on nothing.
    let t0 = Instant::now();
    let outcome = c.gripper.close(40.0, 0.07).await.expect("close");
    assert_eq!(outcome, GraspOutcome::Missed);
    assert!(((Instant::now() - t0).as_secs_f64() - 0.14 / 0.07).abs() < 1e-6);
    assert_eq!(c.gripper.position_m().await.expect("position"), 0.0);
    assert!(!*c.mav_held().borrow());
    assert_eq!(c.world().mav_location(), MavLocation::Docked);
    assert_eq!(c.gripper.fault().await.expect("fault"), None);

    // Slightly beside the grasp pose (3 cm along the base's y): a miss.
    let config = c.world().config().clone();
    let arm_from_gripper = config.base_from_arm.inverse()
        * Pose::translation(0.0, 0.03, 0.0)
        * config.base_from_dock
        * config.gripper_from_mav.inverse();
    let beside = ik(&c, &arm_from_gripper, &REST);
    c.gripper.open().await.expect("open");
    move_linear(&mut c, REST, beside, 2.0)
        .await
        .expect("execute");
    assert_eq!(
        c.gripper.close(40.0, 0.05).await.expect("close"),
        GraspOutcome::Missed
    );
}

#[tokio::test(start_paused = true)]
async fn a_grasp_miss_fault_leaves_the_mav_in_the_dock() {
    let mut c = carrier_with(vec![fault(
        Device::Gripper,
        "close",
        1,
        FaultEffect::GraspMiss,
    )]);
    c.gripper.activate().await.expect("activate");
    let grasp = grasp_joints(&c);
    move_linear(&mut c, REST, grasp, 2.0)
        .await
        .expect("execute");
    assert_eq!(
        c.gripper.close(40.0, 0.05).await.expect("close"),
        GraspOutcome::Missed
    );
    assert_eq!(c.world().mav_location(), MavLocation::Docked);
    // The second try finds it.
    c.gripper.open().await.expect("open");
    assert!(matches!(
        c.gripper.close(40.0, 0.05).await.expect("close"),
        GraspOutcome::Grasped { .. }
    ));
    // Put back and released at the dock, it is docked again.
    c.gripper.open().await.expect("open");
    assert_eq!(c.world().mav_location(), MavLocation::Docked);
}

#[tokio::test(start_paused = true)]
async fn a_timeout_fault_answers_late_and_moves_nothing() {
    let mut c = carrier_with(vec![fault(
        Device::Base,
        "navigate",
        2,
        FaultEffect::Timeout { after_s: 3.0 },
    )]);
    let goal = Pose::translation(0.5, 0.0, 0.0);
    c.base
        .navigate(&goal, &Progress::none())
        .await
        .expect("first");
    let t0 = Instant::now();
    let err = c
        .base
        .navigate(&Pose::identity(), &Progress::none())
        .await
        .expect_err("second");
    assert_eq!(err.kind(), ErrorKind::Timeout);
    assert_eq!(err.device(), Device::Base);
    assert_eq!(Instant::now() - t0, Duration::from_secs(3));
    assert_eq!(c.world().world_from_base(), goal);
    c.base
        .navigate(&Pose::identity(), &Progress::none())
        .await
        .expect("third");
    assert_eq!(c.log().count(Device::Base, "navigate"), 3);
}

#[tokio::test(start_paused = true)]
async fn a_disconnect_fails_that_call_and_every_later_one() {
    let mut c = carrier_with(vec![fault(
        Device::Camera,
        "capture",
        2,
        FaultEffect::Disconnect,
    )]);
    c.camera.capture().await.expect("first");
    for _ in 0..3 {
        let err = c.camera.capture().await.expect_err("gone");
        assert_eq!(err.kind(), ErrorKind::Disconnected);
    }
    // The other devices are unaffected.
    c.gripper.activate().await.expect("activate");
}

#[tokio::test(start_paused = true)]
async fn a_dropped_frame_times_out_after_one_period_and_skips_a_number() {
    let mut c = carrier();
    c.inject(fault(Device::Camera, "capture", 2, FaultEffect::DropFrame))
        .expect("valid fault");
    assert_eq!(c.camera.capture().await.expect("1").sequence, 1);
    let t0 = Instant::now();
    let err = c.camera.capture().await.expect_err("dropped");
    assert_eq!(err.kind(), ErrorKind::Timeout);
    // Tokio's timer rounds up to whole milliseconds.
    let late = (Instant::now() - t0).as_secs_f64() - SimCameraConfig::default().frame_period_s;
    assert!((0.0..0.001).contains(&late), "{late}");
    assert_eq!(c.camera.capture().await.expect("3").sequence, 3);
}

#[tokio::test(start_paused = true)]
async fn injected_faults_count_calls_from_the_injection() {
    let mut c = carrier();
    c.gripper.activate().await.expect("activate");
    c.gripper.close(40.0, 0.05).await.expect("close");
    c.gripper.close(40.0, 0.05).await.expect("close");
    c.inject(fault(
        Device::Gripper,
        "close",
        1,
        FaultEffect::Timeout { after_s: 1.0 },
    ))
    .expect("valid fault");
    let err = c.gripper.close(40.0, 0.05).await.expect_err("timeout");
    assert_eq!(err.kind(), ErrorKind::Timeout);
    c.gripper.close(40.0, 0.05).await.expect("close");
    // Bad specs are refused.
    assert!(
        c.inject(fault(Device::Camera, "capture", 0, FaultEffect::DropFrame))
            .is_err()
    );
    assert!(
        c.inject(fault(Device::Arm, "teleport", 1, FaultEffect::Disconnect))
            .is_err()
    );
    assert!(
        c.inject(fault(Device::Gripper, "close", 1, FaultEffect::DropFrame))
            .is_err()
    );
}

#[tokio::test(start_paused = true)]
async fn camera_noise_is_deterministic_with_the_seed() {
    let frames = |seed: u64| async move {
        let mut c = SimCarrier::new(SimCarrierConfig { seed, ..config() }).expect("valid");
        let a = c.camera.capture().await.expect("capture");
        let b = c.camera.capture().await.expect("capture");
        (a.points_in_camera, b.points_in_camera)
    };
    let (a1, b1) = frames(7).await;
    let (a2, b2) = frames(7).await;
    let (a3, _) = frames(8).await;
    let bits = |cloud: &crate::PointCloud| -> Vec<[u32; 3]> {
        cloud
            .points
            .iter()
            .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
            .collect()
    };
    assert_eq!(bits(&a1), bits(&a2));
    assert_eq!(bits(&b1), bits(&b2));
    assert_ne!(bits(&a1), bits(&b1));
    assert_ne!(bits(&a1), bits(&a3));
    // The noise and the dropouts have the configured size.
    let finite = |c: &crate::PointCloud| c.points.iter().filter(|p| p.z.is_finite()).count();
    let n = a1.len() as f64;
    let (fa, fb) = (finite(&a1) as f64, finite(&b1) as f64);
    assert!(fa > 0.3 * n, "{fa}");
    assert!((fa - fb).abs() < 0.01 * n);
    let diffs: Vec<f64> = a1
        .points
        .iter()
        .zip(&b1.points)
        .filter(|(p, q)| p.z.is_finite() && q.z.is_finite())
        .map(|(p, q)| f64::from(p.z - q.z))
        .collect();
    let sd = (diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64).sqrt();
    // Two independent draws: √2 σ.
    let want = 0.002 * 2f64.sqrt();
    assert!((sd - want).abs() < 0.1 * want, "{sd}");
}

#[test]
fn depth_is_along_the_optical_axis() {
    // A wall 2 m ahead of a camera looking along the world's x.
    let scene = Scene {
        name: "wall".into(),
        bounds_min_m: Point3::new(-5.0, -5.0, -5.0),
        bounds_max_m: Point3::new(5.0, 5.0, 5.0),
        floor_z_m: None,
        boxes: vec![SceneBox {
            name: "wall".into(),
            center_m: Point3::new(2.5, 0.0, 0.0),
            size_m: Vector3::new(1.0, 10.0, 10.0),
            yaw_rad: 0.0,
        }],
    };
    // Optical z along world x: camera x = -world y, camera y = -world z.
    let world_from_camera = pose_from_xyz_rpy([0.0; 3], -FRAC_PI_2, 0.0, -FRAC_PI_2);
    let config = SimCameraConfig {
        depth_noise_m: 0.0,
        dropout: 0.0,
        ..SimCameraConfig::default()
    };
    let intrinsics =
        crate::device::Intrinsics::from_fov(320, 240, config.hfov_rad, config.vfov_rad);
    let cloud = crate::camera::sim::render(&scene, &world_from_camera, &config, &intrinsics, 1, 1);
    assert_eq!(cloud.len(), 320 * 240);
    assert!(cloud.points.iter().all(|p| (p.z - 2.0).abs() < 1e-5));
    // The top-left pixel looks left (−x) and up (−y).
    let p = cloud.points[0];
    assert!(p.x < -1.0 && p.y < -0.9, "{p}");
    let back = world_from_camera * p.cast::<f64>();
    assert!((back.x - 2.0).abs() < 1e-5 && back.y > 1.0 && back.z > 0.9);
}

#[test]
fn bad_configs_are_refused() {
    let bad = |f: fn(&mut SimCarrierConfig)| {
        let mut config = config();
        f(&mut config);
        SimCarrier::new(config).expect_err("refused")
    };
    assert!(matches!(
        bad(|c| c.camera.width_px = 800),
        SimConfigError::CameraResolution { .. }
    ));
    assert!(matches!(
        bad(|c| c.camera.min_range_m = -1.0),
        SimConfigError::NotPositive { .. }
    ));
    assert!(matches!(
        bad(|c| c.camera.max_range_m = 0.1),
        SimConfigError::EmptyRange { .. }
    ));
    assert!(matches!(
        bad(|c| c.camera.dropout = 1.5),
        SimConfigError::NotAFraction { .. }
    ));
    assert!(matches!(
        bad(|c| c.max_velocity_rad_s[3] = 0.0),
        SimConfigError::NotPositive { .. }
    ));
    assert!(matches!(
        bad(|c| c.rest_joints_rad[0] = 10.0),
        SimConfigError::RestOutsideLimits
    ));
    assert!(matches!(
        bad(|c| c.faults.push(fault(
            Device::Arm,
            "execute",
            1,
            FaultEffect::Timeout { after_s: f64::NAN }
        ))),
        SimConfigError::Fault { index: 0, .. }
    ));
    let mut vga = config();
    vga.camera.width_px = 640;
    vga.camera.height_px = 480;
    assert!(SimCarrier::new(vga).is_ok());
}

#[tokio::test(start_paused = true)]
async fn the_devices_box_as_trait_objects_and_the_handles_outlive_them() {
    let c = carrier();
    let handles = c.handles();
    let SimCarrier {
        base,
        arm,
        gripper,
        camera,
        ..
    } = c;
    let mut base: Box<dyn MobileBase> = Box::new(base);
    let mut arm: Box<dyn Arm> = Box::new(arm);
    let mut gripper: Box<dyn Gripper> = Box::new(gripper);
    let mut camera: Box<dyn DepthCamera> = Box::new(camera);
    let task = tokio::spawn(async move {
        base.navigate(&Pose::translation(0.5, 0.0, 0.0), &Progress::none())
            .await
            .expect("navigate");
        arm.move_to_named("rest", &Progress::none())
            .await
            .expect("rest");
        gripper.activate().await.expect("activate");
        camera.capture().await.expect("capture").sequence
    });
    assert_eq!(task.await.expect("task"), 1);
    assert_eq!(
        handles.world().world_from_base(),
        Pose::translation(0.5, 0.0, 0.0)
    );
    assert_eq!(handles.log().snapshot().len(), 4);
    assert!(!*handles.mav_held().borrow());
    assert_eq!(handles.arm_state().borrow().positions_rad, REST);
}

#[tokio::test(start_paused = true)]
async fn a_dropped_close_still_grasps_and_a_dropped_named_move_logs_its_stop() {
    let mut c = carrier();
    c.gripper.activate().await.expect("activate");
    let grasp = grasp_joints(&c);
    move_linear(&mut c, REST, grasp, 2.0)
        .await
        .expect("execute");
    tokio::select! {
        _ = c.gripper.close(40.0, 0.03) => panic!("finished early"),
        () = tokio::time::sleep(Duration::from_millis(100)) => {}
    }
    // The fingers go on to the commanded position: the MAV is held.
    assert!(*c.mav_held().borrow());
    assert!((c.world().gripper_opening_m() - 0.0925).abs() < 1e-12);

    let none = Progress::none();
    tokio::select! {
        _ = c.arm.move_to_named("rest", &none) => panic!("finished early"),
        () = tokio::time::sleep(Duration::from_millis(500)) => {}
    }
    assert!(!c.world().arm_moving());
    let last = c.log().snapshot().last().cloned().expect("a record");
    assert_eq!(last.device, Device::Arm);
    assert_eq!(last.command, "stop");
    assert_eq!(last.detail, "(dropped move_to_named)");
    // The MAV moved with the arm as far as it got.
    let world = c.world();
    assert!(pose_close(
        &world.world_from_mav(),
        &(world.world_from_gripper() * world.config().gripper_from_mav),
        1e-12
    ));
    assert!(!pose_close(
        &world.world_from_mav(),
        &world.world_from_dock(),
        1e-3
    ));
}
