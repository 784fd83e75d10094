//! The ROS 2 messages the Nav2 base speaks, laid out field for field as
//! their `.msg` and `.action` files give them, so that serde's CDR
//! encoding is their wire form:
//! `geometry_msgs/PoseStamped`, `geometry_msgs/PoseWithCovarianceStamped`,
//! `nav_msgs/Odometry` and `nav2_msgs/action/NavigateToPose` as ROS 2
//! Jazzy defines them.
//!
//! Which distributions this serves: the goal and feedback have this
//! layout from Humble on; the result has `error_code` from Iron and
//! `error_msg` from Jazzy (Humble's result is empty, Iron's has only the
//! code), so the result matches Jazzy and later (Kilted keeps it).

use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use ros2_client::Message;
use serde::{Deserialize, Serialize};

use crate::Pose;

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// `builtin_interfaces/Duration` (the same layout as `Time`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RosDuration {
    pub sec: i32,
    pub nanosec: u32,
}

impl RosDuration {
    /// A duration in seconds, clamped to what the message can hold.
    pub fn from_secs_f64(secs: f64) -> Self {
        let secs = if secs.is_finite() {
            secs.clamp(0.0, f64::from(i32::MAX))
        } else {
            0.0
        };
        let whole = secs.floor();
        Self {
            sec: whole as i32,
            nanosec: (((secs - whole) * 1e9) as u32).min(999_999_999),
        }
    }

    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

impl Time {
    /// The system clock now (ROS stamps are wall-clock time).
    pub fn now() -> Self {
        let since = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Self {
            sec: i32::try_from(since.as_secs()).unwrap_or(i32::MAX),
            nanosec: since.subsec_nanos(),
        }
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `geometry_msgs/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RosQuaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for RosQuaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RosPose {
    pub position: Point,
    pub orientation: RosQuaternion,
}

/// Why a message's pose is not a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("the position is not finite")]
    Position,
    #[error("the orientation is not a unit quaternion (norm {0})")]
    Orientation(f64),
}

impl RosPose {
    pub fn from_pose(pose: &Pose) -> Self {
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        Self {
            position: Point {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: RosQuaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        }
    }

    /// The pose, if its numbers make one: a finite position and a
    /// quaternion within 1 % of unit length (normalised).
    pub fn to_pose(&self) -> Result<Pose, PoseError> {
        let p = self.position;
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(PoseError::Position);
        }
        let o = self.orientation;
        let q = Quaternion::new(o.w, o.x, o.y, o.z);
        let norm = q.norm();
        if !norm.is_finite() || (norm - 1.0).abs() > 0.01 {
            return Err(PoseError::Orientation(norm));
        }
        Ok(Pose::from_parts(
            Translation3::new(p.x, p.y, p.z),
            UnitQuaternion::from_quaternion(q),
        ))
    }
}

/// `geometry_msgs/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: RosPose,
}

/// `geometry_msgs/PoseWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: RosPose,
    /// The `float64[36]`, row-major 6 × 6 (x, y, z, rotation about x, y,
    /// z), as six rows: the same bytes on the wire (a fixed array has no
    /// length), and serde derives arrays up to 32 long only.
    pub covariance: [[f64; 6]; 6],
}

/// `geometry_msgs/PoseWithCovarianceStamped`: AMCL's `/amcl_pose`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovarianceStamped {
    pub header: Header,
    pub pose: PoseWithCovariance,
}

impl Message for PoseWithCovarianceStamped {}
impl Message for PoseStamped {}

/// `geometry_msgs/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Vector3 {
    /// The Euclidean norm; NaN if a component is not finite.
    pub fn norm(&self) -> f64 {
        if self.x.is_finite() && self.y.is_finite() && self.z.is_finite() {
            (self.x * self.x + self.y * self.y + self.z * self.z).sqrt()
        } else {
            f64::NAN
        }
    }
}

/// `geometry_msgs/Twist`: linear (m/s) and angular (rad/s) velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `geometry_msgs/TwistWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    /// The `float64[36]`, as six rows (see [`PoseWithCovariance`]).
    pub covariance: [[f64; 6]; 6],
}

/// `nav_msgs/Odometry`: the base's pose in `header.frame_id` (`odom`) and
/// its twist in `child_frame_id` (`base_link`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

impl Message for Odometry {}

/// `nav2_msgs/action/NavigateToPose`'s goal.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NavigateToPoseGoal {
    pub pose: PoseStamped,
    /// Empty: the navigator's default behaviour tree.
    pub behavior_tree: String,
}

/// `nav2_msgs/action/NavigateToPose`'s result (Jazzy).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NavigateToPoseResult {
    pub error_code: u16,
    pub error_msg: String,
}

/// `nav2_msgs/action/NavigateToPose`'s feedback.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NavigateToPoseFeedback {
    pub current_pose: PoseStamped,
    pub navigation_time: RosDuration,
    pub estimated_time_remaining: RosDuration,
    pub number_of_recoveries: i16,
    pub distance_remaining: f32,
}

impl Message for NavigateToPoseGoal {}
impl Message for NavigateToPoseResult {}
impl Message for NavigateToPoseFeedback {}

/// `NavigateToPose`'s result codes (its `.action` file's constants).
pub mod error_code {
    pub const NONE: u16 = 0;
    pub const UNKNOWN: u16 = 9000;
    pub const FAILED_TO_LOAD_BEHAVIOR_TREE: u16 = 9001;
    pub const TF_ERROR: u16 = 9002;
}
