//! Point clouds as a depth sensor delivers them.

use nalgebra::Point3;

use crate::Pose;

/// A set of points in one frame, in metres.
///
/// Single precision, like the depth cameras that produce them (and like
/// OctoMap's `point3d`, so that a point lands in the same voxel in both).
/// Points may be NaN or infinite where the sensor had no return; consumers
/// skip and count those.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    pub points: Vec<Point3<f32>>,
}

impl PointCloud {
    pub fn new(points: Vec<Point3<f32>>) -> Self {
        Self { points }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// One capture: points in the sensor frame plus the sensor's pose in the
/// world (`world_from_sensor`) at the moment of capture.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    pub world_from_sensor: Pose,
    pub points_in_sensor: PointCloud,
}

impl Scan {
    /// The sensor origin in the world frame.
    pub fn origin_in_world(&self) -> Point3<f64> {
        self.world_from_sensor * Point3::origin()
    }
}
