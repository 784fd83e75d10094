//! Reposition: no launch was feasible from where the base stopped, so the
//! carrier searches base poses near the site, in the map it has built, for
//! one from which the world-fixed L0 region offers a launch, drives there
//! through the same base driver, and maps again what the new pose needs.

use std::sync::Arc;

use mavlaunch_hal::{ErrorKind, Pose};
use serde::Serialize;
use serde_json::json;

use super::navigate::{arrival_error, drive_once, send_again, within_tolerance};
use super::{Aborted, Reconstruct, RepositionNext};
use crate::map::OccupancyMap;
use crate::site::{Site, nominal_world_from_base};
use crate::supervisor::abort::AbortCause;
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::motion::rest_joints;
use crate::supervisor::reposition::{
    BasePoseReport, BasePoseRequest, offers_launch, search_base_pose,
};

/// The base pose grid's steps.
const STEP_M: f64 = 0.05;
const STEP_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// Poses judged per reposition, at most (each qualifying one's neighbours
/// included).
const MAX_JUDGED: usize = 96;
/// Drives to chosen poses per reposition, at most (a goal the base refuses
/// is passed over and the search goes on).
const MAX_DRIVES: usize = 3;

/// No launch was feasible where the base stands.
#[derive(Debug)]
pub struct Reposition {
    pub site: Site,
    pub map: Arc<OccupancyMap>,
    /// Why: what PlanLaunch found.
    pub reason: String,
}

/// One reposition, as the journal and `summary.json` keep it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RepositionRecord {
    pub attempt: u32,
    pub reason: String,
    /// Where the base stood, the pose chosen and where it stopped (world:
    /// x, y in metres, yaw in degrees).
    pub from: [f64; 3],
    pub goal: [f64; 3],
    pub reached: [f64; 3],
    /// The launch the chosen pose offered in the map (world, metres).
    pub launch_xyz_m: [f64; 3],
    /// Poses judged, and why those before it were not chosen.
    pub judged: usize,
    pub footprint_blocked: usize,
    pub no_pick_up: usize,
    pub no_launch: usize,
    /// Goals the base refused before this one.
    pub refused: usize,
    /// Of the chosen pose's neighbours at the arrival tolerance, how many
    /// offered a launch too.
    pub neighbours_qualifying: usize,
}

fn ground(p: &Pose) -> [f64; 3] {
    [
        p.translation.x,
        p.translation.y,
        mavlaunch_hal::types::math::yaw_of(&p.rotation).to_degrees(),
    ]
}

