//! The supervisor's arm motions in a partial map: the unknown space the
//! mapping and the pick-up treat as an obstacle, and the pick-up at the
//! dock, all at the site where the base stands.

use std::sync::Arc;

use mavlaunch::collision::{CollisionChecker, UnknownPolicy};
use mavlaunch::config::{self, Carrier, Mission, UnknownSpace};
use mavlaunch::launch::REST_JOINTS;
use mavlaunch::map::OccupancyMap;
use mavlaunch::site::{DockPlate, MapCoverage, Site, Tool};
use mavlaunch::supervisor::motion;

fn lab() -> (Carrier, Mission) {
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    (Carrier::builtin(), mission)
}

fn site(carrier: &Carrier, mission: &Mission) -> Site {
    Site::nominal(Arc::new(carrier.clone()), Arc::new(mission.clone()))
}

/// The lab with the docked MAV's centre at 0.47 m: the gripper housing
/// coming in level passes above the chassis top (0.40 m).
fn lab_with_the_dock_clear_of_the_chassis() -> (Carrier, Mission) {
    let (mut carrier, mission) = lab();
    carrier.mav.base_from_dock.translation.vector.z = 0.47;
    (carrier, mission)
}

/// The checker of `site` over `map`, unknown space an obstacle in the
/// launch region.
fn launch_checker(
    site: &Site,
    map: &OccupancyMap,
    tool: Tool,
    plate: DockPlate,
) -> CollisionChecker {
    site.checker_in(map, MapCoverage::LaunchRegion, tool, plate)
        .unwrap()
}

/// Before the first capture every voxel is unknown: the rest configuration
/// must still be free, whichever unknown-space setting the mission has.
#[test]
fn rest_is_free_in_an_unmapped_site() {
    let (carrier, mut mission) = lab();
    let map = OccupancyMap::new(mission.launch.voxel_m).unwrap();
    for space in [
        mission.planning.unknown_space,
        UnknownSpace::Obstacle,
        UnknownSpace::ObstacleInLaunchRegion { margin_m: 0.3 },
    ] {
        mission.planning.unknown_space = space;
        let site = site(&carrier, &mission);
        let unknown = site.unknown_policy(MapCoverage::LaunchRegion);
        let UnknownPolicy::ObstacleInside(region) = unknown else {
            panic!("{space:?}: {unknown:?}");
        };
        // The launch search region itself always counts.
        let bare = site.launch_region(0.0);
        assert!((0..3).all(|i| region.min[i] <= bare.min[i] && region.max[i] >= bare.max[i]));
        let checker = launch_checker(&site, &map, Tool::OpenEmpty, DockPlate::Included);
        assert_eq!(checker.check(&REST_JOINTS), None, "{space:?}");
        // The unknown region is an obstacle: a pose with the gripper in
        // it collides.
        let centre = nalgebra::center(&bare.min, &bare.max);
        let inside = checker.environment().sphere_collides(&centre, 0.01);
        assert!(inside, "{space:?}");
    }
}

/// The mission's own margin leaves the arm's base housing out of the
/// unknown region the launch search uses, too, whatever the map covers.
#[test]
fn the_launch_search_start_is_free_in_an_unmapped_site() {
    let (carrier, mission) = lab();
    let map = OccupancyMap::new(mission.launch.voxel_m).unwrap();
    let site = site(&carrier, &mission);
    for coverage in [MapCoverage::Whole, MapCoverage::LaunchRegion] {
        let checker = site
            .checker_in(&map, coverage, Tool::ClosedWithMav, DockPlate::Included)
            .unwrap();
        assert_eq!(checker.check(&REST_JOINTS), None, "{coverage:?}");
    }
}

/// The pick-up comes in along the gripper's axis, level: the gripper
/// housing (0.055 m spheres about that axis) must pass above the chassis
/// top (0.40 m). With the MAV's centre at 0.47 m it does; the pick-up
/// joints are then found from rest in an unmapped site.
#[test]
fn a_pick_up_at_a_dock_clear_of_the_chassis_is_found() {
    let (carrier, mission) = lab_with_the_dock_clear_of_the_chassis();
    let map = OccupancyMap::new(mission.launch.voxel_m).unwrap();
    let site = site(&carrier, &mission);
    let build = |tool, plate| launch_checker(&site, &map, tool, plate);
    let with_plate = build(Tool::OpenEmpty, DockPlate::Included);
    let open_no_plate = build(Tool::OpenEmpty, DockPlate::Excluded);
    let closed_no_plate = build(Tool::ClosedWithMav, DockPlate::Excluded);
    let j = motion::pick_up_joints(
        &site,
        &with_plate,
        &open_no_plate,
        &closed_no_plate,
        &REST_JOINTS,
    )
    .unwrap();
    assert_eq!(with_plate.check(&j.pregrasp), None);
    assert_eq!(with_plate.check(&j.lift), None);
}

/// An arm stopped at the grasp, its fingers round the docked MAV down to
/// the dock plate, is in contact with the plate: the planner refuses such
/// a start, and the retract leaves the contact straight back along the
/// approach, touching nothing new, then plans home.
#[test]
fn the_retract_leaves_the_dock_plate_it_touches() {
    use mavlaunch::planning::{EscapeError, PlannerParams, plan, plan_from_contact};
    let (carrier, mission) = lab_with_the_dock_clear_of_the_chassis();
    let map = OccupancyMap::new(mission.launch.voxel_m).unwrap();
    let site = site(&carrier, &mission);
    let build = |tool, plate| launch_checker(&site, &map, tool, plate);
    let open = build(Tool::OpenEmpty, DockPlate::Included);
    let j = motion::pick_up_joints(
        &site,
        &open,
        &build(Tool::OpenEmpty, DockPlate::Excluded),
        &build(Tool::ClosedWithMav, DockPlate::Excluded),
        &REST_JOINTS,
    )
    .unwrap();
    let contacts = open.collisions(&j.grasp);
    assert!(
        !contacts.is_empty(),
        "the fingers touch the plate at the grasp"
    );
    let params = PlannerParams::default();
    assert!(plan(&open, &j.grasp, &[REST_JOINTS], &params, None).is_err());
    // Back along the approach it leaves the plate cleanly, and goes on to
    // the pre-grasp.
    let p = plan_from_contact(&open, &j.grasp, &[j.pregrasp], &[], &params, None).unwrap();
    assert_eq!(p.waypoints.first(), Some(&j.grasp));
    assert_eq!(p.waypoints.last(), Some(&j.pregrasp));
    // Every state of the escape holds only the start's contacts; from the
    // first free one on, every state is free.
    let samples = &p.trajectory.positions_rad;
    let first_free = samples
        .iter()
        .position(|q| open.collisions(q).is_empty())
        .unwrap();
    for q in &samples[..first_free] {
        assert!(open.collisions(q).iter().all(|c| contacts.contains(c)));
    }
    for q in &samples[first_free..] {
        assert_eq!(open.check(q), None);
    }
    // A start whose joints are out of their limits is refused outright.
    let mut bad = j.grasp;
    bad[2] = 9.0;
    assert!(matches!(
        plan_from_contact(&open, &bad, &[REST_JOINTS], &[], &params, None),
        Err(EscapeError::Limits(_))
    ));
}
