//! Planning on the lab mock-up: trajectories judged collision-free by
//! parry3d, and the mapping viewpoints for the mission's grid.

use std::f64::consts::FRAC_PI_2;

use mavlaunch::config::{self, Carrier};
use mavlaunch::planning::{
    PlanError, PlannerParams, PlanningError, SiteSetup, ViewpointRequest, plan, plan_viewpoints,
    queries, site_setup,
};
use mavlaunch::site::Tool;
use mavlaunch_hal::models::kinematics::Joints;

fn setup(with_mav: bool) -> (Carrier, SiteSetup) {
    // With the MAV closed in the gripper, or open and empty (mapping).
    let tool = if with_mav {
        Tool::ClosedWithMav
    } else {
        Tool::OpenEmpty
    };
    let carrier = Carrier::builtin();
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    let s = site_setup(&carrier, &mission, &scene, tool).unwrap();
    (carrier, s)
}

#[test]
fn lab_mockup_trajectories_are_collision_free_for_parry_and_within_limits() {
    let (carrier, s) = setup(true);
    let c = &s.checker;
    let qs = queries(&s, 24, 3);
    assert_eq!(qs.len(), 24);
    let params = PlannerParams {
        max_velocity_rad_s: carrier.arm.max_velocity_rad_s,
        max_acceleration_rad_s2: carrier.arm.max_acceleration_rad_s2,
        ..PlannerParams::default()
    };
    let mut solved = 0;
    for q in &qs {
        let p = match plan(c, &q.start, &q.goals, &params, None) {
            Ok(p) => p,
            // Random goals may sit in pockets of free space no path reaches;
            // the only acceptable failure is running out of iterations.
            Err(PlanningError::Plan(PlanError::BudgetExhausted { .. })) => continue,
            Err(e) => panic!("unexpected failure: {e}"),
        };
        solved += 1;
        let tr = &p.trajectory;
        assert_eq!(tr.dt_s, 1.0 / 500.0);
        assert_eq!(tr.positions_rad.first(), Some(&q.start));
        assert!(q.goals.contains(tr.positions_rad.last().unwrap()));
        // Every 10th sample (20 ms) and the waypoints, through parry3d.
        for s in tr.positions_rad.iter().step_by(10).chain(&p.waypoints) {
            assert!(
                !crate::parry_oracle::robot_collides(c, s),
                "parry3d finds a collision at {s:?}"
            );
            assert!(c.kinematics().limits.contains(s));
        }
        for v in &tr.velocities_rad_s {
            for (vj, max) in v.iter().zip(&carrier.arm.max_velocity_rad_s) {
                assert!(vj.abs() <= max + 1e-9);
            }
        }
    }
    assert!(solved >= 16, "only {solved} of 24 queries solved");
}

#[test]
fn viewpoints_cover_the_mission_grid() {
    let (carrier, s) = setup(false);
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    let c = &s.checker;
    let rest: Joints = [0.0, -2.0, 2.0, -FRAC_PI_2, -FRAC_PI_2, 0.0];
    assert_eq!(c.check(&rest), None, "the rest configuration must be free");
    let tool_from_camera = carrier.camera.gripper_from_camera;
    let world_from_rest_camera =
        c.world_from_arm() * c.kinematics().base_from_tool(&rest) * tool_from_camera;
    let request = ViewpointRequest {
        l0_in_world: s.world_from_l0 * nalgebra::Point3::origin(),
        base_yaw_rad: mission.site.world_from_site.rotation.angle(),
        azimuths_rad: mission.mapping.azimuth_rad.clone(),
        elevations_rad: mission.mapping.elevation_rad.clone(),
        world_from_rest_camera,
        rest_joints: rest,
        tool_from_camera,
        step_m: mission.launch.voxel_m,
        min_range_m: 0.25,
        reach_m: 1.0,
    };
    let views = plan_viewpoints(c, &request, &PlannerParams::default(), None).unwrap();
    let grid = mission.mapping.azimuth_rad.len() * mission.mapping.elevation_rad.len();
    assert_eq!(views.views.len() + views.unreachable.len(), grid);
    assert!(
        views.views.len() >= grid - 1,
        "{} of {grid} views: {:?}",
        views.views.len(),
        views.unreachable
    );
    for v in &views.views {
        assert_eq!(c.check(&v.joints), None);
        // The camera looks at L0 from the planned distance.
        let cam = c.world_from_arm() * c.kinematics().base_from_tool(&v.joints) * tool_from_camera;
        let to_l0 = request.l0_in_world - cam.translation.vector;
        let axis = cam.rotation * nalgebra::Vector3::z();
        assert!((to_l0.coords.normalize() - axis).norm() < 1e-6);
        assert!((to_l0.coords.norm() - v.range_m).abs() < 1e-6);
        assert!(v.range_m >= 0.25);
    }
}
