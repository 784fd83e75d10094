//! What the simulated carrier is: its geometry (from the carrier file),
//! its world (a scene), its sensor's imperfections and the faults to
//! inject.

use crate::models::kinematics::ArmKinematics;
use crate::{Device, Pose, Scene};

/// The whole simulated carrier.
#[derive(Debug, Clone)]
pub struct SimCarrierConfig {
    /// The world the carrier drives in and the camera sees.
    pub scene: Scene,
    /// Where the base starts (`world_from_base`).
    pub world_from_base_start: Pose,
    /// The arm's kinematics with the gripper's virtual end-effector as the
    /// tool (`base_from_tool` is `arm_from_gripper`).
    pub kinematics: ArmKinematics,
    /// The arm's base in the mobile base frame.
    pub base_from_arm: Pose,
    /// The camera's optical frame in the gripper frame (hand-eye).
    pub gripper_from_camera: Pose,
    /// The grasped MAV in the gripper frame.
    pub gripper_from_mav: Pose,
    /// The docked MAV in the mobile base frame.
    pub base_from_dock: Pose,
    /// The MAV's box: length, width, height.
    pub mav_size_m: [f64; 3],
    /// The gripper's full opening.
    pub gripper_stroke_m: f64,
    /// Joint speed limits, rad/s (named moves run at them).
    pub max_velocity_rad_s: [f64; 6],
    /// Joint acceleration limits, rad/s².
    pub max_acceleration_rad_s2: [f64; 6],
    /// The arm's joints at start; also its `rest` configuration.
    pub rest_joints_rad: [f64; 6],
    pub base: SimBaseConfig,
    pub camera: SimCameraConfig,
    /// Seeds every random choice (depth noise, dropouts).
    pub seed: u64,
    pub faults: Vec<FaultSpec>,
}

/// The simulated mobile base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimBaseConfig {
    pub speed_m_s: f64,
    pub yaw_rate_rad_s: f64,
    /// The base's footprint radius: a goal whose footprint touches an
    /// obstacle is rejected.
    pub footprint_radius_m: f64,
    /// How far from its goal the base stops (a real base's localisation
    /// and control error): exactly this far, in a direction drawn from the
    /// seed for each drive among those whose footprint is free (on the
    /// goal when none of 16 draws is).
    pub arrival_error_m: f64,
    /// How far from the goal's heading it stops: exactly this much, to a
    /// side drawn from the seed.
    pub arrival_yaw_error_rad: f64,
}

impl Default for SimBaseConfig {
    fn default() -> Self {
        Self {
            speed_m_s: 0.5,
            yaw_rate_rad_s: 45f64.to_radians(),
            footprint_radius_m: 0.5,
            arrival_error_m: 0.0,
            arrival_yaw_error_rad: 0.0,
        }
    }
}

/// The simulated depth camera (an L515: 70° × 55°, 0.25–9 m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimCameraConfig {
    /// 640 × 480 or 320 × 240.
    pub width_px: u32,
    pub height_px: u32,
    pub hfov_rad: f64,
    pub vfov_rad: f64,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Standard deviation of the depth noise, metres.
    pub depth_noise_m: f64,
    /// Probability that a pixel has no return.
    pub dropout: f64,
    /// How long a capture takes (one frame at 30 fps).
    pub frame_period_s: f64,
}

impl Default for SimCameraConfig {
    fn default() -> Self {
        Self {
            width_px: 320,
            height_px: 240,
            hfov_rad: 70f64.to_radians(),
            vfov_rad: 55f64.to_radians(),
            min_range_m: 0.25,
            max_range_m: 9.0,
            depth_noise_m: 0.002,
            dropout: 0.01,
            frame_period_s: 1.0 / 30.0,
        }
    }
}

/// A fault to inject: on the `nth` call (1-based) of `call` on `device`.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    pub device: Device,
    /// The trait method's name: `navigate`, `execute`, `move_to_named`,
    /// `close`, `open`, `capture`, `state`, `activate`, …
    pub call: String,
    pub nth: u32,
    pub effect: FaultEffect,
}

/// What an injected fault does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultEffect {
    /// The call never answers: it fails with `Timeout` after
    /// `after_s` (the device model's own time out).
    Timeout { after_s: f64 },
    /// The link drops: this call and every later one fail `Disconnected`.
    Disconnect,
    /// The arm protectively stops at this fraction of the trajectory.
    ProtectiveStop { at_fraction: f64 },
    /// The gripper closes beside the MAV: nothing grasped.
    GraspMiss,
    /// The held MAV slips out of the fingers (on the gripper's
    /// `grip_status`): they close on nothing and the MAV is let go where
    /// it is.
    Slip,
    /// The camera drops the frame (`Timeout` after one frame period).
    DropFrame,
}
