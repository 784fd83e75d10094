//! Where the carrier moves itself when no launch is feasible from where its
//! base stopped: base poses near the site, nearest the site first, each
//! judged in the map already built (no new scan is needed to choose). A
//! pose qualifies when the carrier's body stands clear of every occupied
//! voxel there and, from it, the pick-up at the dock and Algorithm 1 find a
//! launch into the world-fixed L0 region: the same checks PlanLaunch will
//! make, in the same map. The base will stop somewhere within its arrival
//! tolerance of the pose it is sent to, not on it: a qualifying pose is
//! also judged at its neighbours that far off (ahead, behind, left, right
//! and turned either way), and the first whose neighbours all qualify is
//! chosen, else the one with the most. Pure and synchronous, cancellable.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Point3, Translation3, Vector3};

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::Joints;

use crate::collision::RobotGeometry;
use crate::launch::{LaunchSetup, find_launch};
use crate::map::{Aabb, OccupancyMap};
use crate::site::{DockPlate, MapCoverage, Site, Tool, nominal_world_from_base};

use super::motion::pick_up_joints;

/// What the search may try.
#[derive(Debug, Clone, PartialEq)]
pub struct BasePoseRequest {
    /// Offsets from the site's goal, at most this far (m) ...
    pub radius_m: f64,
    /// ... and turned at most this much (rad).
    pub radius_rad: f64,
    /// The grid of offsets (m) and of turns (rad).
    pub step_m: f64,
    pub step_rad: f64,
    /// Poses already stood at without a launch (where the base stopped
    /// each time): a candidate within `near_m` and `near_rad` of one is
    /// passed over.
    pub tried: Vec<Pose>,
    pub near_m: f64,
    pub near_rad: f64,
    /// How far from its goal the base may stop (the mission's arrival
    /// tolerance): where a qualifying pose's neighbours are judged.
    pub tolerance_m: f64,
    pub tolerance_rad: f64,
    /// At most this many poses are judged (the footprint and the launch),
    /// neighbours included.
    pub max_judged: usize,
    /// The planner's seed.
    pub seed: u64,
}

/// What the search found.
#[derive(Debug, Clone, PartialEq)]
pub struct BasePoseReport {
    /// The pose to drive to, and the launch it offers (position, world).
    pub chosen: Option<(Pose, Point3<f64>)>,
    /// Of the chosen pose's neighbours at the arrival tolerance, how many
    /// qualify too (of [`NEIGHBOURS`]).
    pub neighbours_qualifying: usize,
    /// Candidate poses on the grid within the radius.
    pub candidates: usize,
    /// Passed over: near a pose already tried.
    pub near_tried: usize,
    /// Judged: the body against the map, then the launch.
    pub judged: usize,
    pub footprint_blocked: usize,
    pub no_pick_up: usize,
    pub no_launch: usize,
    pub cancelled: bool,
}

/// The candidate poses around the site's goal, nearest first (by offset,
/// then by turn; ties by angle of the offset, then turn sign, so the order
/// is fixed).
pub fn candidate_poses(site: &Site, req: &BasePoseRequest) -> Vec<Pose> {
    let goal = nominal_world_from_base(site.mission());
    let heading = mavlaunch_hal::types::math::yaw_of(&goal.rotation);
    let n = (req.radius_m / req.step_m + 1e-9).floor() as i32;
    let m = if req.step_rad > 0.0 {
        (req.radius_rad / req.step_rad + 1e-9).floor() as i32
    } else {
        0
    };
    let mut out = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            let offset = Vector3::new(f64::from(i), f64::from(j), 0.0) * req.step_m;
            if offset.norm() > req.radius_m + 1e-9 {
                continue;
            }
            for k in -m..=m {
                out.push((offset, f64::from(k) * req.step_rad, i, j, k));
            }
        }
    }
    out.sort_by(|a, b| {
        a.0.norm()
            .total_cmp(&b.0.norm())
            .then(a.1.abs().total_cmp(&b.1.abs()))
            .then(
                mavlaunch_hal::types::math::atan2(a.0.y, a.0.x)
                    .total_cmp(&mavlaunch_hal::types::math::atan2(b.0.y, b.0.x)),
            )
            .then(a.4.cmp(&b.4))
    });
    out.into_iter()
        .map(|(offset, turn, ..)| {
            let t = goal * Point3::from(offset);
            Pose::from_parts(
                Translation3::new(t.x, t.y, goal.translation.z),
                mavlaunch_hal::types::math::rotation_z(heading + turn),
            )
        })
        .collect()
}

