//! The value types every layer exchanges: poses and their rotations'
//! arithmetic, point clouds and scans, the scene's boxes, and the one
//! device error.

pub mod cloud;
pub mod error;
pub mod math;
pub mod pose;
pub mod scene;
