//! Universal Robots e-Series: the RTDE codec (`rtde`), our URScript
//! control program and its register layout (`script`), the dashboard's
//! client (`dashboard`), the RTDE client (`link`), the driver (`driver`,
//! [`UrArm`]: [`crate::device::Arm`]) and a protocol-level controller
//! simulator (`sim`, [`UrSim`]) over the simulated arm.

pub mod config;
pub mod dashboard;
pub mod driver;
pub mod link;
pub mod rtde;
pub mod script;
pub mod sim;

#[cfg(test)]
mod tests;

pub use config::UrConfig;
pub use driver::UrArm;
pub use sim::{UrFaults, UrModel, UrSim, UrSimConfig, UrSimHandle};
