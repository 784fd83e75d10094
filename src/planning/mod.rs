//! Arm motion planning: RRT-Connect to any of a set of goal
//! configurations, shortcutting, and time parameterisation into a
//! trajectory sampled for streaming to the controller. Pure and
//! synchronous; cancellable through a flag the caller may set at any time.

mod bench;
mod escape;
mod rrt;
mod shortcut;
mod timing;
mod viewpoints;

#[cfg(test)]
mod tests;

use std::sync::atomic::AtomicBool;

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::Joints;

use crate::collision::CollisionChecker;

pub use bench::{Query, SetupError, SiteSetup, peer_problem, queries, site_setup};
pub use escape::{EscapeError, plan_from_contact};
pub(crate) use rrt::max_abs;
pub use rrt::{PlanError, RrtParams, RrtSession, SessionStats, rrt_connect};
pub use shortcut::{path_length, shortcut};
pub use timing::{TimedTrajectory, TimingError, time_parameterize};
pub use viewpoints::{
    L515_FOV_RAD, Viewpoint, ViewpointPlan, ViewpointRequest, look_at, plan_viewpoints,
    unknown_in_view,
};

/// Everything one query needs besides the checker.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerParams {
    pub rrt: RrtParams,
    /// Random shortcut attempts after the greedy pass.
    pub shortcut_attempts: usize,
    pub max_velocity_rad_s: Joints,
    pub max_acceleration_rad_s2: Joints,
    /// Trajectory sample rate (a UR controller takes 500 Hz).
    pub rate_hz: f64,
}

impl Default for PlannerParams {
    /// UR5e-like operating limits: 180 deg/s and 360 deg/s^2 on every joint.
    fn default() -> Self {
        Self {
            rrt: RrtParams::default(),
            shortcut_attempts: 40,
            max_velocity_rad_s: [std::f64::consts::PI; 6],
            max_acceleration_rad_s2: [2.0 * std::f64::consts::PI; 6],
            rate_hz: 500.0,
        }
    }
}

/// A planned motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Waypoints after shortcutting, start first.
    pub waypoints: Vec<Joints>,
    /// Waypoints of the raw RRT-Connect path.
    pub raw_waypoints: usize,
    pub trajectory: TimedTrajectory,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanningError {
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Timing(#[from] TimingError),
}

/// Plans from `start` to any of `goals`, shortcuts and times the path.
pub fn plan(
    checker: &CollisionChecker,
    start: &Joints,
    goals: &[Joints],
    params: &PlannerParams,
    cancel: Option<&AtomicBool>,
) -> Result<Plan, PlanningError> {
    let raw = rrt_connect(checker, start, goals, &params.rrt, cancel)?;
    finish(checker, &raw, params)
}

/// A raw planner path shortcut and timed.
pub fn finish(
    checker: &CollisionChecker,
    raw: &[Joints],
    params: &PlannerParams,
) -> Result<Plan, PlanningError> {
    let waypoints = shortcut(checker, raw, params.shortcut_attempts, params.rrt.seed);
    let trajectory = time_parameterize(
        &waypoints,
        &params.max_velocity_rad_s,
        &params.max_acceleration_rad_s2,
        params.rate_hz,
    )?;
    Ok(Plan {
        raw_waypoints: raw.len(),
        waypoints,
        trajectory,
    })
}

/// The goal configurations that put the tool (the gripper's virtual end
/// effector) at `world_from_tool`, nearest to `seed` first.
pub fn goals_for_tool_pose(
    checker: &CollisionChecker,
    world_from_tool: &Pose,
    seed: &Joints,
) -> Result<Vec<Joints>, PlanError> {
    let arm_from_tool = checker.world_from_arm().inverse() * world_from_tool;
    checker
        .kinematics()
        .ik_tool(&arm_from_tool, Some(seed))
        .map_err(|_| PlanError::GoalUnreachable)
}

/// Plans to a tool pose: the goal set is every IK solution of the pose.
pub fn plan_to_tool_pose(
    checker: &CollisionChecker,
    start: &Joints,
    world_from_tool: &Pose,
    params: &PlannerParams,
    cancel: Option<&AtomicBool>,
) -> Result<Plan, PlanningError> {
    let goals = goals_for_tool_pose(checker, world_from_tool, start)?;
    plan(checker, start, &goals, params, cancel)
}
