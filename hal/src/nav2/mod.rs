//! The mobile base through ROS 2 Nav2, without a ROS installation: a
//! pure-Rust ROS 2 client over its own DDS.
//!
//! - [`msgs`]: the messages, laid out as ROS 2 Jazzy's `.msg` and
//!   `.action` files give them (their CDR is pinned by golden bytes).
//! - [`Nav2Base`] (feature `ros2`): the [`crate::device::MobileBase`]
//!   over `nav2_msgs/action/NavigateToPose` and a pose topic.
//! - [`Nav2Sim`] (feature `ros2`): a simulated Nav2 over the simulated
//!   base.
//! - [`Nav2Config`] and the name checks: plain data, in every build.

mod config;

pub use config::{MAX_DOMAIN_ID, Nav2Config, check_frame_id, check_ros_name};

#[cfg(feature = "ros2")]
mod driver;
#[cfg(feature = "ros2")]
pub mod msgs;
#[cfg(feature = "ros2")]
mod node;
#[cfg(feature = "ros2")]
mod sim;
#[cfg(test)]
#[cfg(feature = "ros2")]
mod tests;

#[cfg(feature = "ros2")]
pub use driver::Nav2Base;
#[cfg(feature = "ros2")]
pub use node::{
    NodeError, RosNode, sensor_qos, services_qos, start_node, status_qos, topic_default_qos,
};
#[cfg(feature = "ros2")]
pub use sim::{Nav2Sim, Nav2SimConfig, Nav2SimError, Nav2SimFaults};
