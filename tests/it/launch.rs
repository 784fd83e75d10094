//! Algorithm 1 on the lab mock-up: the winner is the nearest valid pose in
//! lattice order, not L0 itself, and parry3d finds its takeoff volume and
//! its arm path collision-free; a scene with no room gives typed counts.

use mavlaunch::config::{self, Carrier};
use mavlaunch::launch::{
    CandidateClass, LaunchError, LaunchSetup, REST_JOINTS, candidates, classify, find_launch,
};
use mavlaunch::map::OccupancyMap;
use mavlaunch::planning::plan;
use mavlaunch_hal::Scene;

use crate::parry_oracle::{box_collides, robot_collides, robot_touches_box};

fn setup(scene: &Scene) -> LaunchSetup {
    let carrier = Carrier::builtin();
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    let map = OccupancyMap::from_scene(scene, mission.launch.voxel_m).unwrap();
    LaunchSetup::nominal(&carrier, &mission, &map, None).unwrap()
}

fn lab() -> Scene {
    config::load_scene("missions/scenes/lab-mockup.toml").unwrap()
}

#[test]
fn the_lab_mockup_launch_is_near_l0_but_not_l0_and_parry_agrees() {
    let f = setup(&lab());
    let p = f.problem();
    assert!(p.attached.config_free(&REST_JOINTS));
    let launch = find_launch(&p, None).unwrap();
    let c = launch.candidate;
    assert_ne!(c.lattice, [0, 0, 0], "the pocket makes L0 itself unsafe");
    assert!(c.distance_m <= 0.4);
    // Nearest first: no earlier candidate passes all four checks.
    let all = candidates(&p);
    let index = all.iter().position(|x| *x == c).unwrap();
    assert_eq!(launch.examined, index + 1);
    for earlier in &all[..index] {
        let (class, goals) = classify(&p, earlier);
        if class == CandidateClass::Valid {
            assert!(
                plan(p.attached, &p.start, &goals, p.planner, None).is_err(),
                "{earlier:?}"
            );
        }
    }
    // parry3d: the takeoff volume misses the map; the falling MAV misses the
    // arm and the open gripper at the launch configuration.
    assert!(!box_collides(
        p.attached,
        &p.volume.outer_box(&c.world_from_mav, c.yaw_rad)
    ));
    let q_launch = *launch.plan.waypoints.last().unwrap();
    let fall = p.volume.robot_box(&c.world_from_mav, c.yaw_rad);
    assert!(!robot_touches_box(p.released, &q_launch, &fall));
    // ... and the arm's path with the MAV attached misses the map.
    for q in launch.plan.trajectory.positions_rad.iter().step_by(10) {
        assert!(!robot_collides(p.attached, q), "{q:?}");
    }
    // The gripper at the end holds the MAV at the chosen pose.
    let world_from_mav = p.attached.world_from_arm()
        * p.attached.kinematics().base_from_tool(&q_launch)
        * p.gripper_from_mav;
    assert!(
        (world_from_mav.translation.vector - c.world_from_mav.translation.vector).norm() < 1e-6
    );
    assert_eq!(launch.rejected.total() + 1, launch.examined);
}

#[test]
fn every_valid_pose_has_a_takeoff_volume_parry_finds_free() {
    let f = setup(&lab());
    let p = f.problem();
    let mut valid = 0;
    for c in candidates(&p).iter().step_by(7) {
        let (class, goals) = classify(&p, c);
        if class == CandidateClass::Valid {
            valid += 1;
            assert!(!box_collides(
                p.attached,
                &p.volume.outer_box(&c.world_from_mav, c.yaw_rad)
            ));
            let fall = p.volume.robot_box(&c.world_from_mav, c.yaw_rad);
            assert!(!robot_touches_box(p.released, &goals[0], &fall));
        }
    }
    assert!(valid > 10, "{valid}");
}

