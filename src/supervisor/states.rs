//! The flowchart's states. Each is a type holding what it was handed; its
//! `run` returns only the successors the flowchart allows (the
//! [`flowchart!`] declaration below), so an illegal transition does not
//! compile.

use std::time::Duration;

use mavlaunch_hal::Pose;
use mavlaunch_hal::device::{GraspOutcome, SafetyStatus};
use mavlaunch_hal::kinematics::Joints;
use nalgebra::{Point3, Vector3};
use serde_json::json;

use super::abort::AbortCause;
use super::context::{Ctx, Fault, compute, error_chain};
use super::custody::Custody;
use super::events::EventKind;
use super::graph::{StateId, flowchart};
use super::motion::{self, PickUpJoints};
use crate::collision::UnknownPolicy;
use crate::launch::report::write_plan_files;
use crate::launch::{LaunchError, LaunchPlan, LaunchSetup, classify_region, find_launch};
use crate::map::OccupancyMap;
use crate::planning::{PlannerParams, ViewpointRequest, plan, plan_viewpoints, world_from_base};

flowchart! {
    Init -> InitNext { Navigate }
    Navigate -> NavigateNext { Reconstruct }
    Reconstruct -> ReconstructNext { PlanLaunch }
    PlanLaunch -> PlanLaunchNext { PickUp, Aborted }
    PickUp -> PickUpNext { ExecuteLaunch }
    ExecuteLaunch -> ExecuteLaunchNext { Release }
    Release -> ReleaseNext { ConfirmHover }
    ConfirmHover -> ConfirmHoverNext { Scout }
    Scout -> ScoutNext { Done }
}

/// A state with what it holds: the supervisor's position in the flowchart.
#[derive(Debug)]
pub enum Stage {
    Init(Init),
    Navigate(Navigate),
    Reconstruct(Reconstruct),
    PlanLaunch(PlanLaunch),
    PickUp(PickUp),
    ExecuteLaunch(ExecuteLaunch),
    Release(Release),
    ConfirmHover(ConfirmHover),
    Scout(Scout),
    Done(Done),
    Aborted(Aborted),
}

impl Stage {
    pub fn id(&self) -> StateId {
        match self {
            Stage::Init(_) => StateId::Init,
            Stage::Navigate(_) => StateId::Navigate,
            Stage::Reconstruct(_) => StateId::Reconstruct,
            Stage::PlanLaunch(_) => StateId::PlanLaunch,
            Stage::PickUp(_) => StateId::PickUp,
            Stage::ExecuteLaunch(_) => StateId::ExecuteLaunch,
            Stage::Release(_) => StateId::Release,
            Stage::ConfirmHover(_) => StateId::ConfirmHover,
            Stage::Scout(_) => StateId::Scout,
            Stage::Done(_) => StateId::Done,
            Stage::Aborted(_) => StateId::Aborted,
        }
    }

    /// Runs a non-terminal state to its successor; a terminal one is
    /// returned as it is.
    pub async fn step(self, ctx: &mut Ctx) -> Result<Stage, Fault> {
        Ok(match self {
            Stage::Init(s) => s.run(ctx).await?.into(),
            Stage::Navigate(s) => s.run(ctx).await?.into(),
            Stage::Reconstruct(s) => s.run(ctx).await?.into(),
            Stage::PlanLaunch(s) => s.run(ctx).await?.into(),
            Stage::PickUp(s) => s.run(ctx).await?.into(),
            Stage::ExecuteLaunch(s) => s.run(ctx).await?.into(),
            Stage::Release(s) => s.run(ctx).await?.into(),
            Stage::ConfirmHover(s) => s.run(ctx).await?.into(),
            Stage::Scout(s) => s.run(ctx).await?.into(),
            terminal @ (Stage::Done(_) | Stage::Aborted(_)) => terminal,
        })
    }
}

/// How far the arm may be from a configuration and still be "at" it.
const AT_JOINTS_TOL_RAD: f64 = 0.02;
/// Depth camera captures tried per viewpoint.
const CAPTURE_ATTEMPTS: u32 = 3;
/// The camera's minimum range (an L515's).
const MIN_RANGE_M: f64 = 0.25;

fn at_joints(a: &Joints, b: &Joints) -> bool {
    (0..6).all(|j| (a[j] - b[j]).abs() <= AT_JOINTS_TOL_RAD)
}

fn fault_msg(ctx: &Ctx, cause: AbortCause, action: &str, message: impl Into<String>) -> Fault {
    ctx.fault(cause, action, 1, vec![message.into()])
}

/// Preflight: devices linked, arm at rest and not stopped, gripper active,
/// MAV docked with enough battery.
#[derive(Debug)]
pub struct Init;

