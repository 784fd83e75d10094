//! ExecuteLaunch: a second opinion on the launch path and the takeoff
//! volume from another geometry engine, then the arm carries the MAV along
//! ξref to the launch pose, stopping once on the way for the last look: a
//! fresh depth frame of the takeoff volume, against which the rest of the
//! path and the volume are checked again (see `launch::last_look`). When
//! something has entered them, the MAV is not carried on: the launch is
//! planned again from where the arm stands, in the map with the frame in
//! it, once; failing that the mission aborts safely (the ladder carries
//! the MAV home around what was seen). A camera that is a recording
//! (`backend = "bag"`) has no frame of the present: the look is skipped,
//! and the record says so.

use std::sync::Arc;

use mavlaunch_hal::Device;
use mavlaunch_hal::models::kinematics::Joints;
use nalgebra::Point3;
use serde_json::json;

use super::{ExecuteLaunchNext, LaunchChoice, Release};
use crate::config::CameraBackend;
use crate::launch::last_look::{self, LookPoint};
use crate::launch::{LaunchError, LaunchPlan, LaunchSetup, search, verify_launch};
use crate::map::OccupancyMap;
use crate::site::MapCoverage;
use crate::supervisor::abort::AbortCause;
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::motion::{arm_joints, at_joints, execute, to_hal};

/// Carries the MAV along ξref to the launch pose.
#[derive(Debug)]
pub struct ExecuteLaunch {
    pub choice: LaunchChoice,
    /// The map the launch was planned in.
    pub map: Arc<OccupancyMap>,
}

/// How often a launch is planned again after a last look found its way
/// blocked.
const MAX_REPLANS: u32 = 1;
/// Depth captures tried for the last look.
const CAPTURE_ATTEMPTS: u32 = 3;
/// The camera's minimum range (an L515's).
const MIN_RANGE_M: f64 = 0.25;
/// A look whose frame has a depth on fewer than one pixel in this many is
/// covered, not a look.
const BLIND_SHARE_INV: usize = 100;

/// What one last look saw and what the mission did about it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LastLookRecord {
    /// 1 for the planned launch, 2 for the one planned again.
    pub attempt: u32,
    pub look: LookPoint,
    /// The share of the takeoff volume the camera could see, 0 to 1.
    pub coverage: f64,
    /// The frame's pixels, and the points with a depth kept after the
    /// robot and the MAV were cut out (`points_of_self`).
    pub pixels: usize,
    pub points: usize,
    pub points_of_self: usize,
    /// Points of the frame in the takeoff volume or the arm's way ahead.
    pub intruding: usize,
    /// Voxels hit where the map held no surface, and those in the takeoff
    /// volume.
    pub new_hits: usize,
    pub hits_in_volume: usize,
    /// The rest of ξref and the takeoff volume were free in the fresh map.
    pub free: bool,
    pub first_hit: Option<String>,
    /// `carried_on`, `replanned` or `aborted`; `skipped` when the camera
    /// cannot see the present (a recording).
    pub action: &'static str,
    /// Why it was aborted, or the launch planned again (world, metres).
    pub detail: Option<String>,
    pub replanned_launch_xyz_m: Option<[f64; 3]>,
    /// Points of the takeoff volume in view hidden behind a surface where
    /// the map saw free space (see `last_look::hidden_by_change`).
    pub hidden_by_change: usize,
    /// The second opinion in the map with the frame, for the record.
    pub in_voxels: crate::launch::Verdict,
}

/// Refuses to move unless the arm stands where the path starts.
async fn arm_at_path_start(ctx: &mut Ctx, first: &Joints) -> Result<(), Fault> {
    let q = arm_joints(ctx).await?;
    if at_joints(&q, first) {
        return Ok(());
    }
    Err(ctx.fail(
        AbortCause::Unexpected,
        "start the launch path",
        format!("the arm is at {q:?}, the path starts at {first:?}"),
    ))
}

impl LastLookRecord {
    /// No look was taken, for `why`.
    fn skipped(attempt: u32, look: LookPoint, why: &str) -> Self {
        Self {
            attempt,
            coverage: look.coverage(),
            look,
            pixels: 0,
            points: 0,
            points_of_self: 0,
            intruding: 0,
            new_hits: 0,
            hits_in_volume: 0,
            free: false,
            first_hit: None,
            action: "skipped",
            detail: Some(why.to_owned()),
            replanned_launch_xyz_m: None,
            hidden_by_change: 0,
            in_voxels: crate::launch::Verdict {
                free: false,
                samples: 0,
                obstacle_voxels: 0,
                first_hit: None,
            },
        }
    }
}

