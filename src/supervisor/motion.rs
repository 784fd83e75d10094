//! The arm's motions the states need: planned paths in the current map,
//! the dock's pick-up poses, and timed trajectories in the HAL's form.

use mavlaunch_hal::Pose;
use mavlaunch_hal::device::JointTrajectory;
use mavlaunch_hal::kinematics::Joints;
use nalgebra::{Point3, Translation3, Vector3};

use crate::collision::{
    CollisionChecker, Environment, GripperState, Part, RobotGeometry, ToolSetup, UnknownPolicy,
    dock_plate, robot_bodies,
};
use crate::config::{Carrier, Mission, SearchRegion, UnknownSpace};
use crate::map::{Aabb, OccupancyMap};
use crate::planning::{TimedTrajectory, planning_region, time_parameterize};

/// Why a motion cannot be prepared.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    #[error("building the collision model: {0}")]
    Model(String),
    #[error("the dock's {0} pose is out of the arm's reach")]
    Unreachable(&'static str),
    #[error("no collision-free {0}")]
    Blocked(&'static str),
    #[error("timing the motion: {0}")]
    Timing(String),
}

/// The launch search region around L0 grown by `margin_m`, world frame.
pub fn launch_region(mission: &Mission, world_from_base: &Pose, margin_m: f64) -> Aabb {
    let world_from_l0 = world_from_base * mission.launch.base_from_l0;
    let half = match mission.launch.search {
        SearchRegion::Box { half_extents_m } => {
            world_from_base.rotation.to_rotation_matrix().matrix().abs() * half_extents_m
        }
        SearchRegion::Ball { radius_m } => Vector3::repeat(radius_m),
    } + Vector3::repeat(margin_m);
    let l0 = Point3::from(world_from_l0.translation.vector);
    Aabb::new(l0 - half, l0 + half)
}

/// The margin around the launch region where unknown space still counts
/// when the mission treats it as an obstacle everywhere: the arm's motions
/// in a partial map (mapping, the pick-up behind the carrier) then keep
/// out of the unseen launch region only.
pub const DEFAULT_UNKNOWN_MARGIN_M: f64 = 0.1;

/// Where unknown space is an obstacle for the arm's motions before and
/// around the launch: the launch search region grown by the mission's
/// `unknown_margin_m` ([`DEFAULT_UNKNOWN_MARGIN_M`] when the mission makes
/// unknown space an obstacle everywhere, which a partial map cannot
/// honour), the margin capped so the box stays clear of the arm's base
/// housing. The housing stands fixed on the carrier, where nothing unseen
/// can be, and no camera view ever sees it; a box reaching into it would
/// make every configuration collide.
pub fn unknown_policy(
    carrier: &Carrier,
    mission: &Mission,
    world_from_base: &Pose,
) -> UnknownPolicy {
    let margin_m = match mission.planning.unknown_space {
        UnknownSpace::ObstacleInLaunchRegion { margin_m } => margin_m,
        UnknownSpace::Obstacle => DEFAULT_UNKNOWN_MARGIN_M,
    };
    let region = launch_region(mission, world_from_base, 0.0);
    let world_from_arm = world_from_base * carrier.arm.base_from_arm;
    let geometry = RobotGeometry::from_carrier(carrier);
    // The clearance between the bare region and the housing's spheres
    // (link 0, in the arm's base frame): the grown box must not reach them.
    let clearance_m = geometry
        .links
        .iter()
        .filter(|b| b.part == Part::Link(0))
        .flat_map(|b| b.spheres.iter())
        .map(|s| {
            let c = world_from_arm * s.center;
            box_distance(&region, &c) - s.radius_m
        })
        .fold(f64::INFINITY, f64::min);
    // Half a voxel short of touching: the environment blocks whole voxels
    // whose centre lies in the box.
    let cap_m = (clearance_m - 0.5 * mission.launch.voxel_m).max(0.0);
    UnknownPolicy::ObstacleInside(launch_region(mission, world_from_base, margin_m.min(cap_m)))
}

/// The smallest distance per axis the box must grow by to reach `p`:
/// growing an axis-aligned box by `m` on every side reaches `p` exactly
/// when this is at most `m` (the grown box is a box, not a rounded one).
fn box_distance(b: &Aabb, p: &Point3<f64>) -> f64 {
    (0..3)
        .map(|i| (b.min[i] - p[i]).max(p[i] - b.max[i]).max(0.0))
        .fold(0.0, f64::max)
}

/// The checker for `tool` in `map` with the carrier at `world_from_base`;
/// `with_dock_plate` false leaves the dock plate out of the carrier's body
/// (the gripper's fingers reach round the docked MAV to its plate).
pub fn checker_in(
    carrier: &Carrier,
    world_from_base: &Pose,
    map: &OccupancyMap,
    unknown: UnknownPolicy,
    tool: &ToolSetup,
    with_dock_plate: bool,
) -> Result<CollisionChecker, MotionError> {
    let floor_z_m = world_from_base.translation.z - map.resolution_m();
    let region = planning_region(carrier, world_from_base, floor_z_m);
    let env = Environment::from_map(map, &region, unknown)
        .map_err(|e| MotionError::Model(e.to_string()))?;
    let geometry = RobotGeometry::from_carrier(carrier);
    let plate = dock_plate(&carrier.mav.base_from_dock, carrier.mav.size_m.z);
    let boxes = geometry
        .carrier_boxes
        .iter()
        .copied()
        .filter(|b| with_dock_plate || *b != plate)
        .collect();
    let flange_from_camera =
        carrier.gripper.flange_from_gripper * carrier.camera.gripper_from_camera;
    let bodies = robot_bodies(&geometry, &flange_from_camera, tool);
    CollisionChecker::new(
        carrier.arm_kinematics(),
        *world_from_base,
        carrier.arm.base_from_arm,
        &bodies,
        boxes,
        env,
    )
    .map_err(|e| MotionError::Model(e.to_string()))
}

/// [`checker_in`] on a blocking thread: building the obstacle grid and its
/// distance field takes milliseconds, which the supervisor's loop must not
/// spend (an abort could not be served meanwhile).
pub async fn checker_in_background(
    carrier: &Carrier,
    world_from_base: &Pose,
    map: &OccupancyMap,
    unknown: UnknownPolicy,
    tool: &ToolSetup,
    with_dock_plate: bool,
) -> Result<CollisionChecker, MotionError> {
    let (c, w, m, t) = (carrier.clone(), *world_from_base, map.clone(), tool.clone());
    super::context::compute(move |_| checker_in(&c, &w, &m, unknown, &t, with_dock_plate))
        .await
        .map_err(|e| MotionError::Model(e.to_string()))?
}

pub fn open_empty() -> ToolSetup {
    ToolSetup {
        gripper: GripperState::Open,
        mav: None,
    }
}

pub fn closed_with_mav(carrier: &Carrier) -> ToolSetup {
    ToolSetup {
        gripper: GripperState::Closed,
        mav: Some((
            carrier.gripper.flange_from_gripper * carrier.mav.gripper_from_mav,
            carrier.mav.size_m,
        )),
    }
}

/// The three arm configurations of a pick-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickUpJoints {
    /// Gripper open, `approach_m` back from the MAV along its axis.
    pub pregrasp: Joints,
    /// Fingers around the docked MAV.
    pub grasp: Joints,
    /// The MAV lifted `lift_m` straight up off its dock.
    pub lift: Joints,
}