impl Init {
    pub async fn run(self, ctx: &mut Ctx) -> Result<InitNext, Fault> {
        ctx.enter_step("Connect").await?;
        let r = ctx.devices.mav.connect().await;
        ctx.command("mav", "connect", &r);
        r.map_err(|e| ctx.device_fault("connect to the MAV", 1, &e))?;

        ctx.enter_step("Preflight").await?;
        let arm = ctx
            .devices
            .arm
            .state()
            .await
            .map_err(|e| ctx.device_fault("read the arm's state", 1, &e))?;
        if arm.safety != SafetyStatus::Normal {
            return Err(fault_msg(
                ctx,
                AbortCause::Refused,
                "preflight",
                format!("the arm is in {:?}", arm.safety),
            ));
        }
        let rest = ctx
            .devices
            .arm
            .named_configuration("rest")
            .unwrap_or(crate::launch::REST_JOINTS);
        if !at_joints(&arm.positions_rad, &rest) {
            return Err(fault_msg(
                ctx,
                AbortCause::Refused,
                "preflight",
                format!(
                    "the arm is not at rest: joints {:?}, rest {:?}",
                    arm.positions_rad, rest
                ),
            ));
        }
        // Activating a Robotiq re-homes its fingers (a full stroke): only
        // once the arm is known to be at rest and not stopped.
        let r = ctx.devices.gripper.activate().await;
        ctx.command("gripper", "activate", &r);
        r.map_err(|e| ctx.device_fault("activate the gripper", 1, &e))?;
        let battery = ctx.devices.mav.battery_pct().await;
        ctx.command("mav", "battery?", &battery);
        let battery = battery.map_err(|e| ctx.device_fault("read the MAV's battery", 1, &e))?;
        let min = ctx.mission.scout.min_battery_pct;
        if f64::from(battery) < min {
            return Err(fault_msg(
                ctx,
                AbortCause::Refused,
                "preflight",
                format!(
                    "the MAV's battery is at {battery} %, below the mission's minimum of {min} %"
                ),
            ));
        }
        let telemetry = *ctx.devices.mav.telemetry().borrow();
        if telemetry.is_some_and(|t| t.motors_running) {
            return Err(fault_msg(
                ctx,
                AbortCause::Refused,
                "preflight",
                "the MAV's motors are running",
            ));
        }
        ctx.note("preflight passed", json!({ "battery_pct": battery }));
        Ok(InitNext::Navigate(Navigate))
    }
}

/// The base drives to the site.
#[derive(Debug)]
pub struct Navigate;

impl Navigate {
    pub async fn run(self, ctx: &mut Ctx) -> Result<NavigateNext, Fault> {
        let goal = world_from_base(&ctx.mission);
        let (progress, _forward) = ctx.progress();
        ctx.base_moving = true;
        let r = ctx.devices.base.navigate(&goal, &progress).await;
        let t = goal.translation.vector;
        ctx.command("base", format!("navigate ({:.2}, {:.2})", t.x, t.y), &r);
        let reached = r.map_err(|e| ctx.device_fault("drive to the site", 1, &e))?;
        ctx.base_moving = false;
        Ok(NavigateNext::Reconstruct(Reconstruct {
            world_from_base: reached,
        }))
    }
}

/// Maps the launch region from the planned viewpoints (Figure 5).
#[derive(Debug)]
pub struct Reconstruct {
    pub world_from_base: Pose,
}

/// What the mapping did, for the record.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MappingReport {
    pub views_planned: usize,
    pub views_captured: usize,
    pub skipped: Vec<String>,
    pub frames_dropped: u32,
}

