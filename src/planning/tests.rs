//! End-to-end planning on a pocket scene: RRT-Connect, shortcutting and
//! timing, every sampled configuration checked again.

use std::f64::consts::FRAC_PI_2;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Point3, Vector3};

use mavlaunch_hal::models::kinematics::{ArmKinematics, DhParams, JointLimits, Joints};
use mavlaunch_hal::{Pose, Scene, SceneBox};

use super::*;
use crate::collision::{
    Collision, CollisionChecker, Environment, GripperState, RobotGeometry, ToolSetup,
    UnknownPolicy, robot_bodies,
};
use crate::map::{Aabb, OccupancyMap};

fn pocket_scene() -> Scene {
    let b = |name: &str, c: [f64; 3], s: [f64; 3]| SceneBox {
        name: name.into(),
        center_m: Point3::from(c),
        size_m: Vector3::from(s),
        yaw_rad: 0.0,
    };
    Scene {
        name: "pocket".into(),
        bounds_min_m: Point3::new(-1.0, -1.2, -0.05),
        bounds_max_m: Point3::new(1.6, 1.2, 1.8),
        floor_z_m: Some(0.0),
        boxes: vec![
            b("platform", [0.75, 0.0, 0.2], [0.5, 0.8, 0.4]),
            b("left", [0.75, 0.3, 0.65], [0.5, 0.2, 0.5]),
            b("right", [0.75, -0.3, 0.65], [0.5, 0.2, 0.5]),
            b("bricks", [1.05, 0.0, 0.5], [0.1, 0.4, 0.2]),
        ],
    }
}

fn checker() -> CollisionChecker {
    let map = OccupancyMap::from_scene(&pocket_scene(), 0.05).unwrap();
    let kin = ArmKinematics::new(
        DhParams::ur5e(),
        JointLimits::ur_default(),
        Pose::translation(0.0, 0.0, 0.2),
    );
    let tool = ToolSetup {
        gripper: GripperState::Closed,
        mav: None,
    };
    let bodies = robot_bodies(
        &RobotGeometry::ur5e_2f140(),
        &Pose::translation(0.0, -0.085, 0.07),
        &tool,
    );
    let region = Aabb::new(Point3::new(-1.0, -1.2, -0.05), Point3::new(1.6, 1.2, 1.8));
    let env = Environment::from_map(&map, &region, UnknownPolicy::Obstacle).unwrap();
    // The arm on a mast 0.45 m above the floor, the carrier body left out.
    CollisionChecker::new(
        kin,
        Pose::identity(),
        Pose::translation(0.0, 0.0, 0.45),
        &bodies,
        Vec::new(),
        env,
    )
    .unwrap()
}

fn dense_check(c: &CollisionChecker, tr: &TimedTrajectory) {
    for (k, q) in tr.positions_rad.iter().enumerate() {
        assert!(c.config_free(q), "sample {k} collides: {q:?}");
    }
}

const UP: Joints = [0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0];

#[test]
fn plans_into_the_pocket_and_back() {
    let c = checker();
    assert!(c.config_free(&UP));
    // Tool pointing forward (+x) into the pocket at 0.55 m height.
    let into = Pose::from_parts(
        nalgebra::Translation3::new(0.62, 0.0, 0.6),
        nalgebra::UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0),
    );
    let params = PlannerParams::default();
    let there = plan_to_tool_pose(&c, &UP, &into, &params, None).unwrap();
    dense_check(&c, &there.trajectory);
    let end = there.waypoints.last().unwrap();
    let reached = c.world_from_arm() * c.kinematics().base_from_tool(end);
    assert!((reached.translation.vector - into.translation.vector).norm() < 1e-9);
    assert!(there.waypoints.len() <= there.raw_waypoints);
    // And back to the start configuration.
    let back = plan(&c, end, &[UP], &params, None).unwrap();
    dense_check(&c, &back.trajectory);
    assert_eq!(back.waypoints.last(), Some(&UP));
}

#[test]
fn failures_are_typed() {
    let c = checker();
    let params = PlannerParams::default();
    // The upper arm pitched 1 rad below the horizontal reaches down into
    // the platform in front of the arm.
    let into_the_box = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    assert!(!c.config_free(&into_the_box));
    let r = plan(&c, &into_the_box, &[UP], &params, None);
    assert!(
        matches!(
            r,
            Err(PlanningError::Plan(PlanError::StartInCollision(
                Collision::Environment { .. }
            )))
        ),
        "{r:?}"
    );
    let too_far = Pose::translation(3.0, 0.0, 0.5);
    assert!(matches!(
        plan_to_tool_pose(&c, &UP, &too_far, &params, None),
        Err(PlanningError::Plan(PlanError::GoalUnreachable))
    ));
    let in_the_platform = Pose::translation(0.6, 0.0, 0.3);
    let r = plan_to_tool_pose(&c, &UP, &in_the_platform, &params, None);
    assert!(
        matches!(
            r,
            Err(PlanningError::Plan(PlanError::AllGoalsInCollision { .. }))
        ),
        "{r:?}"
    );
    let cancel = AtomicBool::new(true);
    cancel.store(true, Ordering::Relaxed);
    let far_goal = [std::f64::consts::PI, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0];
    let r = plan(&c, &UP, &[far_goal], &params, Some(&cancel));
    assert!(
        matches!(
            r,
            Err(PlanningError::Plan(PlanError::Cancelled { iterations: 0 }))
        ),
        "{r:?}"
    );
}

