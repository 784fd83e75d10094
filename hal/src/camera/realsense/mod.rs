//! The RealSense L515: the z16-to-points conversion every backend shares
//! (`depth`), librealsense's `.bag` recordings read in pure Rust (`bag`,
//! the ROS bag 2.0 records; `ros`, the messages; `recording`, the
//! librealsense layout), a recording played as the camera (`camera`), and,
//! with the `realsense` feature, the live camera through librealsense
//! (`live`).

pub mod bag;
pub mod camera;
pub mod depth;
#[cfg(feature = "realsense")]
pub mod live;
pub mod recording;
mod ros;
#[cfg(test)]
pub(crate) mod testbag;
#[cfg(test)]
mod tests;

pub use camera::{BagCamera, Pace};
pub use depth::{Deprojection, DepthIntrinsics, Distortion, UnsupportedIntrinsics};
pub use recording::{BagError, DepthStream, RecordedFrame, Recording};
