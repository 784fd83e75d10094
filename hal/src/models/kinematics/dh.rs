//! Standard Denavit–Hartenberg parameters of Universal Robots arms.
//!
//! Joint `i` (1-based) turns about `z_{i-1}`, and the frame after it is
//! `base_from_link[i-1] · Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)`. The values
//! are the ones Universal Robots publish ("DH Parameters for calculations of
//! kinematics and dynamics", universal-robots.com); with them, frame 0 is the
//! controller's `base` frame and frame 6 its flange (`tool0`, the TCP with a
//! zero TCP offset), as `getActualTCPPose` and ur_rtde report them.

use std::f64::consts::FRAC_PI_2;

use nalgebra::Translation3;

use crate::Pose;

/// Largest deviation of a DH twist from the UR form, in radians; larger
/// deviations would make the analytic IK inexact.
pub(crate) const ALPHA_TOLERANCE_RAD: f64 = 1e-12;
/// Largest length treated as zero in the UR form, in metres.
pub(crate) const LENGTH_TOLERANCE_M: f64 = 1e-12;
/// Smallest upper-arm and forearm length, and smallest shoulder offset, the
/// analytic IK accepts, in metres.
pub const MIN_LINK_M: f64 = 1e-6;

/// The twists every UR arm has: `[π/2, 0, 0, π/2, -π/2, 0]`.
pub const UR_ALPHA_RAD: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];

/// Standard DH parameters of a six-joint arm, as Universal Robots publish
/// them (`θ` offsets are zero on every UR arm, so they are not stored).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhParams {
    /// Offsets along `z_{i-1}`, in metres.
    pub d_m: [f64; 6],
    /// Lengths along `x_i`, in metres (negative on UR arms: the upper arm
    /// and forearm point along `-x` at the zero pose).
    pub a_m: [f64; 6],
    /// Twists about `x_i`, in radians.
    pub alpha_rad: [f64; 6],
}

impl DhParams {
    /// Universal Robots UR3e.
    pub fn ur3e() -> Self {
        Self::ur(0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921)
    }

    /// Universal Robots UR5e.
    pub fn ur5e() -> Self {
        Self::ur(0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996)
    }

    /// Universal Robots UR10e.
    pub fn ur10e() -> Self {
        Self::ur(0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655)
    }

    /// Universal Robots UR16e.
    pub fn ur16e() -> Self {
        Self::ur(0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655)
    }

    fn ur(d1: f64, a2: f64, a3: f64, d4: f64, d5: f64, d6: f64) -> Self {
        DhParams {
            d_m: [d1, 0.0, 0.0, d4, d5, d6],
            a_m: [0.0, a2, a3, 0.0, 0.0, 0.0],
            alpha_rad: UR_ALPHA_RAD,
        }
    }

    /// The transform across joint `joint` (0-based) at angle `theta_rad`:
    /// `link_{joint}_from_link_{joint+1}` = `Rz(θ) · Tz(d) · Tx(a) · Rx(α)`.
    /// `joint` must be below 6.
    pub(crate) fn joint_transform(&self, joint: usize, theta_rad: f64) -> Pose {
        let (d, a, alpha) = (self.d_m[joint], self.a_m[joint], self.alpha_rad[joint]);
        let (s, c) = crate::types::math::sin_cos(theta_rad);
        Pose::from_parts(
            Translation3::new(a * c, a * s, d),
            crate::types::math::rotation_z(theta_rad) * crate::types::math::rotation_x(alpha),
        )
    }

    /// The offset of the wrist's first axis from the shoulder's plane,
    /// `d2 + d3 + d4`: joints 2, 3 and 4 are parallel, so their offsets
    /// along that common axis add up.
    pub(crate) fn shoulder_offset_m(&self) -> f64 {
        self.d_m[1] + self.d_m[2] + self.d_m[3]
    }

    /// Whether these parameters have the UR form the analytic inverse
    /// kinematics needs: twists `[π/2, 0, 0, π/2, -π/2, 0]`, `a` zero except
    /// the upper arm (`a2`) and forearm (`a3`), neither of which is zero, a
    /// non-zero shoulder offset `d2 + d3 + d4`, and every value finite.
    /// Any `d1`, `d5`, `d6` are fine.
    ///
    /// # Errors
    /// The first of [`DhParams::ur_form_problems`].
    pub fn check_ur_form(&self) -> Result<(), DhFormError> {
        match self.ur_form_problems().first() {
            Some(problem) => Err(*problem),
            None => Ok(()),
        }
    }

    /// Every way these parameters depart from the UR form (see
    /// [`DhParams::check_ur_form`]), in the order of the rules; empty if
    /// none. Non-finite values are one problem, reported alone.
    pub fn ur_form_problems(&self) -> Vec<DhFormError> {
        let values = self.d_m.iter().chain(&self.a_m).chain(&self.alpha_rad);
        if values.into_iter().any(|v| !v.is_finite()) {
            return vec![DhFormError::NonFinite];
        }
        let mut problems = Vec::new();
        for (joint, (&expected_rad, &got_rad)) in
            UR_ALPHA_RAD.iter().zip(&self.alpha_rad).enumerate()
        {
            if (got_rad - expected_rad).abs() > ALPHA_TOLERANCE_RAD {
                problems.push(DhFormError::Twist {
                    joint,
                    expected_rad,
                    got_rad,
                });
            }
        }
        for joint in [0, 3, 4, 5] {
            if self.a_m[joint].abs() > LENGTH_TOLERANCE_M {
                problems.push(DhFormError::NonZeroLength {
                    joint,
                    got_m: self.a_m[joint],
                });
            }
        }
        for joint in [1, 2] {
            if self.a_m[joint].abs() < MIN_LINK_M {
                problems.push(DhFormError::ZeroLength { joint });
            }
        }
        if self.shoulder_offset_m().abs() < MIN_LINK_M {
            problems.push(DhFormError::ZeroShoulderOffset);
        }
        problems
    }
}

