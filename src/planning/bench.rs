//! Reproducible planning workloads: the robot at a mission's site in a
//! scene, seeded start/goal queries, and the same problem written out for
//! a peer planner (OMPL + FCL) so both solve identical queries.

use std::sync::Arc;

use nalgebra::{Point3, Translation3, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde_json::{Value, json};

use mavlaunch_hal::models::kinematics::Joints;
use mavlaunch_hal::{Pose, Scene};

use crate::collision::CollisionChecker;
use crate::config::{Carrier, Mission};
use crate::map::{MapError, OccupancyMap};
use crate::site::{DockPlate, MapCoverage, Site, SiteError, Tool};

/// The robot at its mission site, ready to plan.
#[derive(Debug, Clone)]
pub struct SiteSetup {
    pub checker: CollisionChecker,
    /// The nominal launch pose L0, world frame.
    pub world_from_l0: Pose,
    /// Half extents of the launch search box around L0 (base axes).
    pub launch_half_extents_m: Vector3<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(transparent)]
    Map(#[from] MapError),
    #[error(transparent)]
    Site(#[from] SiteError),
}

/// The carrier at `mission`'s nominal site in a map rasterised from
/// `scene` (the whole planning region known), with `tool`, the dock plate
/// part of the carrier's body.
pub fn site_setup(
    carrier: &Carrier,
    mission: &Mission,
    scene: &Scene,
    tool: Tool,
) -> Result<SiteSetup, SetupError> {
    let map = OccupancyMap::from_scene(scene, mission.launch.voxel_m)?;
    let site = Site::nominal(Arc::new(carrier.clone()), Arc::new(mission.clone()));
    let checker = site.checker_in(&map, MapCoverage::Whole, tool, DockPlate::Included)?;
    Ok(SiteSetup {
        checker,
        world_from_l0: site.world_from_l0(),
        launch_half_extents_m: site.launch_half_extents_m(),
    })
}

/// One planning query: any goal may be reached.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    pub start: Joints,
    pub goals: Vec<Joints>,
}

fn unit(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// `count` seeded queries: each starts at a random free configuration; half
/// aim the gripper, approach axis horizontal, at a random point of the
/// launch box around L0 (the launch search's kind of query), half at the
/// tool pose of another random free configuration. The goal set is every
/// collision-free IK solution; a query is kept only if it has one.
pub fn queries(setup: &SiteSetup, count: usize, seed: u64) -> Vec<Query> {
    let c = &setup.checker;
    let limits = c.kinematics().limits;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(count);
    let random_free = |rng: &mut ChaCha8Rng| -> Joints {
        loop {
            let q: Joints = std::array::from_fn(|j| {
                // Within +-pi: the wrapped twins of a configuration add nothing.
                let (lo, hi) = (
                    limits.min_rad[j].max(-std::f64::consts::PI),
                    limits.max_rad[j].min(std::f64::consts::PI),
                );
                lo + unit(rng) * (hi - lo)
            });
            if c.config_free(&q) {
                return q;
            }
        }
    };
    let mut attempts = 0;
    while out.len() < count && attempts < count * 200 {
        attempts += 1;
        let start = random_free(&mut rng);
        let world_from_tool = if out.len() % 2 == 0 {
            let h = setup.launch_half_extents_m;
            let offset = Vector3::new(
                (2.0 * unit(&mut rng) - 1.0) * h.x,
                (2.0 * unit(&mut rng) - 1.0) * h.y,
                (2.0 * unit(&mut rng) - 1.0) * h.z,
            );
            let p = setup.world_from_l0 * Point3::from(offset);
            let yaw = unit(&mut rng) * std::f64::consts::TAU;
            // Approach axis (tool z) horizontal along the yaw, tool x down.
            let r = mavlaunch_hal::types::math::rotation_from_rpy(
                0.0,
                std::f64::consts::FRAC_PI_2,
                yaw,
            );
            Pose::from_parts(Translation3::from(p.coords), r)
        } else {
            let q = random_free(&mut rng);
            c.world_from_arm() * c.kinematics().base_from_tool(&q)
        };
        let arm_from_tool = c.world_from_arm().inverse() * world_from_tool;
        let Ok(solutions) = c.kinematics().ik_tool(&arm_from_tool, Some(&start)) else {
            continue;
        };
        let goals: Vec<Joints> = solutions.into_iter().filter(|g| c.config_free(g)).collect();
        if !goals.is_empty() {
            out.push(Query { start, goals });
        }
    }
    out
}

fn matrix(p: &Pose) -> Value {
    let m = p.to_homogeneous();
    json!(
        (0..4)
            .map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<f64>>())
            .collect::<Vec<_>>()
    )
}

/// The problem in the peer harness's JSON format
/// (`mavlaunch-planning-problem/1`, see `benches/peers/planning/`).
pub fn peer_problem(setup: &SiteSetup, queries: &[Query], time_limit_s: f64) -> Value {
    let c = &setup.checker;
    let kin = c.kinematics();
    let bodies: Vec<Value> = c
        .bodies()
        .iter()
        .map(|b| {
            json!({
                "frame": b.frame,
                "spheres": b.spheres.iter().map(|s| vec![s.center.x, s.center.y, s.center.z, s.radius_m]).collect::<Vec<_>>(),
            })
        })
        .collect();
    let pairs: Vec<Value> = c
        .self_collision_pairs()
        .iter()
        .map(|(a, b)| json!([a, b]))
        .collect();
    // The carrier body as boxes in the world frame (yaw of the base), and
    // the arm frames that stand on it (the base housing and link 1).
    let wfb = c.world_from_base();
    let yaw = wfb.rotation.euler_angles().2;
    let static_boxes: Vec<Value> = c
        .carrier_boxes()
        .iter()
        .map(|b| {
            let w = wfb * b.center_in_base;
            let h = b.half_extents_m;
            json!([w.x, w.y, w.z, h.x, h.y, h.z, yaw])
        })
        .collect();
    let env = c.environment();
    let half = env.voxel_m() / 2.0;
    let mut boxes: Vec<Value> = env
        .obstacle_cubes()
        .map(|o| json!([o.x, o.y, o.z, half, half, half]))
        .collect();
    // The planning region's walls: leaving the region is a collision here.
    let b = env.bounds();
    let (lo, hi) = (b.min, b.max);
    let mid = nalgebra::center(&lo, &hi);
    let ext = (hi - lo) / 2.0;
    let t = 0.1;
    for axis in 0..3 {
        for side in [-1.0, 1.0] {
            let mut center = mid;
            let mut half_ext = ext + Vector3::repeat(t);
            center[axis] = if side < 0.0 {
                lo[axis] - t / 2.0
            } else {
                hi[axis] + t / 2.0
            };
            half_ext[axis] = t / 2.0;
            boxes.push(json!([
                center.x, center.y, center.z, half_ext.x, half_ext.y, half_ext.z
            ]));
        }
    }
    // Our straight-line check steps bound every point's travel to half a
    // voxel; the peer gets the equivalent joint step for the worst joint.
    let lever = c.lever_arms_m();
    let resolution = half / lever.iter().sum::<f64>();
    json!({
        "format": "mavlaunch-planning-problem/1",
        "dh": {"d_m": kin.dh.d_m, "a_m": kin.dh.a_m, "alpha_rad": kin.dh.alpha_rad},
        "joint_limits": {"min_rad": kin.limits.min_rad, "max_rad": kin.limits.max_rad},
        "base_from_arm": matrix(c.world_from_arm()),
        "bodies": bodies,
        "self_collision": pairs,
        "static_spheres": [],
        "static_boxes": static_boxes,
        "static_exempt_frames": [0, 1],
        "obstacle_boxes": boxes,
        "motion_check_resolution_rad": resolution,
        "queries": queries.iter().enumerate().map(|(i, q)| json!({"id": i, "start": q.start, "goals": q.goals})).collect::<Vec<_>>(),
        "time_limit_s": time_limit_s,
    })
}