impl ExecuteLaunch {
    pub async fn run(mut self, ctx: &mut Ctx) -> Result<ExecuteLaunchNext, Fault> {
        ctx.enter_step("CheckPath").await?;
        self.second_opinion(ctx).await?;
        let mut attempt = 1;
        loop {
            ctx.enter_step("Carry").await?;
            let setup = self.choice.setup.clone();
            let plan = self.choice.plan.clone();
            let gripper_from_camera = ctx.carrier.camera.gripper_from_camera;
            let max_range_m = ctx.mission.mapping.max_range_m;
            let look = ctx
                .compute("choose the last look's place on ξref", move |_| {
                    last_look::choose_look(
                        &setup,
                        &plan,
                        &gripper_from_camera,
                        MIN_RANGE_M,
                        max_range_m,
                    )
                })
                .await?;
            if ctx.carrier.camera.backend == CameraBackend::Bag {
                // A recording holds the mapping's views and nothing of the
                // present: there is no last look to take, and that is said.
                let why = "the camera is a recording (backend \"bag\"): it has no frame of the world as it is now";
                ctx.note(format!("no last look: {why}"), json!({ "look": look }));
                ctx.last_looks
                    .push(LastLookRecord::skipped(attempt, look, why));
                let trajectory = to_hal(
                    ctx,
                    "time the launch path",
                    &self.choice.plan.plan.trajectory,
                )?;
                arm_at_path_start(ctx, &trajectory.first()).await?;
                execute(ctx, &trajectory, "the launch path ξref").await?;
                return Ok(ExecuteLaunchNext::Release(Release {
                    choice: self.choice,
                }));
            }
            let (before, after) = last_look::split_at(&self.choice.plan.plan.waypoints, &look);
            arm_at_path_start(ctx, &before.first().copied().unwrap_or(look.joints)).await?;
            if before.len() >= 2 {
                let leg = self.leg(ctx, before)?;
                let trajectory = to_hal(ctx, "time the launch path", &leg.plan.trajectory)?;
                execute(ctx, &trajectory, "the launch path ξref, to the last look").await?;
            }

            ctx.enter_step("LastLook").await?;
            let ahead = self.leg(ctx, after)?;
            let (record, updated) = self.look(ctx, attempt, look, &ahead).await?;
            ctx.recovery.map = Some(updated.clone());
            if record.free {
                ctx.note(
                    format!(
                        "the last look: the takeoff volume and the rest of ξref are free ({:.0} % of the volume in view, {} points)",
                        100.0 * record.coverage,
                        record.points
                    ),
                    json!({ "last_look": record }),
                );
                ctx.last_looks.push(record);
                self.map = updated;
                ctx.enter_step("FinalLeg").await?;
                if ahead.plan.waypoints.len() >= 2 {
                    let trajectory = to_hal(ctx, "time the launch path", &ahead.plan.trajectory)?;
                    execute(
                        ctx,
                        &trajectory,
                        "the launch path ξref, after the last look",
                    )
                    .await?;
                }
                return Ok(ExecuteLaunchNext::Release(Release {
                    choice: self.choice,
                }));
            }
            let hit = record.first_hit.clone().unwrap_or_default();
            if attempt > MAX_REPLANS {
                let mut record = record;
                record.action = "aborted";
                let why = format!(
                    "the last look found the way blocked again ({hit}) after {MAX_REPLANS} new plan"
                );
                record.detail = Some(why.clone());
                ctx.note(why.clone(), json!({ "last_look": record }));
                ctx.last_looks.push(record);
                return Err(ctx.fail(AbortCause::NoFeasibleLaunch, "the last look", why));
            }
            ctx.enter_step("Replan").await?;
            let q = arm_joints(ctx).await?;
            match self.replan(ctx, updated.clone(), q).await? {
                Ok((setup, plan)) => {
                    let t = plan.candidate.world_from_mav.translation.vector;
                    let mut record = record;
                    record.action = "replanned";
                    record.replanned_launch_xyz_m = Some([t.x, t.y, t.z]);
                    record.detail = Some(format!(
                        "something entered the takeoff volume or the path ({hit}); a new launch at ({:.3}, {:.3}, {:.3}) m, {:.3} m from L0",
                        t.x, t.y, t.z, plan.candidate.distance_m
                    ));
                    ctx.note(
                        format!("the last look: the way is blocked ({hit}); launching elsewhere"),
                        json!({ "last_look": record }),
                    );
                    ctx.last_looks.push(record);
                    self.choice.setup = setup;
                    self.choice.plan = plan;
                    self.map = updated;
                    attempt += 1;
                }
                Err(why) => {
                    let mut record = record;
                    record.action = "aborted";
                    let why = format!(
                        "the last look found the way blocked ({hit}), and {why}: the MAV is not released"
                    );
                    record.detail = Some(why.clone());
                    ctx.note(why.clone(), json!({ "last_look": record }));
                    ctx.last_looks.push(record);
                    return Err(ctx.fail(AbortCause::NoFeasibleLaunch, "the last look", why));
                }
            }
        }
    }

