//! The volume the released MAV sweeps during its takeoff dip.
//!
//! The MAV is level at release, turned by its yaw. Its body box, grown by
//! the propeller-guard margin and the lateral drift margin, is swept from
//! the release pose down to the lowest point of the dip, into one box
//! that the map (occupied and unknown voxels) and the carrier must not
//! touch.
//!
//! Against the robot (the arm and the open gripper in the launch
//! configuration) the margins do not apply: the body box already includes
//! the Tello's propeller guards, the robot's geometry is known exactly
//! (it held the MAV a moment ago, between the open fingers and just off
//! the palm), and any margin wider than the gap between the body and the
//! open pads would make every launch from the gripper unsafe. There the
//! bare body, swept down by the dip, must miss every sphere of the robot.

use nalgebra::{Point3, Vector3};

use mavlaunch_hal::Pose;

use crate::map::Aabb;

/// The takeoff volume's dimensions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TakeoffVolume {
    /// MAV body edges (length, width, height).
    pub size_m: Vector3<f64>,
    pub guard_margin_m: f64,
    pub drift_margin_m: f64,
    /// Depth of the dip below the release height.
    pub dip_m: f64,
}

impl TakeoffVolume {
    /// Half extents along world x and y of the level body turned by `yaw`,
    /// grown by `lateral_m`.
    fn footprint(&self, yaw_rad: f64, lateral_m: f64) -> (f64, f64) {
        let (s, c) = mavlaunch_hal::types::math::sin_cos(yaw_rad);
        let (hx, hy) = (self.size_m.x / 2.0, self.size_m.y / 2.0);
        (
            hx * c.abs() + hy * s.abs() + lateral_m,
            hx * s.abs() + hy * c.abs() + lateral_m,
        )
    }

    /// One box holding the whole sweep with the full margins (world frame),
    /// for the map and the carrier.
    pub fn outer_box(&self, world_from_mav: &Pose, yaw_rad: f64) -> Aabb {
        let c = world_from_mav.translation.vector;
        let (ex, ey) = self.footprint(yaw_rad, self.guard_margin_m + self.drift_margin_m);
        let hz = self.size_m.z / 2.0 + self.guard_margin_m;
        Aabb::new(
            Point3::new(c.x - ex, c.y - ey, c.z - hz - self.dip_m),
            Point3::new(c.x + ex, c.y + ey, c.z + hz),
        )
    }

    /// The bare body swept down by the dip (world frame), for the robot.
    pub fn robot_box(&self, world_from_mav: &Pose, yaw_rad: f64) -> Aabb {
        let c = world_from_mav.translation.vector;
        let (ex, ey) = self.footprint(yaw_rad, 0.0);
        let hz = self.size_m.z / 2.0;
        Aabb::new(
            Point3::new(c.x - ex, c.y - ey, c.z - hz - self.dip_m),
            Point3::new(c.x + ex, c.y + ey, c.z + hz),
        )
    }

    /// The MAV body alone at the release pose (no margins), world frame.
    pub fn body_box(&self, world_from_mav: &Pose, yaw_rad: f64) -> Aabb {
        let c = world_from_mav.translation.vector;
        let (ex, ey) = self.footprint(yaw_rad, 0.0);
        let hz = self.size_m.z / 2.0;
        Aabb::new(
            Point3::new(c.x - ex, c.y - ey, c.z - hz),
            Point3::new(c.x + ex, c.y + ey, c.z + hz),
        )
    }
}

/// Squared distance from a point to a box (0 inside).
pub fn point_aabb_distance_sq(p: &Point3<f64>, b: &Aabb) -> f64 {
    (0..3)
        .map(|i| {
            let d = (b.min[i] - p[i]).max(p[i] - b.max[i]).max(0.0);
            d * d
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn volume() -> TakeoffVolume {
        TakeoffVolume {
            size_m: Vector3::new(0.098, 0.0925, 0.041),
            guard_margin_m: 0.02,
            drift_margin_m: 0.05,
            dip_m: 0.12,
        }
    }

    #[test]
    fn the_sweep_reaches_down_by_the_dip_and_out_by_the_margins() {
        let v = volume();
        let at = Pose::translation(1.0, 2.0, 0.5);
        let b = v.outer_box(&at, 0.0);
        assert!((b.min.z - (0.5 - 0.0205 - 0.02 - 0.12)).abs() < 1e-12);
        assert!((b.max.z - (0.5 + 0.0205 + 0.02)).abs() < 1e-12);
        assert!((b.max.x - (1.0 + 0.049 + 0.07)).abs() < 1e-12);
        // Turned a quarter: length and width swap.
        let t = v.outer_box(&at, std::f64::consts::FRAC_PI_2);
        assert!((t.max.x - (1.0 + 0.04625 + 0.07)).abs() < 1e-9);
        // Against the robot: the bare body, swept down by the dip.
        let r = v.robot_box(&at, 0.0);
        assert!((r.min.z - (0.5 - 0.0205 - 0.12)).abs() < 1e-12);
        assert!((r.max.y - 2.0 - 0.04625).abs() < 1e-12);
        assert!(r.max.y - 2.0 < 0.07, "inside a 0.14 m finger opening");
    }

    #[test]
    fn point_box_distance() {
        let b = Aabb::new(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 1.0, 1.0));
        assert_eq!(point_aabb_distance_sq(&Point3::new(0.5, 0.5, 0.5), &b), 0.0);
        assert!((point_aabb_distance_sq(&Point3::new(2.0, 0.5, 3.0), &b) - 5.0).abs() < 1e-12);
    }
}
