//! The Robotiq 2F gripper (2F-85, 2F-140): the real driver over its two
//! protocols, the URCap's ASCII socket on the UR controller and Modbus
//! RTU (serial, or RTU framing over TCP), and a simulator that serves both
//! from the simulated gripper.

pub mod config;
pub mod driver;
mod link;
pub mod registers;
pub mod sim;
pub mod urcap;

pub use config::{RobotiqConfig, Transport};
pub use driver::RobotiqGripper;
pub use registers::{Command, Scale, Status};
pub use sim::{RobotiqModel, RobotiqSim, RobotiqSimConfig, RobotiqSimHandle, WireFaults};

#[cfg(test)]
mod tests;
