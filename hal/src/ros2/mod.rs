//! The executive on the ROS 2 graph (feature `ros2`): the standard
//! messages it speaks ([`msgs`]) and its node ([`ExecutiveNode`]: the
//! publishers and the `~/abort` service). What is published, and when,
//! is the executive's business (`src/ros2/` in the binary's crate).
//! [`fibonacci`] is `test_msgs/action/Fibonacci`, for checking the
//! action plumbing against a stock ROS 2 stack.

mod executive;
pub mod fibonacci;
pub mod msgs;
#[cfg(test)]
mod tests;

pub use executive::{
    AbortHandler, ExecutiveNode, ExecutiveNodeConfig, ExecutiveNodeError, PublishError,
    STATE_HISTORY, latched_qos, stream_qos,
};
