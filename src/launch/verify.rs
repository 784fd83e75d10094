//! A second opinion before the launch path is flown: every sample of the
//! arm's trajectory and the takeoff volume checked with parry3d against
//! the map's obstacle voxels (occupied, and unknown where the site's policy
//! says), the planning region's walls and the carrier's body: what the
//! arm could hit in the world. (The arm against itself is the sphere
//! model's own business, which the controller's self-collision checks also
//! guard; a model whose rest pose keeps two wrist spheres 45 µm apart would
//! only ever disagree with itself there.)
//!
//! It shares only the robot's sphere model and the kinematics with the
//! planner's checker. The obstacle lookup (straight from the map's voxels,
//! not the checker's grid and distance field), the geometry engine
//! (parry3d's ball–cuboid tests, not our sphere–cube arithmetic) and the
//! motion bound are its own: each sphere is grown by half its largest
//! travel to the neighbouring 500 Hz samples (joint steps times the lever
//! arms), so the continuous motion between samples is covered, not
//! sampled. Where the grown spheres touch and the sample itself does not,
//! the motion to halfway to each neighbour is halved until it is
//! certified or a configuration on it touches, down to the planner's own
//! floor: the second opinion is as exact as the planner's guarantee, not
//! stricter, so a path that passes a few millimetres from the plank at
//! speed is not refused for its speed.

use std::collections::HashSet;

use nalgebra::{Point3, Vector3};
use parry3d::math::{Pose as PPose, Vec3};
use parry3d::query::intersection_test;
use parry3d::shape::{Ball, Cuboid, Shape};

use mavlaunch_hal::models::kinematics::Joints;

use super::search::LaunchPlan;
use super::setup::LaunchSetup;
use crate::collision::{CollisionChecker, Part, UnknownPolicy, UnknownRule};
use crate::map::{Aabb, OccupancyMap, VoxelKey, VoxelState};

/// What the second opinion found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// Nothing touches anything it must not.
    pub free: bool,
    /// Trajectory samples checked.
    pub samples: usize,
    /// Obstacle voxels near the motion and the takeoff.
    pub obstacle_voxels: usize,
    /// The first contact found, described.
    pub first_hit: Option<String>,
}

/// Whether two placed shapes intersect (touching counts); a pair parry3d
/// cannot test counts as touching.
fn touch(p1: &PPose, s1: &dyn Shape, p2: &PPose, s2: &dyn Shape) -> bool {
    intersection_test(p1, s1, p2, s2).map_or(true, |i| i.intersecting)
}

fn vec3(p: &Point3<f64>) -> Vec3 {
    Vec3::new(p.x as f32, p.y as f32, p.z as f32)
}

/// The obstacle voxels of `map` inside `region` clipped to `near`:
/// occupied ones, and unknown ones where `unknown` makes them obstacles.
fn obstacles(map: &OccupancyMap, unknown: &UnknownRule, near: &Aabb) -> HashSet<VoxelKey> {
    let mut keys: HashSet<VoxelKey> = map
        .voxels_in_box(near, VoxelState::Occupied)
        .into_iter()
        .collect();
    let unknown_box = match unknown.policy {
        UnknownPolicy::Obstacle => Some(*near),
        UnknownPolicy::ObstacleInside(b) => intersect(near, &b),
        UnknownPolicy::Free => None,
    };
    if let Some(b) = unknown_box {
        keys.extend(
            map.voxels_in_box(&b, VoxelState::Unknown)
                .into_iter()
                .filter(|k| unknown.blocks(&map.center_of(*k))),
        );
    }
    keys
}

fn intersect(a: &Aabb, b: &Aabb) -> Option<Aabb> {
    let min = Point3::new(
        a.min.x.max(b.min.x),
        a.min.y.max(b.min.y),
        a.min.z.max(b.min.z),
    );
    let max = Point3::new(
        a.max.x.min(b.max.x),
        a.max.y.min(b.max.y),
        a.max.z.min(b.max.z),
    );
    (min.x < max.x && min.y < max.y && min.z < max.z).then(|| Aabb::new(min, max))
}

fn grow(b: &Aabb, by_m: f64) -> Aabb {
    let d = Vector3::repeat(by_m);
    Aabb::new(b.min - d, b.max + d)
}

