//! Kinematics of Universal Robots arms: forward kinematics from the
//! published DH parameters, the analytic inverse (up to eight solutions),
//! joint limits, and per-joint lever arms for bounding motion.
//!
//! Frames follow the controller: `base` is the arm's base frame (DH frame 0,
//! the one ur_rtde's `getActualTCPPose` uses), `flange` the tool flange
//! (DH frame 6, `tool0`), and `tool` whatever `flange_from_tool` puts on it
//! (the gripper's virtual end-effector, for mavlaunch). Angles are radians,
//! lengths metres.
//!
//! - `dh`: [`DhParams`] and the published tables of the UR3e, UR5e, UR10e
//!   and UR16e.
//! - `ik`: the closed-form inverse for arms of the UR form.

mod dh;
mod ik;

use nalgebra::Vector3;

use crate::Pose;

pub use dh::{DhFormError, DhParams, MIN_LINK_M, UR_ALPHA_RAD};
pub use ik::{REACH_TOLERANCE_M, WRIST_SINGULAR_SIN};

/// Six joint angles, in radians, base joint first.
pub type Joints = [f64; 6];

/// Position limits per joint, in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub min_rad: Joints,
    pub max_rad: Joints,
}

impl JointLimits {
    /// What a UR controller allows by default: ±2π on every joint.
    pub fn ur_default() -> Self {
        JointLimits {
            min_rad: [-std::f64::consts::TAU; 6],
            max_rad: [std::f64::consts::TAU; 6],
        }
    }

    /// Whether every joint of `q` lies within its limits (bounds included);
    /// `false` for NaN.
    pub fn contains(&self, q: &Joints) -> bool {
        (0..6).all(|j| self.min_rad[j] <= q[j] && q[j] <= self.max_rad[j])
    }
}

impl Default for JointLimits {
    fn default() -> Self {
        JointLimits::ur_default()
    }
}

/// An arm: its DH parameters, joint limits and the tool on its flange.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmKinematics {
    pub dh: DhParams,
    pub limits: JointLimits,
    /// The tool frame in the flange frame.
    pub flange_from_tool: Pose,
}

/// Why the inverse kinematics found no configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IkError {
    /// No configuration of the arm reaches the pose, whatever the limits.
    #[error(
        "pose unreachable: {reason} (flange at [{:.4}, {:.4}, {:.4}] m in the arm's base frame)",
        .flange_in_base_m[0], .flange_in_base_m[1], .flange_in_base_m[2]
    )]
    Unreachable {
        reason: UnreachableReason,
        /// Where the flange was asked to be.
        flange_in_base_m: [f64; 3],
    },
    /// The arm reaches the pose, but every solution breaks a joint limit.
    #[error("every one of the {solutions} IK solutions lies outside the joint limits")]
    OutsideLimits {
        /// Solutions found before the limits were applied.
        solutions: usize,
    },
    /// The pose or the seed holds a NaN or an infinity.
    #[error("the {what} is not finite")]
    NonFinite {
        /// `"pose"` or `"seed"`.
        what: &'static str,
    },
    /// The DH parameters are not of the form the analytic solution needs.
    #[error("DH parameters unsupported by the analytic IK: {0}")]
    UnsupportedDh(#[from] DhFormError),
}

/// What puts a pose out of reach.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UnreachableReason {
    /// The wrist centre (the flange origin moved back by `d6` along the
    /// flange's z axis) is closer to the base's z axis than the shoulder
    /// offset `d2 + d3 + d4`, so no base angle puts it in the arm's plane.
    #[error(
        "the wrist centre is {wrist_radius_m:.4} m from the base axis, \
         less than the shoulder offset {shoulder_offset_m:.4} m"
    )]
    NearBaseAxis {
        wrist_radius_m: f64,
        shoulder_offset_m: f64,
    },
    /// On every branch, the shoulder-to-wrist distance is outside what the
    /// upper arm and forearm span; the branch that came closest is reported.
    #[error(
        "the elbow would have to span {distance_m:.4} m, but it spans \
         {min_m:.4} m to {max_m:.4} m"
    )]
    ElbowReach {
        distance_m: f64,
        min_m: f64,
        max_m: f64,
    },
}

impl ArmKinematics {
    pub fn new(dh: DhParams, limits: JointLimits, flange_from_tool: Pose) -> Self {
        ArmKinematics {
            dh,
            limits,
            flange_from_tool,
        }
    }

    /// The flange (DH frame 6, `tool0`) in the base frame.
    pub fn base_from_flange(&self, q: &Joints) -> Pose {
        (0..6).fold(Pose::identity(), |base_from_link, j| {
            base_from_link * self.dh.joint_transform(j, q[j])
        })
    }

    /// The tool in the base frame: `base_from_flange · flange_from_tool`.
    pub fn base_from_tool(&self, q: &Joints) -> Pose {
        self.base_from_flange(q) * self.flange_from_tool
    }

