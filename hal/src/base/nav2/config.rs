//! The Nav2 base's settings: where on the ROS 2 graph the navigator and
//! the localisation are, and how patient to be with them.

use std::time::Duration;

/// What the Nav2 base driver connects to.
#[derive(Debug, Clone, PartialEq)]
pub struct Nav2Config {
    /// The ROS domain (`ROS_DOMAIN_ID`), 0 to [`MAX_DOMAIN_ID`].
    pub domain_id: u16,
    /// The `nav2_msgs/action/NavigateToPose` action's name.
    pub action: String,
    /// The frame of the goals and of the pose (`map`).
    pub frame_id: String,
    /// The localisation estimate (`geometry_msgs/PoseWithCovarianceStamped`).
    pub pose_topic: String,
    /// Discovering the action server and its answer to a goal, within this.
    pub server_timeout: Duration,
    /// No feedback on an active goal for this long: `Timeout`.
    pub feedback_timeout: Duration,
    /// A pose older than this is stale: an error, never a guess.
    pub pose_max_age: Duration,
    /// The base's odometry (`nav_msgs/Odometry`): its twist tells whether
    /// the base moves while no goal of ours is active.
    pub odom_topic: String,
    /// Odometry older than this is stale: `is_moving` is then an error.
    pub odom_max_age: Duration,
    /// A twist whose linear speed exceeds this (m/s), or whose angular
    /// speed exceeds `moving_above_rad_s`, is a moving base; below both,
    /// the base is still (odometry is noisy at rest).
    pub moving_above_m_s: f64,
    pub moving_above_rad_s: f64,
    /// The action server acknowledges a cancel within this.
    pub cancel_timeout: Duration,
    /// Use only the loopback interface: discovery by unicast to
    /// 127.0.0.1, loopback locators only (the in-process simulator, tests).
    pub loopback_only: bool,
}

impl Default for Nav2Config {
    fn default() -> Self {
        Self {
            domain_id: 0,
            action: "/navigate_to_pose".into(),
            frame_id: "map".into(),
            pose_topic: "/amcl_pose".into(),
            server_timeout: Duration::from_secs(10),
            feedback_timeout: Duration::from_secs(5),
            pose_max_age: Duration::from_secs(2),
            odom_topic: "/odom".into(),
            odom_max_age: Duration::from_secs(1),
            moving_above_m_s: 0.005,
            moving_above_rad_s: 0.01,
            cancel_timeout: Duration::from_secs(2),
            loopback_only: false,
        }
    }
}