impl Reconstruct {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ReconstructNext, Fault> {
        let carrier = ctx.carrier.clone();
        let mission = ctx.mission.clone();
        let mut map = OccupancyMap::new(mission.launch.voxel_m).map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "create the map",
                e.to_string(),
            )
        })?;
        let mut report = MappingReport::default();
        // From the rest pose first: it sees the launch region from the
        // carrier's side.
        let rest = ctx
            .devices
            .arm
            .named_configuration("rest")
            .unwrap_or(crate::launch::REST_JOINTS);
        self.capture_into(ctx, &mut map, &mut report, "rest")
            .await?;

        ctx.enter_step("PlanViews").await?;
        // Before the launch region is mapped, the only unknown space the
        // arm must not enter is that region itself.
        let unknown = motion::unknown_policy(&carrier, &mission, &self.world_from_base);
        let checker = motion::checker_in_background(
            &carrier,
            &self.world_from_base,
            &map,
            unknown,
            &motion::open_empty(),
            true,
        )
        .await
        .map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "build the collision model",
                e.to_string(),
            )
        })?;
        let kin = carrier.arm_kinematics();
        let tool_from_camera = carrier.camera.gripper_from_camera;
        let world_from_rest_camera =
            checker.world_from_arm() * kin.base_from_tool(&rest) * tool_from_camera;
        let request = ViewpointRequest {
            l0_in_world: (self.world_from_base * mission.launch.base_from_l0) * Point3::origin(),
            base_yaw_rad: self.world_from_base.rotation.euler_angles().2,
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
        let views_checker = checker.clone();
        let views_params = params.clone();
        let views = compute(move |cancel| {
            plan_viewpoints(&views_checker, &request, &views_params, Some(cancel))
        })
        .await
        .map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "plan the viewpoints",
                e.to_string(),
            )
        })?
        .map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "plan the viewpoints",
                e.to_string(),
            )
        })?;
        report.views_planned = views.views.len();
        for (az, el) in &views.unreachable {
            report.skipped.push(format!(
                "az {:.0}° el {:.0}°: unreachable",
                az.to_degrees(),
                el.to_degrees()
            ));
        }
        ctx.note(
            format!(
                "{} viewpoints planned, {} unreachable",
                views.views.len(),
                views.unreachable.len()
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
            let moved = self
                .move_arm(ctx, &map, unknown, &at, &view.joints, &params, &label)
                .await?;
            if !moved {
                report.skipped.push(format!("{label}: no path"));
                continue;
            }
            at = view.joints;
            self.capture_into(ctx, &mut map, &mut report, &label)
                .await?;
        }
        ctx.enter_step("MoveToView").await?;
        if !at_joints(&at, &rest)
            && !self
                .move_arm(ctx, &map, unknown, &at, &rest, &params, "rest")
                .await?
        {
            return Err(fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "return to rest",
                "no collision-free path back to rest",
            ));
        }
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
            world_from_base: self.world_from_base,
            map,
            mapping: report,
        }))
    }

    /// Plans and executes a move in the current map; false when no path.
    #[allow(clippy::too_many_arguments)]
    async fn move_arm(
        &self,
        ctx: &mut Ctx,
        map: &OccupancyMap,
        unknown: UnknownPolicy,
        from: &Joints,
        to: &Joints,
        params: &PlannerParams,
        label: &str,
    ) -> Result<bool, Fault> {
        let checker = motion::checker_in_background(
            &ctx.carrier,
            &self.world_from_base,
            map,
            unknown,
            &motion::open_empty(),
            true,
        )
        .await
        .map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "build the collision model",
                e.to_string(),
            )
        })?;
        let (from, to, params) = (*from, *to, params.clone());
        let planned = compute(move |cancel| plan(&checker, &from, &[to], &params, Some(cancel)))
            .await
            .map_err(|e| {
                fault_msg(
                    ctx,
                    AbortCause::DeviceFault { arm_stopped: false },
                    "plan a move",
                    e.to_string(),
                )
            })?;
        let Ok(p) = planned else {
            return Ok(false);
        };
        let trajectory = motion::to_hal(&p.trajectory).map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "time a move",
                e.to_string(),
            )
        })?;
        execute(ctx, &trajectory, &format!("move to {label}")).await?;
        Ok(true)
    }

    /// Captures (retrying dropped frames) and integrates; a viewpoint whose
    /// captures keep failing is skipped and recorded.
    async fn capture_into(
        &self,
        ctx: &mut Ctx,
        map: &mut OccupancyMap,
        report: &mut MappingReport,
        label: &str,
    ) -> Result<(), Fault> {
        ctx.enter_step("Capture").await?;
        let carrier = ctx.carrier.clone();
        for attempt in 1..=CAPTURE_ATTEMPTS {
            let frame = ctx.devices.camera.capture().await;
            ctx.command(
                "camera",
                format!("capture at {label} (attempt {attempt})"),
                &frame,
            );
            let frame = match frame {
                Ok(f) => f,
                Err(e) if e.kind() == mavlaunch_hal::ErrorKind::Timeout => {
                    report.frames_dropped += 1;
                    continue;
                }
                Err(e) => return Err(ctx.device_fault(format!("capture at {label}"), attempt, &e)),
            };
            let arm = ctx
                .devices
                .arm
                .state()
                .await
                .map_err(|e| ctx.device_fault("read the arm's state", 1, &e))?;
            ctx.enter_step("Integrate").await?;
            let world_from_camera = self.world_from_base
                * carrier.arm.base_from_arm
                * carrier.arm_kinematics().base_from_tool(&arm.positions_rad)
                * carrier.camera.gripper_from_camera;
            // Off the runtime: a frame's integration takes milliseconds.
            let to_world = world_from_camera.cast::<f32>();
            let max_range_m = ctx.mission.mapping.max_range_m;
            let resolution_m = map.resolution_m();
            let placeholder = OccupancyMap::new(resolution_m).map_err(|e| {
                fault_msg(
                    ctx,
                    AbortCause::DeviceFault { arm_stopped: false },
                    "integrate the frame",
                    e.to_string(),
                )
            })?;
            let mut owned = std::mem::replace(map, placeholder);
            let cloud = frame.points_in_camera;
            let integrated = compute(move |_| {
                let points: Vec<Point3<f32>> = cloud
                    .points
                    .iter()
                    .filter(|p| p.coords.iter().all(|c| c.is_finite()))
                    .map(|p| to_world * p)
                    .collect();
                let origin = to_world * Point3::origin();
                let stats = owned.insert_point_cloud(&points, origin, Some(max_range_m));
                (owned, stats, points.len())
            })
            .await
            .map_err(|e| {
                fault_msg(
                    ctx,
                    AbortCause::DeviceFault { arm_stopped: false },
                    "integrate the frame",
                    e.to_string(),
                )
            })?;
            let (owned, stats, count) = integrated;
            *map = owned;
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

pub(super) fn planner_params(ctx: &Ctx) -> PlannerParams {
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

/// Executes `trajectory`, recording the command; a fault keeps its kind.
pub(super) async fn execute(
    ctx: &mut Ctx,
    trajectory: &mavlaunch_hal::device::JointTrajectory,
    what: &str,
) -> Result<(), Fault> {
    let (progress, _forward) = ctx.progress();
    let r = ctx.devices.arm.execute(trajectory, &progress).await;
    ctx.command(
        "arm",
        format!("execute {what} ({:.2} s)", trajectory.duration_s()),
        &r,
    );
    r.map_err(|e| ctx.device_fault(what, 1, &e))
}

/// Algorithm 1 in the map just built.
#[derive(Debug)]
pub struct PlanLaunch {
    pub world_from_base: Pose,
    pub map: OccupancyMap,
    pub mapping: MappingReport,
}

/// The launch chosen and the pick-up that precedes it.
#[derive(Debug)]
pub struct LaunchChoice {
    pub setup: LaunchSetup,
    pub plan: LaunchPlan,
    pub pick_up: PickUpJoints,
}

impl PlanLaunch {
    pub async fn run(self, ctx: &mut Ctx) -> Result<PlanLaunchNext, Fault> {
        let carrier = ctx.carrier.clone();
        let mission = ctx.mission.clone();
        let rest = ctx
            .devices
            .arm
            .named_configuration("rest")
            .unwrap_or(crate::launch::REST_JOINTS);
        let plate_free = motion::unknown_policy(&carrier, &mission, &self.world_from_base);
        // The pick-up's checkers and joints, off the runtime.
        let (c, m, w, map) = (
            carrier.clone(),
            mission.clone(),
            self.world_from_base,
            self.map.clone(),
        );
        let found = compute(move |_| {
            let (open, closed) = (motion::open_empty(), motion::closed_with_mav(&c));
            let build = |tool: &crate::collision::ToolSetup, plate| {
                motion::checker_in(&c, &w, &map, plate_free, tool, plate)
            };
            let (open_plate, open_free, closed_free) = (
                build(&open, true)?,
                build(&open, false)?,
                build(&closed, false)?,
            );
            motion::pick_up_joints(&c, &m, &open_plate, &open_free, &closed_free, &rest)
        })
        .await
        .map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "plan the pick-up",
                e.to_string(),
            )
        })?;
        let pick_up = found.map_err(|e| {
            let cause = match e {
                motion::MotionError::Model(_) | motion::MotionError::Timing(_) => {
                    AbortCause::DeviceFault { arm_stopped: false }
                }
                motion::MotionError::Unreachable(_) | motion::MotionError::Blocked(_) => {
                    AbortCause::NoFeasibleLaunch
                }
            };
            fault_msg(ctx, cause, "plan the pick-up", e.to_string())
        })?;

        let map = self.map;
        let (c, m) = (carrier.clone(), mission.clone());
        let seed = ctx.seed;
        let out_dir = ctx.out_dir.clone();
        let searched = compute(move |cancel| {
            let mut setup = LaunchSetup::new(&c, &m, &map, Some(pick_up.lift))?;
            setup.planner.rrt.seed = seed;
            let found = find_launch(&setup.problem(), Some(cancel));
            // The run folder's plan and figure: the whole region classified
            // (checks 1-3), as `mavlaunch plan` draws it.
            let files = out_dir.as_ref().map(|dir| {
                let (launch, rejected, examined) = match &found {
                    Ok(plan) => (Some(plan), plan.rejected, plan.examined),
                    Err(LaunchError::NoFeasibleLaunch { examined, rejected })
                    | Err(LaunchError::Cancelled { examined, rejected }) => {
                        (None, *rejected, *examined)
                    }
                };
                let classified =
                    classify_region(&setup.problem(), false, Some(cancel), &mut |_, _| {})
                        .map_err(|e| e.to_string())?;
                let title = format!(
                    "Launch region of mission “{}” (carrier “{}”), as mapped",
                    m.name, c.name
                );
                write_plan_files(
                    dir,
                    &title,
                    &setup,
                    &map,
                    launch,
                    &rejected,
                    examined,
                    &classified,
                    false,
                    json!({ "mission": m.name, "carrier": c.name, "map": "map.bt" }),
                )
                .map_err(|e| e.to_string())
            });
            // The map as OctoMap reads it, written here too: off the
            // supervisor's thread.
            if let Some(dir) = &out_dir {
                let path = dir.join("map.bt");
                let written = std::fs::File::create(&path).and_then(|f| {
                    crate::map::write_bt(&map, std::io::BufWriter::new(f)).map(|_| ())
                });
                if let Err(e) = written {
                    tracing::error!("writing {}: {e}", path.display());
                }
            }
            Ok::<_, crate::launch::LaunchSetupError>((setup, found, map, files))
        })
        .await
        .map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "search for a launch",
                e.to_string(),
            )
        })?;
        let (setup, found, map, files) = searched.map_err(|e| {
            ctx.fault(
                AbortCause::NoFeasibleLaunch,
                "set up the launch search",
                1,
                error_chain(&e),
            )
        })?;
        match files {
            Some(Ok(paths)) => ctx.note(
                "wrote the plan and the launch region's figure",
                json!({ "files": paths }),
            ),
            Some(Err(e)) => tracing::error!("writing the plan files: {e}"),
            None => {}
        }
        match found {
            Ok(plan) => {
                let c = &plan.candidate;
                let t = c.world_from_mav.translation.vector;
                ctx.note(
                    format!(
                        "launch at ({:.3}, {:.3}, {:.3}) m, yaw {:.0}°",
                        t.x,
                        t.y,
                        t.z,
                        c.yaw_rad.to_degrees()
                    ),
                    json!({ "examined": plan.examined, "predicted_dip_m": setup.takeoff.dip_m }),
                );
                // What an abort needs to carry a gripped MAV back.
                ctx.dock_return = Some(super::context::DockReturn {
                    world_from_base: self.world_from_base,
                    map: map.clone(),
                    pick_up,
                });
                Ok(PlanLaunchNext::PickUp(PickUp {
                    choice: LaunchChoice {
                        setup,
                        plan,
                        pick_up,
                    },
                    map,
                }))
            }
            Err(LaunchError::NoFeasibleLaunch { examined, rejected }) => {
                let message = format!(
                    "no feasible launch among {examined} candidates ({} blocked, {} takeoff-unsafe, {} unreachable, {} without a path)",
                    rejected.blocked,
                    rejected.takeoff_unsafe,
                    rejected.unreachable,
                    rejected.path_infeasible
                );
                let fault = fault_msg(
                    ctx,
                    AbortCause::NoFeasibleLaunch,
                    "search for a launch",
                    message,
                );
                Ok(PlanLaunchNext::Aborted(Aborted { fault }))
            }
            Err(e @ LaunchError::Cancelled { .. }) => Err(fault_msg(
                ctx,
                AbortCause::Operator,
                "search for a launch",
                e.to_string(),
            )),
        }
    }
}

