//! The arm's motions the states need: the dock's pick-up configurations,
//! collision models built off the runtime, and timed trajectories in the
//! HAL's form.

use mavlaunch_hal::device::JointTrajectory;
use mavlaunch_hal::models::kinematics::Joints;

use crate::collision::CollisionChecker;
use crate::config::Carrier;
use crate::planning::{TimedTrajectory, time_parameterize};
use crate::site::Site;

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

/// Joint configurations for the pick-up: a collision-free pre-grasp (gripper
/// open), the grasp and the lift on the same IK branch, the straight moves
/// between them free of everything but the dock plate.
pub fn pick_up_joints(
    site: &Site,
    open: &CollisionChecker,
    open_no_plate: &CollisionChecker,
    closed_no_plate: &CollisionChecker,
    seed: &Joints,
) -> Result<PickUpJoints, MotionError> {
    let [pre_w, grasp_w, lift_w] = site.pick_up_poses();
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
