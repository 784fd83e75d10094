//! Navigate: the base drives to the site. Everything after plans where the
//! base stopped, not where it was sent; a stop further off than the
//! mission's arrival tolerance sends the base to its goal once more.

use mavlaunch_hal::{Device, ErrorKind, Pose};
use serde_json::json;

use super::{NavigateNext, Reconstruct};
use crate::site::{Site, nominal_world_from_base};
use crate::supervisor::context::{Ctx, Fault};

/// The base drives to the site.
#[derive(Debug)]
pub struct Navigate;

impl Navigate {
    pub async fn run(self, ctx: &mut Ctx) -> Result<NavigateNext, Fault> {
        let goal = nominal_world_from_base(&ctx.mission);
        let reached = drive_to(ctx, &goal)
            .await
            .map_err(|e| ctx.device_fault("drive to the site", 1, &e))?;
        let site = Site::new(ctx.carrier.clone(), ctx.mission.clone(), reached)
            .with_rest_joints(crate::supervisor::motion::rest_joints(ctx));
        ctx.recovery.site = Some(site.clone());
        Ok(NavigateNext::Reconstruct(Reconstruct { site, map: None }))
    }
}

/// How far `reached` stopped from `goal`: metres, and radians of heading.
pub(super) fn arrival_error(goal: &Pose, reached: &Pose) -> (f64, f64) {
    let off = reached.translation.vector - goal.translation.vector;
    let turned = (reached.rotation.inverse() * goal.rotation).angle();
    (off.xy().norm(), turned)
}

/// One drive to `goal`, recorded, the base marked moving meanwhile, and
/// where it stopped noted.
pub(super) async fn drive_once(ctx: &mut Ctx, goal: &Pose) -> mavlaunch_hal::Result<Pose> {
    let (progress, _forward) = ctx.progress();
    ctx.base_moving = true;
    let t = goal.translation.vector;
    let what = format!("navigate ({:.2}, {:.2})", t.x, t.y);
    let reached = ctx
        .ask(Device::Base, &what, |d| d.base.navigate(goal, &progress))
        .await;
    // A drive that failed may have left the base moving: the ladder's
    // base step reads it and stops it.
    let reached = reached?;
    ctx.base_moving = false;
    let (off_m, turned_rad) = arrival_error(goal, &reached);
    ctx.note(
        format!(
            "reached ({:.3}, {:.3}), {:.1} cm and {:.2}° from the goal",
            reached.translation.x,
            reached.translation.y,
            off_m * 100.0,
            turned_rad.to_degrees()
        ),
        json!({
            "xyz_m": [reached.translation.x, reached.translation.y, reached.translation.z],
            "yaw_rad": reached.rotation.euler_angles().2,
            "goal_xyz_m": [t.x, t.y, t.z],
            "off_m": off_m,
            "off_rad": turned_rad,
        }),
    );
    ctx.tape.base(reached);
    Ok(reached)
}

/// Drives the base to `goal`; where it stops further off than the
/// mission's `navigate.arrival_tolerance_m` or `_deg`, sends it once more
/// (a real base stops anywhere within its own goal tolerance). Returns
/// where it stopped last.
pub(super) async fn drive_to(ctx: &mut Ctx, goal: &Pose) -> mavlaunch_hal::Result<Pose> {
    let reached = drive_once(ctx, goal).await?;
    if within_tolerance(ctx, goal, &reached) {
        return Ok(reached);
    }
    send_again(ctx, goal, reached, "").await
}

/// Whether `reached` is within the mission's arrival tolerance of `goal`.
pub(super) fn within_tolerance(ctx: &Ctx, goal: &Pose, reached: &Pose) -> bool {
    let nav = ctx.mission.navigate;
    let (off_m, turned_rad) = arrival_error(goal, reached);
    off_m <= nav.arrival_tolerance_m && turned_rad <= nav.arrival_tolerance_rad
}

/// Sends the base to `goal` once more from `reached`, beyond the
/// tolerance (`why` says more); where it stops then.
pub(super) async fn send_again(
    ctx: &mut Ctx,
    goal: &Pose,
    reached: Pose,
    why: &str,
) -> mavlaunch_hal::Result<Pose> {
    let nav = ctx.mission.navigate;
    let (off_m, turned_rad) = arrival_error(goal, &reached);
    ctx.note(
        format!(
            "stopped {:.1} cm and {:.2}° from the goal, beyond the mission's {:.1} cm and {:.2}°{why}: sent once more",
            off_m * 100.0,
            turned_rad.to_degrees(),
            nav.arrival_tolerance_m * 100.0,
            nav.arrival_tolerance_rad.to_degrees()
        ),
        json!({ "off_m": off_m, "off_rad": turned_rad }),
    );
    match drive_once(ctx, goal).await {
        Ok(again) => Ok(again),
        // The base refuses the same goal from where it stands now (its
        // own tolerance met): it stays where it stopped.
        Err(e) if e.kind() == ErrorKind::Rejected => {
            ctx.note(
                format!("the base refused the goal again: {e}; it stays where it stopped"),
                json!({}),
            );
            Ok(reached)
        }
        Err(e) => Err(e),
    }
}
