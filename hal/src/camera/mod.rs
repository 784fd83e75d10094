//! The depth camera: its trait ([`DepthCamera`]), the in-world simulator
//! ([`sim`]) and the RealSense L515 ([`realsense`]: its `.bag` recordings
//! and, with the `realsense` feature, the live camera).

pub mod realsense;
pub mod sim;

use async_trait::async_trait;
use tokio::time::Instant;

use crate::{PointCloud, Result};

/// Pinhole intrinsics of the depth stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
}

impl Intrinsics {
    /// Intrinsics of an undistorted image with the given fields of view.
    pub fn from_fov(width_px: u32, height_px: u32, hfov_rad: f64, vfov_rad: f64) -> Self {
        let fx_px = width_px as f64 / 2.0 / (hfov_rad / 2.0).tan();
        let fy_px = height_px as f64 / 2.0 / (vfov_rad / 2.0).tan();
        Self {
            width_px,
            height_px,
            fx_px,
            fy_px,
            cx_px: (width_px as f64 - 1.0) / 2.0,
            cy_px: (height_px as f64 - 1.0) / 2.0,
        }
    }
}

/// One depth frame: points in the camera's optical frame (x right, y down,
/// z forward, metres), one per pixel, NaN where there was no return.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    pub points_in_camera: PointCloud,
    /// When the frame was exposed, on tokio time.
    pub stamp: Instant,
    /// The device's frame counter; gaps mean dropped frames.
    pub sequence: u64,
}

/// A depth camera (RealSense L515-class).
///
/// Real device: librealsense2 (`rs2::pipeline` with a depth stream at
/// 640 × 480 or 320 × 240, 30 fps), `rs2::pointcloud::calculate` for the
/// points, `rs2_intrinsics` from the stream profile, and the frame's
/// timestamp and frame number. A frame that does not arrive within the
/// timeout (`wait_for_frames`) is a `Timeout`; an unplugged camera a
/// `Disconnected`.
#[async_trait]
pub trait DepthCamera: Send {
    /// Captures the next frame.
    ///
    /// Cancel safety: dropping the future discards the frame; nothing
    /// moves.
    async fn capture(&mut self) -> Result<DepthFrame>;

    fn intrinsics(&self) -> Intrinsics;

    /// The valid depth range, metres: readings outside it are NaN.
    fn range_m(&self) -> (f64, f64);

    /// Frames lost so far: the gaps in the device's frame numbers between
    /// the frames delivered (a frame that timed out shows as the gap).
    fn frames_dropped(&self) -> u64;
}