impl Reposition {
    pub async fn run(self, ctx: &mut Ctx) -> Result<RepositionNext, Fault> {
        let nav = ctx.mission.navigate;
        let attempt = u32::try_from(ctx.repositions.len()).unwrap_or(u32::MAX) + 1;
        let rest = rest_joints(ctx);
        let from = *self.site.world_from_base();
        // Where the base has stood without a launch: the first stop and
        // every reposition's.
        let mut tried: Vec<Pose> = std::iter::once(from)
            .chain(ctx.repositions.iter().map(|r| {
                Pose::from_parts(
                    nalgebra::Translation3::new(r.reached[0], r.reached[1], from.translation.z),
                    mavlaunch_hal::types::math::rotation_z(r.reached[2].to_radians()),
                )
            }))
            .collect();
        let mut refused = 0;
        loop {
            ctx.enter_step("SearchPoses").await?;
            let req = BasePoseRequest {
                radius_m: nav.reposition_radius_m,
                radius_rad: nav.reposition_radius_rad,
                step_m: STEP_M,
                step_rad: STEP_RAD,
                tried: tried.clone(),
                // The grid's own spacing, less a little: the next pose over
                // is judged again.
                near_m: 0.5 * STEP_M,
                near_rad: 0.5 * STEP_RAD,
                tolerance_m: nav.arrival_tolerance_m,
                tolerance_rad: nav.arrival_tolerance_rad,
                max_judged: MAX_JUDGED,
                seed: ctx.seed,
            };
            let (site, map) = (self.site.clone(), self.map.clone());
            let report = ctx
                .compute("search base poses", move |cancel| {
                    search_base_pose(&site, &map, &rest, &req, Some(cancel))
                })
                .await?;
            let data = report_json(&report);
            let Some((goal, launch)) = report.chosen else {
                let why = format!(
                    "no base pose within {:.2} m and {:.0}° of the site offers a feasible launch in the map: {}",
                    nav.reposition_radius_m,
                    nav.reposition_radius_rad.to_degrees(),
                    summary(&report)
                );
                ctx.note(why.clone(), data);
                let fault = ctx.fail(AbortCause::NoFeasibleLaunch, "reposition", why);
                return Ok(RepositionNext::Aborted(Aborted { fault }));
            };
            let site_goal = nominal_world_from_base(&ctx.mission);
            let (off_m, off_rad) = arrival_error(&site_goal, &goal);
            ctx.note(
                format!(
                    "reposition {attempt}: to ({:.3}, {:.3}, {:.1}°), {:.1} cm and {:.1}° from the site, offering a launch at ({:.3}, {:.3}, {:.3}) m ({} of its {} neighbours at the arrival tolerance too)",
                    goal.translation.x,
                    goal.translation.y,
                    mavlaunch_hal::types::math::yaw_of(&goal.rotation).to_degrees(),
                    off_m * 100.0,
                    off_rad.to_degrees(),
                    launch.x,
                    launch.y,
                    launch.z,
                    report.neighbours_qualifying,
                    crate::supervisor::reposition::NEIGHBOURS
                ),
                data,
            );
            ctx.enter_step("Drive").await?;
            let reached = match self.drive(ctx, &goal, &rest).await? {
                Ok(p) => p,
                Err(e) if e.kind() == ErrorKind::Rejected && refused + 1 < MAX_DRIVES => {
                    // The base's own map says no: pass the pose over.
                    ctx.note(format!("the base refused the pose: {e}"), json!({}));
                    refused += 1;
                    tried.push(goal);
                    continue;
                }
                Err(e) => return Err(ctx.device_fault("drive to the new base pose", 1, &e)),
            };
            let record = RepositionRecord {
                attempt,
                reason: self.reason.clone(),
                from: ground(&from),
                goal: ground(&goal),
                reached: ground(&reached),
                launch_xyz_m: [launch.x, launch.y, launch.z],
                judged: report.judged,
                footprint_blocked: report.footprint_blocked,
                no_pick_up: report.no_pick_up,
                no_launch: report.no_launch,
                refused,
                neighbours_qualifying: report.neighbours_qualifying,
            };
            ctx.note(
                format!(
                    "reposition {attempt} done: the base stands at ({:.3}, {:.3}, {:.1}°)",
                    record.reached[0], record.reached[1], record.reached[2]
                ),
                json!({ "reposition": record }),
            );
            ctx.repositions.push(record);
            let site = self.site.with_base(reached);
            ctx.recovery.site = Some(site.clone());
            return Ok(RepositionNext::Reconstruct(Reconstruct {
                site,
                map: Some(self.map),
            }));
        }
    }
}

impl Reposition {
    /// Drives to `goal`. Where the base stops beyond the mission's arrival
    /// tolerance it is sent once more, unless a launch is feasible from
    /// where it stopped (judged in the map, as the search judged the goal):
    /// a second drive could only make it worse.
    async fn drive(
        &self,
        ctx: &mut Ctx,
        goal: &Pose,
        rest: &mavlaunch_hal::models::kinematics::Joints,
    ) -> Result<mavlaunch_hal::Result<Pose>, Fault> {
        let reached = match drive_once(ctx, goal).await {
            Ok(p) => p,
            Err(e) => return Ok(Err(e)),
        };
        if within_tolerance(ctx, goal, &reached) {
            return Ok(Ok(reached));
        }
        let (site, map, rest, seed) = (self.site.clone(), self.map.clone(), *rest, ctx.seed);
        let feasible = ctx
            .compute("judge where the base stopped", move |cancel| {
                offers_launch(&site, &map, &rest, &reached, seed, Some(cancel))
            })
            .await?;
        if feasible {
            ctx.note(
                "stopped beyond the arrival tolerance, but a launch is feasible from there: it stays",
                json!({}),
            );
            return Ok(Ok(reached));
        }
        Ok(send_again(ctx, goal, reached, ", and no launch is feasible from there").await)
    }
}

fn summary(r: &BasePoseReport) -> String {
    format!(
        "{} poses judged of {} ({} with the body on an occupied voxel, {} without a pick-up, {} without a launch), {} passed over as tried{}",
        r.judged,
        r.candidates,
        r.footprint_blocked,
        r.no_pick_up,
        r.no_launch,
        r.near_tried,
        if r.judged >= MAX_JUDGED {
            format!(" (at most {MAX_JUDGED} are judged)")
        } else {
            String::new()
        }
    )
}

fn report_json(r: &BasePoseReport) -> serde_json::Value {
    json!({
        "candidates": r.candidates,
        "judged": r.judged,
        "near_tried": r.near_tried,
        "footprint_blocked": r.footprint_blocked,
        "no_pick_up": r.no_pick_up,
        "no_launch": r.no_launch,
        "neighbours_qualifying": r.neighbours_qualifying,
        "cancelled": r.cancelled,
    })
}
