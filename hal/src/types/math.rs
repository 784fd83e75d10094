//! Elementary functions that give the same bits on every CPU.
//!
//! std's `sin`, `cos`, `atan2`, `hypot`, `exp`, … call the C library, and
//! glibc picks each function's implementation when the program loads, by
//! the CPU's features (with FMA or without): the results then differ in the
//! last bit from one x86-64 machine to another. A planner that branches on
//! a collision check at a boundary, or a search that sorts by a distance,
//! turns such a bit into a different plan for the same seed. Everything on
//! the planning path (kinematics, the poses built from configuration files,
//! the launch lattice, the takeoff prediction) uses these instead: the
//! `libm` crate's (a port of musl's), compiled into the binary, the same
//! code on every CPU.
//!
//! Multiplication, division, addition and `sqrt` are exactly rounded by
//! IEEE 754 and need no such care, as long as nothing fuses them (Rust does
//! not contract `a * b + c` into an FMA).

use nalgebra::{Quaternion, UnitQuaternion};

/// `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}

#[inline]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}

#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}

/// The angle of `(x, y)`, in `[-π, π]`.
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}

/// `sqrt(x² + y²)` without overflow.
#[inline]
pub fn hypot(x: f64, y: f64) -> f64 {
    libm::hypot(x, y)
}

#[inline]
pub fn acos(x: f64) -> f64 {
    libm::acos(x)
}

#[inline]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}

/// `Rz(yaw) · Ry(pitch) · Rx(roll)`, as nalgebra's
/// `UnitQuaternion::from_euler_angles`.
pub fn rotation_from_rpy(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
    let (sr, cr) = sin_cos(roll_rad * 0.5);
    let (sp, cp) = sin_cos(pitch_rad * 0.5);
    let (sy, cy) = sin_cos(yaw_rad * 0.5);
    UnitQuaternion::new_normalize(Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ))
}

/// A turn by `yaw_rad` about the z axis.
pub fn rotation_z(yaw_rad: f64) -> UnitQuaternion<f64> {
    let (s, c) = sin_cos(yaw_rad * 0.5);
    UnitQuaternion::new_unchecked(Quaternion::new(c, 0.0, 0.0, s))
}

/// A turn by `angle_rad` about the x axis.
pub fn rotation_x(angle_rad: f64) -> UnitQuaternion<f64> {
    let (s, c) = sin_cos(angle_rad * 0.5);
    UnitQuaternion::new_unchecked(Quaternion::new(c, s, 0.0, 0.0))
}

/// The heading of a rotation: the angle of its x axis's projection on the
/// horizontal plane (for a level rotation, its yaw).
pub fn yaw_of(rotation: &UnitQuaternion<f64>) -> f64 {
    let x = rotation * nalgebra::Vector3::x();
    atan2(x.y, x.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_match_nalgebra() {
        for &(r, p, y) in &[
            (0.1, -0.4, 2.5),
            (0.0, std::f64::consts::FRAC_PI_2, -3.0),
            (-2.0, 0.3, 0.0),
        ] {
            let ours = rotation_from_rpy(r, p, y);
            let theirs = UnitQuaternion::from_euler_angles(r, p, y);
            assert!(ours.angle_to(&theirs) < 1e-14, "{r} {p} {y}");
        }
        let z = rotation_z(0.7);
        assert!(z.angle_to(&UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7)) < 1e-15);
        assert!((yaw_of(&z) - 0.7).abs() < 1e-15);
        let x = rotation_x(-1.2);
        assert!(x.angle_to(&UnitQuaternion::from_euler_angles(-1.2, 0.0, 0.0)) < 1e-15);
    }

    /// Pinned bits: the same on every CPU, whatever the C library would
    /// have picked there.
    #[test]
    fn results_are_pinned_to_the_bit() {
        let (s, c) = sin_cos(1.0);
        assert_eq!(s.to_bits(), 0.8414709848078965f64.to_bits());
        assert_eq!(c.to_bits(), 0.5403023058681398f64.to_bits());
        assert_eq!(atan2(1.0, 2.0).to_bits(), 0.4636476090008061f64.to_bits());
    }
}
