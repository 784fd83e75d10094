//! parry3d as the oracle of the fast collision path: wherever parry3d finds
//! a sphere of the robot intersecting an obstacle cube, a carrier box or
//! another sphere it must not touch, the fast path must report a collision.

use nalgebra::{Point3, Vector3};
use parry3d::math::{Pose, Vec3};
use parry3d::query::contact;
use parry3d::shape::{Ball, Cuboid};
use proptest::prelude::*;

use mavlaunch_hal::models::kinematics::{ArmKinematics, DhParams, JointLimits};

use super::*;
use crate::map::{Aabb, OccupancyMap};

fn vec3(p: &Point3<f64>) -> Vec3 {
    Vec3::new(p.x as f32, p.y as f32, p.z as f32)
}

/// A map with a table top, two box stacks and unknown space beyond 1.2 m.
fn scene_map() -> OccupancyMap {
    let mut m = OccupancyMap::new(0.05).unwrap();
    let v = 0.05;
    for iz in -2..32 {
        for iy in -24..24 {
            for ix in -24..24 {
                let c = Point3::new(
                    (f64::from(ix) + 0.5) * v,
                    (f64::from(iy) + 0.5) * v,
                    (f64::from(iz) + 0.5) * v,
                );
                if c.x > 1.2 {
                    continue; // unknown
                }
                let table = c.z < 0.3 && c.x > 0.5 && c.x < 1.0 && c.y.abs() < 0.6;
                let stack = c.x > 0.5 && c.x < 0.8 && (c.y - 0.3).abs() < 0.08 && c.z < 0.7;
                let k = m.key_of(&c).unwrap();
                m.set_state(k, table || stack);
            }
        }
    }
    m
}

fn checker() -> &'static CollisionChecker {
    static CHECKER: std::sync::OnceLock<CollisionChecker> = std::sync::OnceLock::new();
    CHECKER.get_or_init(build_checker)
}

fn build_checker() -> CollisionChecker {
    let kin = ArmKinematics::new(
        DhParams::ur5e(),
        JointLimits::ur_default(),
        mavlaunch_hal::Pose::translation(0.0, 0.0, 0.2),
    );
    let geometry = RobotGeometry::ur5e_2f140();
    let tool = ToolSetup {
        gripper: GripperState::Closed,
        mav: Some((
            mavlaunch_hal::Pose::translation(0.0, 0.0, 0.2),
            Vector3::new(0.098, 0.0925, 0.041),
        )),
    };
    let bodies = robot_bodies(
        &geometry,
        &mavlaunch_hal::Pose::translation(0.0, -0.085, 0.07),
        &tool,
    );
    let region = Aabb::new(Point3::new(-1.2, -1.2, -0.1), Point3::new(1.4, 1.2, 1.6));
    let env = Environment::from_map(&scene_map(), &region, UnknownPolicy::Obstacle).unwrap();
    CollisionChecker::new(
        kin,
        mavlaunch_hal::Pose::identity(),
        mavlaunch_hal::Pose::translation(0.0, 0.0, 0.0),
        &bodies,
        Vec::new(),
        env,
    )
    .unwrap()
}

/// parry3d's verdict on the environment (obstacle voxels, leaving the region) for `q`.
fn parry_collides(c: &CollisionChecker, q: &[f64; 6]) -> bool {
    let spheres = c.world_spheres(q);
    let env = c.environment();
    let half = (env.voxel_m() / 2.0) as f32;
    let cube = Cuboid::new(Vec3::splat(half));
    let bounds = env.bounds();
    let [nx, ny, nz] = env.dims();
    let v = env.voxel_m();
    for (_, center, r) in &spheres {
        // Leaving the region is a collision for the planner too.
        let inside =
            (0..3).all(|i| center[i] - r >= bounds.min[i] && center[i] + r < bounds.max[i]);
        if !inside {
            return true;
        }
        let ball = Ball::new(*r as f32);
        // Candidate cells: the sphere's bounding box plus one cell of margin,
        // indexed independently of the fast path.
        let rel = center - env.origin();
        let span = |c: f64, n: usize| {
            let lo = (((c - r) / v).floor() - 1.0).max(0.0) as usize;
            let hi = ((((c + r) / v).floor() + 1.0).max(0.0) as usize).min(n - 1);
            lo..=hi
        };
        let cells = span(rel.z, nz).flat_map(|z| {
            span(rel.y, ny).flat_map(move |y| span(rel.x, nx).map(move |x| (x, y, z)))
        });
        for (x, y, z) in cells {
            if !env.is_obstacle_cell(x, y, z) {
                continue;
            }
            let o = env.cell_center(x, y, z);
            let found = contact(
                &Pose::from_translation(vec3(center)),
                &ball,
                &Pose::from_translation(vec3(&o)),
                &cube,
                0.0,
            )
            .unwrap();
            // Count only clear penetrations: f32 rounding decides touching.
            if found.is_some_and(|c| c.dist < -1e-5) {
                return true;
            }
        }
    }
    false
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]
    #[test]
    fn fast_path_never_frees_what_parry_finds_colliding(
        q in prop::array::uniform6(-std::f64::consts::PI..std::f64::consts::PI)
    ) {
        let c = checker();
        let fast = c.check(&q);
        if parry_collides(c, &q) {
            prop_assert!(fast.is_some(), "parry3d: collision; fast path: free at {:?}", q);
        }
    }
}

