//! The mission file: what to do. `name`, `site.world_from_site` and
//! `launch.l0` are required; everything else defaults to the paper's
//! choices (5 cm voxels, Az {-30, 0, 30} x El {0, 30} viewpoints, unknown
//! space an obstacle everywhere, ...).

use std::time::Duration;

use mavlaunch_hal::{Pose, pose_from_xyz_rpy};
use nalgebra::{Isometry2, Vector3};
use serde::Deserialize;

use super::choices::UnknownSpaceMode;
use super::load::Schema;
use super::navigate::{NavigateConfig, RawNavigate, navigate};
use super::source::ConfigPath;
use super::validate::{Checker, Choice, MAX_ANGLE_DEG};

/// A validated mission: SI units, radians, frames in names.
#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    pub name: String,
    pub site: SiteConfig,
    pub launch: LaunchConfig,
    pub mapping: MappingConfig,
    pub timeouts: Timeouts,
    pub scout: ScoutConfig,
    pub confirm: ConfirmConfig,
    pub planning: PlanningConfig,
    pub pick_up: PickUpConfig,
    pub release: ReleaseConfig,
    pub navigate: NavigateConfig,
}

/// How the MAV is taken from its dock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickUpConfig {
    /// Grip force, newtons (at most the carrier's `gripper.max_force_n`).
    pub grasp_force_n: f64,
    /// Finger speed while closing, m/s.
    pub grasp_speed_m_s: f64,
    /// Grasps tried before the mission aborts (a miss reopens and retries).
    pub grasp_attempts: u32,
    /// The gripper approaches the dock from this far back along its axis.
    pub approach_m: f64,
    /// And lifts the MAV this far off the dock.
    pub lift_m: f64,
}

impl Default for PickUpConfig {
    fn default() -> Self {
        PickUpConfig {
            grasp_force_n: 40.0,
            grasp_speed_m_s: 0.05,
            grasp_attempts: 2,
            approach_m: 0.10,
            lift_m: 0.08,
        }
    }
}

/// What the mission says to do with a gripped MAV on abort.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OnAbortGripped {
    /// Stop and hold it where it is (the default): an operator decides.
    #[default]
    Hold,
    /// Take it back to the dock and open there.
    ReturnToDock,
}

/// The release and the hover that confirms it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReleaseConfig {
    /// From the takeoff command to the gripper's opening; `None`: the
    /// carrier's `mav.thrust_delay_secs`, so the release is timed to the
    /// thrust.
    pub delay_secs: Option<f64>,
    /// What an abort does with a gripped MAV.
    pub on_abort_gripped: OnAbortGripped,
    /// The hover must settle within this of the predicted height.
    pub hover_tolerance_m: f64,
}

impl Default for ReleaseConfig {
    fn default() -> Self {
        ReleaseConfig {
            delay_secs: None,
            on_abort_gripped: OnAbortGripped::Hold,
            hover_tolerance_m: 0.15,
        }
    }
}

/// Where the mobile base goes.
#[derive(Debug, Clone, PartialEq)]
pub struct SiteConfig {
    /// The base's goal on the ground plane, in the world frame.
    pub world_from_site: Isometry2<f64>,
    /// The simulated carrier's world: a scene file, relative to the
    /// mission file's folder as written (`run` resolves it).
    pub scene: Option<std::path::PathBuf>,
}

/// The launch search (Algorithm 1).
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchConfig {
    /// The nominal launch pose `L0` in the site's frame: the base's goal,
    /// `site.world_from_site` (yaw only: the MAV launches level). It is a
    /// place in the world, wherever the base really stops, unless
    /// `l0_moves_with_base`.
    pub base_from_l0: Pose,
    /// L0, its lattice and its region hang on the pose the base reached
    /// instead of the site's (the meaning before L0 was world-fixed).
    pub l0_moves_with_base: bool,
    /// Voxel edge of the launch-region map, in metres.
    pub voxel_m: f64,
    /// MAV yaws tried at each candidate position, in radians.
    pub yaw_candidates_rad: Vec<f64>,
    /// The region around `L0` the search may shift to.
    pub search: SearchRegion,
}