/// Takes the MAV from its dock.
#[derive(Debug)]
pub struct PickUp {
    pub choice: LaunchChoice,
    pub map: OccupancyMap,
}

impl PickUp {
    pub async fn run(self, ctx: &mut Ctx) -> Result<PickUpNext, Fault> {
        if ctx.mission.confirm.before_pick_up {
            ctx.enter_step("ConfirmPickUp").await?;
            ctx.gate("the pick-up").await?;
        }
        let carrier = ctx.carrier.clone();
        let mission = ctx.mission.clone();
        let j = self.choice.pick_up;
        let rest = ctx
            .devices
            .arm
            .named_configuration("rest")
            .unwrap_or(crate::launch::REST_JOINTS);

        ctx.enter_step("Approach").await?;
        let r = ctx.devices.gripper.open().await;
        ctx.command("gripper", "open", &r);
        r.map_err(|e| ctx.device_fault("open the gripper", 1, &e))?;
        let unknown = motion::unknown_policy(
            &carrier,
            &mission,
            self.choice.setup.attached.world_from_base(),
        );
        let checker = motion::checker_in_background(
            &carrier,
            self.choice.setup.attached.world_from_base(),
            &self.map,
            unknown,
            &motion::open_empty(),
            true,
        )
        .await
        .map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "build the collision model",
                e.to_string(),
            )
        })?;
        let params = planner_params(ctx);
        let planned =
            compute(move |cancel| plan(&checker, &rest, &[j.pregrasp], &params, Some(cancel)))
                .await
                .map_err(|e| {
                    fault_msg(
                        ctx,
                        AbortCause::DeviceFault { arm_stopped: false },
                        "plan the approach",
                        e.to_string(),
                    )
                })?
                .map_err(|e| {
                    fault_msg(
                        ctx,
                        AbortCause::NoFeasibleLaunch,
                        "plan the approach",
                        e.to_string(),
                    )
                })?;
        let approach = motion::to_hal(&planned.trajectory).map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "time the approach",
                e.to_string(),
            )
        })?;
        execute(ctx, &approach, "approach the dock").await?;
        let timing = |ctx: &Ctx, e: motion::MotionError| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "time a move",
                e.to_string(),
            )
        };
        let in_move =
            motion::straight(&carrier, &[j.pregrasp, j.grasp]).map_err(|e| timing(ctx, e))?;
        let out_move =
            motion::straight(&carrier, &[j.grasp, j.pregrasp]).map_err(|e| timing(ctx, e))?;
        execute(ctx, &in_move, "reach round the MAV").await?;

        let attempts = mission.pick_up.grasp_attempts;
        let mut grasped = false;
        for attempt in 1..=attempts {
            ctx.enter_step("Grasp").await?;
            // Until the gripper says what it found, the MAV may be between
            // closed fingers (a cancelled or failed close): an abort holds.
            ctx.custody_uncertain = true;
            let r = ctx
                .devices
                .gripper
                .close(
                    mission.pick_up.grasp_force_n,
                    mission.pick_up.grasp_speed_m_s,
                )
                .await;
            ctx.command(
                "gripper",
                format!(
                    "close {} N {} m/s (attempt {attempt})",
                    mission.pick_up.grasp_force_n, mission.pick_up.grasp_speed_m_s
                ),
                &r,
            );
            let outcome = r.map_err(|e| ctx.device_fault("grasp the MAV", attempt, &e))?;
            ctx.custody_uncertain = false;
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
                    ctx.note(format!("grasp {attempt} of {attempts} missed"), json!({}));
                    let r = ctx.devices.gripper.open().await;
                    ctx.command("gripper", "open (after a miss)", &r);
                    r.map_err(|e| ctx.device_fault("reopen after a miss", attempt, &e))?;
                    if attempt < attempts {
                        // Back off and come in again.
                        execute(ctx, &out_move, "back off from the dock").await?;
                        execute(ctx, &in_move, "reach round the MAV again").await?;
                    }
                }
            }
        }
        if !grasped {
            // Leave the dock clear before the abort holds.
            execute(ctx, &out_move, "back off from the dock").await?;
            return Err(fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "grasp the MAV",
                format!("the MAV was not detected between the fingers after {attempts} grasps"),
            ));
        }
        ctx.enter_step("Lift").await?;
        let lift = motion::straight(&carrier, &[j.grasp, j.lift]).map_err(|e| timing(ctx, e))?;
        execute(ctx, &lift, "lift the MAV off its dock").await?;
        Ok(PickUpNext::ExecuteLaunch(ExecuteLaunch {
            choice: self.choice,
        }))
    }
}

