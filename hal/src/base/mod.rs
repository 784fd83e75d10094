//! The mobile base: its trait ([`MobileBase`]), the in-world simulator
//! ([`sim`]) and Nav2 over ROS 2 ([`nav2`], with its simulator in
//! `nav2::sim`).

pub mod nav2;
pub mod sim;

use async_trait::async_trait;

use crate::{Pose, Result};

use crate::device::Progress;

/// The mobile base: drives the carrier to a goal on the ground plane.
///
/// Real device: a differential-drive or omnidirectional base behind a
/// navigation stack (for example a ROS 2 Nav2 `NavigateToPose` action
/// reached over a bridge, or a vendor SDK such as Clearpath's or
/// MiR's REST API). `navigate` maps to sending the goal and following the
/// action's feedback; `stop` to cancelling the goal and commanding zero
/// velocity; `pose` to the localisation estimate (`map → base_link`).
#[async_trait]
pub trait MobileBase: Send {
    /// Drives to `world_from_goal` (only x, y and yaw are used: the base
    /// stays on the ground plane) and returns the pose reached.
    ///
    /// Errors: `Rejected` if the goal is unreachable (inside an obstacle,
    /// outside the map), `Timeout` if the base stops making progress,
    /// `Fault` on a base fault (bumper, motor driver).
    ///
    /// Cancel safety: dropping the future commands the base to stop (the
    /// goal is cancelled); the base then decelerates where it is.
    async fn navigate(&mut self, world_from_goal: &Pose, progress: &Progress) -> Result<Pose>;

    /// Stops the base: cancels any goal and commands zero velocity.
    /// Idempotent; succeeds when the base is already still.
    async fn stop(&mut self) -> Result<()>;

    /// The base's current pose in the world (`world_from_base`).
    async fn pose(&mut self) -> Result<Pose>;

    /// Whether the base is moving (a goal is active or it has not yet come
    /// to rest).
    async fn is_moving(&mut self) -> Result<bool>;
}