/// Whether the carrier's body at `world_from_base` touches an occupied
/// voxel of `map` (each body box by its turned hull). The voxels of the
/// ground it stands on are the floor, not an obstacle: the body is judged
/// from one voxel above the ground (a kerb lower than that is not in a map
/// of this resolution anyway).
pub fn body_touches_map(site: &Site, map: &OccupancyMap, world_from_base: &Pose) -> bool {
    let geometry = RobotGeometry::from_carrier(site.carrier());
    let r = world_from_base.rotation.to_rotation_matrix();
    let above_ground_z = world_from_base.translation.z + map.resolution_m();
    geometry.carrier_boxes.iter().any(|b| {
        let c = world_from_base * b.center_in_base;
        let h = r.matrix().abs() * b.half_extents_m;
        let (mut lo, hi) = (c - h, c + h);
        lo.z = lo.z.max(above_ground_z);
        lo.z < hi.z && map.box_touches_occupied(&Aabb::new(lo, hi))
    })
}

/// Neighbours judged around a qualifying pose.
pub const NEIGHBOURS: usize = 6;

/// The poses `tolerance` off `pose`: ahead, behind, left, right (in the
/// pose's own axes) and turned either way.
fn neighbours(pose: &Pose, m: f64, rad: f64) -> [Pose; NEIGHBOURS] {
    let shift = |x: f64, y: f64| pose * Translation3::new(x, y, 0.0);
    let turn = |a: f64| pose * mavlaunch_hal::types::math::rotation_z(a);
    [
        shift(m, 0.0),
        shift(-m, 0.0),
        shift(0.0, m),
        shift(0.0, -m),
        turn(rad),
        turn(-rad),
    ]
}

fn near(a: &Pose, b: &Pose, m: f64, rad: f64) -> bool {
    (a.translation.vector - b.translation.vector).norm() <= m
        && (a.rotation.inverse() * b.rotation).angle() <= rad
}

/// The nearest base pose to the site from which a launch is feasible in
/// `map`, the arm resting at `rest`.
pub fn search_base_pose(
    site: &Site,
    map: &OccupancyMap,
    rest: &Joints,
    req: &BasePoseRequest,
    cancel: Option<&AtomicBool>,
) -> BasePoseReport {
    let poses = candidate_poses(site, req);
    let mut report = BasePoseReport {
        chosen: None,
        neighbours_qualifying: 0,
        candidates: poses.len(),
        near_tried: 0,
        judged: 0,
        footprint_blocked: 0,
        no_pick_up: 0,
        no_launch: 0,
        cancelled: false,
    };
    let judge = |report: &mut BasePoseReport, pose: &Pose| -> Option<Point3<f64>> {
        report.judged += 1;
        if body_touches_map(site, map, pose) {
            report.footprint_blocked += 1;
            return None;
        }
        match launch_from(site, map, rest, pose, req.seed, cancel) {
            Judged::Launch(at) => Some(at),
            Judged::NoPickUp => {
                report.no_pick_up += 1;
                None
            }
            Judged::NoLaunch => {
                report.no_launch += 1;
                None
            }
        }
    };
    let cancelled = || cancel.is_some_and(|f| f.load(Ordering::Relaxed));
    // The best qualifying pose so far: (neighbours qualifying, pose, launch).
    let mut best: Option<(usize, Pose, Point3<f64>)> = None;
    for pose in poses {
        if cancelled() {
            report.cancelled = true;
            return report;
        }
        if req
            .tried
            .iter()
            .any(|t| near(t, &pose, req.near_m, req.near_rad))
        {
            report.near_tried += 1;
            continue;
        }
        if report.judged >= req.max_judged {
            break;
        }
        let Some(launch) = judge(&mut report, &pose) else {
            continue;
        };
        let mut qualifying = 0;
        for n in neighbours(&pose, req.tolerance_m, req.tolerance_rad) {
            if cancelled() {
                report.cancelled = true;
                return report;
            }
            if judge(&mut report, &n).is_some() {
                qualifying += 1;
            }
        }
        if best.as_ref().is_none_or(|(q, ..)| qualifying > *q) {
            best = Some((qualifying, pose, launch));
        }
        if qualifying == NEIGHBOURS {
            break;
        }
    }
    if let Some((qualifying, pose, launch)) = best {
        report.chosen = Some((pose, launch));
        report.neighbours_qualifying = qualifying;
    }
    report
}

/// Whether, with the base at `pose`, the carrier's body is clear of the
/// map and a pick-up and a launch are feasible.
pub fn offers_launch(
    site: &Site,
    map: &OccupancyMap,
    rest: &Joints,
    pose: &Pose,
    seed: u64,
    cancel: Option<&AtomicBool>,
) -> bool {
    !body_touches_map(site, map, pose)
        && matches!(
            launch_from(site, map, rest, pose, seed, cancel),
            Judged::Launch(_)
        )
}

