//! The executive on ROS 2 (`[ros2] enabled = true`): what `run` and the
//! daemon publish of a mission, and the `~/abort` service.
//!
//! The ROS 2 layer (message layouts, nodes, QoS) is the hal's
//! (`mavlaunch_hal::ros2`); here is the executive's node (`node`: its
//! publishers and the abort service) and what is said: [`view`] decides it
//! from the run's samples, and the bridge (feature `ros2`) publishes it
//! from a thread of its own, fed by the same tap as the recording
//! ([`crate::recording::Tap`]), so the supervisor never waits on DDS.
//!
//! - `~/state` (`std_msgs/String`, reliable, transient-local): JSON with
//!   the socket `status`'s `phase`, `mission`, `state`, `state_path`,
//!   `custody`, `progress` and `last_fault`, at each transition, step,
//!   custody change and fault, and progress at most twice a second.
//! - `/diagnostics`, 1 Hz: one status per device.
//! - `/joint_states`, 100 Hz while a mission runs: `ur_description`'s names.
//! - `~/launch_pose` (`geometry_msgs/PoseStamped`, frame `world`): the
//!   MAV's pose at the release, once planned.
//! - `~/map` (`sensor_msgs/PointCloud2`, frame `world`): the occupied
//!   voxels' centres after each integration.
//! - `~/abort` (`std_srvs/srv/Trigger`): refused unless
//!   `[ros2] allow_abort = true`.

#[cfg(feature = "ros2")]
mod bridge;
#[cfg(feature = "ros2")]
mod node;
#[cfg(feature = "ros2")]
pub mod view;

#[cfg(feature = "ros2")]
pub use bridge::{Counts, DIAGNOSTICS_PERIOD, JOINT_STATE_PERIOD, Ros2Link};
#[cfg(feature = "ros2")]
pub use node::{
    AbortHandler, ExecutiveNode, ExecutiveNodeConfig, ExecutiveNodeError, PublishError,
    STATE_HISTORY, latched_qos, stream_qos,
};

use std::sync::Arc;

/// Samples queued for the bridge at most; past that they are dropped.
pub const TAP_CAPACITY: usize = 4096;

/// Where an allowed `~/abort` goes: given the caller (its DDS GID), it
/// runs the abort and says what it aborts, or why there is nothing to.
pub type AbortTarget = Arc<dyn Fn(&str) -> Result<String, NothingToAbort> + Send + Sync>;

/// Why an allowed `~/abort` aborted nothing: the daemon's own words
/// ("the daemon is idle", "mission … is ending"), the service's reply.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{why}")]
pub struct NothingToAbort {
    pub why: String,
}

impl NothingToAbort {
    /// No mission's abort line to abort through.
    pub fn no_mission() -> Self {
        Self {
            why: "no mission is running".into(),
        }
    }
}

/// Why the executive could not go on ROS 2.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error(
        "[ros2] enabled = true: this build has no ROS 2; build with the `ros2` feature (on by default)"
    )]
    NotBuilt,
    #[cfg(feature = "ros2")]
    #[error("[ros2]: {0}")]
    Node(#[source] node::ExecutiveNodeError),
    #[error("[ros2]: the bridge thread: {0}")]
    Thread(#[source] std::io::Error),
}

/// A build without the `ros2` feature: there is no link to make.
#[cfg(not(feature = "ros2"))]
#[derive(Debug)]
pub enum Ros2Link {}

#[cfg(not(feature = "ros2"))]
impl Ros2Link {
    /// Always refuses: this build has no ROS 2.
    pub fn start(
        _settings: &crate::config::Ros2Settings,
        _loopback_only: bool,
    ) -> Result<Self, Ros2Error> {
        Err(Ros2Error::NotBuilt)
    }

    pub fn tap(&self) -> crate::recording::Tap {
        match *self {}
    }

    pub fn set_abort(&self, _target: AbortTarget) {
        match *self {}
    }
}
