//! The supervisor's arm motions, all in one place: the pure preparation
//! (`prepare`: the dock's pick-up configurations and timed trajectories in
//! the HAL's form), the moves the states make through [`Ctx::call`] (the
//! arm's rest, its joints, planned and straight moves with the grip
//! watched while the MAV is carried, the collision model and the planner's
//! parameters), the retract to rest ([`retract`]) and the abort ladder's
//! return of a gripped MAV to its dock (`dock`).

mod dock;
mod prepare;
pub mod retract;

use std::sync::Arc;

use mavlaunch_hal::Device;
use mavlaunch_hal::device::{JointTrajectory, watch_grip};
use mavlaunch_hal::models::kinematics::Joints;

pub use dock::{DockError, return_to_dock};
pub use prepare::{MotionError, PickUpJoints, pick_up_joints};
pub use retract::{Retracted, retract, retract_after_hold, retract_in_ladder, stays_without_a_map};

use super::abort::AbortCause;
use super::context::{Ctx, Fault};
use super::custody::Custody;
use crate::collision::CollisionChecker;
use crate::planning::{Plan, PlanError, PlannerParams, PlanningError, plan};

/// How far the arm may be from a configuration and still be "at" it.
pub const AT_JOINTS_TOL_RAD: f64 = 0.02;

pub fn at_joints(a: &Joints, b: &Joints) -> bool {
    (0..6).all(|j| (a[j] - b[j]).abs() <= AT_JOINTS_TOL_RAD)
}

/// The arm's rest configuration: the arm's own, else the built-in one.
pub fn rest_joints(ctx: &Ctx) -> Joints {
    ctx.devices
        .arm
        .named_configuration("rest")
        .unwrap_or(crate::launch::REST_JOINTS)
}

pub fn planner_params(ctx: &Ctx) -> PlannerParams {
    PlannerParams {
        rrt: crate::planning::RrtParams {
            max_iterations: ctx.mission.planning.planning_iterations,
            seed: ctx.seed,
            ..Default::default()
        },
        max_velocity_rad_s: ctx.carrier.arm.max_velocity_rad_s,
        max_acceleration_rad_s2: ctx.carrier.arm.max_acceleration_rad_s2,
        ..PlannerParams::default()
    }
}

/// The arm's joints, as the arm reports them.
pub async fn arm_joints(ctx: &mut Ctx) -> Result<Joints, Fault> {
    let state = ctx
        .call(Device::Arm, "read the arm's state", |d| d.arm.state())
        .await?;
    ctx.tape.joints(state.positions_rad);
    Ok(state.positions_rad)
}

/// How often the grip is read while the arm carries the MAV.
const GRIP_WATCH_PERIOD: std::time::Duration = std::time::Duration::from_millis(50);

/// Executes `trajectory`, recording the command; a fault keeps its kind.
/// While the MAV is gripped the grip is watched meanwhile: a grip that no
/// longer holds (the MAV slipped out) or cannot be read stops the arm (the
/// motion's future is dropped, which commands the stop) and is a fault,
/// with custody unknown.
pub async fn execute(ctx: &mut Ctx, trajectory: &JointTrajectory, what: &str) -> Result<(), Fault> {
    let (progress, _forward) = ctx.progress_along(Some(trajectory));
    let label = format!("execute {what} ({:.2} s)", trajectory.duration_s());
    if ctx.custody != Custody::Gripped {
        let r = ctx
            .ask(Device::Arm, &label, |d| {
                d.arm.execute(trajectory, &progress)
            })
            .await;
        return r.map_err(|e| ctx.device_fault(what, 1, &e));
    }
    let devices = &mut ctx.devices;
    let slipped = tokio::select! {
        r = devices.arm.execute(trajectory, &progress) => Ok(r),
        grip = watch_grip(devices.gripper.as_mut(), GRIP_WATCH_PERIOD) => Err(grip),
    };
    match slipped {
        Ok(r) => {
            ctx.command(Device::Arm, label, &r);
            r.map_err(|e| ctx.device_fault(what, 1, &e))
        }
        Err(grip) => {
            let why = match &grip {
                Ok(status) => {
                    format!("the gripper no longer holds the MAV ({status:?}): it slipped out")
                }
                Err(e) => format!("the grip could not be read: {e}"),
            };
            ctx.command::<(), _>(Device::Arm, format!("{label} (stopped)"), &Err(why.clone()));
            ctx.set_custody(Custody::Unknown);
            Err(ctx.fail(AbortCause::Unexpected, what, why))
        }
    }
}

/// A planner trajectory in the arm's form; one that cannot be is a bug.
pub fn to_hal(
    ctx: &Ctx,
    what: &str,
    t: &crate::planning::TimedTrajectory,
) -> Result<JointTrajectory, Fault> {
    prepare::to_hal(t).map_err(|e| ctx.fail(AbortCause::Internal, what, e.to_string()))
}

/// A straight joint-space move through `waypoints` at the carrier's
/// limits.
pub fn straight(ctx: &Ctx, waypoints: &[Joints]) -> Result<JointTrajectory, Fault> {
    prepare::straight(&ctx.carrier, waypoints)
        .map_err(|e| ctx.fail(AbortCause::Internal, "time a move", e.to_string()))
}

/// Plans a path from `from` to any of `goals` in `checker` off the
/// runtime; `Ok(Err(_))` when there is none.
pub async fn plan_path(
    ctx: &mut Ctx,
    checker: &Arc<CollisionChecker>,
    from: Joints,
    goals: Vec<Joints>,
) -> Result<Result<Plan, PlanningError>, Fault> {
    let (checker, params) = (checker.clone(), planner_params(ctx));
    ctx.compute("plan a move", move |cancel| {
        plan(&checker, &from, &goals, &params, Some(cancel))
    })
    .await
}

/// Plans and executes a move from `from` to `to`; false when there is no
/// path (nothing moved).
pub async fn move_arm(
    ctx: &mut Ctx,
    checker: &Arc<CollisionChecker>,
    from: Joints,
    to: Joints,
    label: &str,
) -> Result<bool, Fault> {
    match plan_path(ctx, checker, from, vec![to]).await? {
        Ok(p) => {
            let trajectory = to_hal(ctx, "time a move", &p.trajectory)?;
            execute(ctx, &trajectory, &format!("move to {label}")).await?;
            Ok(true)
        }
        Err(PlanningError::Plan(PlanError::Cancelled { .. })) => Err(ctx.fail(
            AbortCause::Operator,
            "plan a move",
            "the planner was cancelled",
        )),
        Err(_) => Ok(false),
    }
}

/// The collision model for `tool` in `map` at the site, built off the
/// runtime.
pub async fn checker(
    ctx: &mut Ctx,
    site: &crate::site::Site,
    map: &Arc<crate::map::OccupancyMap>,
    tool: crate::site::Tool,
    plate: crate::site::DockPlate,
) -> Result<Arc<CollisionChecker>, Fault> {
    // Off the runtime: building the obstacle grid and its distance field
    // takes milliseconds, which the loop must not spend (an abort could
    // not be served meanwhile).
    let (site, map) = (site.clone(), map.clone());
    let built = ctx
        .compute("build the collision model", move |_| {
            site.checker_in(&map, crate::site::MapCoverage::LaunchRegion, tool, plate)
        })
        .await?;
    built.map(Arc::new).map_err(|e| {
        ctx.fail(
            AbortCause::Internal,
            "build the collision model",
            e.to_string(),
        )
    })
}
