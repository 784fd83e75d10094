//! PickUp: open, approach the dock on a planned path, reach round the MAV,
//! close (custody unknown until the gripper says what it found), verify,
//! lift. A missed grasp reopens and tries again.

use std::sync::Arc;

use mavlaunch_hal::Device;
use mavlaunch_hal::device::GraspOutcome;
use serde_json::json;

use super::{ExecuteLaunch, LaunchChoice, PickUpNext};
use crate::map::OccupancyMap;
use crate::site::{DockPlate, Tool};
use crate::supervisor::abort::AbortCause;
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::custody::Custody;
use crate::supervisor::motion::{checker, execute, plan_path, rest_joints, straight, to_hal};

/// Takes the MAV from its dock.
#[derive(Debug)]
pub struct PickUp {
    pub choice: LaunchChoice,
    pub map: Arc<OccupancyMap>,
}

impl PickUp {
    pub async fn run(self, ctx: &mut Ctx) -> Result<PickUpNext, Fault> {
        if ctx.mission.confirm.before_pick_up {
            ctx.enter_step("ConfirmPickUp").await?;
            ctx.gate("the pick-up").await?;
        }
        let mission = ctx.mission.clone();
        let j = self.choice.pick_up;
        let rest = rest_joints(ctx);

        ctx.enter_step("Approach").await?;
        ctx.call(Device::Gripper, "open", |d| d.gripper.open())
            .await?;
        let site = &self.choice.site;
        let open = checker(ctx, site, &self.map, Tool::OpenEmpty, DockPlate::Included).await?;
        let planned = plan_path(ctx, &open, rest, vec![j.pregrasp])
            .await?
            .map_err(|e| ctx.fail(AbortCause::NoPath, "plan the approach", e.to_string()))?;
        let approach = to_hal(ctx, "time the approach", &planned.trajectory)?;
        execute(ctx, &approach, "approach the dock").await?;
        let in_move = straight(ctx, &[j.pregrasp, j.grasp])?;
        let out_move = straight(ctx, &[j.grasp, j.pregrasp])?;
        execute(ctx, &in_move, "reach round the MAV").await?;

        let attempts = mission.pick_up.grasp_attempts;
        let (force_n, speed_m_s) = (
            mission.pick_up.grasp_force_n,
            mission.pick_up.grasp_speed_m_s,
        );
        let mut grasped = false;
        for attempt in 1..=attempts {
            ctx.enter_step("Grasp").await?;
            // Until the gripper says what it found, the MAV may be between
            // closed fingers (a cut-off or failed close): an abort holds,
            // and so does a restart after a crash.
            ctx.set_custody(Custody::Unknown);
            let outcome = ctx
                .call_attempt(
                    Device::Gripper,
                    format!("close {force_n} N {speed_m_s} m/s (attempt {attempt})"),
                    attempt,
                    |d| d.gripper.close(force_n, speed_m_s),
                )
                .await?;
            ctx.enter_step("Verify").await?;
            match outcome {
                GraspOutcome::Grasped { width_m } => {
                    ctx.grasp_width_m = Some(width_m);
                    ctx.set_custody(Custody::Gripped);
                    ctx.note(
                        format!("grasped, {:.1} mm between the fingers", width_m * 1e3),
                        json!({ "attempt": attempt }),
                    );
                    grasped = true;
                    break;
                }
                GraspOutcome::Missed => {
                    // Nothing between the fingers: the MAV is still on its dock.
                    ctx.set_custody(Custody::Docked);
                    ctx.note(format!("grasp {attempt} of {attempts} missed"), json!({}));
                    ctx.call_attempt(Device::Gripper, "open (after a miss)", attempt, |d| {
                        d.gripper.open()
                    })
                    .await?;
                    if attempt < attempts {
                        // Back off and come in again.
                        execute(ctx, &out_move, "back off from the dock").await?;
                        execute(ctx, &in_move, "reach round the MAV again").await?;
                    }
                }
            }
        }
        if !grasped {
            // Leave the dock clear before the abort retracts the arm.
            execute(ctx, &out_move, "back off from the dock").await?;
            return Err(ctx.fail(
                AbortCause::Unexpected,
                "grasp the MAV",
                format!("the MAV was not detected between the fingers after {attempts} grasps"),
            ));
        }
        ctx.enter_step("Lift").await?;
        let lift = straight(ctx, &[j.grasp, j.lift])?;
        execute(ctx, &lift, "lift the MAV off its dock").await?;
        Ok(PickUpNext::ExecuteLaunch(ExecuteLaunch {
            choice: self.choice,
            map: self.map,
        }))
    }
}