/// Carries the MAV along ξref to the launch pose.
#[derive(Debug)]
pub struct ExecuteLaunch {
    pub choice: LaunchChoice,
}

impl ExecuteLaunch {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ExecuteLaunchNext, Fault> {
        let arm = ctx
            .devices
            .arm
            .state()
            .await
            .map_err(|e| ctx.device_fault("read the arm's state", 1, &e))?;
        let trajectory = motion::to_hal(&self.choice.plan.plan.trajectory).map_err(|e| {
            fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "time the launch path",
                e.to_string(),
            )
        })?;
        if !at_joints(&arm.positions_rad, &trajectory.first()) {
            return Err(fault_msg(
                ctx,
                AbortCause::DeviceFault { arm_stopped: false },
                "start the launch path",
                format!(
                    "the arm is at {:?}, the path starts at {:?}",
                    arm.positions_rad,
                    trajectory.first()
                ),
            ));
        }
        execute(ctx, &trajectory, "the launch path ξref").await?;
        Ok(ExecuteLaunchNext::Release(Release {
            choice: self.choice,
        }))
    }
}

/// Takeoff, then the gripper opens at the release delay.
#[derive(Debug)]
pub struct Release {
    pub choice: LaunchChoice,
}

impl Release {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ReleaseNext, Fault> {
        if ctx.mission.confirm.before_release {
            ctx.enter_step("ConfirmRelease").await?;
            ctx.gate("the release").await?;
        }
        ctx.enter_step("Takeoff").await?;
        let delay_s = ctx
            .mission
            .release
            .delay_secs
            .unwrap_or(ctx.carrier.mav.thrust_delay_s);
        let delay = Duration::try_from_secs_f64(delay_s).unwrap_or(Duration::ZERO);
        ctx.motors_commanded = true;
        ctx.record(EventKind::Command {
            device: "mav".into(),
            command: "takeoff".into(),
            result: "sent".into(),
        });
        let open_path = format!("{}/Open", StateId::Release);
        // The takeoff runs on while the gripper opens: only disjoint fields
        // of the context are touched until it ends.
        let mut telemetry = ctx.devices.mav.telemetry();
        let mut takeoff = Box::pin(ctx.devices.mav.takeoff());
        let early = tokio::select! {
            r = &mut takeoff => Some(r),
            () = tokio::time::sleep(delay) => None,
        };
        let opened = if early.is_none() {
            // Custody turns at the open command, before the fingers move: from
            // here an abort lands the MAV (it may be flying free) and never cuts
            // its motors. A failed open is a fault; it turns custody back
            // to Gripped unless the fingers stand clear of the MAV.
            super::context::set_custody_fields(
                &mut ctx.custody,
                &mut ctx.recorder,
                &ctx.status,
                &open_path,
                Custody::Released,
            );
            let r = ctx.devices.gripper.open().await;
            let result = match &r {
                Ok(()) => "ok".to_owned(),
                Err(e) => format!("error: {e}"),
            };
            let command = format!("open (release, {delay_s:.3} s after takeoff)");
            ctx.recorder.record(
                &open_path,
                EventKind::Command {
                    device: "gripper".into(),
                    command,
                    result,
                },
            );
            if r.is_err() {
                // A failed open may have left the MAV in the hand with its
                // motors spinning: unless the fingers say they are clear of
                // it, it is gripped (and the abort cuts its motors).
                let width_m = held_width_m(ctx.grasp_width_m, &ctx.carrier);
                let position = ask_opening_m(ctx.devices.gripper.as_mut()).await;
                let clear = matches!(position, Ok(Ok(p)) if clear_of(p, width_m));
                if !clear {
                    ctx.custody_uncertain = !matches!(position, Ok(Ok(_)));
                    super::context::set_custody_fields(
                        &mut ctx.custody,
                        &mut ctx.recorder,
                        &ctx.status,
                        &open_path,
                        Custody::Gripped,
                    );
                }
            }
            Some(r)
        } else {
            None
        };
        // While the takeoff completes, the telemetry shows the dip.
        let mut lowest_m = f64::INFINITY;
        let done = match (&early, &opened) {
            (None, Some(Ok(()))) => loop {
                tokio::select! {
                    r = &mut takeoff => break Some(r),
                    changed = telemetry.changed() => {
                        if changed.is_err() {
                            break Some((&mut takeoff).await);
                        }
                        if let Some(t) = *telemetry.borrow_and_update() {
                            lowest_m = lowest_m.min(t.height_m);
                        }
                    }
                }
            },
            _ => None,
        };
        drop(takeoff);
        if let Some(r) = early {
            // Takeoff ended before the gripper opened: it failed (a held
            // MAV cannot complete it). The motors may spin: the abort's
            // emergency handles it; the gripper stays closed.
            return Err(match r {
                Ok(()) => fault_msg(
                    ctx,
                    AbortCause::DeviceFault { arm_stopped: false },
                    "takeoff",
                    "the takeoff reported complete while the MAV was still gripped",
                ),
                Err(e) => ctx.device_fault("takeoff", 1, &e),
            });
        }
        ctx.enter_step("Open").await?;
        if let Some(Err(e)) = opened {
            return Err(ctx.device_fault("open the gripper at release", 1, &e));
        }
        if let Some(done) = done {
            ctx.command("mav", "takeoff (confirmed)", &done);
            done.map_err(|e| ctx.device_fault("takeoff", 1, &e))?;
        }
        Ok(ReleaseNext::ConfirmHover(ConfirmHover {
            choice: self.choice,
            lowest_m,
        }))
    }
}

