//! Reconstruct: map the launch region from the planned viewpoints (the
//! paper's Figure 5), starting with a capture from rest, then back to
//! rest. After a reposition the map already holds the region (it is fixed
//! in the world): only the views that would still observe unknown voxels
//! of it are taken again.

use std::sync::Arc;

use mavlaunch_hal::Device;
use nalgebra::Point3;
use serde_json::json;

use super::{PlanLaunch, ReconstructNext};
use crate::map::OccupancyMap;
use crate::planning::{ViewpointRequest, plan_viewpoints, unknown_in_view};
use crate::site::{DockPlate, Site, Tool};
use crate::supervisor::abort::AbortCause;
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::motion::{at_joints, checker, move_arm, planner_params, rest_joints};

/// Depth camera captures tried per viewpoint.
const CAPTURE_ATTEMPTS: u32 = 3;
/// The camera's minimum range (an L515's).
const MIN_RANGE_M: f64 = 0.25;

/// Maps the launch region from the planned viewpoints (Figure 5).
#[derive(Debug)]
pub struct Reconstruct {
    pub site: Site,
    /// The map built before a reposition, which this mapping adds to.
    pub map: Option<Arc<OccupancyMap>>,
}

/// After a reposition, a view is taken again when it would observe at
/// least this share of the launch region's unknown voxels ...
const RESCAN_SHARE: f64 = 0.01;
/// ... and at least this many of them.
const RESCAN_MIN_VOXELS: usize = 8;

/// What the mapping did, for the record.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MappingReport {
    pub views_planned: usize,
    pub views_captured: usize,
    pub skipped: Vec<String>,
    pub frames_dropped: u32,
    /// After a reposition: the views passed over, which would have
    /// observed too few unknown voxels of the region.
    pub views_not_needed: usize,
}

impl Reconstruct {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ReconstructNext, Fault> {
        let mission = ctx.mission.clone();
        let rescan = self.map.is_some();
        let mut map = match &self.map {
            Some(map) => map.clone(),
            None => {
                let mut map = OccupancyMap::new(mission.launch.voxel_m)
                    .map_err(|e| ctx.fail(AbortCause::Internal, "create the map", e.to_string()))?;
                // Frames are integrated off the runtime, at the lowest
                // priority; two walking threads give the same map in about
                // half the time.
                map.set_insert_threads(
                    std::thread::available_parallelism().map_or(1, |n| n.get().min(2)),
                );
                Arc::new(map)
            }
        };
        let mut report = MappingReport::default();
        let dropped_before = ctx.devices.camera.frames_dropped();
        let rest = rest_joints(ctx);
        let kin = ctx.carrier.arm_kinematics();
        let tool_from_camera = ctx.carrier.camera.gripper_from_camera;
        let world_from_rest_camera =
            self.site.world_from_arm() * kin.base_from_tool(&rest) * tool_from_camera;
        // What a view must still observe after a reposition to be taken.
        let region = self.site.launch_region(0.0);
        let needed = {
            let unknown = map
                .voxels_in_box(&region, crate::map::VoxelState::Unknown)
                .len();
            let share = (unknown as f64 * RESCAN_SHARE).ceil() as usize;
            share.max(RESCAN_MIN_VOXELS)
        };
        let max_range_m = mission.mapping.max_range_m;
        let gain = move |map: &OccupancyMap, world_from_camera: &mavlaunch_hal::Pose| {
            unknown_in_view(map, world_from_camera, &region, MIN_RANGE_M, max_range_m)
        };
        // From the rest pose first: it sees the launch region from the
        // carrier's side.
        let rest_needed = !rescan || {
            let owned = map.clone();
            ctx.compute("judge the view from rest", move |_| {
                gain(&owned, &world_from_rest_camera) >= needed
            })
            .await?
        };
        if rest_needed {
            self.capture_into(ctx, &mut map, &mut report, "rest")
                .await?;
        } else {
            report.views_not_needed += 1;
        }

        ctx.enter_step("PlanViews").await?;
        // Before the launch region is mapped, the only unknown space the
        // arm must not enter is that region itself.
        let views_checker =
            checker(ctx, &self.site, &map, Tool::OpenEmpty, DockPlate::Included).await?;
        let request = ViewpointRequest {
            l0_in_world: self.site.world_from_l0() * Point3::origin(),
            base_yaw_rad: mavlaunch_hal::types::math::yaw_of(&self.site.world_from_base().rotation),
            azimuths_rad: mission.mapping.azimuth_rad.clone(),
            elevations_rad: mission.mapping.elevation_rad.clone(),
            world_from_rest_camera,
            rest_joints: rest,
            tool_from_camera,
            step_m: mission.launch.voxel_m,
            min_range_m: MIN_RANGE_M,
            reach_m: 1.0,
        };
        let params = planner_params(ctx);
        let planned = ctx
            .compute("plan the viewpoints", move |cancel| {
                plan_viewpoints(&views_checker, &request, &params, Some(cancel))
            })
            .await?;
        let mut views = planned
            .map_err(|e| ctx.fail(AbortCause::NoPath, "plan the viewpoints", e.to_string()))?;
        report.views_planned = views.views.len();
        for (az, el) in &views.unreachable {
            report.skipped.push(format!(
                "az {:.0}° el {:.0}°: unreachable",
                az.to_degrees(),
                el.to_degrees()
            ));
        }
        if rescan {
            let before = views.views.len();
            let owned = map.clone();
            views.views = ctx
                .compute("choose the views still needed", move |_| {
                    views
                        .views
                        .into_iter()
                        .filter(|v| gain(&owned, &v.world_from_camera) >= needed)
                        .collect()
                })
                .await?;
            report.views_not_needed += before - views.views.len();
        }
        ctx.note(
            format!(
                "{} viewpoints planned, {} unreachable{}",
                report.views_planned,
                views.unreachable.len(),
                if rescan {
                    format!(
                        "; after the reposition {} of them still needed (each observing at least {needed} unknown voxels of the launch region)",
                        views.views.len()
                    )
                } else {
                    String::new()
                }
            ),
            json!({}),
        );

