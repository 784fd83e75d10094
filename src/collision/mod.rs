//! The robot against its surroundings: arm links, gripper, camera and the
//! carried MAV as spheres in the arm's link frames, checked against the
//! occupancy map (occupied and unknown voxels), the carrier's body and
//! itself. The fast path is exact against voxel cubes; parry3d is the
//! oracle in tests.

mod checker;
mod contacts;
mod env;
mod geometry;
mod lanes;
#[cfg(test)]
mod oracle_tests;

pub use checker::{
    CheckerError, Collision, CollisionChecker, MAX_MOTION_CHECKS, MAX_SPHERES, MIN_GROWTH_M,
};
pub use env::{EnvError, Environment, UnknownPolicy, UnknownRule};
pub use geometry::{
    BaseBox, Body, GripperState, Part, RobotGeometry, Sphere, ToolSetup, dock_plate, robot_bodies,
    self_collision_pairs, spheres_covering_box,
};
pub use lanes::Kernel;