#[test]
fn a_full_pocket_gives_no_feasible_launch_with_counts() {
    let mut scene = lab();
    scene.boxes.push(mavlaunch_hal::SceneBox {
        name: "fills the launch region".into(),
        center_m: nalgebra::Point3::new(2.65, 0.0, 0.5),
        size_m: nalgebra::Vector3::new(0.58, 0.28, 0.36),
        yaw_rad: 0.0,
    });
    let f = setup(&scene);
    let p = f.problem();
    match find_launch(&p, None) {
        Err(LaunchError::NoFeasibleLaunch { examined, rejected }) => {
            assert_eq!(examined, candidates(&p).len());
            assert_eq!(rejected.total(), examined);
            assert!(rejected.blocked > 0);
        }
        other => panic!("expected no feasible launch, got {other:?}"),
    }
}

/// Issue 23: Algorithm 1 returns the nearest *feasible* launch. Under the
/// table, with the base stopped 10 cm and 5° off its goal, the nearest
/// valid candidates have no path; the one returned is the first in the
/// search's order that does, every candidate before it being invalid by
/// checks 1–3 or path-checked without a path.
#[test]
fn the_nearest_feasible_launch_is_returned_when_nearer_valid_ones_have_no_path() {
    use mavlaunch::launch::{PathOutcome, search};
    use mavlaunch::site::{MapCoverage, Site};
    use std::sync::Arc;
    let carrier = Arc::new(Carrier::builtin());
    let mission = Arc::new(config::load_mission("missions/under-table.toml").unwrap());
    let scene = config::load_scene("missions/scenes/under-table.toml").unwrap();
    let map = OccupancyMap::from_scene(&scene, mission.launch.voxel_m).unwrap();
    let nominal = Site::nominal(carrier, mission);
    let goal = *nominal.world_from_base();
    let mut exercised = 0;
    for k in 0..8 {
        let bearing = f64::from(k) * std::f64::consts::FRAC_PI_4;
        for turn_deg in [-5.0f64, 5.0] {
            let offset = goal.rotation
                * nalgebra::Vector3::new(0.1 * bearing.cos(), 0.1 * bearing.sin(), 0.0);
            let reached = mavlaunch_hal::Pose::from_parts(
                nalgebra::Translation3::from(goal.translation.vector + offset),
                goal.rotation
                    * nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, turn_deg.to_radians()),
            );
            let site = nominal.with_base(reached);
            let env = site.environment(&map, MapCoverage::LaunchRegion).unwrap();
            let Ok(setup) = LaunchSetup::in_environment(&site, env, None) else {
                continue;
            };
            let p = setup.problem();
            let s = search(&p, false, None);
            let Ok(found) = s.found else { continue };
            let winner = found.candidate;
            let (last, before) = s.path_checked.split_last().unwrap();
            assert_eq!(last.candidate, winner);
            assert_eq!(last.outcome, PathOutcome::Reached);
            assert!(before.iter().all(|c| c.outcome != PathOutcome::Reached));
            if before.is_empty() {
                continue;
            }
            exercised += 1;
            // Every candidate nearer in the search's order than the winner:
            // refused by checks 1-3, or path-checked without a path.
            let all = candidates(&p);
            let index = all.iter().position(|c| *c == winner).unwrap();
            assert_eq!(found.examined, index + 1);
            for earlier in &all[..index] {
                let (class, _) = classify(&p, earlier);
                let checked = before.iter().any(|c| c.candidate == *earlier);
                assert_eq!(
                    class == CandidateClass::Valid,
                    checked,
                    "{earlier:?}: {class:?}, path-checked {checked}"
                );
            }
            // The order is the lattice's: nearest first.
            assert!(
                s.path_checked
                    .windows(2)
                    .all(|w| w[0].candidate.distance_m <= w[1].candidate.distance_m + 1e-12)
            );
        }
    }
    assert!(
        exercised > 0,
        "no base pose here has a nearer valid candidate without a path"
    );
}
