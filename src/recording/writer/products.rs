//! The run's products as the recording draws them: each map (its occupied
//! voxels, and the unknown ones in the launch region) and the launch (the
//! candidates by class, the choice, its take-off volume and the tool's
//! path).

use foxglove::messages::{PoseInFrame, SceneUpdate};
use nalgebra::Point3;

use super::Writer;
use crate::launch::{CHOSEN, class_color};
use crate::map::{Aabb, OccupancyMap, VoxelState};
use crate::recording::messages::{self as m, FRAME_WORLD};
use crate::supervisor::products::LaunchProducts;

/// Points of the tool path drawn at most.
const PATH_POINTS: usize = 400;

impl Writer {
    pub(super) fn map(&mut self, t_ns: u64, map: &OccupancyMap, region: &Aabb) {
        let v = map.resolution_m();
        let occupied: Vec<_> = {
            // Classified from the log-odds the walk yields: looking each
            // known voxel's block up again (a hash per voxel, over every
            // free voxel of the rays) was most of this message's cost.
            let model = map.sensor_model();
            let mut keys: Vec<_> = map
                .iter_known()
                .filter(|(_, log_odds)| model.classify(*log_odds) == VoxelState::Occupied)
                .map(|(k, _)| k)
                .collect();
            // Blocks are hashed: order the cubes so the file is the same.
            keys.sort_unstable();
            keys.iter()
                .map(|k| m::cube(&map.center_of(*k), [v; 3], m::color(95, 95, 95, 1.0)))
                .collect()
        };
        let t = self.at("/map/occupied", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "occupied");
        e.cubes = occupied;
        self.out.log(
            "/map/occupied",
            &self.ch.occupied,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
        let mut unknown = map.voxels_in_box(region, VoxelState::Unknown);
        unknown.sort_unstable();
        let t = self.at("/map/unknown_in_region", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "unknown_in_region");
        e.cubes = unknown
            .iter()
            .map(|k| m::cube(&map.center_of(*k), [v; 3], m::color(245, 200, 40, 0.25)))
            .collect();
        self.out.log(
            "/map/unknown_in_region",
            &self.ch.unknown,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
    }

    pub(super) fn launch(&mut self, t_ns: u64, l: &LaunchProducts) {
        let v = l.setup.voxel_m;
        let t = self.at("/launch/candidates", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "candidates");
        e.cubes = l
            .classified
            .iter()
            .map(|c| {
                let rgb = class_color(c.class);
                let p = Point3::from(c.candidate.world_from_mav.translation.vector);
                m::cube(&p, [v * 0.5; 3], m::color(rgb.0, rgb.1, rgb.2, 0.8))
            })
            .collect();
        if let Some(plan) = &l.plan {
            let p = Point3::from(plan.candidate.world_from_mav.translation.vector);
            e.cubes.push(m::cube(
                &p,
                [v * 0.8; 3],
                m::color(CHOSEN.0, CHOSEN.1, CHOSEN.2, 1.0),
            ));
        }
        self.out.log(
            "/launch/candidates",
            &self.ch.candidates,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
        if let Some(s) = &mut self.scene {
            s.predicted_dip_m = Some(l.setup.takeoff.dip_m);
        }
        let Some(plan) = &l.plan else { return };
        let world_from_mav = plan.candidate.world_from_mav;
        let t = self.at("/launch/choice", t_ns);
        self.out.log(
            "/launch/choice",
            &self.ch.choice,
            &PoseInFrame {
                timestamp: Some(m::timestamp(t)),
                frame_id: FRAME_WORLD.into(),
                pose: Some(m::pose(&world_from_mav)),
            },
            t,
        );
        let yaw_rad = mavlaunch_hal::types::math::yaw_of(&world_from_mav.rotation);
        let t = self.at("/launch/takeoff_volume", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "takeoff_volume");
        e.cubes = vec![
            m::aabb_cube(
                &l.setup.volume.outer_box(&world_from_mav, yaw_rad),
                m::color(245, 145, 20, 0.25),
            ),
            m::aabb_cube(
                &l.setup.volume.body_box(&world_from_mav, yaw_rad),
                m::color(230, 60, 40, 0.5),
            ),
        ];
        self.out.log(
            "/launch/takeoff_volume",
            &self.ch.takeoff_volume,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
        let world_from_arm = *l.setup.attached.world_from_arm();
        let kin = l.setup.attached.kinematics();
        let positions = &plan.plan.trajectory.positions_rad;
        let step = positions.len().div_ceil(PATH_POINTS).max(1);
        let mut points: Vec<Point3<f64>> = positions
            .iter()
            .step_by(step)
            .chain(positions.last())
            .map(|q| (world_from_arm * kin.base_from_tool(q)) * Point3::origin())
            .collect();
        points.dedup();
        let t = self.at("/launch/trajectory", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "tool_path");
        e.lines = vec![m::polyline(&points, m::color(0, 170, 70, 1.0), 0.006)];
        self.out.log(
            "/launch/trajectory",
            &self.ch.trajectory,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
    }
}
