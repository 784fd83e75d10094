//! What the protocol simulators' commands (`ur-sim`, `robotiq-sim`,
//! `nav2-sim`) read alike: the carrier file whose simulated devices stand
//! behind the protocol, the scene, and durations given in seconds.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use mavlaunch::config::{self, Carrier};
use mavlaunch_hal::Scene;
use nalgebra::Point3;

/// The carrier file at `path`, or the built-in carrier.
///
/// # Errors
/// The file does not load (its errors name the file, line and key).
pub fn carrier(path: Option<&Path>) -> anyhow::Result<Carrier> {
    match path {
        Some(path) => config::load_carrier(path).map_err(|e| anyhow::anyhow!("{e}")),
        None => Ok(Carrier::builtin()),
    }
}

/// The scene file at `path`, or an empty yard `half_width_m` each way
/// from the origin, with a floor, named `name`.
///
/// # Errors
/// The file does not load.
pub fn scene(path: Option<&Path>, name: &str, half_width_m: f64) -> anyhow::Result<Scene> {
    match path {
        Some(path) => config::load_scene(path).map_err(|e| anyhow::anyhow!("{e}")),
        None => Ok(Scene {
            name: name.into(),
            bounds_min_m: Point3::new(-half_width_m, -half_width_m, -0.1),
            bounds_max_m: Point3::new(half_width_m, half_width_m, 3.0),
            floor_z_m: Some(0.0),
            boxes: Vec::new(),
        }),
    }
}

/// `s` seconds of flag `what`.
///
/// # Errors
/// `s` is negative, not finite, or too large for a duration.
pub fn seconds(what: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s)
        .with_context(|| format!("{what}: {s} is not a duration in seconds"))
}
