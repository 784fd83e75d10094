//! The ROS 2 layer, without a ROS installation: a pure-Rust ROS 2 client
//! over its own DDS, shared by the Nav2 base ([`crate::base::nav2`]) and
//! the executive's node (in the binary's crate).
//!
//! - [`names`]: ROS 2's rules for domain ids, names and frame ids (every
//!   build).
//! - `node` (feature `ros2`): a node on its own DDS participant, and the
//!   QoS profiles the carrier's topics, services and actions use.
//! - `msgs` (feature `ros2`): the standard messages, laid out field for
//!   field as ROS 2 Jazzy's `.msg`, `.srv` and `.action` files give them
//!   (their CDR is pinned by golden bytes).
//! - `fibonacci` (feature `ros2`): `test_msgs/action/Fibonacci`, for
//!   checking the action plumbing against a stock ROS 2 stack.

pub mod names;

#[cfg(feature = "ros2")]
pub mod fibonacci;
#[cfg(feature = "ros2")]
pub mod msgs;
#[cfg(feature = "ros2")]
mod node;
#[cfg(test)]
#[cfg(feature = "ros2")]
mod tests;

pub use names::{
    MAX_DOMAIN_ID, NameError, check_absolute_ros_name, check_frame_id, check_ros_name,
};
#[cfg(feature = "ros2")]
pub use node::{
    NodeError, RosNode, action_client_qos, action_server_qos, sensor_qos, services_qos, start_node,
    status_qos, topic_default_qos,
};
