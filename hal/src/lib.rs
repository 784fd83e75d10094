//! Hardware abstraction for the mavlaunch carrier.
//!
//! This crate holds what the hardware *is* and how to talk to it: the shared
//! value types every layer exchanges (poses, point clouds), the arm's
//! kinematics, the MAV's takeoff model (`takeoff`), the device traits
//! (`device`) with their one error type (`error`), the simulated carrier
//! (`sim`), the Tello SDK driver and simulator (`tello`), the Robotiq
//! gripper's drivers and simulator (`robotiq`), the RealSense L515's
//! recordings and live camera (`realsense`), the UR arm's RTDE and
//! dashboard driver and simulator (`ur`), the mobile base through Nav2 and
//! its simulator (`nav2`), and the ROS 2 layer they and the executive's
//! bridge share (`ros2`).
//! It never depends on the mission executive (`mavlaunch`): dependencies point
//! one way, from the executive to here.

pub mod cloud;
pub mod device;
pub mod error;
pub mod file;
pub mod kinematics;
pub mod math;
pub mod nav2;
pub mod pose;
pub mod realsense;
pub mod robotiq;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod scene;
pub mod sim;
pub mod takeoff;
pub mod tello;
pub mod text;
pub mod ur;

pub use cloud::{PointCloud, Scan};
pub use error::{Device, Error, ErrorKind, Result};
pub use pose::{Pose, pose_from_xyz_rpy};
pub use scene::{Scene, SceneBox};
pub use takeoff::{TakeoffError, TakeoffParams, TakeoffPrediction, TakeoffSample, predict_takeoff};
