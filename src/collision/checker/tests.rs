use nalgebra::{Point3, UnitQuaternion, Vector3};

use mavlaunch_hal::Pose;

use super::*;
use crate::collision::{GripperState, RobotGeometry, ToolSetup, UnknownPolicy, robot_bodies};
use crate::config::Carrier;
use crate::map::{Aabb, OccupancyMap};

/// The carrier at the world origin in empty space (unknown counts as
/// free), with the carrier file's collision model.
fn checker(carrier: &Carrier) -> CollisionChecker {
    let map = OccupancyMap::new(0.05).unwrap();
    let region = Aabb::new(Point3::new(-1.5, -1.5, -0.5), Point3::new(1.5, 1.5, 2.0));
    let env = Environment::from_map(&map, &region, UnknownPolicy::Free).unwrap();
    let geometry = RobotGeometry::from_carrier(carrier);
    let tool = ToolSetup {
        gripper: GripperState::Closed,
        mav: None,
    };
    let flange_from_camera =
        carrier.gripper.flange_from_gripper * carrier.camera.gripper_from_camera;
    CollisionChecker::new(
        carrier.arm_kinematics(),
        Pose::identity(),
        carrier.arm.base_from_arm,
        &robot_bodies(&geometry, &flange_from_camera, &tool),
        geometry.carrier_boxes.clone(),
        env,
    )
    .unwrap()
}

#[test]
fn the_dock_plate_is_part_of_the_carrier_body() {
    let with_plate = Carrier::builtin();
    let mut without_plate = Carrier::builtin();
    without_plate.collision.dock_plate = false;
    let (with_plate, without_plate) = (checker(&with_plate), checker(&without_plate));
    // The closed gripper straight down at the dock pose: the fingertip
    // spheres' centres (r 0.025) sit 0.0105 m above the plate's top
    // face and 0.04 m above the chassis.
    let base_from_dock = Carrier::builtin().mav.base_from_dock;
    let down = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    let base_from_tool = Pose::from_parts(base_from_dock.translation, down);
    let arm_from_tool = Carrier::builtin().arm.base_from_arm.inverse() * base_from_tool;
    let Ok(solutions) = with_plate.kinematics().ik_tool(&arm_from_tool, None) else {
        panic!("the dock is in reach")
    };
    let free_without: Vec<_> = solutions
        .iter()
        .filter(|q| without_plate.check(q).is_none())
        .collect();
    assert!(
        !free_without.is_empty(),
        "some grasp pose is free without the plate"
    );
    for q in free_without {
        assert_eq!(
            with_plate.check(q),
            Some(Collision::Carrier {
                part: Part::Gripper
            }),
            "{q:?}"
        );
    }
}

/// The checker at the lab mock-up's site, the MAV in the closed gripper
/// (the benchmark's setup: 6 328 obstacle voxels around the arm).
fn lab_checker() -> CollisionChecker {
    let mission = crate::config::load_mission("missions/lab-mockup.toml").unwrap();
    let scene = crate::config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    crate::planning::site_setup(
        &Carrier::builtin(),
        &mission,
        &scene,
        crate::site::Tool::ClosedWithMav,
    )
    .unwrap()
    .checker
}

