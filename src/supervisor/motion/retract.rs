//! Bringing the arm home with its gripper empty: after the scouting
//! flight, and in the abort ladder whenever an abort leaves the arm away
//! from rest with nothing in the hand. The path is planned in the current
//! map at the site where the base stopped; a start in contact may touch
//! only what it already touches until it leaves that contact
//! (`plan_from_contact`). Where no safe path exists the arm stays, and
//! the caller holds for a person with this module's explanation.

use mavlaunch_hal::models::kinematics::Joints;
use serde_json::json;

use super::{arm_joints, at_joints, checker, execute, planner_params, rest_joints, to_hal};
use crate::planning::plan_from_contact;
use crate::site::{DockPlate, Tool};
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::custody::Custody;

/// How a retract ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Retracted {
    /// The arm was at rest already.
    AtRest,
    /// The arm moved back to rest.
    Moved,
    /// The arm stays where it is: why, what was tried, and what a person
    /// must do.
    Stays(String),
}

/// Planner seeds the retract tries before it gives up.
const RETRACT_SEEDS: u64 = 3;

/// What an operator must do with an arm that cannot come home by itself.
const BY_HAND: &str = "move the arm to rest by hand (the teach pendant's free drive or a manual move), then release the hold with `confirm --hold`";

fn fmt_joints(q: &Joints) -> String {
    let deg: Vec<String> = q.iter().map(|v| format!("{:.1}", v.to_degrees())).collect();
    format!("[{}]°", deg.join(", "))
}

/// Brings the arm home when an operator releases a hold with the MAV on
/// its dock: the same retract as after a mission, planned in the map the
/// run left, recorded under the state the run ended in (`ended_in`), step
/// `RetractAfterHold`.
pub async fn retract_after_hold(
    ctx: &mut Ctx,
    ended_in: crate::supervisor::StateId,
) -> Result<Retracted, Fault> {
    ctx.enter_state(ended_in);
    ctx.enter_step("RetractAfterHold").await?;
    retract(ctx).await
}

/// What an operator is told of an arm this daemon cannot plan a way home
/// for (it restarted since the run, so it has no map of the site).
pub fn stays_without_a_map(q: &Joints) -> String {
    format!(
        "the arm is at {}, away from rest, and no map of the site is known to plan its way back in (the daemon has restarted since the run); {BY_HAND}",
        fmt_joints(q)
    )
}

/// Brings the arm, its gripper empty, back to rest.
pub async fn retract(ctx: &mut Ctx) -> Result<Retracted, Fault> {
    let rest = rest_joints(ctx);
    let q = arm_joints(ctx).await?;
    if at_joints(&q, &rest) {
        return Ok(Retracted::AtRest);
    }
    let (Some(site), Some(map)) = (ctx.recovery.site.clone(), ctx.recovery.map.clone()) else {
        let why = format!(
            "the arm stays at {}, away from rest: no map of the site is known to plan its way back in; {BY_HAND}",
            fmt_joints(&q)
        );
        ctx.note(why.clone(), json!({}));
        return Ok(Retracted::Stays(why));
    };
    let open = checker(ctx, &site, &map, Tool::OpenEmpty, DockPlate::Included).await?;
    // Near the dock the only way out is back along the approach.
    let towards: Vec<Joints> = ctx
        .recovery
        .pick_up
        .map(|p| vec![p.pregrasp])
        .unwrap_or_default();
    let params = planner_params(ctx);
    // A few seeds: a budget that one seed exhausts another may not.
    let planned = ctx
        .compute("plan the retract", move |cancel| {
            let mut last = None;
            for k in 0..RETRACT_SEEDS {
                let mut p = params.clone();
                p.rrt.seed = params.rrt.seed.wrapping_add(k);
                match plan_from_contact(&open, &q, &[rest], &towards, &p, Some(cancel)) {
                    Ok(plan) => return Ok(plan),
                    Err(e) => last = Some(e),
                }
            }
            Err(last.unwrap_or(crate::planning::EscapeError::NoEscape {
                contacts: Vec::new(),
                tried: 0,
            }))
        })
        .await?;
    match planned {
        Ok(p) => {
            let trajectory = to_hal(ctx, "time the retract", &p.trajectory)?;
            execute(ctx, &trajectory, "retract to rest").await?;
            Ok(Retracted::Moved)
        }
        Err(e) => {
            let why = format!(
                "the arm stays at {}: tried to plan back to rest in the current map, and {e}; {BY_HAND}",
                fmt_joints(&q)
            );
            ctx.note(why.clone(), json!({}));
            Ok(Retracted::Stays(why))
        }
    }
}

/// The ladder's retract: only with the gripper known empty (a released MAV
/// must have landed first); what it leaves for a person, if anything.
pub async fn retract_in_ladder(ctx: &mut Ctx) -> Option<String> {
    match ctx.custody {
        Custody::Docked | Custody::Landed => {}
        c => {
            return Some(format!(
                "the arm was not retracted: the MAV is {c}, not known to be clear of the gripper"
            ));
        }
    }
    match retract(ctx).await {
        Ok(Retracted::AtRest | Retracted::Moved) => None,
        Ok(Retracted::Stays(why)) => Some(why),
        Err(fault) => Some(fault.to_string()),
    }
}
