//! The simulated carrier: every device trait backed by models of the
//! hardware in one shared world, deterministic with a seed, on tokio time.

pub mod config;

pub use config::{FaultEffect, FaultSpec, SimBaseConfig, SimCameraConfig, SimCarrierConfig};