    /// The second opinion on the whole launch, before the arm moves.
    async fn second_opinion(&self, ctx: &mut Ctx) -> Result<(), Fault> {
        let (setup, plan, map) = (
            self.choice.setup.clone(),
            self.choice.plan.clone(),
            self.map.clone(),
        );
        let unknown = self.choice.site.unknown_rule(MapCoverage::LaunchRegion);
        let verdict = ctx
            .compute("verify the launch path", move |_| {
                verify_launch(&setup, &map, &unknown, &plan)
            })
            .await?;
        // The planner's own verdict: the path passed its motion checks and
        // the takeoff its volume checks, or it would not have been chosen.
        let planner = "collision-free (the launch search's checks)";
        let data = json!({ "planner": planner, "parry3d": verdict });
        if !verdict.free {
            let hit = verdict.first_hit.clone().unwrap_or_default();
            ctx.note("the second opinion disagrees with the plan", data);
            return Err(ctx.fail(
                AbortCause::Disagreement,
                "verify the launch path",
                format!("the planner found the path {planner}; parry3d finds: {hit}"),
            ));
        }
        ctx.note(
            format!(
                "the second opinion agrees: {} samples and the takeoff volume free of {} obstacle voxels",
                verdict.samples, verdict.obstacle_voxels
            ),
            data,
        );
        Ok(())
    }

    /// The chosen launch with its path cut to `waypoints`.
    fn leg(&self, ctx: &Ctx, waypoints: Vec<Joints>) -> Result<LaunchPlan, Fault> {
        last_look::with_path(&self.choice.setup, &self.choice.plan, waypoints)
            .map_err(|e| ctx.fail(AbortCause::Internal, "time the launch path", e.to_string()))
    }

    /// Takes the last look's frame where the arm stands and judges the way
    /// ahead in the map with it. Returns the record (action `carried_on`
    /// until the caller decides otherwise) and the map with the frame.
    async fn look(
        &self,
        ctx: &mut Ctx,
        attempt: u32,
        look: LookPoint,
        ahead: &LaunchPlan,
    ) -> Result<(LastLookRecord, Arc<OccupancyMap>), Fault> {
        let mut frame = None;
        for n in 1..=CAPTURE_ATTEMPTS {
            let what = format!("capture the last look (attempt {n})");
            match ctx.ask(Device::Camera, &what, |d| d.camera.capture()).await {
                Ok(f) => {
                    frame = Some(f);
                    break;
                }
                Err(e) if e.kind() == mavlaunch_hal::ErrorKind::Timeout && n < CAPTURE_ATTEMPTS => {
                }
                Err(e) => return Err(ctx.device_fault("capture the last look", n, &e)),
            }
        }
        let Some(frame) = frame else {
            return Err(ctx.fail(
                AbortCause::Unexpected,
                "capture the last look",
                "no frame: the MAV is not released blind",
            ));
        };
        let q = ctx
            .call(Device::Arm, "read the arm's state", |d| d.arm.state())
            .await?
            .positions_rad;
        ctx.tape.joints(q);
        let setup = self.choice.setup.clone();
        let map = self.map.clone();
        let ahead = ahead.clone();
        let unknown = self.choice.site.unknown_rule(MapCoverage::LaunchRegion);
        let gripper_from_camera = ctx.carrier.camera.gripper_from_camera;
        let max_range_m = ctx.mission.mapping.max_range_m;
        let intrinsics = ctx.devices.camera.intrinsics();
        let judged = ctx
            .compute("judge the last look", move |_| {
                let world_from_camera =
                    last_look::world_from_camera(&setup, &gripper_from_camera, &q);
                let to_world = world_from_camera.cast::<f32>();
                let pixels = frame.points_in_camera.points.len();
                let hidden = last_look::hidden_by_change(
                    &setup,
                    &ahead,
                    &map,
                    &frame.points_in_camera.points,
                    &intrinsics,
                    &world_from_camera,
                );
                let points: Vec<Point3<f32>> = frame
                    .points_in_camera
                    .points
                    .iter()
                    .filter(|p| p.coords.iter().all(|c| c.is_finite()))
                    .map(|p| to_world * p)
                    .collect();
                let (points, of_self) = last_look::cut_out_self(&setup, &q, points);
                let with_depth = points.len() + of_self;
                last_look::judge(
                    &setup,
                    &map,
                    &unknown,
                    &ahead,
                    &q,
                    &points,
                    of_self,
                    to_world * Point3::origin(),
                    max_range_m,
                )
                .map(|(mut updated, verdict)| {
                    // Behind something new: not known free any more, for
                    // planning again.
                    for p in &hidden {
                        if let Some(key) = updated.key_of(p) {
                            updated.set_state(key, true);
                        }
                    }
                    ((updated, verdict), with_depth, pixels, hidden.len())
                })
            })
            .await?;
        let ((updated, verdict), with_depth, pixels, hidden) = judged
            .map_err(|e| ctx.fail(AbortCause::Internal, "judge the last look", e.to_string()))?;
        let updated = Arc::new(updated);
        // The recording's map stays the one the launch was planned in, as
        // map.bt is; the look's verdict is in the events.
        // A camera that should see the volume and gives almost no depth
        // is covered (something inside its minimum range): that is no
        // look at all, and the way is not known free.
        let blind = look.seen > 0 && with_depth * BLIND_SHARE_INV < pixels;
        let (free, first_hit) = if blind {
            (
                false,
                Some(format!(
                    "the camera's view is covered: {with_depth} of {pixels} pixels have a depth (something closer than its {MIN_RANGE_M} m minimum range?)"
                )),
            )
        } else if hidden > 0 && verdict.free {
            (
                false,
                Some(format!(
                    "{hidden} of the takeoff volume's {} points in view are hidden behind a surface where the map saw free space: something new stands in front of it or around it",
                    look.seen
                )),
            )
        } else {
            (verdict.free, verdict.first_hit)
        };
        let record = LastLookRecord {
            attempt,
            coverage: look.coverage(),
            look,
            points: verdict.points,
            points_of_self: verdict.points_of_self,
            intruding: verdict.intruding,
            new_hits: verdict.new_hits,
            hits_in_volume: verdict.hits_in_volume,
            pixels,
            free,
            first_hit,
            action: "carried_on",
            detail: None,
            replanned_launch_xyz_m: None,
            hidden_by_change: hidden,
            in_voxels: verdict.in_voxels,
        };
        Ok((record, updated))
    }