/// The batch check, on both builds of its kernel, gives the sequential
/// check's verdict on seeded configurations (within and beyond the
/// limits) with and without growth, the same first collision without
/// growth, and the same answer on seeded motions: every decision of the
/// planner is the one the sequential check made.
#[test]
fn the_fast_check_agrees_with_the_sequential_one_on_both_kernels() {
    use rand_chacha::ChaCha8Rng;
    use rand_core::{Rng, SeedableRng};
    let wide = lab_checker();
    let scalar = wide.clone().with_scalar_kernel();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let limits = wide.kin.limits;
    let mut seen = [0usize; 3];
    let kind = |v: &Verdict| match v {
        Verdict::Free => 0,
        Verdict::Near => 1,
        Verdict::Collides(_) => 2,
    };
    for round in 0..1500 {
        let a: Joints = std::array::from_fn(|j| {
            let (lo, hi) = (limits.min_rad[j], limits.max_rad[j]);
            // A few beyond the limits.
            lo + (unit() * 1.02 - 0.01) * (hi - lo)
        });
        let step = [0.6, 0.1, 0.01][round % 3];
        let b: Joints = std::array::from_fn(|j| a[j] + (unit() - 0.5) * 2.0 * step);
        let want = wide.reference_check_grown(&a, None);
        for c in [&wide, &scalar] {
            assert_eq!(c.check_grown(&a, None), want, "round {round}: {a:?}");
        }
        seen[kind(&want)] += 1;
        let rates = wide.travel_rates(&a, &b);
        for half in [0.5, 0.125, 1.0 / 64.0, 1.0 / 4096.0] {
            let mut g = Growth {
                sphere_m: [0.0; MAX_SPHERES],
                radius_m: [0.0; MAX_SPHERES],
                dq: std::array::from_fn(|j| (b[j] - a[j]).abs()),
                half,
            };
            for (k, s) in wide.spheres.iter().enumerate() {
                g.sphere_m[k] = rates[k] * half + GROWTH_FLOOR_M;
                g.radius_m[k] = s.radius_m + g.sphere_m[k];
            }
            let want = kind(&wide.reference_check_grown(&a, Some(&g)));
            seen[want] += 1;
            for c in [&wide, &scalar] {
                assert_eq!(kind(&c.check_grown(&a, Some(&g))), want, "round {round}");
            }
        }
        if round % 3 == 0 {
            let want = wide.motion_free_by(&a, &b, |q, g| wide.reference_check_grown(q, g));
            for c in [&wide, &scalar] {
                assert_eq!(c.motion_free(&a, &b), want, "round {round}");
            }
        }
    }
    // Every verdict occurs often, or the comparison means little.
    assert!(seen.iter().all(|&n| n > 150), "{seen:?}");
}

/// The travel bounds hold: over seeded straight motions, no sphere
/// centre moves farther than its rate allows, and no pair's distance
/// changes by more than its pair rate (the bounds a motion check rests
/// on).
#[test]
fn sphere_travel_and_pair_distance_stay_within_their_bounds() {
    use rand_chacha::ChaCha8Rng;
    use rand_core::{Rng, SeedableRng};
    let c = checker(&Carrier::builtin());
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let n = c.spheres.len();
    for _ in 0..300 {
        let a: Joints = std::array::from_fn(|_| (unit() - 0.5) * std::f64::consts::TAU);
        let b: Joints = std::array::from_fn(|j| a[j] + (unit() - 0.5) * 0.8);
        let rates = c.travel_rates(&a, &b);
        let g = Growth {
            sphere_m: [0.0; MAX_SPHERES],
            radius_m: [0.0; MAX_SPHERES],
            dq: std::array::from_fn(|j| (b[j] - a[j]).abs()),
            half: 1.0,
        };
        let (sa, sb) = (c.world_spheres(&a), c.world_spheres(&b));
        for k in 0..n {
            let moved = (sa[k].1 - sb[k].1).norm();
            assert!(
                moved <= rates[k] + 1e-12,
                "sphere {k}: {moved} > {}",
                rates[k]
            );
        }
        for &(ba, bb) in &c.pairs {
            for i in c.body_ranges[ba].0..c.body_ranges[ba].1 {
                for j in c.body_ranges[bb].0..c.body_ranges[bb].1 {
                    let da = (sa[i].1 - sa[j].1).norm();
                    let db = (sb[i].1 - sb[j].1).norm();
                    let bound = c.pair_growth(i, j, &g);
                    assert!(
                        (da - db).abs() <= bound,
                        "pair {i}/{j}: {} > {bound}",
                        (da - db).abs()
                    );
                }
            }
        }
    }
}
