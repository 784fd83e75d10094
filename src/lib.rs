//! mavlaunch: the mission executive of a mobile manipulator that launches a
//! micro aerial vehicle from its gripper.
//!
//! This library holds what the carrier *decides*: configuration, the
//! occupancy map of the launch region, and (in later milestones) planning,
//! the launch search and the supervisor. Hardware types come from
//! `mavlaunch_hal`; nothing here does device I/O.

pub mod collision;
pub mod config;
pub mod daemon;
pub mod journal;
pub mod launch;
pub mod map;
pub mod planning;
pub mod simulated;
pub mod supervisor;
