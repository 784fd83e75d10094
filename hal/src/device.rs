//! The carrier's devices together: [`Devices`], the traits the supervisor
//! drives (one per device, each defined in its device's folder: `arm`,
//! `gripper`, `base`, `camera`, `mav`) and [`Progress`].
//!
//! Conventions shared by every trait:
//! - Methods are async, take `&mut self` (one command at a time per
//!   device) and return `Send` futures, so a device can live in a spawned
//!   task or behind `Box<dyn …>`.
//! - Every error is a [`crate::Error`] carrying the device and a kind.
//! - **Cancel safety.** Every method that moves hardware documents what
//!   dropping its future does. The rule for all of them: a dropped motion
//!   leaves the device *commanded to stop* (the drop sends the stop; it
//!   does not wait for it to complete). The supervisor aborts a motion by
//!   dropping its future and then calls the device's `stop`, which is
//!   idempotent.
//! - Time is tokio time, so simulators run on a paused clock in tests.
//!
//! Each trait documents how the real device implements each method, so the
//! drivers fit without changing the trait.

pub use crate::arm::{Arm, ArmState, JointTrajectory, SafetyStatus, StopLine, TrajectoryError};
pub use crate::base::MobileBase;
pub use crate::camera::{DepthCamera, DepthFrame, Intrinsics};
pub use crate::gripper::{GraspOutcome, GripStatus, Gripper, GripperFault, watch_grip};
pub use crate::mav::{Mav, MavTelemetry, RcCommand, VideoSink, VideoStats};

use tokio::sync::watch;

/// A carrier's devices, each behind its trait, whatever drives it: what
/// the supervisor owns while a mission runs and the daemon holds between
/// missions.
pub struct Devices {
    pub base: Box<dyn MobileBase>,
    pub arm: Box<dyn Arm>,
    pub gripper: Box<dyn Gripper>,
    pub camera: Box<dyn DepthCamera>,
    pub mav: Box<dyn Mav>,
}

/// Where a long motion reports how far it has got: a fraction in [0, 1].
///
/// Reporting never blocks and never fails; nobody listening is fine.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    sender: Option<watch::Sender<f64>>,
}

impl Progress {
    /// Progress nobody listens to.
    pub fn none() -> Self {
        Self { sender: None }
    }

    /// Progress that a receiver watches.
    pub fn channel() -> (Self, watch::Receiver<f64>) {
        let (sender, receiver) = watch::channel(0.0);
        (
            Self {
                sender: Some(sender),
            },
            receiver,
        )
    }

    pub fn report(&self, fraction: f64) {
        if let Some(sender) = &self.sender {
            sender.send_replace(fraction.clamp(0.0, 1.0));
        }
    }
}
