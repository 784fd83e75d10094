//! The robot as the recording draws it: the carrier's and the arm's
//! bodies once, the transforms of every frame (`/tf`) as the base, the arm
//! and the MAV's custody move them, and the MAV's telemetry.

use std::sync::Arc;

use foxglove::messages::{FrameTransforms, PoseInFrame, SceneUpdate};
use mavlaunch_hal::Pose;
use mavlaunch_hal::device::MavTelemetry;
use mavlaunch_hal::models::kinematics::ArmKinematics;
use nalgebra::Point3;
use serde::Serialize;

use super::Writer;
use crate::collision::{RobotGeometry, robot_bodies};
use crate::config::Carrier;
use crate::recording::messages::{
    self as m, FRAME_ARM_BASE, FRAME_BASE, FRAME_CAMERA, FRAME_FLANGE, FRAME_GRIPPER, FRAME_MAV,
    FRAME_WORLD, LINK_FRAMES,
};
use crate::supervisor::custody::Custody;

/// What the thread knows of the run so far.
pub(super) struct Scene {
    pub(super) carrier: Arc<Carrier>,
    pub(super) kin: ArmKinematics,
    pub(super) world_from_base: Pose,
    pub(super) joints_rad: Option<[f64; 6]>,
    pub(super) custody: Custody,
    /// The MAV's pose at the release, once released.
    pub(super) world_from_release: Option<Pose>,
    pub(super) lowest_m: Option<f64>,
    pub(super) predicted_dip_m: Option<f64>,
}

/// `/mav/state`: the MAV's telemetry. Serialized straight from here (a
/// `json!` object per message was most of the telemetry's cost); the
/// fields are in the order of their names, the order of serde_json's
/// objects, so the bytes are those the object gave.
#[derive(Debug, Serialize)]
struct MavState {
    battery_pct: u8,
    height_m: f64,
    motors_running: bool,
    pitch_rad: f64,
    roll_rad: f64,
    tof_m: f64,
    velocity_m_s: [f64; 3],
    yaw_rad: f64,
}

impl MavState {
    fn of(tm: &MavTelemetry) -> Self {
        Self {
            battery_pct: tm.battery_pct,
            height_m: tm.height_m,
            motors_running: tm.motors_running,
            pitch_rad: tm.pitch_rad,
            roll_rad: tm.roll_rad,
            tof_m: tm.tof_m,
            velocity_m_s: [tm.velocity_m_s.x, tm.velocity_m_s.y, tm.velocity_m_s.z],
            yaw_rad: tm.yaw_rad,
        }
    }
}

/// `/mav/dip`: after the release, the predicted dip against the lowest
/// height so far (fields in name order, as [`MavState`]'s).
#[derive(Debug, Serialize)]
struct Dip {
    height_m: f64,
    lowest_height_m: Option<f64>,
    predicted_dip_m: Option<f64>,
}

