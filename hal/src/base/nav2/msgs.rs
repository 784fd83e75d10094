//! The Nav2 action the base speaks, laid out field for field as its
//! `.action` file gives it, so that serde's CDR encoding is its wire form:
//! `nav2_msgs/action/NavigateToPose` as ROS 2 Jazzy defines it. The
//! geometry and navigation messages it carries are the ROS 2 layer's
//! ([`crate::ros2::msgs`]).
//!
//! Which distributions this serves: the goal and feedback have this
//! layout from Humble on; the result has `error_code` from Iron and
//! `error_msg` from Jazzy (Humble's result is empty, Iron's has only the
//! code), so the result matches Jazzy and later (Kilted keeps it).

use ros2_client::Message;
use serde::{Deserialize, Serialize};

use crate::ros2::msgs::{PoseStamped, RosDuration};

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
