//! The RYZE Tello over SDK 2.0: the real driver and a simulator that
//! speaks the same protocol.

pub mod config;
pub mod driver;
pub mod sim;
pub mod state;
pub mod video;

pub use config::TelloConfig;
pub use driver::{TelloCounters, TelloDriver};
pub use sim::{
    ExecutedCommand, FaultConfig, Grip, SimCounters, SimState, TelloSim, TelloSimConfig,
    TelloSimHandle,
};
pub use state::{MissionPad, StateParseError, TelloState};
pub use video::FrameCounter;

#[cfg(test)]
mod tests;