        let mut at = rest;
        for (i, view) in views.views.iter().enumerate() {
            ctx.enter_step("MoveToView").await?;
            let label = format!(
                "view {} (az {:.0}°, el {:.0}°)",
                i + 1,
                view.azimuth_rad.to_degrees(),
                view.elevation_rad.to_degrees()
            );
            // In the map as it stands: each capture shrinks what is unknown.
            let now = checker(ctx, &self.site, &map, Tool::OpenEmpty, DockPlate::Included).await?;
            if !move_arm(ctx, &now, at, view.joints, &label).await? {
                report.skipped.push(format!("{label}: no path"));
                continue;
            }
            at = view.joints;
            self.capture_into(ctx, &mut map, &mut report, &label)
                .await?;
        }
        ctx.enter_step("MoveToView").await?;
        if !at_joints(&at, &rest) {
            let now = checker(ctx, &self.site, &map, Tool::OpenEmpty, DockPlate::Included).await?;
            if !move_arm(ctx, &now, at, rest, "rest").await? {
                return Err(ctx.fail(
                    AbortCause::NoPath,
                    "return to rest",
                    "no collision-free path back to rest",
                ));
            }
        }
        // Gaps in the camera's frame numbers are dropped frames too (a
        // timed-out capture shows as a gap; count each once).
        let gaps = ctx
            .devices
            .camera
            .frames_dropped()
            .saturating_sub(dropped_before);
        report.frames_dropped = report
            .frames_dropped
            .max(u32::try_from(gaps).unwrap_or(u32::MAX));
        let counts = map.counts();
        ctx.note(
            format!(
                "mapped: {} views captured, {} skipped",
                report.views_captured,
                report.skipped.len()
            ),
            json!({ "report": report, "voxels": format!("{counts:?}") }),
        );
        Ok(ReconstructNext::PlanLaunch(PlanLaunch {
            site: self.site,
            map,
            mapping: report,
        }))
    }

    /// Captures (retrying dropped frames) and integrates; a viewpoint whose
    /// captures keep failing is skipped and recorded. The abort ladder sees
    /// the map as it grows.
    async fn capture_into(
        &self,
        ctx: &mut Ctx,
        map: &mut Arc<OccupancyMap>,
        report: &mut MappingReport,
        label: &str,
    ) -> Result<(), Fault> {
        ctx.enter_step("Capture").await?;
        for attempt in 1..=CAPTURE_ATTEMPTS {
            let what = format!("capture at {label} (attempt {attempt})");
            let frame = match ctx.ask(Device::Camera, &what, |d| d.camera.capture()).await {
                Ok(f) => f,
                Err(e) if e.kind() == mavlaunch_hal::ErrorKind::Timeout => {
                    report.frames_dropped += 1;
                    continue;
                }
                Err(e) => return Err(ctx.device_fault(format!("capture at {label}"), attempt, &e)),
            };
            let arm = ctx
                .call(Device::Arm, "read the arm's state", |d| d.arm.state())
                .await?;
            ctx.tape.joints(arm.positions_rad);
            let (tape, captured_s) = (ctx.tape.clone(), ctx.tape.t_s());
            ctx.enter_step("Integrate").await?;
            let world_from_camera = self.site.world_from_arm()
                * ctx
                    .carrier
                    .arm_kinematics()
                    .base_from_tool(&arm.positions_rad)
                * ctx.carrier.camera.gripper_from_camera;
            // Off the runtime: a frame's integration takes milliseconds.
            let to_world = world_from_camera.cast::<f32>();
            let max_range_m = ctx.mission.mapping.max_range_m;
            let mut owned = Arc::clone(map);
            let cloud = frame.points_in_camera;
            let (integrated, stats, count) = ctx
                .compute("integrate the frame", move |_| {
                    let points: Vec<Point3<f32>> = cloud
                        .points
                        .iter()
                        .filter(|p| p.coords.iter().all(|c| c.is_finite()))
                        .map(|p| to_world * p)
                        .collect();
                    let origin = to_world * Point3::origin();
                    let stats = Arc::make_mut(&mut owned).insert_point_cloud(
                        &points,
                        origin,
                        Some(max_range_m),
                    );
                    if tape.is_on() {
                        // The frame as captured, in the camera's frame.
                        // False once the recording ended, which its own
                        // report says: the run goes on without it.
                        let _ = tape.send(crate::supervisor::tape::Sample::Scan {
                            t_s: captured_s,
                            points_in_camera: cloud.points,
                        });
                    }
                    (owned, stats, points.len())
                })
                .await?;
            *map = integrated;
            ctx.tape.map(map, self.site.launch_region(0.0));
            ctx.recovery.map = Some(map.clone());
            report.views_captured += 1;
            ctx.note(
                format!("integrated {count} points from {label}"),
                json!({ "stats": format!("{stats:?}") }),
            );
            return Ok(());
        }
        report
            .skipped
            .push(format!("{label}: {CAPTURE_ATTEMPTS} captures failed"));
        ctx.note(
            format!("skipped {label}: {CAPTURE_ATTEMPTS} captures failed"),
            json!({}),
        );
        Ok(())
    }
}