#[test]
fn some_configurations_are_free_and_some_are_not() {
    let c = checker();
    // Arm up, elbow bent: clear of the table.
    let up = [
        0.0,
        -std::f64::consts::FRAC_PI_2,
        0.0,
        -std::f64::consts::FRAC_PI_2,
        0.0,
        0.0,
    ];
    assert_eq!(c.check(&up), None);
    assert!(!parry_collides(c, &up));
    // Reaching down into the table.
    let down = [std::f64::consts::PI, -0.3, 1.2, 0.5, 0.0, 0.0];
    assert!(c.check(&down).is_some());
}

/// A seeded sweep that is sure to contain many free configurations: every
/// one the fast path calls free, parry3d must call free too.
#[test]
fn free_configurations_of_a_sweep_are_free_for_parry() {
    use rand_chacha::ChaCha8Rng;
    use rand_core::{Rng, SeedableRng};
    let c = checker();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut free = 0;
    for _ in 0..1500 {
        let q: [f64; 6] = std::array::from_fn(|_| {
            ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * std::f64::consts::PI
        });
        if c.check(&q).is_none() {
            free += 1;
            assert!(
                !parry_collides(c, &q),
                "fast path free, parry3d collision at {q:?}"
            );
        }
    }
    assert!(
        free > 100,
        "only {free} free configurations: the sweep tests too little"
    );
}

/// The first configuration along the straight motion from `a` to `b`, sampled
/// so that no point of the robot moves more than 0.2 mm between samples,
/// that the checker finds in collision.
fn first_collision_along(c: &CollisionChecker, a: &[f64; 6], b: &[f64; 6]) -> Option<[f64; 6]> {
    let lever = c.lever_arms_m();
    let travel: f64 = (0..6).map(|j| (b[j] - a[j]).abs() * lever[j]).sum();
    let n = (travel / 2e-4).ceil().max(1.0) as usize;
    (0..=n).find_map(|k| {
        let t = k as f64 / n as f64;
        let q: [f64; 6] = std::array::from_fn(|j| a[j] + (b[j] - a[j]) * t);
        c.check(&q).map(|_| q)
    })
}

/// A motion called free is free everywhere along it, not only at the
/// states the check visits: no sphere grazes a voxel, the carrier or
/// another sphere between them. Seeded short motions between free
/// configurations of the table scene.
#[test]
fn a_free_motion_is_free_between_its_checked_states() {
    use rand_chacha::ChaCha8Rng;
    use rand_core::{Rng, SeedableRng};
    let c = checker();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let (mut free, mut blocked) = (0, 0);
    while free < 120 {
        let a: [f64; 6] = std::array::from_fn(|_| (unit() - 0.5) * std::f64::consts::TAU);
        let b: [f64; 6] = std::array::from_fn(|j| a[j] + (unit() - 0.5) * 2.0);
        if !(c.config_free(&a) && c.config_free(&b)) {
            continue;
        }
        if c.motion_free(&a, &b) {
            free += 1;
            let hit = first_collision_along(c, &a, &b);
            assert!(
                hit.is_none(),
                "motion {a:?} -> {b:?} called free, collides at {hit:?}"
            );
        } else {
            blocked += 1;
            assert!(blocked < 100_000);
        }
    }
    assert!(blocked > 0, "no blocked motion: none passes an obstacle");
}

/// Motions that only just graze an obstacle between their checked states
/// are refused. From a free start, between an end the motion reaches freely
/// and one it reaches only through an obstacle, bisection finds the end
/// whose straight motion first touches something (as the dense sampling
/// sees it): the contact is a sliver, which a check that samples states a
/// few millimetres apart steps over.
#[test]
fn a_motion_that_grazes_an_obstacle_is_refused() {
    use rand_chacha::ChaCha8Rng;
    use rand_core::{Rng, SeedableRng};
    let c = checker();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let mut grazes = 0;
    let mut tries = 0;
    while grazes < 6 {
        tries += 1;
        assert!(tries < 20_000, "found only {grazes} grazing motions");
        let a: [f64; 6] = std::array::from_fn(|_| (unit() - 0.5) * std::f64::consts::TAU);
        let free_end: [f64; 6] = std::array::from_fn(|j| a[j] + (unit() - 0.5) * 1.2);
        let hit_end: [f64; 6] = std::array::from_fn(|j| a[j] + (unit() - 0.5) * 1.2);
        if !(c.config_free(&a) && c.config_free(&free_end) && c.config_free(&hit_end)) {
            continue;
        }
        if first_collision_along(c, &a, &free_end).is_some()
            || first_collision_along(c, &a, &hit_end).is_none()
        {
            continue;
        }
        let end = |s: f64| -> [f64; 6] {
            std::array::from_fn(|j| free_end[j] + (hit_end[j] - free_end[j]) * s)
        };
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..24 {
            let mid = 0.5 * (lo + hi);
            if first_collision_along(c, &a, &end(mid)).is_some() {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let b = end(hi);
        if !c.config_free(&b) {
            continue;
        }
        grazes += 1;
        assert!(
            !c.motion_free(&a, &b),
            "the motion {a:?} -> {b:?} touches an obstacle at {:?} yet was called free",
            first_collision_along(c, &a, &b)
        );
    }
}
