//! Rigid transforms.
//!
//! Every pose is an `Isometry3<f64>` named `a_from_b`: it maps a point
//! expressed in frame `b` into frame `a`, so compositions read right to left
//! (`world_from_mav = world_from_gripper * gripper_from_mav`). Units are SI
//! (metres, radians).

use nalgebra::{Isometry3, Translation3};

/// A rigid transform `a_from_b` in metres and radians.
pub type Pose = Isometry3<f64>;

/// Builds a pose from a translation in metres and roll, pitch, yaw in radians.
///
/// The rotation is `Rz(yaw) * Ry(pitch) * Rx(roll)` (fixed axes X, then Y,
/// then Z), the convention of URDF's `rpy` and of OctoMap's scan-log `NODE`
/// lines.
pub fn pose_from_xyz_rpy(xyz_m: [f64; 3], roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Pose {
    Isometry3::from_parts(
        Translation3::new(xyz_m[0], xyz_m[1], xyz_m[2]),
        crate::types::math::rotation_from_rpy(roll_rad, pitch_rad, yaw_rad),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    #[test]
    fn rpy_is_fixed_axis_xyz() {
        // Yaw of +90 degrees turns the x axis onto y.
        let p = pose_from_xyz_rpy([1.0, 2.0, 3.0], 0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let v = p.rotation * Vector3::x();
        assert!((v - Vector3::y()).norm() < 1e-12);
        let q = p * Point3::origin();
        assert!((q.coords - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        // Roll then pitch: Rz*Ry*Rx applied to z with roll 90 gives -y, then pitch keeps it.
        let r = pose_from_xyz_rpy([0.0; 3], std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        let w = r.rotation * Vector3::z();
        assert!((w + Vector3::y()).norm() < 1e-12);
    }
}