enum Judged {
    Launch(Point3<f64>),
    NoPickUp,
    NoLaunch,
}

/// The pick-up and the launch search with the base at `pose`, as
/// PlanLaunch makes them.
fn launch_from(
    site: &Site,
    map: &OccupancyMap,
    rest: &Joints,
    pose: &Pose,
    seed: u64,
    cancel: Option<&AtomicBool>,
) -> Judged {
    let at = site.with_base(*pose);
    let Ok(env) = at.environment(map, MapCoverage::LaunchRegion) else {
        return Judged::NoLaunch;
    };
    let checkers = (
        at.checker(env.clone(), Tool::OpenEmpty, DockPlate::Included),
        at.checker(env.clone(), Tool::OpenEmpty, DockPlate::Excluded),
        at.checker(env.clone(), Tool::ClosedWithMav, DockPlate::Excluded),
    );
    let (Ok(open), Ok(open_free), Ok(closed_free)) = checkers else {
        return Judged::NoPickUp;
    };
    let Ok(pick_up) = pick_up_joints(&at, &open, &open_free, &closed_free, rest) else {
        return Judged::NoPickUp;
    };
    let Ok(mut setup) = LaunchSetup::in_environment(&at, env, Some(pick_up.lift)) else {
        return Judged::NoLaunch;
    };
    setup.planner.rrt.seed = seed;
    match find_launch(&setup.problem(), cancel) {
        Ok(plan) => Judged::Launch(Point3::from(
            plan.candidate.world_from_mav.translation.vector,
        )),
        Err(_) => Judged::NoLaunch,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn lab() -> Site {
        let mission = crate::config::load_mission("missions/lab-mockup.toml").unwrap();
        Site::nominal(
            Arc::new(crate::config::Carrier::builtin()),
            Arc::new(mission),
        )
    }

    fn request() -> BasePoseRequest {
        BasePoseRequest {
            radius_m: 0.2,
            radius_rad: 10f64.to_radians(),
            step_m: 0.05,
            step_rad: 5f64.to_radians(),
            tried: Vec::new(),
            near_m: 0.02,
            near_rad: 1f64.to_radians(),
            tolerance_m: 0.05,
            tolerance_rad: 3f64.to_radians(),
            max_judged: 16,
            seed: 1,
        }
    }

    #[test]
    fn candidates_start_at_the_site_and_stay_within_the_radius() {
        let site = lab();
        let req = request();
        let poses = candidate_poses(&site, &req);
        let goal = nominal_world_from_base(site.mission());
        assert_eq!(poses[0], goal, "the site's goal itself first");
        let off = |p: &Pose| (p.translation.vector - goal.translation.vector).norm();
        assert!(poses.windows(2).all(|w| off(&w[0]) <= off(&w[1]) + 1e-12));
        assert!(poses.iter().all(|p| off(p) <= 0.2 + 1e-9));
        assert!(
            poses.iter().all(
                |p| (goal.rotation.inverse() * p.rotation).angle() <= 10f64.to_radians() + 1e-9
            )
        );
        // 49 offsets within 0.2 m on a 5 cm grid (lattice points within four
        // steps of the centre), 5 turns each.
        assert_eq!(poses.len(), 49 * 5);
    }

    #[test]
    fn a_body_over_an_occupied_voxel_is_blocked() {
        let site = lab();
        let scene = crate::config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
        let map = OccupancyMap::from_scene(&scene, 0.05).unwrap();
        let goal = nominal_world_from_base(site.mission());
        assert!(!body_touches_map(&site, &map, &goal));
        // 20 cm further the body's front (0.45 m ahead) is in the platform.
        let into = Pose::from_parts(
            Translation3::new(2.2, 0.0, 0.0),
            nalgebra::UnitQuaternion::identity(),
        );
        assert!(body_touches_map(&site, &map, &into));
    }

    #[test]
    fn the_search_passes_over_poses_tried_and_finds_one_in_the_lab() {
        let site = lab();
        let scene = crate::config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
        let map = OccupancyMap::from_scene(&scene, 0.05).unwrap();
        let goal = nominal_world_from_base(site.mission());
        let mut req = request();
        req.tried = vec![goal];
        let report = search_base_pose(&site, &map, &crate::launch::REST_JOINTS, &req, None);
        assert_eq!(report.near_tried, 1, "the goal was tried");
        let (pose, launch) = report
            .chosen
            .expect("a pose near the lab's site offers a launch");
        assert_ne!(pose, goal);
        let region = site.launch_region(0.0);
        assert!(
            (0..3).all(|i| launch[i] >= region.min[i] - 1e-9 && launch[i] <= region.max[i] + 1e-9)
        );
    }
}
