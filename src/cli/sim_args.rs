//! What the protocol simulators' commands (`ur-sim`, `robotiq-sim`,
//! `nav2-sim`, `tello-sim`) do alike: read the carrier file whose
//! simulated devices stand behind the protocol, the scene, durations
//! given in seconds and percentages; serve on a runtime of their own
//! until Ctrl-C.

use std::path::Path;
use std::process::ExitCode;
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

/// A flag's percentage, 0 to 100 (a clap value parser).
pub fn percent(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if (0.0..=100.0).contains(&v) => Ok(v),
        _ => Err(format!("`{text}` is not a percentage in [0, 100]")),
    }
}

/// The runtime a simulator serves on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Threads {
    /// The command's own thread only.
    One,
    /// Two worker threads.
    Two,
}

/// Serves a simulator until Ctrl-C, on a runtime of its own: `start`
/// binds and spawns it and gives what keeps it running, which `stop` ends
/// once Ctrl-C came.
///
/// # Errors
/// The runtime cannot start, `start` fails, or Ctrl-C cannot be waited
/// for.
pub fn serve_until_ctrl_c<T>(
    threads: Threads,
    start: impl Future<Output = anyhow::Result<T>>,
    stop: impl AsyncFnOnce(T),
) -> anyhow::Result<ExitCode> {
    let mut builder = match threads {
        Threads::One => tokio::runtime::Builder::new_current_thread(),
        Threads::Two => {
            let mut b = tokio::runtime::Builder::new_multi_thread();
            b.worker_threads(2);
            b
        }
    };
    let runtime = builder
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(async {
        let serving = start.await?;
        tokio::signal::ctrl_c()
            .await
            .context("cannot wait for Ctrl-C")?;
        stop(serving).await;
        anyhow::Ok(())
    })?;
    Ok(ExitCode::SUCCESS)
}
