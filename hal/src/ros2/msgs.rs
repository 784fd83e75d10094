//! The standard ROS 2 messages the executive publishes and serves, laid
//! out field for field as ROS 2 Jazzy's `.msg` and `.srv` files give them
//! (the same layouts from Humble on), so that serde's CDR encoding is
//! their wire form: `std_msgs/String`, `diagnostic_msgs/DiagnosticArray`,
//! `sensor_msgs/JointState`, `sensor_msgs/PointCloud2` and
//! `std_srvs/srv/Trigger`; and the ones the Nav2 base's driver and simulator
//! carry: `builtin_interfaces/Time` and `Duration`, `std_msgs/Header`,
//! `geometry_msgs/PoseStamped`, `PoseWithCovarianceStamped` and `Twist`,
//! and `nav_msgs/Odometry`.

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

/// `std_msgs/String`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}

/// `diagnostic_msgs/KeyValue`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/DiagnosticStatus`'s levels (its `byte` constants).
pub mod level {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// One of [`level`].
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// `sensor_msgs/JointState`: names and positions (rad); velocity and
/// effort may be empty, as the message allows.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `sensor_msgs/PointField`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    /// One of [`point_field`].
    pub datatype: u8,
    pub count: u32,
}

/// `sensor_msgs/PointField`'s datatypes.
pub mod point_field {
    pub const FLOAT32: u8 = 7;
}

/// `sensor_msgs/PointCloud2`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointCloud2 {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: Vec<u8>,
    pub is_dense: bool,
}

impl PointCloud2 {
    /// An unordered cloud (height 1) of `x`, `y`, `z` float32 points,
    /// little-endian, in `frame_id` (metres).
    pub fn xyz(header: Header, points_m: &[[f32; 3]]) -> Self {
        let field = |name: &str, offset| PointField {
            name: name.into(),
            offset,
            datatype: point_field::FLOAT32,
            count: 1,
        };
        let mut data = Vec::with_capacity(points_m.len() * 12);
        for p in points_m {
            for c in p {
                data.extend_from_slice(&c.to_le_bytes());
            }
        }
        let width = u32::try_from(points_m.len()).unwrap_or(u32::MAX);
        Self {
            header,
            height: 1,
            width,
            fields: vec![field("x", 0), field("y", 4), field("z", 8)],
            is_bigendian: false,
            point_step: 12,
            row_step: width.saturating_mul(12),
            data,
            is_dense: true,
        }
    }
}

/// `std_srvs/srv/Trigger`'s request: an empty message, which ROS 2 gives
/// one `uint8` so that every type has a member.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}

/// `std_srvs/srv/Trigger`'s response.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TriggerResponse {
    pub success: bool,
    pub message: String,
}

impl Message for StringMsg {}
impl Message for DiagnosticArray {}
impl Message for JointState {}
impl Message for PointCloud2 {}
impl Message for TriggerRequest {}
impl Message for TriggerResponse {}