/// World poses of the gripper for the pick-up at the dock.
pub fn pick_up_poses(carrier: &Carrier, mission: &Mission, world_from_base: &Pose) -> [Pose; 3] {
    let world_from_grasp =
        world_from_base * carrier.mav.base_from_dock * carrier.mav.gripper_from_mav.inverse();
    let pregrasp = world_from_grasp * Translation3::new(0.0, 0.0, -mission.pick_up.approach_m);
    let lift = Translation3::new(0.0, 0.0, mission.pick_up.lift_m) * world_from_grasp;
    [pregrasp, world_from_grasp, lift]
}

/// Joint configurations for the pick-up: a collision-free pre-grasp (gripper
/// open), the grasp and the lift on the same IK branch, the straight moves
/// between them free of everything but the dock plate.
pub fn pick_up_joints(
    carrier: &Carrier,
    mission: &Mission,
    open: &CollisionChecker,
    open_no_plate: &CollisionChecker,
    closed_no_plate: &CollisionChecker,
    seed: &Joints,
) -> Result<PickUpJoints, MotionError> {
    let [pre_w, grasp_w, lift_w] = pick_up_poses(carrier, mission, open.world_from_base());
    let arm_from_world = open.world_from_arm().inverse();
    let kin = open.kinematics();
    let pres = kin
        .ik_tool(&(arm_from_world * pre_w), Some(seed))
        .map_err(|_| MotionError::Unreachable("pre-grasp"))?;
    for pregrasp in pres {
        if open.check(&pregrasp).is_some() {
            continue;
        }
        let Some(grasp) = kin
            .ik_tool(&(arm_from_world * grasp_w), Some(&pregrasp))
            .ok()
            .and_then(|s| s.first().copied())
        else {
            continue;
        };
        let Some(lift) = kin
            .ik_tool(&(arm_from_world * lift_w), Some(&grasp))
            .ok()
            .and_then(|s| s.first().copied())
        else {
            continue;
        };
        let near = |a: &Joints, b: &Joints| (0..6).all(|j| (a[j] - b[j]).abs() < 0.6);
        if near(&pregrasp, &grasp)
            && near(&grasp, &lift)
            && open_no_plate.motion_free(&pregrasp, &grasp)
            && closed_no_plate.motion_free(&grasp, &lift)
            && open.check(&lift).is_none()
        {
            return Ok(PickUpJoints {
                pregrasp,
                grasp,
                lift,
            });
        }
    }
    Err(MotionError::Blocked("pick-up at the dock"))
}

/// A planner trajectory in the form the arm takes.
pub fn to_hal(t: &TimedTrajectory) -> Result<JointTrajectory, MotionError> {
    JointTrajectory::new(t.dt_s, t.positions_rad.clone())
        .map_err(|e| MotionError::Timing(e.to_string()))
}

/// A straight joint-space move through `waypoints`, timed at the carrier's
/// limits.
pub fn straight(carrier: &Carrier, waypoints: &[Joints]) -> Result<JointTrajectory, MotionError> {
    let t = time_parameterize(
        waypoints,
        &carrier.arm.max_velocity_rad_s,
        &carrier.arm.max_acceleration_rad_s2,
        500.0,
    )
    .map_err(|e| MotionError::Timing(e.to_string()))?;
    to_hal(&t)
}