/// The telemetry shows the MAV settled near the predicted height.
#[derive(Debug)]
pub struct ConfirmHover {
    pub choice: LaunchChoice,
    /// The lowest height the telemetry showed from the release on,
    /// relative to the takeoff point.
    pub lowest_m: f64,
}

/// What the hover showed against the prediction.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct HoverReport {
    pub predicted_dip_m: f64,
    pub observed_dip_m: f64,
    pub predicted_hover_z_m: f64,
    pub observed_hover_z_m: f64,
}

/// How long a question to the gripper may take in the release.
const GRIPPER_ASK_TIMEOUT: Duration = Duration::from_millis(500);
/// The open fingers must stand this far wider than the MAV they held for
/// it to count as clear of them.
const RELEASE_CLEARANCE_M: f64 = 0.005;
/// How wide the MAV between the fingers is: as the grasp measured it, else
/// its nominal width.
fn held_width_m(grasp_width_m: Option<f64>, carrier: &crate::config::Carrier) -> f64 {
    grasp_width_m.unwrap_or(carrier.mav.size_m.y)
}

/// The gripper's opening, asked within [`GRIPPER_ASK_TIMEOUT`].
async fn ask_opening_m(
    gripper: &mut dyn mavlaunch_hal::device::Gripper,
) -> Result<mavlaunch_hal::Result<f64>, tokio::time::error::Elapsed> {
    tokio::time::timeout(GRIPPER_ASK_TIMEOUT, gripper.position_m()).await
}