/// The region around `L0` searched for a launch pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SearchRegion {
    /// A box centred on `L0`, axis-aligned in the base frame.
    Box { half_extents_m: Vector3<f64> },
    /// A ball centred on `L0`.
    Ball { radius_m: f64 },
}

impl Default for SearchRegion {
    fn default() -> Self {
        SearchRegion::Ball { radius_m: 0.30 }
    }
}

/// The viewpoints that map the launch region around `L0` (Figure 5).
#[derive(Debug, Clone, PartialEq)]
pub struct MappingConfig {
    pub azimuth_rad: Vec<f64>,
    pub elevation_rad: Vec<f64>,
    /// Depth readings beyond this are ignored, in metres.
    pub max_range_m: f64,
}

impl Default for MappingConfig {
    fn default() -> Self {
        MappingConfig {
            azimuth_rad: [-30.0_f64, 0.0, 30.0].map(f64::to_radians).to_vec(),
            elevation_rad: [0.0_f64, 30.0].map(f64::to_radians).to_vec(),
            max_range_m: 3.0,
        }
    }
}

/// How long each state of the mission may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timeouts {
    pub init: Duration,
    pub navigate: Duration,
    pub reconstruct: Duration,
    pub plan: Duration,
    pub pick_up: Duration,
    pub execute: Duration,
    pub release: Duration,
    pub confirm_hover: Duration,
    pub scout: Duration,
    /// A reposition: the search for a base pose and the drive there.
    pub reposition: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        let secs = Duration::from_secs;
        Timeouts {
            init: secs(30),
            navigate: secs(300),
            reconstruct: secs(180),
            plan: secs(30),
            pick_up: secs(60),
            execute: secs(60),
            release: secs(10),
            confirm_hover: secs(15),
            scout: secs(600),
            reposition: secs(180),
        }
    }
}

/// The MAV's flight once launched.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoutConfig {
    /// Stream video back to the carrier.
    pub video: bool,
    /// Flown in order, then the MAV lands.
    pub waypoints: Vec<Waypoint>,
    /// Do not launch below this battery level, in percent.
    pub min_battery_pct: f64,
}

impl Default for ScoutConfig {
    fn default() -> Self {
        ScoutConfig {
            video: true,
            waypoints: Vec::new(),
            min_battery_pct: 50.0,
        }
    }
}

/// A scouting waypoint relative to the launch pose actually chosen (`L'`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// Position and yaw in the launch frame (roll and pitch are zero).
    pub launch_from_waypoint: Pose,
}

/// Where the mission waits for the operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConfirmConfig {
    pub before_pick_up: bool,
    pub before_release: bool,
}

impl Default for ConfirmConfig {
    fn default() -> Self {
        ConfirmConfig {
            before_pick_up: false,
            before_release: true,
        }
    }
}

/// How the arm's motions are planned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanningConfig {
    /// Where unknown voxels are obstacles.
    pub unknown_space: UnknownSpace,
    /// RRT-Connect's iteration budget per query.
    pub planning_iterations: usize,
}

impl Default for PlanningConfig {
    fn default() -> Self {
        PlanningConfig {
            unknown_space: UnknownSpace::Obstacle,
            planning_iterations: DEFAULT_PLANNING_ITERATIONS,
        }
    }
}

/// Where the planner treats unknown (unobserved) voxels as obstacles;
/// occupied voxels are obstacles everywhere.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum UnknownSpace {
    /// Everywhere in the planning region (the default: unseen is unsafe).
    #[default]
    Obstacle,
    /// Only inside the launch search region around `L0` grown by
    /// `margin_m` on every side (the region the camera mapped); free
    /// elsewhere, e.g. behind the carrier, which the camera never sees.
    ObstacleInLaunchRegion { margin_m: f64 },
}

