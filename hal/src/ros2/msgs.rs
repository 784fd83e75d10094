//! The standard ROS 2 messages the executive publishes and serves, laid
//! out field for field as ROS 2 Jazzy's `.msg` and `.srv` files give them
//! (the same layouts from Humble on), so that serde's CDR encoding is
//! their wire form: `std_msgs/String`, `diagnostic_msgs/DiagnosticArray`,
//! `sensor_msgs/JointState`, `sensor_msgs/PointCloud2` and
//! `std_srvs/srv/Trigger`. `geometry_msgs/PoseStamped` and
//! `std_msgs/Header` are the Nav2 driver's ([`crate::nav2::msgs`]).

use ros2_client::Message;
use serde::{Deserialize, Serialize};

pub use crate::nav2::msgs::{Header, PoseStamped, RosPose, Time};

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