/// Whether fingers `opening_m` apart stand clear of a MAV `width_m` wide.
fn clear_of(opening_m: f64, width_m: f64) -> bool {
    opening_m > width_m + RELEASE_CLEARANCE_M
}

/// A keep-alive this often while the hover is confirmed (the Tello lands
/// by itself after 15 s without a command).
const HOVER_KEEP_ALIVE: Duration = Duration::from_secs(5);

impl ConfirmHover {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ConfirmHoverNext, Fault> {
        // Clear of the gripper: the fingers stand open wider than the MAV.
        let width_m = held_width_m(ctx.grasp_width_m, &ctx.carrier);
        match ask_opening_m(ctx.devices.gripper.as_mut()).await {
            Ok(Ok(p)) if clear_of(p, width_m) => {}
            Ok(Ok(p)) => {
                return Err(fault_msg(
                    ctx,
                    AbortCause::DeviceFault { arm_stopped: false },
                    "check the MAV is clear of the gripper",
                    format!(
                        "the fingers stand {:.1} mm apart, not clear of the {:.1} mm MAV",
                        p * 1e3,
                        width_m * 1e3
                    ),
                ));
            }
            Ok(Err(e)) => return Err(ctx.device_fault("read the gripper's opening", 1, &e)),
            Err(_) => {
                return Err(fault_msg(
                    ctx,
                    AbortCause::DeviceFault { arm_stopped: false },
                    "read the gripper's opening",
                    "no answer in time",
                ));
            }
        }
        let mut rx = ctx.devices.mav.telemetry();
        let mut keep_alive = tokio::time::interval(HOVER_KEEP_ALIVE);
        keep_alive.tick().await;
        let tolerance = ctx.mission.release.hover_tolerance_m;
        let predicted = &self.choice.setup.takeoff;
        let mut lowest = self.lowest_m;
        let mut settled_for = 0;
        let hover = loop {
            let changed = tokio::select! {
                changed = rx.changed() => changed,
                _ = keep_alive.tick() => {
                    let r = ctx.devices.mav.keep_alive().await;
                    ctx.command("mav", "keepalive", &r);
                    continue;
                }
            };
            if changed.is_err() {
                return Err(fault_msg(
                    ctx,
                    AbortCause::DeviceFault { arm_stopped: false },
                    "watch the hover",
                    "the telemetry stream ended",
                ));
            }
            let Some(t) = *rx.borrow_and_update() else {
                continue;
            };
            lowest = lowest.min(t.height_m);
            let near = (t.height_m - predicted.hover_z_m).abs() <= tolerance;
            let still = t.velocity_m_s.z.abs() < 0.1;
            settled_for = if t.motors_running && near && still {
                settled_for + 1
            } else {
                0
            };
            // About a second of steady telemetry at 10 Hz.
            if settled_for >= 10 {
                break t;
            }
        };
        let report = HoverReport {
            predicted_dip_m: predicted.dip_m,
            observed_dip_m: (-lowest).max(0.0),
            predicted_hover_z_m: predicted.hover_z_m,
            observed_hover_z_m: hover.height_m,
        };
        ctx.set_custody(Custody::Airborne);
        ctx.note(
            format!(
                "hovering at {:.2} m (predicted {:.2} m); dip {:.3} m (predicted {:.3} m)",
                report.observed_hover_z_m,
                report.predicted_hover_z_m,
                report.observed_dip_m,
                report.predicted_dip_m
            ),
            json!({ "hover": report }),
        );
        Ok(ConfirmHoverNext::Scout(Scout {
            choice: self.choice,
            hover: report,
        }))
    }
}

/// The scouting flight: waypoints, video, then land.
#[derive(Debug)]
pub struct Scout {
    pub choice: LaunchChoice,
    pub hover: HoverReport,
}

/// Tello `go` needs at least one axis beyond 20 cm.
const MIN_MOVE_M: f64 = 0.2;
const SCOUT_SPEED_M_S: f64 = 0.5;