impl Writer {
    pub(super) fn setup(&mut self, carrier: Arc<Carrier>) {
        let kin = carrier.arm_kinematics();
        let geometry = RobotGeometry::from_carrier(&carrier);
        let t = self.at("/scene/carrier", 0);
        let mut body = m::entity(t, FRAME_BASE, "carrier");
        let grey = m::color(150, 150, 150, 0.6);
        body.cubes = geometry
            .carrier_boxes
            .iter()
            .map(|b| {
                let h = b.half_extents_m * 2.0;
                m::cube(&b.center_in_base, [h.x, h.y, h.z], grey)
            })
            .collect();
        let mut mav = m::entity(t, FRAME_MAV, "mav");
        let s = carrier.mav.size_m;
        mav.cubes = vec![m::cube(
            &Point3::origin(),
            [s.x, s.y, s.z],
            m::color(230, 60, 40, 0.9),
        )];
        self.out.log(
            "/scene/carrier",
            &self.ch.scene_carrier,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![body, mav],
            },
            t,
        );
        let flange_from_camera =
            carrier.gripper.flange_from_gripper * carrier.camera.gripper_from_camera;
        let open = crate::collision::ToolSetup {
            gripper: crate::collision::GripperState::Open,
            mav: None,
        };
        let bodies = robot_bodies(&geometry, &flange_from_camera, &open);
        let t = self.at("/scene/arm", 0);
        self.out.log(
            "/scene/arm",
            &self.ch.scene_arm,
            &SceneUpdate {
                deletions: vec![],
                entities: m::body_entities(t, &bodies),
            },
            t,
        );
        self.scene = Some(Scene {
            carrier,
            kin,
            world_from_base: Pose::identity(),
            joints_rad: None,
            custody: Custody::Docked,
            world_from_release: None,
            lowest_m: None,
            predicted_dip_m: None,
        });
        self.tf(0);
    }

    /// The MAV in the world as its custody places it: on the dock, in the
    /// gripper, or (released) at the release pose lifted by its height.
    pub(super) fn world_from_mav(s: &Scene, height_m: Option<f64>) -> Option<Pose> {
        match (s.custody, s.world_from_release) {
            (Custody::Docked, _) => Some(s.world_from_base * s.carrier.mav.base_from_dock),
            (Custody::Released | Custody::Airborne | Custody::Landed, Some(release)) => {
                let up = nalgebra::Translation3::new(0.0, 0.0, height_m.unwrap_or(0.0));
                Some(up * release)
            }
            _ => {
                let q = s.joints_rad?;
                Some(
                    s.world_from_base
                        * s.carrier.arm.base_from_arm
                        * s.kin.base_from_tool(&q)
                        * s.carrier.mav.gripper_from_mav,
                )
            }
        }
    }

    pub(super) fn tf(&mut self, t_ns: u64) {
        let Some(s) = &self.scene else {
            self.report.skipped += 1;
            return;
        };
        let mut transforms = vec![
            m::transform(t_ns, FRAME_WORLD, FRAME_BASE, &s.world_from_base),
            m::transform(
                t_ns,
                FRAME_BASE,
                FRAME_ARM_BASE,
                &s.carrier.arm.base_from_arm,
            ),
        ];
        if let Some(q) = s.joints_rad {
            let frames = s.kin.link_frames(&q);
            let mut parent = FRAME_ARM_BASE;
            for (i, child) in LINK_FRAMES.iter().enumerate() {
                let parent_from_child = frames[i].inverse() * frames[i + 1];
                transforms.push(m::transform(t_ns, parent, child, &parent_from_child));
                parent = child;
            }
            transforms.push(m::transform(t_ns, parent, FRAME_FLANGE, &Pose::identity()));
            transforms.push(m::transform(
                t_ns,
                FRAME_FLANGE,
                FRAME_GRIPPER,
                &s.carrier.gripper.flange_from_gripper,
            ));
            transforms.push(m::transform(
                t_ns,
                FRAME_GRIPPER,
                FRAME_CAMERA,
                &s.carrier.camera.gripper_from_camera,
            ));
        }
        let released = s.world_from_release.is_some()
            && matches!(
                s.custody,
                Custody::Released | Custody::Airborne | Custody::Landed
            );
        // Once released, the MAV's pose comes with its telemetry.
        if !released && let Some(mav) = Self::world_from_mav(s, None) {
            transforms.push(m::transform(t_ns, FRAME_WORLD, FRAME_MAV, &mav));
        }
        let t = self.at("/tf", t_ns);
        self.out
            .log("/tf", &self.ch.tf, &FrameTransforms { transforms }, t);
    }

    pub(super) fn telemetry(&mut self, t_ns: u64, tm: &MavTelemetry) {
        let Some(s) = &mut self.scene else {
            self.report.skipped += 1;
            return;
        };
        let released = matches!(
            s.custody,
            Custody::Released | Custody::Airborne | Custody::Landed
        );
        if released {
            s.lowest_m = Some(s.lowest_m.map_or(tm.height_m, |l| l.min(tm.height_m)));
        }
        let pose = Self::world_from_mav(s, Some(tm.height_m));
        let dip = released.then_some(Dip {
            height_m: tm.height_m,
            lowest_height_m: s.lowest_m,
            predicted_dip_m: s.predicted_dip_m,
        });
        let state = MavState::of(tm);
        self.raw("/mav/state", t_ns, &state);
        if let Some(dip) = dip {
            self.raw("/mav/dip", t_ns, &dip);
        }
        if let Some(pose) = pose {
            let t = self.at("/mav/telemetry", t_ns);
            self.out.log(
                "/mav/telemetry",
                &self.ch.mav_pose,
                &PoseInFrame {
                    timestamp: Some(m::timestamp(t)),
                    frame_id: FRAME_WORLD.into(),
                    pose: Some(m::pose(&pose)),
                },
                t,
            );
            if released {
                let t = self.at("/tf", t_ns);
                let transforms = vec![m::transform(t, FRAME_WORLD, FRAME_MAV, &pose)];
                self.out
                    .log("/tf", &self.ch.tf, &FrameTransforms { transforms }, t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn telemetry() -> MavTelemetry {
        MavTelemetry {
            height_m: 0.83,
            tof_m: 0.1 + 0.2,
            battery_pct: 87,
            velocity_m_s: nalgebra::Vector3::new(-0.25, 1e-9, 3.0),
            roll_rad: -0.0,
            pitch_rad: 0.015,
            yaw_rad: 1.0 / 3.0,
            motor_time_s: 12.0,
            motors_running: true,
            stamp: tokio::time::Instant::now(),
        }
    }

    #[test]
    fn the_mav_state_is_the_bytes_the_json_object_gave() {
        let tm = telemetry();
        let object = json!({
            "height_m": tm.height_m,
            "tof_m": tm.tof_m,
            "battery_pct": tm.battery_pct,
            "velocity_m_s": [tm.velocity_m_s.x, tm.velocity_m_s.y, tm.velocity_m_s.z],
            "roll_rad": tm.roll_rad,
            "pitch_rad": tm.pitch_rad,
            "yaw_rad": tm.yaw_rad,
            "motors_running": tm.motors_running,
        });
        assert_eq!(
            serde_json::to_vec(&MavState::of(&tm)).unwrap(),
            serde_json::to_vec(&object).unwrap()
        );
    }

    #[test]
    fn the_dip_is_the_bytes_the_json_object_gave() {
        for (lowest, predicted) in [(Some(0.61), Some(0.2)), (None, None), (Some(0.5), None)] {
            let dip = Dip {
                height_m: 0.7,
                lowest_height_m: lowest,
                predicted_dip_m: predicted,
            };
            let object = json!({
                "predicted_dip_m": predicted,
                "lowest_height_m": lowest,
                "height_m": 0.7,
            });
            assert_eq!(
                serde_json::to_vec(&dip).unwrap(),
                serde_json::to_vec(&object).unwrap()
            );
        }
    }
}
