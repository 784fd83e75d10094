//! The Nav2 base's settings: where on the ROS 2 graph the navigator and
//! the localisation are, and how patient to be with them.

use std::time::Duration;

/// The largest ROS domain id: with DDS's default port mapping, 232 is the
/// last domain whose ports fit below 65535 (ROS 2's own rule).
pub const MAX_DOMAIN_ID: u16 = 232;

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

/// Why a ROS name is not one: ROS 2's rules for topic and action names
/// (tokens of letters, digits and `_`, not starting with a digit,
/// separated by single `/`; no `__`; no trailing `/`).
pub fn check_ros_name(name: &str) -> Result<(), String> {
    let body = name.strip_prefix('/').unwrap_or(name);
    if body.is_empty() {
        return Err("is empty".into());
    }
    if name.contains("__") {
        return Err("must not contain `__`".into());
    }
    for token in body.split('/') {
        let mut chars = token.chars();
        match chars.next() {
            None => return Err("must not contain `//` or end with `/`".into()),
            Some(c) if c.is_ascii_digit() => {
                return Err(format!("`{token}` must not start with a digit"));
            }
            Some(_) => {}
        }
        if let Some(bad) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Err(format!(
                "may hold letters, digits, `_` and `/` only, got {bad:?}"
            ));
        }
    }
    Ok(())
}

/// Why a frame id is not one: non-empty, no `/` at the start (tf2's
/// rule), printable ASCII without spaces.
pub fn check_frame_id(frame: &str) -> Result<(), String> {
    if frame.is_empty() {
        return Err("is empty".into());
    }
    if frame.starts_with('/') {
        return Err("must not start with `/` (tf2 frame ids have none)".into());
    }
    if let Some(bad) = frame.chars().find(|c| !c.is_ascii_graphic()) {
        return Err(format!("may hold printable characters only, got {bad:?}"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_names_follow_ros_2_rules() {
        for ok in [
            "navigate_to_pose",
            "/amcl_pose",
            "/robot1/navigate_to_pose",
            "a1_b",
        ] {
            assert_eq!(check_ros_name(ok), Ok(()), "{ok}");
        }
        for bad in ["", "/", "a//b", "a/", "1abc", "a__b", "a b", "a-b", "~/x"] {
            assert!(check_ros_name(bad).is_err(), "{bad}");
        }
        assert_eq!(check_frame_id("map"), Ok(()));
        assert!(check_frame_id("/map").is_err());
        assert!(check_frame_id("").is_err());
        assert!(check_frame_id("my map").is_err());
    }
}