    /// `base_from_link[0]` = identity (base), `base_from_link[i]` = frame
    /// after joint i (DH frame i), `[6]` = flange.
    pub fn link_frames(&self, q: &Joints) -> [Pose; 7] {
        let mut base_from_link = [Pose::identity(); 7];
        for j in 0..6 {
            base_from_link[j + 1] = base_from_link[j] * self.dh.joint_transform(j, q[j]);
        }
        base_from_link
    }

    /// Inverse kinematics of the tool: [`ArmKinematics::ik_flange`] of
    /// `base_from_tool · flange_from_tool⁻¹`.
    ///
    /// # Errors
    /// As [`ArmKinematics::ik_flange`].
    pub fn ik_tool(
        &self,
        base_from_tool: &Pose,
        seed: Option<&Joints>,
    ) -> Result<Vec<Joints>, IkError> {
        self.ik_flange(&(base_from_tool * self.flange_from_tool.inverse()), seed)
    }

    /// For each joint, an upper bound on how far (m) any point of the arm
    /// beyond it, or any point within `extra_reach_m` of the flange origin,
    /// moves per radian of that joint: the largest distance from the
    /// joint's axis to such a point.
    ///
    /// The bound is the sum, over the links after the joint, of `|a|` and of
    /// `|d|` unless that `d` runs parallel to the joint's axis (it does
    /// while the twists in between are zero, as for joints 2 to 4), plus
    /// `extra_reach_m` (negative or NaN counts as 0). It covers the DH
    /// skeleton; add the largest radius of the swept geometry to
    /// `extra_reach_m` to cover the links' surfaces too.
    pub fn lever_arms_m(&self, extra_reach_m: f64) -> [f64; 6] {
        let extra_m = extra_reach_m.max(0.0);
        std::array::from_fn(|joint| {
            let mut parallel = true;
            let mut sum_m = extra_m;
            for link in joint..6 {
                sum_m += self.dh.a_m[link].abs();
                if !parallel {
                    sum_m += self.dh.d_m[link].abs();
                }
                parallel &= self.dh.alpha_rad[link].sin().abs() < 1e-12;
            }
            sum_m
        })
    }
}

/// The flange position of a pose, for error context.
fn position_m(pose: &Pose) -> [f64; 3] {
    let v: Vector3<f64> = pose.translation.vector;
    [v.x, v.y, v.z]
}

#[cfg(test)]
pub(crate) mod test_util {
    use super::*;

    /// Translation distance (m) and rotation angle (rad) between two poses,
    /// the angle computed without `acos`, which loses half the digits near 0.
    pub(crate) fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
        let dt = (a.translation.vector - b.translation.vector).norm();
        let dq = a.rotation.inverse() * b.rotation;
        let dr = 2.0 * dq.imag().norm().atan2(dq.scalar().abs());
        (dt, dr)
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{FRAC_PI_2, PI};

    use nalgebra::{Matrix3, Matrix4, Point3};
    use proptest::prelude::*;

    use super::test_util::pose_error;
    use super::*;

    fn ur5e() -> ArmKinematics {
        ArmKinematics::new(
            DhParams::ur5e(),
            JointLimits::ur_default(),
            Pose::translation(0.0, 0.0, 0.2),
        )
    }

    fn assert_pose(pose: &Pose, rotation: Matrix3<f64>, xyz_m: [f64; 3]) {
        let want = pose.to_homogeneous();
        let mut expected = Matrix4::identity();
        expected.fixed_view_mut::<3, 3>(0, 0).copy_from(&rotation);
        expected[(0, 3)] = xyz_m[0];
        expected[(1, 3)] = xyz_m[1];
        expected[(2, 3)] = xyz_m[2];
        assert!(
            (want - expected).abs().max() < 1e-12,
            "got {want}, expected {expected}"
        );
    }

    #[test]
    fn ur5e_zero_pose_is_the_published_one() {
        // All joints at 0: the arm lies along -x, the flange faces -y.
        let pose = ur5e().base_from_flange(&[0.0; 6]);
        #[rustfmt::skip]
        let rotation = Matrix3::new(
            1.0, 0.0, 0.0,
            0.0, 0.0, -1.0,
            0.0, 1.0, 0.0,
        );
        assert_pose(
            &pose,
            rotation,
            [-(0.425 + 0.3922), -(0.1333 + 0.0996), 0.1625 - 0.0997],
        );
    }