/// The parry3d checks of one robot model against the surroundings.
struct Judge<'a> {
    map: &'a OccupancyMap,
    region: Aabb,
    obstacles: &'a HashSet<VoxelKey>,
    voxel: Cuboid,
}

impl Judge<'_> {
    /// Whether a ball touches an obstacle voxel or leaves the region.
    fn ball_hits(&self, center: &Point3<f64>, radius_m: f64) -> Option<String> {
        let r = Vector3::repeat(radius_m);
        let (lo, hi) = (center - r, center + r);
        if (0..3).any(|i| lo[i] < self.region.min[i] || hi[i] > self.region.max[i]) {
            return Some(format!(
                "leaves the planning region at ({:.3}, {:.3}, {:.3})",
                center.x, center.y, center.z
            ));
        }
        let (Some(a), Some(b)) = (self.map.key_of(&lo), self.map.key_of(&hi)) else {
            return Some("outside the map's key space".into());
        };
        let ball = Ball::new(radius_m as f32);
        let at = PPose::from_translation(vec3(center));
        for z in a.z..=b.z {
            for y in a.y..=b.y {
                for x in a.x..=b.x {
                    let key = VoxelKey::new(x, y, z);
                    if !self.obstacles.contains(&key) {
                        continue;
                    }
                    let c = self.map.center_of(key);
                    let cube = PPose::from_translation(vec3(&c));
                    if touch(&at, &ball, &cube, &self.voxel) {
                        return Some(format!(
                            "touches the obstacle voxel at ({:.3}, {:.3}, {:.3})",
                            c.x, c.y, c.z
                        ));
                    }
                }
            }
        }
        None
    }
}

/// The carrier's boxes as parry3d cuboids placed in the world.
fn carrier_shapes(checker: &CollisionChecker) -> Vec<(PPose, Cuboid)> {
    let wfb = checker.world_from_base();
    let rotation = wfb.rotation.cast::<f32>();
    let q = parry3d::math::Rotation::from_xyzw(rotation.i, rotation.j, rotation.k, rotation.w);
    checker
        .carrier_boxes()
        .iter()
        .map(|b| {
            let c = wfb * b.center_in_base;
            let h = b.half_extents_m;
            (
                PPose::from_parts(vec3(&c), q),
                Cuboid::new(Vec3::new(h.x as f32, h.y as f32, h.z as f32)),
            )
        })
        .collect()
}

/// Each sphere's largest travel between two joint configurations: the
/// joint steps times their lever arms.
fn travel_m(lever_m: &[f64; 6], a: &Joints, b: &Joints) -> f64 {
    (0..6).map(|j| (a[j] - b[j]).abs() * lever_m[j]).sum()
}

/// A motion the second opinion halves down to this growth (m) without
/// certifying it passes that close to something: a hit, as the planner's
/// own motion check refuses it
/// ([`crate::collision::MIN_GROWTH_M`]).
const REFINE_FLOOR_M: f64 = crate::collision::MIN_GROWTH_M;

/// Most configurations the refinement of one sample visits; more counts as
/// a hit (the motion grazes something along a stretch).
const MAX_REFINED_CHECKS: usize = 1 << 13;

fn midpoint(a: &Joints, b: &Joints) -> Joints {
    std::array::from_fn(|j| 0.5 * (a[j] + b[j]))
}

/// The first contact on the straight joint motion from `a` to `b` (`a`
/// checked already): its midpoint with every sphere grown by half the
/// motion's largest travel certifies the whole motion; where that touches
/// and the midpoint itself does not, both halves are checked in turn.
fn motion_hits(
    checker: &CollisionChecker,
    judge: &Judge<'_>,
    carrier: &[(PPose, Cuboid)],
    lever_m: &[f64; 6],
    a: &Joints,
    b: &Joints,
    budget: &mut usize,
) -> Option<String> {
    if let Some(hit) = robot_hits(checker, judge, carrier, b, 0.0) {
        return Some(hit);
    }
    let mut pending = vec![(*a, *b)];
    while let Some((a, b)) = pending.pop() {
        if *budget == 0 {
            return Some(
                "the motion between samples grazes an obstacle too long to certify".into(),
            );
        }
        *budget -= 1;
        let m = midpoint(&a, &b);
        let g = travel_m(lever_m, &a, &b) / 2.0;
        if robot_hits(checker, judge, carrier, &m, g).is_none() {
            continue;
        }
        if let Some(hit) = robot_hits(checker, judge, carrier, &m, 0.0) {
            return Some(hit);
        }
        if g < REFINE_FLOOR_M {
            return Some(format!(
                "the motion between samples passes within {REFINE_FLOOR_M} m of an obstacle"
            ));
        }
        pending.push((m, b));
        pending.push((a, m));
    }
    None
}