/// Why DH parameters are not of the UR form (see [`DhParams::check_ur_form`]).
/// Joints are 0-based indices into the parameter arrays; messages count
/// joints from 1, as Universal Robots do.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DhFormError {
    /// A value is NaN or infinite.
    #[error("a DH parameter is not a finite number")]
    NonFinite,
    /// `alpha_rad[joint]` differs from the UR twist.
    #[error("alpha of joint {} is {got_rad} rad; the UR form needs {expected_rad} rad", .joint + 1)]
    Twist {
        joint: usize,
        expected_rad: f64,
        got_rad: f64,
    },
    /// `a_m[joint]` must be zero (every `a` but the upper arm and forearm).
    #[error("a of joint {} is {got_m} m; the UR form needs 0", .joint + 1)]
    NonZeroLength { joint: usize, got_m: f64 },
    /// `a_m[joint]` (the upper arm or forearm) must not be zero.
    #[error(
        "a of joint {} is (nearly) zero; the UR form needs an upper arm and a forearm",
        .joint + 1
    )]
    ZeroLength { joint: usize },
    /// `d2 + d3 + d4` must not be zero.
    #[error("d2 + d3 + d4 is (nearly) zero; the UR form needs a shoulder offset")]
    ZeroShoulderOffset,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix4;

    /// The textbook standard-DH matrix, written out element by element.
    fn dh_matrix(theta: f64, d: f64, a: f64, alpha: f64) -> Matrix4<f64> {
        let (st, ct) = theta.sin_cos();
        let (sa, ca) = alpha.sin_cos();
        Matrix4::new(
            ct,
            -st * ca,
            st * sa,
            a * ct,
            st,
            ct * ca,
            -ct * sa,
            a * st,
            0.0,
            sa,
            ca,
            d,
            0.0,
            0.0,
            0.0,
            1.0,
        )
    }

    #[test]
    fn joint_transform_is_the_standard_dh_matrix() {
        let dh = DhParams::ur10e();
        for joint in 0..6 {
            for theta in [-2.5, -0.3, 0.0, 1.1, 3.0] {
                let got = dh.joint_transform(joint, theta).to_homogeneous();
                let want = dh_matrix(theta, dh.d_m[joint], dh.a_m[joint], dh.alpha_rad[joint]);
                assert!(
                    (got - want).abs().max() < 1e-15,
                    "joint {joint} theta {theta}"
                );
            }
        }
    }

    #[test]
    fn published_tables_have_the_ur_form() {
        for dh in [
            DhParams::ur3e(),
            DhParams::ur5e(),
            DhParams::ur10e(),
            DhParams::ur16e(),
        ] {
            assert_eq!(dh.check_ur_form(), Ok(()));
            assert_eq!(dh.alpha_rad, UR_ALPHA_RAD);
        }
        let ur5e = DhParams::ur5e();
        assert_eq!(ur5e.d_m, [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]);
        assert_eq!(ur5e.a_m, [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn other_forms_are_named() {
        let mut dh = DhParams::ur5e();
        dh.alpha_rad[4] = FRAC_PI_2;
        assert!(matches!(
            dh.check_ur_form(),
            Err(DhFormError::Twist { joint: 4, .. })
        ));
        let mut dh = DhParams::ur5e();
        dh.a_m[3] = 0.01;
        assert_eq!(
            dh.check_ur_form(),
            Err(DhFormError::NonZeroLength {
                joint: 3,
                got_m: 0.01
            })
        );
        let mut dh = DhParams::ur5e();
        dh.a_m[2] = 0.0;
        assert_eq!(
            dh.check_ur_form(),
            Err(DhFormError::ZeroLength { joint: 2 })
        );
        let mut dh = DhParams::ur5e();
        dh.d_m[1] = 0.1;
        dh.d_m[3] = -0.1;
        assert_eq!(dh.check_ur_form(), Err(DhFormError::ZeroShoulderOffset));
        dh.a_m[0] = 0.5;
        assert_eq!(
            dh.ur_form_problems(),
            [
                DhFormError::NonZeroLength {
                    joint: 0,
                    got_m: 0.5
                },
                DhFormError::ZeroShoulderOffset
            ]
        );
        dh.d_m[0] = f64::NAN;
        assert_eq!(dh.ur_form_problems(), [DhFormError::NonFinite]);
        assert_eq!(
            DhFormError::ZeroLength { joint: 1 }.to_string(),
            "a of joint 2 is (nearly) zero; the UR form needs an upper arm and a forearm"
        );
    }
}
