//! The mobile base through ROS 2 Nav2, on the ROS 2 layer
//! ([`crate::ros2`]: the node, its QoS and the standard messages).
//!
//! - [`msgs`] (feature `ros2`): `nav2_msgs/action/NavigateToPose`, laid
//!   out as ROS 2 Jazzy's `.action` file gives it (its CDR is pinned by
//!   golden bytes).
//! - [`Nav2Base`] (feature `ros2`): the [`crate::device::MobileBase`]
//!   over `NavigateToPose`, a pose topic and the odometry (`driver`; its
//!   topic subscriptions and their bad samples in `topics`).
//! - [`Nav2Sim`] (feature `ros2`): Nav2's protocol simulator over the
//!   in-world simulated base.
//! - [`Nav2Config`]: plain data, in every build.

mod config;

pub use config::Nav2Config;

#[cfg(feature = "ros2")]
mod driver;
#[cfg(feature = "ros2")]
pub mod msgs;
#[cfg(feature = "ros2")]
mod sim;
#[cfg(test)]
#[cfg(feature = "ros2")]
mod tests;
#[cfg(feature = "ros2")]
mod topics;

#[cfg(feature = "ros2")]
pub use driver::Nav2Base;
#[cfg(feature = "ros2")]
pub use sim::{Nav2Sim, Nav2SimConfig, Nav2SimError, Nav2SimFaults};