    #[test]
    fn ur5e_upright_and_turned_poses() {
        // Shoulder and wrist 1 at -90 degrees: the arm stands up, the
        // flange faces -y with its x axis along -x.
        let kin = ur5e();
        let pose = kin.base_from_flange(&[0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0]);
        #[rustfmt::skip]
        let rotation = Matrix3::new(
            -1.0, 0.0, 0.0,
            0.0, 0.0, -1.0,
            0.0, -1.0, 0.0,
        );
        assert_pose(
            &pose,
            rotation,
            [0.0, -(0.1333 + 0.0996), 0.1625 + 0.425 + 0.3922 + 0.0997],
        );
        // Base at +90 degrees turns the zero pose about z: -x becomes -y.
        let pose = kin.base_from_flange(&[FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0]);
        #[rustfmt::skip]
        let rotation = Matrix3::new(
            0.0, -1.0, 0.0,
            1.0, 0.0, 0.0,
            0.0, 0.0, 1.0,
        ) * Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
        assert_pose(
            &pose,
            rotation,
            [0.1333 + 0.0996, -(0.425 + 0.3922), 0.1625 - 0.0997],
        );
        // Wrist 2 at +90 degrees: the flange's z axis turns from -y to -x
        // (about wrist 2's axis, which points down at the zero pose).
        let pose = kin.base_from_flange(&[0.0, 0.0, 0.0, 0.0, FRAC_PI_2, 0.0]);
        let z = pose.rotation * Vector3::z();
        assert!((z - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12, "{z}");
        let p = pose.translation.vector;
        let want = Vector3::new(-(0.425 + 0.3922) - 0.0996, -0.1333, 0.1625 - 0.0997);
        assert!((p - want).norm() < 1e-12, "{p}");
    }

    #[test]
    fn link_frames_chain_to_the_flange_and_the_tool() {
        let kin = ur5e();
        let q = [0.3, -1.2, 0.8, -0.4, 1.9, -2.7];
        let frames = kin.link_frames(&q);
        assert_eq!(frames[0], Pose::identity());
        assert_eq!(frames[1], kin.dh.joint_transform(0, q[0]));
        let (dt, dr) = pose_error(&frames[6], &kin.base_from_flange(&q));
        assert!(dt < 1e-15 && dr < 1e-15);
        // The shoulder frame sits d1 above the base.
        let o1 = frames[1] * Point3::origin();
        assert!((o1.coords - Vector3::new(0.0, 0.0, 0.1625)).norm() < 1e-15);
        let tool = kin.base_from_tool(&q);
        let (dt, dr) = pose_error(&tool, &(frames[6] * Pose::translation(0.0, 0.0, 0.2)));
        assert!(dt < 1e-15 && dr < 1e-15);
    }

    #[test]
    fn limits_contain_their_bounds_and_not_nan() {
        let limits = JointLimits::ur_default();
        assert!(limits.contains(&[2.0 * PI, -2.0 * PI, 0.0, 1.0, -1.0, 3.0]));
        assert!(!limits.contains(&[2.0 * PI + 1e-9, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert!(!limits.contains(&[0.0, 0.0, 0.0, 0.0, 0.0, f64::NAN]));
        assert_eq!(JointLimits::default(), limits);
    }

    #[test]
    fn ur5e_lever_arms() {
        let (a2, a3, d4, d5, d6) = (0.425, 0.3922, 0.1333, 0.0997, 0.0996);
        let got = ur5e().lever_arms_m(0.3);
        let want = [
            a2 + a3 + d4 + d5 + d6 + 0.3,
            a2 + a3 + d5 + d6 + 0.3,
            a3 + d5 + d6 + 0.3,
            d5 + d6 + 0.3,
            d6 + 0.3,
            0.3,
        ];
        for j in 0..6 {
            assert!((got[j] - want[j]).abs() < 1e-15, "joint {j}: {got:?}");
        }
        assert_eq!(ur5e().lever_arms_m(f64::NAN)[5], 0.0);
        assert_eq!(ur5e().lever_arms_m(-1.0)[5], 0.0);
    }

    fn joints() -> impl Strategy<Value = Joints> {
        prop::array::uniform6(-2.0 * PI..2.0 * PI)
    }

    proptest! {
        /// Turning joint j by a small angle moves every frame beyond it,
        /// and every point within the extra reach of the flange, by at most
        /// the lever arm times the angle.
        #[test]
        fn lever_arms_bound_motion(
            q in joints(),
            joint in 0usize..6,
            delta in -1e-3f64..1e-3,
            dir in prop::array::uniform3(-1.0f64..1.0),
        ) {
            let kin = ArmKinematics::new(
                DhParams::ur16e(),
                JointLimits::ur_default(),
                Pose::identity(),
            );
            let extra_m = 0.25;
            let levers = kin.lever_arms_m(extra_m);
            let mut moved = q;
            moved[joint] += delta;
            let before = kin.link_frames(&q);
            let after = kin.link_frames(&moved);
            let dir = Vector3::from(dir);
            let offset = if dir.norm() > 1e-6 { dir.normalize() * extra_m } else { Vector3::zeros() };
            let bound = levers[joint] * delta.abs() * (1.0 + 1e-9) + 1e-15;
            for link in joint + 1..7 {
                let shift = (after[link].translation.vector - before[link].translation.vector).norm();
                prop_assert!(shift <= bound, "link {link}: {shift} > {bound}");
            }
            let tip = |f: &Pose| f * Point3::from(offset);
            let shift = (tip(&after[6]) - tip(&before[6])).norm();
            prop_assert!(shift <= bound, "tip: {shift} > {bound}");
        }
    }
}