const DEFAULT_VOXEL_M: f64 = 0.05;
const DEFAULT_PLANNING_ITERATIONS: usize = 20_000;
const PLANNING_ITERATIONS_RANGE: (u64, u64) = (100, 10_000_000);
const DEFAULT_UNKNOWN_MARGIN_M: f64 = 0.3;
const MAX_UNKNOWN_MARGIN_M: f64 = 2.0;
const DEFAULT_YAW_CANDIDATES_DEG: [f64; 4] = [0.0, 90.0, 180.0, 270.0];
const MAX_SITE_OFFSET_M: f64 = 10_000.0;
const MAX_L0_OFFSET_M: f64 = 10.0;
const MAX_WAYPOINT_OFFSET_M: f64 = 100.0;
const MAX_SEARCH_M: f64 = 2.0;
/// The L515 reaches 9 m.
const MAX_RANGE_M: f64 = 9.0;
/// One day.
const MAX_TIMEOUT_SECS: f64 = 86_400.0;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
pub(crate) struct RawMission {
    // Required keys are options here, checked in validation, so that every
    // missing one is reported.
    name: Option<String>,
    site: Option<RawSite>,
    launch: Option<RawLaunch>,
    mapping: Option<RawMapping>,
    timeouts: Option<RawTimeouts>,
    scout: Option<RawScout>,
    confirm: Option<RawConfirm>,
    planning: Option<RawPlanning>,
    pick_up: Option<RawPickUp>,
    release: Option<RawRelease>,
    navigate: Option<RawNavigate>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawPickUp {
    grasp_force_n: Option<f64>,
    grasp_speed_m_s: Option<f64>,
    grasp_attempts: Option<u64>,
    approach_m: Option<f64>,
    lift_m: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawRelease {
    delay_secs: Option<f64>,
    on_abort_gripped: Option<String>,
    hover_tolerance_m: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawSite {
    world_from_site: Option<RawGroundPose>,
    scene: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(
    deny_unknown_fields,
    expecting = "a table with `x_m`, `y_m` and `yaw_deg`"
)]
struct RawGroundPose {
    x_m: Option<f64>,
    y_m: Option<f64>,
    yaw_deg: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawLaunch {
    l0: Option<RawYawPose>,
    l0_moves_with_base: Option<bool>,
    voxel_m: Option<f64>,
    yaw_candidates_deg: Option<Vec<f64>>,
    search: Option<RawSearch>,
}

/// `{ xyz_m = [x, y, z], yaw_deg = yaw }`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table with `xyz_m` and `yaw_deg`")]
struct RawYawPose {
    xyz_m: Option<[f64; 3]>,
    yaw_deg: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(
    deny_unknown_fields,
    expecting = "a table with `half_extents_m` or `radius_m`"
)]
struct RawSearch {
    half_extents_m: Option<[f64; 3]>,
    radius_m: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawMapping {
    azimuth_deg: Option<Vec<f64>>,
    elevation_deg: Option<Vec<f64>>,
    max_range_m: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawTimeouts {
    init_secs: Option<f64>,
    navigate_secs: Option<f64>,
    reconstruct_secs: Option<f64>,
    plan_secs: Option<f64>,
    pick_up_secs: Option<f64>,
    execute_secs: Option<f64>,
    release_secs: Option<f64>,
    confirm_hover_secs: Option<f64>,
    scout_secs: Option<f64>,
    reposition_secs: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawScout {
    video: Option<bool>,
    waypoints: Option<Vec<RawYawPose>>,
    min_battery_pct: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawPlanning {
    unknown_space: Option<String>,
    unknown_margin_m: Option<f64>,
    planning_iterations: Option<u64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawConfirm {
    before_pick_up: Option<bool>,
    before_release: Option<bool>,
}

impl Schema for Mission {
    type Raw = RawMission;

    fn validate(raw: RawMission, ck: &mut Checker) -> Mission {
        let root = ConfigPath::root();
        let name = ck.required(&root, "name", raw.name);
        let site_raw = ck.required(&root, "site", raw.site);
        let launch_raw = ck.required(&root, "launch", raw.launch);
        Mission {
            name: name
                .map(|n| ck.name(&root.key("name"), n))
                .unwrap_or_default(),
            // A missing table is one problem, not one per key it lacks.
            site: match site_raw {
                Some(raw) => site(ck, &root.key("site"), raw),
                None => SiteConfig {
                    world_from_site: Isometry2::identity(),
                    scene: None,
                },
            },
            launch: match launch_raw {
                Some(raw) => launch(ck, &root.key("launch"), raw),
                None => LaunchConfig {
                    base_from_l0: Pose::identity(),
                    l0_moves_with_base: false,
                    voxel_m: DEFAULT_VOXEL_M,
                    yaw_candidates_rad: Vec::new(),
                    search: SearchRegion::default(),
                },
            },
            mapping: mapping(ck, &root.key("mapping"), raw.mapping.unwrap_or_default()),
            timeouts: timeouts(ck, &root.key("timeouts"), raw.timeouts.unwrap_or_default()),
            scout: scout(ck, &root.key("scout"), raw.scout.unwrap_or_default()),
            confirm: confirm(raw.confirm.unwrap_or_default()),
            planning: planning(ck, &root.key("planning"), raw.planning.unwrap_or_default()),
            pick_up: pick_up(ck, &root.key("pick_up"), raw.pick_up.unwrap_or_default()),
            release: release(ck, &root.key("release"), raw.release.unwrap_or_default()),
            navigate: navigate(ck, &root.key("navigate"), raw.navigate.unwrap_or_default()),
        }
    }
}

fn site(ck: &mut Checker, at: &ConfigPath, raw: RawSite) -> SiteConfig {
    let scene = raw
        .scene
        .map(|s| std::path::PathBuf::from(ck.name(&at.key("scene"), s)));
    let Some(pose) = ck.required(at, "world_from_site", raw.world_from_site) else {
        return SiteConfig {
            world_from_site: Isometry2::identity(),
            scene,
        };
    };
    let at = at.key("world_from_site");
    let mut coordinate = |key: &str, value: Option<f64>| {
        ck.required(&at, key, value).map_or(0.0, |v| {
            ck.between(&at.key(key), v, -MAX_SITE_OFFSET_M, MAX_SITE_OFFSET_M)
        })
    };
    let x_m = coordinate("x_m", pose.x_m);
    let y_m = coordinate("y_m", pose.y_m);
    let yaw_rad = yaw(ck, &at, pose.yaw_deg);
    SiteConfig {
        world_from_site: {
            let (s, c) = mavlaunch_hal::types::math::sin_cos(yaw_rad);
            Isometry2::from_parts(
                nalgebra::Translation2::new(x_m, y_m),
                nalgebra::UnitComplex::from_cos_sin_unchecked(c, s),
            )
        },
        scene,
    }
}

/// An optional `yaw_deg` under `at`, in radians.
fn yaw(ck: &mut Checker, at: &ConfigPath, yaw_deg: Option<f64>) -> f64 {
    yaw_deg
        .map_or(0.0, |v| {
            ck.between(&at.key("yaw_deg"), v, -MAX_ANGLE_DEG, MAX_ANGLE_DEG)
        })
        .to_radians()
}

fn yaw_pose(ck: &mut Checker, at: &ConfigPath, raw: &RawYawPose, max_abs_m: f64) -> Pose {
    let xyz_m = ck.required(at, "xyz_m", raw.xyz_m).map_or([0.0; 3], |xyz| {
        ck.each_between(&at.key("xyz_m"), xyz, -max_abs_m, max_abs_m)
    });
    pose_from_xyz_rpy(xyz_m, 0.0, 0.0, yaw(ck, at, raw.yaw_deg))
}

fn launch(ck: &mut Checker, at: &ConfigPath, raw: RawLaunch) -> LaunchConfig {
    let voxel_m = raw.voxel_m.map_or(DEFAULT_VOXEL_M, |v| {
        ck.between(&at.key("voxel_m"), v, 0.01, 0.5)
    });
    let yaw_candidates_rad = match raw.yaw_candidates_deg {
        Some(yaws) => ck.angles_rad(
            &at.key("yaw_candidates_deg"),
            &yaws,
            -MAX_ANGLE_DEG,
            MAX_ANGLE_DEG,
        ),
        None => DEFAULT_YAW_CANDIDATES_DEG.map(f64::to_radians).to_vec(),
    };
    LaunchConfig {
        base_from_l0: match ck.required(at, "l0", raw.l0) {
            Some(l0) => yaw_pose(ck, &at.key("l0"), &l0, MAX_L0_OFFSET_M),
            None => Pose::identity(),
        },
        l0_moves_with_base: raw.l0_moves_with_base.unwrap_or(false),
        voxel_m,
        yaw_candidates_rad,
        search: raw
            .search
            .map_or_else(SearchRegion::default, |s| search(ck, &at.key("search"), s)),
    }
}

fn search(ck: &mut Checker, at: &ConfigPath, raw: RawSearch) -> SearchRegion {
    match (raw.half_extents_m, raw.radius_m) {
        (Some(half_extents_m), None) => {
            let path = at.key("half_extents_m");
            for (i, v) in half_extents_m.iter().enumerate() {
                ck.positive_at_most(&path.index(i), *v, MAX_SEARCH_M);
            }
            SearchRegion::Box {
                half_extents_m: Vector3::from(half_extents_m),
            }
        }
        (None, Some(radius_m)) => SearchRegion::Ball {
            radius_m: ck.positive_at_most(&at.key("radius_m"), radius_m, MAX_SEARCH_M),
        },
        (Some(_), Some(_)) => {
            ck.invalid(
                at,
                "give one of `half_extents_m` (a box) or `radius_m` (a ball), not both",
            );
            SearchRegion::default()
        }
        (None, None) => {
            ck.invalid(
                at,
                "give one of `half_extents_m` (a box) or `radius_m` (a ball)",
            );
            SearchRegion::default()
        }
    }
}

fn mapping(ck: &mut Checker, at: &ConfigPath, raw: RawMapping) -> MappingConfig {
    let d = MappingConfig::default();
    MappingConfig {
        azimuth_rad: raw.azimuth_deg.map_or(d.azimuth_rad, |v| {
            ck.angles_rad(&at.key("azimuth_deg"), &v, -180.0, 180.0)
        }),
        elevation_rad: raw.elevation_deg.map_or(d.elevation_rad, |v| {
            ck.angles_rad(&at.key("elevation_deg"), &v, -90.0, 90.0)
        }),
        max_range_m: raw.max_range_m.map_or(d.max_range_m, |v| {
            ck.positive_at_most(&at.key("max_range_m"), v, MAX_RANGE_M)
        }),
    }
}

fn timeouts(ck: &mut Checker, at: &ConfigPath, raw: RawTimeouts) -> Timeouts {
    let d = Timeouts::default();
    let mut timeout = |key: &str, raw: Option<f64>, default: Duration| match raw {
        Some(secs) => {
            let secs = ck.positive_at_most(&at.key(key), secs, MAX_TIMEOUT_SECS);
            Duration::try_from_secs_f64(secs).unwrap_or(default)
        }
        None => default,
    };
    Timeouts {
        init: timeout("init_secs", raw.init_secs, d.init),
        navigate: timeout("navigate_secs", raw.navigate_secs, d.navigate),
        reconstruct: timeout("reconstruct_secs", raw.reconstruct_secs, d.reconstruct),
        plan: timeout("plan_secs", raw.plan_secs, d.plan),
        pick_up: timeout("pick_up_secs", raw.pick_up_secs, d.pick_up),
        execute: timeout("execute_secs", raw.execute_secs, d.execute),
        release: timeout("release_secs", raw.release_secs, d.release),
        confirm_hover: timeout(
            "confirm_hover_secs",
            raw.confirm_hover_secs,
            d.confirm_hover,
        ),
        scout: timeout("scout_secs", raw.scout_secs, d.scout),
        reposition: timeout("reposition_secs", raw.reposition_secs, d.reposition),
    }
}

fn scout(ck: &mut Checker, at: &ConfigPath, raw: RawScout) -> ScoutConfig {
    let d = ScoutConfig::default();
    let path = at.key("waypoints");
    let waypoints = raw
        .waypoints
        .unwrap_or_default()
        .iter()
        .enumerate()
        .map(|(i, w)| Waypoint {
            launch_from_waypoint: yaw_pose(ck, &path.index(i), w, MAX_WAYPOINT_OFFSET_M),
        })
        .collect();
    ScoutConfig {
        video: raw.video.unwrap_or(d.video),
        waypoints,
        min_battery_pct: raw.min_battery_pct.map_or(d.min_battery_pct, |v| {
            ck.between(&at.key("min_battery_pct"), v, 0.0, 100.0)
        }),
    }
}

fn confirm(raw: RawConfirm) -> ConfirmConfig {
    let d = ConfirmConfig::default();
    ConfirmConfig {
        before_pick_up: raw.before_pick_up.unwrap_or(d.before_pick_up),
        before_release: raw.before_release.unwrap_or(d.before_release),
    }
}

fn planning(ck: &mut Checker, at: &ConfigPath, raw: RawPlanning) -> PlanningConfig {
    let d = PlanningConfig::default();
    let named_obstacle = raw
        .unknown_space
        .as_deref()
        .is_none_or(|name| name == UnknownSpaceMode::Obstacle.name());
    let mode = ck.choice(
        &at.key("unknown_space"),
        raw.unknown_space,
        UnknownSpaceMode::default(),
    );
    let margin_at = at.key("unknown_margin_m");
    let margin = |ck: &mut Checker| {
        raw.unknown_margin_m.map_or(DEFAULT_UNKNOWN_MARGIN_M, |v| {
            ck.between(&margin_at, v, 0.0, MAX_UNKNOWN_MARGIN_M)
        })
    };
    let unknown_space = match mode {
        UnknownSpaceMode::Obstacle if named_obstacle => {
            if raw.unknown_margin_m.is_some() {
                ck.invalid(
                    &margin_at,
                    format!(
                        "only applies when unknown_space is {:?}",
                        UnknownSpaceMode::ObstacleInLaunchRegion.name()
                    ),
                );
            }
            UnknownSpace::Obstacle
        }
        // An unknown name (reported by `choice`): the margin may be meant,
        // so it is checked too.
        UnknownSpaceMode::Obstacle => {
            margin(ck);
            UnknownSpace::Obstacle
        }
        UnknownSpaceMode::ObstacleInLaunchRegion => UnknownSpace::ObstacleInLaunchRegion {
            margin_m: margin(ck),
        },
    };
    let (low, high) = PLANNING_ITERATIONS_RANGE;
    let planning_iterations = raw.planning_iterations.map_or(d.planning_iterations, |n| {
        let n = ck.count_between(&at.key("planning_iterations"), n, low, high);
        usize::try_from(n).unwrap_or(d.planning_iterations)
    });
    PlanningConfig {
        unknown_space,
        planning_iterations,
    }
}

fn pick_up(ck: &mut Checker, at: &ConfigPath, raw: RawPickUp) -> PickUpConfig {
    let d = PickUpConfig::default();
    PickUpConfig {
        grasp_force_n: raw.grasp_force_n.map_or(d.grasp_force_n, |v| {
            ck.positive_at_most(&at.key("grasp_force_n"), v, 1000.0)
        }),
        grasp_speed_m_s: raw.grasp_speed_m_s.map_or(d.grasp_speed_m_s, |v| {
            ck.positive_at_most(&at.key("grasp_speed_m_s"), v, 0.25)
        }),
        grasp_attempts: raw.grasp_attempts.map_or(d.grasp_attempts, |n| {
            ck.count_between(&at.key("grasp_attempts"), n, 1, 10) as u32
        }),
        approach_m: raw.approach_m.map_or(d.approach_m, |v| {
            ck.between(&at.key("approach_m"), v, 0.0, 0.5)
        }),
        lift_m: raw
            .lift_m
            .map_or(d.lift_m, |v| ck.between(&at.key("lift_m"), v, 0.0, 0.5)),
    }
}

fn release(ck: &mut Checker, at: &ConfigPath, raw: RawRelease) -> ReleaseConfig {
    let d = ReleaseConfig::default();
    let on_abort_gripped = match raw.on_abort_gripped.as_deref() {
        None => d.on_abort_gripped,
        Some("hold") => OnAbortGripped::Hold,
        Some("return_to_dock") => OnAbortGripped::ReturnToDock,
        Some(other) => {
            ck.invalid(
                &at.key("on_abort_gripped"),
                format!("must be \"hold\" or \"return_to_dock\", got {other:?}"),
            );
            d.on_abort_gripped
        }
    };
    ReleaseConfig {
        delay_secs: raw
            .delay_secs
            .map(|v| ck.between(&at.key("delay_secs"), v, 0.0, 5.0)),
        on_abort_gripped,
        hover_tolerance_m: raw.hover_tolerance_m.map_or(d.hover_tolerance_m, |v| {
            ck.positive_at_most(&at.key("hover_tolerance_m"), v, 2.0)
        }),
    }
}

#[cfg(test)]
#[path = "mission_tests.rs"]
mod tests;
