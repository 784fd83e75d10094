//! The RYZE Tello over SDK 2.0: the real driver and a simulator that
//! speaks the same protocol.

pub mod config;

pub use config::TelloConfig;
