//! The supervisor's arm motions in a partial map: the unknown space the
//! mapping and the pick-up treat as an obstacle, and the pick-up at the
//! dock.

use mavlaunch::collision::UnknownPolicy;
use mavlaunch::config::{self, Carrier, Mission, UnknownSpace};
use mavlaunch::launch::REST_JOINTS;
use mavlaunch::map::OccupancyMap;
use mavlaunch::planning::world_from_base;
use mavlaunch::supervisor::motion;

fn lab() -> (Carrier, Mission) {
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    (Carrier::builtin(), mission)
}

/// Before the first capture every voxel is unknown: the rest configuration
/// must still be free, whichever unknown-space setting the mission has.
#[test]
fn rest_is_free_in_an_unmapped_site() {
    let (carrier, mut mission) = lab();
    let base = world_from_base(&mission);
    let map = OccupancyMap::new(mission.launch.voxel_m).unwrap();
    for space in [
        mission.planning.unknown_space,
        UnknownSpace::Obstacle,
        UnknownSpace::ObstacleInLaunchRegion { margin_m: 0.3 },
    ] {
        mission.planning.unknown_space = space;
        let unknown = motion::unknown_policy(&carrier, &mission, &base);
        let UnknownPolicy::ObstacleInside(region) = unknown else {
            panic!("{space:?}: {unknown:?}");
        };
        // The launch search region itself always counts.
        let bare = motion::launch_region(&mission, &base, 0.0);
        assert!((0..3).all(|i| region.min[i] <= bare.min[i] && region.max[i] >= bare.max[i]));
        let checker =
            motion::checker_in(&carrier, &base, &map, unknown, &motion::open_empty(), true)
                .unwrap();
        assert_eq!(checker.check(&REST_JOINTS), None, "{space:?}");
        // The unknown region is an obstacle: a pose with the gripper in
        // it collides.
        let (lo, hi) = (bare.min, bare.max);
        let centre = nalgebra::center(&lo, &hi);
        let inside = checker.environment().sphere_collides(&centre, 0.01);
        assert!(inside, "{space:?}");
    }
}

/// The mission's own margin leaves the arm's base housing out of the
/// unknown region the launch search uses, too.
#[test]
fn the_launch_search_start_is_free_in_an_unmapped_site() {
    let (carrier, mission) = lab();
    let base = world_from_base(&mission);
    let map = OccupancyMap::new(mission.launch.voxel_m).unwrap();
    let unknown = mavlaunch::planning::unknown_policy(&mission, &base);
    let checker =
        motion::checker_in(&carrier, &base, &map, unknown, &motion::open_empty(), true).unwrap();
    assert_eq!(checker.check(&REST_JOINTS), None);
}

/// The pick-up comes in along the gripper's axis, level: the gripper
/// housing (0.055 m spheres about that axis) must pass above the chassis
/// top (0.40 m). With the MAV's centre at 0.47 m it does; the pick-up
/// joints are then found from rest in an unmapped site.
#[test]
fn a_pick_up_at_a_dock_clear_of_the_chassis_is_found() {
    let (mut carrier, mission) = lab();
    carrier.mav.base_from_dock.translation.vector.z = 0.47;
    let base = world_from_base(&mission);
    let map = OccupancyMap::new(mission.launch.voxel_m).unwrap();
    let unknown = motion::unknown_policy(&carrier, &mission, &base);
    let (open, closed) = (motion::open_empty(), motion::closed_with_mav(&carrier));
    let with_plate = motion::checker_in(&carrier, &base, &map, unknown, &open, true).unwrap();
    let open_no_plate = motion::checker_in(&carrier, &base, &map, unknown, &open, false).unwrap();
    let closed_no_plate =
        motion::checker_in(&carrier, &base, &map, unknown, &closed, false).unwrap();
    let j = motion::pick_up_joints(
        &carrier,
        &mission,
        &with_plate,
        &open_no_plate,
        &closed_no_plate,
        &REST_JOINTS,
    )
    .unwrap();
    assert_eq!(with_plate.check(&j.pregrasp), None);
    assert_eq!(with_plate.check(&j.lift), None);
}
