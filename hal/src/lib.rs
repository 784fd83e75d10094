//! Hardware abstraction for the mavlaunch carrier.
//!
//! This crate holds what the hardware *is* and how to talk to it, sorted by
//! device: each device's folder holds its trait (`mod.rs`), its in-world
//! simulator (`sim.rs`) and one folder per vendor protocol, with that
//! protocol's simulator inside it:
//!
//! - [`arm`]: the UR e-Series arm ([`arm::ur`]);
//! - [`gripper`]: the Robotiq 2F gripper ([`gripper::robotiq`]);
//! - [`base`]: the mobile base through Nav2 ([`base::nav2`]);
//! - [`camera`]: the RealSense L515 ([`camera::realsense`]);
//! - [`mav`]: the Tello ([`mav::tello`]).
//!
//! Beside them: the value types every layer exchanges ([`types`]), the
//! models of the hardware ([`models`]: kinematics, the takeoff), the
//! carrier's devices together ([`device`]), the simulated carrier's shared
//! world ([`sim`]), the ROS 2 layer the Nav2 base and the executive's node
//! share ([`ros2`]), and small file and text helpers.
//!
//! A new device is a new folder. It never depends on the mission executive
//! (`mavlaunch`): dependencies point one way, from the executive to here.

pub mod arm;
pub mod base;
pub mod camera;
pub mod device;
pub mod file;
pub mod gripper;
pub mod mav;
pub mod models;
pub mod ros2;
pub mod sim;
pub mod text;
pub mod types;

pub use models::takeoff::{
    TakeoffError, TakeoffParams, TakeoffPrediction, TakeoffSample, predict_takeoff,
};
pub use types::cloud::{PointCloud, Scan};
pub use types::error::{Device, Error, ErrorKind, Result};
pub use types::pose::{Pose, pose_from_xyz_rpy};
pub use types::scene::{Scene, SceneBox};