    /// Plans the launch again from `q` in `map`, with the second opinion
    /// on what it finds; `Ok(Err(why))` when there is no such launch.
    async fn replan(
        &self,
        ctx: &mut Ctx,
        map: Arc<OccupancyMap>,
        q: Joints,
    ) -> Result<Result<(LaunchSetup, LaunchPlan), ReplanError>, Fault> {
        let site = self.choice.site.clone();
        let seed = ctx.seed;
        ctx.compute("plan the launch again", move |cancel| {
            let env = site
                .environment(&map, MapCoverage::LaunchRegion)
                .map_err(ReplanError::Model)?;
            let mut setup =
                LaunchSetup::in_environment(&site, env, Some(q)).map_err(ReplanError::Start)?;
            setup.planner.rrt.seed = seed;
            let found = search(&setup.problem(), false, Some(cancel)).found;
            let plan = match found {
                Ok(plan) => plan,
                Err(LaunchError::NoFeasibleLaunch { examined, rejected }) => {
                    return Err(ReplanError::NoFeasibleLaunch { examined, rejected });
                }
                Err(e @ LaunchError::Cancelled { .. }) => return Err(ReplanError::Cancelled(e)),
            };
            let unknown = site.unknown_rule(MapCoverage::LaunchRegion);
            let verdict = verify_launch(&setup, &map, &unknown, &plan);
            if !verdict.free {
                return Err(ReplanError::Refused(verdict.first_hit.unwrap_or_default()));
            }
            Ok((setup, plan))
        })
        .await
    }
}

/// Why the launch could not be planned again after the last look.
#[derive(Debug, thiserror::Error)]
enum ReplanError {
    #[error("no collision model in the new map: {0}")]
    Model(crate::site::SiteError),
    #[error("no launch from where the arm stands: {0}")]
    Start(crate::launch::LaunchSetupError),
    #[error(
        "no feasible launch from where the arm stands among {examined} candidates ({rejected})"
    )]
    NoFeasibleLaunch {
        examined: usize,
        rejected: crate::launch::RejectionCounts,
    },
    #[error("{0}")]
    Cancelled(LaunchError),
    #[error("the second opinion refuses the new launch: {0}")]
    Refused(String),
}