/// Checks the robot of `checker` at `q` with every sphere grown by
/// `grow_m`; the first contact, described.
fn robot_hits(
    checker: &CollisionChecker,
    judge: &Judge<'_>,
    carrier: &[(PPose, Cuboid)],
    q: &Joints,
    grow_m: f64,
) -> Option<String> {
    let spheres = checker.world_spheres(q);
    for (part, c, r) in &spheres {
        if let Some(hit) = judge.ball_hits(c, r + grow_m) {
            return Some(format!("{part:?} {hit}"));
        }
        // The base housing and the first link stand on the carrier.
        if matches!(part, Part::Link(0) | Part::Link(1)) {
            continue;
        }
        let ball = Ball::new((r + grow_m) as f32);
        let at = PPose::from_translation(vec3(c));
        if carrier
            .iter()
            .any(|(pose, cube)| touch(&at, &ball, pose, cube))
        {
            return Some(format!("{part:?} touches the carrier's body"));
        }
    }
    None
}

/// The second opinion on `plan` in `map` with unknown space treated as
/// `unknown` (the site's policy the plan was made under).
pub fn verify_launch(
    setup: &LaunchSetup,
    map: &OccupancyMap,
    unknown: &UnknownRule,
    plan: &LaunchPlan,
) -> Verdict {
    let checker = &setup.attached;
    let samples = &plan.plan.trajectory.positions_rad;
    let lever = checker.lever_arms_m();
    let region = checker.environment().bounds();
    // Half the largest travel to either neighbour, per sample.
    let growth: Vec<f64> = (0..samples.len())
        .map(|k| {
            let before = k
                .checked_sub(1)
                .map_or(0.0, |p| travel_m(&lever, &samples[p], &samples[k]));
            let after = samples
                .get(k + 1)
                .map_or(0.0, |n| travel_m(&lever, &samples[k], n));
            before.max(after) / 2.0
        })
        .collect();
    // Every obstacle voxel the motion or the takeoff could touch: inside
    // the region, near the robot's spheres over the whole motion.
    let candidate = &plan.candidate;
    let outer = setup
        .volume
        .outer_box(&candidate.world_from_mav, candidate.yaw_rad);
    let mut near = outer;
    for (k, q) in samples.iter().enumerate() {
        for (_, c, r) in checker.world_spheres(q) {
            let g = r + growth[k];
            for i in 0..3 {
                near.min[i] = near.min[i].min(c[i] - g);
                near.max[i] = near.max[i].max(c[i] + g);
            }
        }
    }
    let near = intersect(&grow(&near, map.resolution_m()), &region).unwrap_or(region);
    let obstacles = obstacles(map, unknown, &near);
    let half = (map.resolution_m() / 2.0) as f32;
    let judge = Judge {
        map,
        region,
        obstacles: &obstacles,
        voxel: Cuboid::new(Vec3::splat(half)),
    };
    let carrier = carrier_shapes(checker);
    let verdict = |first_hit: Option<String>| Verdict {
        free: first_hit.is_none(),
        samples: samples.len(),
        obstacle_voxels: obstacles.len(),
        first_hit,
    };
    let dt = plan.plan.trajectory.dt_s;
    for (k, q) in samples.iter().enumerate() {
        if robot_hits(checker, &judge, &carrier, q, growth[k]).is_none() {
            continue;
        }
        // The grown spheres touch: the sample itself, then the motion to
        // halfway to either neighbour, halved until it is certified or a
        // configuration on it touches.
        let halfway = |n: Option<&Joints>| n.map(|n| midpoint(q, n));
        let sides = [
            halfway(k.checked_sub(1).map(|p| &samples[p])),
            halfway(samples.get(k + 1)),
        ];
        let mut budget = MAX_REFINED_CHECKS;
        let hit = robot_hits(checker, &judge, &carrier, q, 0.0).or_else(|| {
            sides
                .iter()
                .flatten()
                .find_map(|end| motion_hits(checker, &judge, &carrier, &lever, q, end, &mut budget))
        });
        if let Some(hit) = hit {
            return verdict(Some(format!(
                "sample {k} ({:.3} s) of the launch path: {hit}",
                k as f64 * dt
            )));
        }
    }
    // The takeoff volume: the swept, margined box against the surroundings
    // (parry3d's cuboid against every obstacle voxel and carrier box).
    let c = nalgebra::center(&outer.min, &outer.max);
    let h = (outer.max - outer.min) / 2.0;
    let sweep = Cuboid::new(Vec3::new(h.x as f32, h.y as f32, h.z as f32));
    let at = PPose::from_translation(vec3(&c));
    let mut first = None;
    for key in &obstacles {
        let v = map.center_of(*key);
        if touch(
            &at,
            &sweep,
            &PPose::from_translation(vec3(&v)),
            &judge.voxel,
        ) && first.is_none()
        {
            first = Some(format!(
                "the takeoff volume touches the obstacle voxel at ({:.3}, {:.3}, {:.3})",
                v.x, v.y, v.z
            ));
        }
    }
    if first.is_none()
        && carrier
            .iter()
            .any(|(pose, cube)| touch(&at, &sweep, pose, cube))
    {
        first = Some("the takeoff volume touches the carrier's body".into());
    }
    if (0..3).any(|i| outer.min[i] < region.min[i] || outer.max[i] > region.max[i]) {
        first.get_or_insert_with(|| "the takeoff volume leaves the planning region".into());
    }
    verdict(first)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collision::UnknownPolicy;
    use crate::config::{self, Carrier};
    use crate::launch::find_launch;

    fn lab() -> (LaunchSetup, OccupancyMap, LaunchPlan) {
        let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
        let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
        let map = OccupancyMap::from_scene(&scene, mission.launch.voxel_m).unwrap();
        let setup = LaunchSetup::nominal(&Carrier::builtin(), &mission, &map, None).unwrap();
        let plan = find_launch(&setup.problem(), None).unwrap();
        (setup, map, plan)
    }

    /// The planner's launch in the lab: the second opinion agrees. An
    /// obstacle put on the path, or into the takeoff volume, afterwards:
    /// it disagrees and says where.
    #[test]
    fn it_agrees_with_a_free_launch_and_finds_what_was_put_in_its_way() {
        let (setup, map, plan) = lab();
        let unknown = UnknownRule::plain(UnknownPolicy::Free);
        let v = verify_launch(&setup, &map, &unknown, &plan);
        assert!(v.free, "{v:?}");
        assert_eq!(v.samples, plan.plan.trajectory.positions_rad.len());

        // A voxel on the gripper halfway along the path.
        let mid = &plan.plan.trajectory.positions_rad[plan.plan.trajectory.positions_rad.len() / 2];
        let (_, c, _) = setup
            .attached
            .world_spheres(mid)
            .into_iter()
            .find(|(p, _, _)| *p == Part::Gripper)
            .unwrap();
        let mut blocked = map.clone();
        blocked.set_state(map.key_of(&c).unwrap(), true);
        let v = verify_launch(&setup, &blocked, &unknown, &plan);
        assert!(!v.free);
        let hit = v.first_hit.unwrap();
        assert!(hit.contains("of the launch path"), "{hit}");

        // A voxel inside the takeoff volume that the arm's path misses:
        // the second opinion finds it as the takeoff's.
        let outer = setup
            .volume
            .outer_box(&plan.candidate.world_from_mav, plan.candidate.yaw_rad);
        let in_volume = map.voxels_in_box(&outer, VoxelState::Free);
        let mut takeoff_hits = 0;
        for key in in_volume.iter().step_by(7) {
            let mut blocked = map.clone();
            blocked.set_state(*key, true);
            let v = verify_launch(&setup, &blocked, &unknown, &plan);
            assert!(!v.free, "a voxel in the takeoff volume is always found");
            takeoff_hits += usize::from(v.first_hit.unwrap_or_default().contains("takeoff volume"));
        }
        assert!(
            takeoff_hits > 0,
            "some voxel of the dip is the takeoff's alone"
        );
    }
}
