//! The abort ladder's return of a gripped MAV to its dock.

use super::retract::{Retracted, retract};
use super::{arm_joints, checker, execute, planner_params, straight, to_hal};
use crate::planning::PlanningError;
use crate::site::{DockPlate, Tool};
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::custody::Custody;

/// Why the gripped MAV was not put back on its dock with the arm home.
#[derive(Debug, thiserror::Error)]
pub enum DockError {
    #[error("no pick-up was planned, so no way back is known")]
    NoPickUp,
    #[error("no path back above the dock: {0}")]
    NoPath(PlanningError),
    /// A step of the way failed.
    #[error("{0}")]
    Fault(Fault),
    /// The MAV is on its dock, but the arm could not come home: why.
    #[error("{0}")]
    ArmStays(String),
}

impl From<Fault> for DockError {
    fn from(f: Fault) -> Self {
        DockError::Fault(f)
    }
}

/// Carries the gripped MAV back along a planned path to above its dock,
/// down into it, opens, backs out: the mission's `return_to_dock`.
pub async fn return_to_dock(ctx: &mut Ctx) -> Result<(), DockError> {
    let (Some(site), Some(map), Some(j)) = (
        ctx.recovery.site.clone(),
        ctx.recovery.map.clone(),
        ctx.recovery.pick_up,
    ) else {
        return Err(DockError::NoPickUp);
    };
    let attached = checker(ctx, &site, &map, Tool::ClosedWithMav, DockPlate::Included).await?;
    let q = arm_joints(ctx).await?;
    let params = planner_params(ctx);
    let path = ctx
        .compute("plan the way back to the dock", move |cancel| {
            crate::planning::plan(&attached, &q, &[j.lift], &params, Some(cancel))
        })
        .await?
        .map_err(DockError::NoPath)?;
    let back = to_hal(ctx, "time the way back", &path.trajectory)?;
    execute(ctx, &back, "carry the MAV back above its dock").await?;
    let down = straight(ctx, &[j.lift, j.grasp])?;
    execute(ctx, &down, "set the MAV on its dock").await?;
    ctx.call(mavlaunch_hal::Device::Gripper, "open (at the dock)", |d| {
        d.gripper.open()
    })
    .await?;
    ctx.set_custody(Custody::Docked);
    let out = straight(ctx, &[j.grasp, j.pregrasp])?;
    execute(ctx, &out, "back out of the dock").await?;
    // Then home: the gripper is empty now.
    match retract(ctx).await? {
        Retracted::AtRest | Retracted::Moved => Ok(()),
        Retracted::Stays(why) => Err(DockError::ArmStays(why)),
    }
}