impl Scout {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ScoutNext, Fault> {
        ctx.enter_step("Fly").await?;
        let mission = ctx.mission.clone();
        let video = match (&ctx.out_dir, mission.scout.video) {
            (Some(dir), true) => {
                let path = dir.join("scout.h264");
                match std::fs::File::create(&path) {
                    Ok(f) => {
                        let r = ctx
                            .devices
                            .mav
                            .video_on(Box::new(std::io::BufWriter::new(f)))
                            .await;
                        ctx.command("mav", "streamon", &r);
                        r.map_err(|e| ctx.device_fault("start the video", 1, &e))?;
                        true
                    }
                    Err(e) => {
                        tracing::error!("creating {}: {e}", path.display());
                        false
                    }
                }
            }
            _ => false,
        };
        // The video stops whatever happens to the flight.
        let flown = self.flight(ctx, &mission).await;
        let stats = if video {
            let r = ctx.devices.mav.video_off().await;
            ctx.command("mav", "streamoff", &r);
            r.ok()
        } else {
            None
        };
        flown?;
        ctx.note("scout flight done", json!({ "video": stats.map(|s| json!({ "bytes": s.bytes, "frames": s.frames, "datagrams": s.datagrams })) }));
        Ok(ScoutNext::Done(Done {
            hover: Some(self.hover),
            video: stats,
            launch: Some(self.choice),
        }))
    }
}

impl Scout {
    /// The waypoints, the landing and the arm's retract.
    async fn flight(&self, ctx: &mut Ctx, mission: &crate::config::Mission) -> Result<(), Fault> {
        let mut yaw_rad = 0.0;
        let mut at = Vector3::zeros();
        for (i, w) in mission.scout.waypoints.iter().enumerate() {
            let target = w.launch_from_waypoint.translation.vector;
            let target_yaw = w.launch_from_waypoint.rotation.euler_angles().2;
            let delta_launch = target - at;
            // In the MAV's current frame (yaw only).
            let delta_mav =
                nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), -yaw_rad) * delta_launch;
            if delta_mav.iter().any(|v| v.abs() >= MIN_MOVE_M) {
                let r = ctx.devices.mav.move_by(delta_mav, SCOUT_SPEED_M_S).await;
                ctx.command(
                    "mav",
                    format!(
                        "move to waypoint {} ({:.2}, {:.2}, {:.2}) m",
                        i + 1,
                        delta_mav.x,
                        delta_mav.y,
                        delta_mav.z
                    ),
                    &r,
                );
                r.map_err(|e| ctx.device_fault(format!("fly to waypoint {}", i + 1), 1, &e))?;
                at = target;
            } else if delta_mav.norm() > 1e-9 {
                ctx.note(
                    format!(
                        "waypoint {}: a move of {:.2} m is below the MAV's 0.2 m minimum; skipped",
                        i + 1,
                        delta_mav.norm()
                    ),
                    json!({}),
                );
            }
            let turn = wrap(target_yaw - yaw_rad);
            if turn.abs() >= 1f64.to_radians() {
                let r = ctx.devices.mav.rotate(turn).await;
                ctx.command(
                    "mav",
                    format!("turn {:.0}° at waypoint {}", turn.to_degrees(), i + 1),
                    &r,
                );
                r.map_err(|e| ctx.device_fault(format!("turn at waypoint {}", i + 1), 1, &e))?;
                yaw_rad = target_yaw;
            }
            let r = ctx.devices.mav.keep_alive().await;
            ctx.command("mav", "keep-alive", &r);
            r.map_err(|e| ctx.device_fault("keep the MAV's link alive", 1, &e))?;
        }
        ctx.enter_step("Land").await?;
        let r = ctx.devices.mav.land().await;
        ctx.command("mav", "land", &r);
        r.map_err(|e| ctx.device_fault("land", 1, &e))?;
        ctx.motors_commanded = false;
        ctx.set_custody(Custody::Landed);
        self.retract(ctx).await?;
        Ok(())
    }

    /// The arm goes back to rest, the gripper open and empty, on a path
    /// planned in the launch's map, so the carrier is ready for the next
    /// mission. No path is recorded and left to the next preflight, which
    /// refuses an arm away from rest.
    async fn retract(&self, ctx: &mut Ctx) -> Result<(), Fault> {
        ctx.enter_step("Retract").await?;
        let rest = ctx
            .devices
            .arm
            .named_configuration("rest")
            .unwrap_or(crate::launch::REST_JOINTS);
        let q = ctx
            .devices
            .arm
            .state()
            .await
            .map_err(|e| ctx.device_fault("read the arm's state", 1, &e))?
            .positions_rad;
        if at_joints(&q, &rest) {
            return Ok(());
        }
        let checker = self.choice.setup.released.clone();
        let params = planner_params(ctx);
        let planned = compute(move |cancel| plan(&checker, &q, &[rest], &params, Some(cancel)))
            .await
            .map_err(|e| {
                fault_msg(
                    ctx,
                    AbortCause::DeviceFault { arm_stopped: false },
                    "plan the retract",
                    e.to_string(),
                )
            })?;
        match planned {
            Ok(p) => {
                let t = motion::to_hal(&p.trajectory).map_err(|e| {
                    fault_msg(
                        ctx,
                        AbortCause::DeviceFault { arm_stopped: false },
                        "time the retract",
                        e.to_string(),
                    )
                })?;
                execute(ctx, &t, "retract to rest").await
            }
            Err(e) => {
                ctx.note(
                    format!("no path back to rest ({e}): the arm stays at the launch pose"),
                    json!({}),
                );
                Ok(())
            }
        }
    }
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI { r - t } else { r }
}

/// The mission completed.
#[derive(Debug)]
pub struct Done {
    pub hover: Option<HoverReport>,
    pub video: Option<mavlaunch_hal::device::VideoStats>,
    pub launch: Option<LaunchChoice>,
}

/// The mission stopped; the abort ladder has run or runs next.
#[derive(Debug)]
pub struct Aborted {
    pub fault: Fault,
}
