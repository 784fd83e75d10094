//! Hardware abstraction for the mavlaunch carrier.
//!
//! This crate holds what the hardware *is* and how to talk to it: the shared
//! value types every layer exchanges (poses, point clouds), the arm's
//! kinematics, the MAV's takeoff model (`takeoff`), the device traits
//! (`device`) with their one error type (`error`), the simulated carrier
//! (`sim`) and the Tello SDK driver and simulator (`tello`).
//! It never depends on the mission executive (`mavlaunch`): dependencies point
//! one way, from the executive to here.

pub mod cloud;
pub mod device;
pub mod error;
pub mod kinematics;
pub mod pose;
pub mod scene;
pub mod sim;
pub mod takeoff;
pub mod tello;

pub use cloud::{PointCloud, Scan};
pub use error::{Device, Error, ErrorKind, Result};
pub use pose::{Pose, pose_from_xyz_rpy};
pub use scene::{Scene, SceneBox};
pub use takeoff::{TakeoffError, TakeoffParams, TakeoffPrediction, TakeoffSample, predict_takeoff};