#[test]
fn same_seed_same_path() {
    let c = checker();
    let into = Pose::from_parts(
        nalgebra::Translation3::new(0.62, 0.05, 0.6),
        nalgebra::UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0),
    );
    let params = PlannerParams::default();
    let a = plan_to_tool_pose(&c, &UP, &into, &params, None).unwrap();
    let b = plan_to_tool_pose(&c, &UP, &into, &params, None).unwrap();
    assert_eq!(a.waypoints, b.waypoints);
}

/// A mission at (0, 0) turned 90 degrees to the left, L0 0.65 m ahead
/// (world (0, 0.65, 0.5)), with `planning` as its `[planning]` table.
fn turned_mission(planning: &str) -> crate::config::Mission {
    let text = format!(
        "name = \"m\"\n\
         site.world_from_site = {{ x_m = 0, y_m = 0, yaw_deg = 90 }}\n\
         [launch]\nl0 = {{ xyz_m = [0.65, 0, 0.5] }}\n\
         search = {{ half_extents_m = [0.3, 0.15, 0.2] }}\n\
         [planning]\n{planning}"
    );
    match crate::config::mission_from_str(&text, "m.toml", crate::config::Format::Toml) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn unknown_space_is_an_obstacle_where_the_mission_says() {
    use crate::config::Carrier;

    let launch =
        turned_mission("unknown_space = \"obstacle_in_launch_region\"\nunknown_margin_m = 0.1\n");
    let everywhere = turned_mission("unknown_space = \"obstacle\"\n");
    let world_from_base = Pose::from_parts(
        nalgebra::Translation3::identity(),
        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2),
    );
    use crate::site::{MapCoverage, Site, Tool};
    use std::sync::Arc;
    let at = |m: &crate::config::Mission| {
        Site::new(
            Arc::new(Carrier::builtin()),
            Arc::new(m.clone()),
            world_from_base,
        )
    };
    assert_eq!(
        at(&everywhere).unknown_policy(MapCoverage::Whole),
        UnknownPolicy::Obstacle
    );
    // The site-frame box turns with the site: half extents (0.15, 0.3, 0.2)
    // in the world, plus the 0.1 m margin.
    let UnknownPolicy::ObstacleInside(b) = at(&launch).unknown_policy(MapCoverage::Whole) else {
        panic!("inside a box")
    };
    assert!(
        (b.min - Point3::new(-0.25, 0.25, 0.2)).norm() < 1e-9,
        "{b:?}"
    );
    assert!(
        (b.max - Point3::new(0.25, 1.05, 0.8)).norm() < 1e-9,
        "{b:?}"
    );

    // Known space covers only the near half of the launch region.
    let scene = Scene {
        name: "half-known".into(),
        bounds_min_m: Point3::new(-0.5, 0.2, -0.05),
        bounds_max_m: Point3::new(0.5, 0.6, 1.0),
        floor_z_m: Some(0.0),
        boxes: Vec::new(),
    };
    let carrier = Carrier::builtin();
    let (Ok(strict), Ok(lenient)) = (
        site_setup(&carrier, &everywhere, &scene, Tool::ClosedWithMav),
        site_setup(&carrier, &launch, &scene, Tool::ClosedWithMav),
    ) else {
        panic!("both set up")
    };
    let blocked = |s: &SiteSetup, x: f64, y: f64, z: f64| {
        s.checker
            .environment()
            .sphere_collides(&Point3::new(x, y, z), 0.001)
    };
    // Unknown, behind the carrier: an obstacle only when it is everywhere.
    assert!(blocked(&strict, 0.025, -0.775, 1.025));
    assert!(!blocked(&lenient, 0.025, -0.775, 1.025));
    // Unknown, in the far half of the launch region: an obstacle for both.
    assert!(blocked(&strict, 0.025, 0.875, 0.525));
    assert!(blocked(&lenient, 0.025, 0.875, 0.525));
    // Known free space, for both.
    assert!(!blocked(&strict, 0.025, 0.425, 0.525));
    assert!(!blocked(&lenient, 0.025, 0.425, 0.525));
    // The carrier's body comes from the carrier file: chassis, mast, dock plate.
    assert_eq!(strict.checker.carrier_boxes().len(), 3);
    assert_eq!(
        strict.checker.carrier_boxes(),
        &RobotGeometry::from_carrier(&carrier).carrier_boxes[..]
    );
}
