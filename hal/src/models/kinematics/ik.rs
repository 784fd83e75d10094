//! The closed-form inverse kinematics of arms of the UR form.
//!
//! With `p` the flange position and `n, o, a` its x, y, z axes in the base
//! frame, and `z1 = (sin q1, -cos q1, 0)` the common direction of joints 2,
//! 3 and 4:
//! 1. **Shoulder (q1)**: the wrist centre `p5 = p - d6·a` lies at height
//!    `d4' = d2 + d3 + d4` along `z1`, so `r·sin(q1 - ψ) = d4'` with `(r, ψ)`
//!    the polar coordinates of `p5` in the base's xy plane: two solutions,
//!    none when `r < |d4'|`.
//! 2. **Wrist 2 (q5)**: `z1` seen from the flange is
//!    `(sin q5 cos q6, -sin q5 sin q6, cos q5)`, so
//!    `q5 = atan2(±√((n·z1)² + (o·z1)²), a·z1)` (two solutions; `atan2`
//!    keeps full precision near `q5 = 0`, where `acos` would lose half).
//! 3. **Wrist 3 (q6)**: `atan2(-(o·z1)/sin q5, (n·z1)/sin q5)`. At the wrist
//!    singularity (`|sin q5| <` [`WRIST_SINGULAR_SIN`]) wrist 3 is parallel
//!    to joints 2 to 4, and the four share the planar motion: q6 is the
//!    seed's, q5 is 0 or π, and there is one wrist branch instead of two.
//!    Near it, q6 is defined by the pose but lost in rounding (its error
//!    grows like `1e-16 / |sin q5|`); harmless, as q4 absorbs it, except
//!    that it moves the wrist centre by `d5` times that error, which can
//!    push a stretched elbow out of reach.
//! 4. **Elbow (q2, q3, q4)**: `A1⁻¹ · T · A6⁻¹ · A5⁻¹ = A2 · A3 · A4` is a
//!    planar two-link problem for the origin of frame 4 plus the sum
//!    `q2 + q3 + q4` from its rotation: `cos q3` from the law of cosines
//!    (two solutions, none when the distance is out of the arms' span),
//!    then `q2` and `q4`.
//!
//!    If the elbow cannot close with that q6 at or near the singularity,
//!    the q6 nearest to it that puts frame 4 on the edge of the elbow's
//!    span is taken instead, provided the flange turns by at most
//!    `π · WRIST_SINGULAR_SIN` with it.
//!
//! Clamping: a distance up to [`REACH_TOLERANCE_M`] beyond what the arm
//! spans (in steps 1 and 4) is rounding, not unreachability; the clamped
//! solution misses the pose by at most that much.

use nalgebra::{Matrix3, Vector3};

use super::{ArmKinematics, IkError, JointLimits, Joints, UnreachableReason, position_m};
use crate::Pose;
use crate::types::math;

/// How far (m) a pose may lie beyond the arm's span in the shoulder or
/// elbow equations and still be solved, by clamping, as rounding error.
pub const REACH_TOLERANCE_M: f64 = 1e-10;

/// Below this `|sin q5|` the wrist is singular: q6 is kept at the seed's
/// value. The flange rotation error this choice adds is at most
/// `π · WRIST_SINGULAR_SIN` radians.
pub const WRIST_SINGULAR_SIN: f64 = 1e-10;

/// Solutions closer than this (rad, every joint) are one solution.
const SAME_SOLUTION_RAD: f64 = 1e-9;

impl ArmKinematics {
    /// All analytic IK solutions for the flange pose, nearest the seed
    /// first.
    ///
    /// - Up to 8 solutions (shoulder × wrist × elbow branches); a shoulder
    ///   branch whose wrist is singular has one wrist branch, not two, and
    ///   coinciding branches are returned once.
    /// - Each joint is moved by whole turns into its limits, to the
    ///   representative nearest the seed's value; a solution with a joint
    ///   that has no representative within the limits is dropped. So with
    ///   ±2π limits every branch appears exactly once.
    /// - Order: by the largest single-joint difference from the seed
    ///   (max-abs, which tracks move time when joints share a speed), ties
    ///   by the Euclidean distance. No seed means all zeros.
    /// - At the wrist singularity (`|sin q5|` below [`WRIST_SINGULAR_SIN`])
    ///   q6 (wrist 3) keeps the seed's value and the other joints are solved
    ///   for it; if the elbow cannot reach with it, q6 is the value nearest
    ///   the seed's with which it can.
    ///
    /// Every solution returned reproduces the pose to within about 1e-10 m
    /// and 1e-10 rad (see [`REACH_TOLERANCE_M`]).
    ///
    /// # Errors
    /// - [`IkError::Unreachable`]: no configuration reaches the pose.
    /// - [`IkError::OutsideLimits`]: some do, none within the joint limits.
    /// - [`IkError::NonFinite`]: the pose or the seed holds NaN or infinity.
    /// - [`IkError::UnsupportedDh`]: the DH parameters are not of the UR
    ///   form ([`super::DhParams::check_ur_form`]).
    pub fn ik_flange(
        &self,
        base_from_flange: &Pose,
        seed: Option<&Joints>,
    ) -> Result<Vec<Joints>, IkError> {
        self.dh.check_ur_form()?;
        let pose_values = base_from_flange
            .translation
            .vector
            .iter()
            .chain(base_from_flange.rotation.coords.iter());
        if pose_values.into_iter().any(|v| !v.is_finite()) {
            return Err(IkError::NonFinite { what: "pose" });
        }
        let seed = seed.copied().unwrap_or([0.0; 6]);
        if seed.iter().any(|v| !v.is_finite()) {
            return Err(IkError::NonFinite { what: "seed" });
        }

        let raw =
            solve(self, base_from_flange, seed[5]).map_err(|reason| IkError::Unreachable {
                reason,
                flange_in_base_m: position_m(base_from_flange),
            })?;
        // Coinciding branches (a stretched elbow, a shoulder on the edge of
        // its reach) are one solution, up to whole turns.
        let mut distinct: Vec<Joints> = Vec::with_capacity(raw.len());
        for q in raw {
            let same = |s: &Joints| (0..6).all(|j| angle_between(s[j], q[j]) < SAME_SOLUTION_RAD);
            if !distinct.iter().any(same) {
                distinct.push(q);
            }
        }
        let mut solutions: Vec<Joints> = distinct
            .iter()
            .filter_map(|q| wrap_into_limits(q, &self.limits, &seed))
            .collect();
        if solutions.is_empty() {
            return Err(IkError::OutsideLimits {
                solutions: distinct.len(),
            });
        }
        let key = |q: &Joints| (max_abs_difference(q, &seed), squared_distance(q, &seed));
        solutions.sort_by(|a, b| {
            let (ka, kb) = (key(a), key(b));
            ka.0.total_cmp(&kb.0)
                .then(ka.1.total_cmp(&kb.1))
                .then_with(|| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal))
        });
        Ok(solutions)
    }
}

/// Every branch's solution, each angle in `(-3π, 3π]` (not yet wrapped),
/// or why there is none.
fn solve(
    kin: &ArmKinematics,
    base_from_flange: &Pose,
    seed_q6: f64,
) -> Result<Vec<Joints>, UnreachableReason> {
    let dh = &kin.dh;
    let d4 = dh.shoulder_offset_m();
    let rotation: Matrix3<f64> = base_from_flange.rotation.to_rotation_matrix().into_inner();
    let (n, o, a) = (
        rotation.column(0).into_owned(),
        rotation.column(1).into_owned(),
        rotation.column(2).into_owned(),
    );

    // 1. Shoulder.
    let wrist: Vector3<f64> = base_from_flange.translation.vector - dh.d_m[5] * a;
    let radius = math::hypot(wrist.x, wrist.y);
    if radius < d4.abs() - REACH_TOLERANCE_M {
        return Err(UnreachableReason::NearBaseAxis {
            wrist_radius_m: radius,
            shoulder_offset_m: d4.abs(),
        });
    }
    let psi = math::atan2(wrist.y, wrist.x);
    let along = ((radius - d4.abs()).max(0.0) * (radius + d4.abs())).sqrt();

    let elbow = Elbow::new(dh.a_m[1], dh.a_m[2]);
    // The elbow distance of the branch that came closest to the span.
    let mut closest: Option<(f64, f64)> = None;
    let mut solutions = Vec::with_capacity(8);
    for q1 in [psi + math::atan2(d4, along), psi + math::atan2(d4, -along)] {
        let (s1, c1) = math::sin_cos(q1);
        let z1 = Vector3::new(s1, -c1, 0.0);
        let (nz, oz, az) = (n.dot(&z1), o.dot(&z1), a.dot(&z1));

        // 2 and 3. Wrist.
        let sin_q5 = math::hypot(nz, oz);
        let singular = sin_q5 < WRIST_SINGULAR_SIN;
        let wrist = |s5: f64| {
            (
                math::atan2(s5, az),
                math::atan2(-oz * s5.signum(), nz * s5.signum()),
            )
        };
        let wrists = if singular {
            [(math::atan2(0.0, az), seed_q6); 2]
        } else {
            [wrist(sin_q5), wrist(-sin_q5)]
        };

        for &(q5, q6) in &wrists[..if singular { 1 } else { 2 }] {
            // 4. Elbow, on frame 4 in frame 1.
            let frame4 = |q6: f64| {
                dh.joint_transform(0, q1).inverse()
                    * base_from_flange
                    * dh.joint_transform(5, q6).inverse()
                    * dh.joint_transform(4, q5).inverse()
            };
            let mut q6 = q6;
            let mut link1_from_link4 = frame4(q6);
            let mut miss_m = elbow.miss_m(&link1_from_link4);
            if miss_m > REACH_TOLERANCE_M {
                // Near the singularity, q6 moves the wrist centre but
                // hardly the flange: take the nearest q6 that closes the
                // elbow, if the flange turns by less than the singular
                // tolerance with it.
                let distance = elbow.distance_m(&link1_from_link4);
                let retry = elbow
                    .closing_q6(dh, q1, base_from_flange, q6, distance)
                    .filter(|&v| sin_q5 * angle_between(v, q6) <= WRIST_SINGULAR_ERROR_RAD);
                if let Some(v) = retry {
                    let frame = frame4(v);
                    let miss = elbow.miss_m(&frame);
                    if miss < miss_m {
                        (q6, link1_from_link4, miss_m) = (v, frame, miss);
                    }
                }
            }
            if miss_m > REACH_TOLERANCE_M {
                let distance = elbow.distance_m(&link1_from_link4);
                if closest.is_none_or(|(m, _)| miss_m < m) {
                    closest = Some((miss_m, distance));
                }
                continue;
            }
            let r14 = link1_from_link4.rotation.to_rotation_matrix().into_inner();
            let q234 = math::atan2(r14[(1, 0)], r14[(0, 0)]);
            for (q2, q3) in elbow.solve(&link1_from_link4) {
                solutions.push([q1, q2, q3, q234 - q2 - q3, q5, q6]);
            }
        }
    }
    match closest {
        // Every branch failed at the elbow.
        Some((_, distance_m)) if solutions.is_empty() => Err(UnreachableReason::ElbowReach {
            distance_m,
            min_m: elbow.span_min_m,
            max_m: elbow.span_max_m,
        }),
        _ => Ok(solutions),
    }
}

/// The largest flange rotation (rad) a singular or near-singular wrist
/// solution may add by its choice of q6.
const WRIST_SINGULAR_ERROR_RAD: f64 = std::f64::consts::PI * WRIST_SINGULAR_SIN;

/// `|a - b|` as an angle, in `[0, π]`.
fn angle_between(a: f64, b: f64) -> f64 {
    let (s, c) = math::sin_cos(a - b);
    math::atan2(s, c).abs()
}

/// The planar two-link arm of joints 2 and 3 (upper arm `a2`, forearm
/// `a3`), reaching for the origin of frame 4 in frame 1.
struct Elbow {
    a2: f64,
    a3: f64,
    span_min_m: f64,
    span_max_m: f64,
}

impl Elbow {
    fn new(a2: f64, a3: f64) -> Self {
        Elbow {
            a2,
            a3,
            span_min_m: (a2.abs() - a3.abs()).abs(),
            span_max_m: a2.abs() + a3.abs(),
        }
    }

    fn distance_m(&self, link1_from_link4: &Pose) -> f64 {
        let v = link1_from_link4.translation.vector;
        math::hypot(v.x, v.y)
    }

    /// How far (m) the target lies outside the span; negative inside.
    fn miss_m(&self, link1_from_link4: &Pose) -> f64 {
        let distance = self.distance_m(link1_from_link4);
        (distance - self.span_max_m).max(self.span_min_m - distance)
    }

    /// The two `(q2, q3)` reaching the target (one twice when stretched
    /// or folded), clamped onto the span.
    fn solve(&self, link1_from_link4: &Pose) -> [(f64, f64); 2] {
        let (a2, a3) = (self.a2, self.a3);
        let v = link1_from_link4.translation.vector;
        let distance = math::hypot(v.x, v.y);
        let cos_q3 = ((distance * distance - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)).clamp(-1.0, 1.0);
        let sin_q3 = ((1.0 - cos_q3) * (1.0 + cos_q3)).sqrt();
        [sin_q3, -sin_q3].map(|s3| {
            let q3 = math::atan2(s3, cos_q3);
            (
                math::atan2(v.y, v.x) - math::atan2(a3 * s3, a2 + a3 * cos_q3),
                q3,
            )
        })
    }

    /// The q6 nearest `q6` that puts the origin of frame 4 (now at
    /// `distance_m` from the shoulder) on the edge of the span it misses,
    /// or `None` if no q6 does.
    ///
    /// In frame 1 that origin is `w + d5 · (sin q6 · n + cos q6 · o)`
    /// (projected on the arm's plane), with `w` the wrist centre and `n`,
    /// `o` the flange's x and y axes: a circle of radius `d5`, traversed
    /// as q6 turns.
    fn closing_q6(
        &self,
        dh: &super::DhParams,
        q1: f64,
        base_from_flange: &Pose,
        q6: f64,
        distance_m: f64,
    ) -> Option<f64> {
        let link1_from_flange = dh.joint_transform(0, q1).inverse() * base_from_flange;
        let r = link1_from_flange.rotation.to_rotation_matrix().into_inner();
        let w = link1_from_flange.translation.vector - dh.d_m[5] * r.column(2);
        let d5 = dh.d_m[4];
        let target = if distance_m > self.span_max_m {
            self.span_max_m
        } else {
            self.span_min_m
        };
        // |w + d5·u|² = target², with w·u = ρ·cos(q6 - β).
        let (wx, wy) = (w.x, w.y);
        let wn = wx * r[(0, 0)] + wy * r[(1, 0)];
        let wo = wx * r[(0, 1)] + wy * r[(1, 1)];
        let rho = math::hypot(wn, wo);
        if d5.abs() < f64::EPSILON || rho < f64::EPSILON {
            return None;
        }
        let k = (target * target - wx * wx - wy * wy - d5 * d5) / (2.0 * d5);
        if k.abs() > rho + REACH_TOLERANCE_M {
            return None;
        }
        let beta = math::atan2(wn, wo);
        let offset = math::acos((k / rho).clamp(-1.0, 1.0));
        [beta + offset, beta - offset]
            .into_iter()
            .min_by(|x, y| angle_between(*x, q6).total_cmp(&angle_between(*y, q6)))
    }
}

/// The elbow joint's index: at ±π (and every odd multiple) the forearm
/// folds back through the upper arm, so no motion crosses it.
const ELBOW: usize = 2;

/// `q` with each joint moved by whole turns to the representative within
/// the limits nearest the seed's value; `None` if a joint has none. The
/// elbow keeps to the seed's side of its fold: its representative lies
/// between the same odd multiples of π as the seed's elbow when the limits
/// allow one there (the one nearest the seed could lie across the fold,
/// where no path from the seed leads), else the nearest as for the others.
pub(crate) fn wrap_into_limits(q: &Joints, limits: &JointLimits, seed: &Joints) -> Option<Joints> {
    let mut out = [0.0; 6];
    for j in 0..6 {
        let (lo, hi) = (limits.min_rad[j], limits.max_rad[j]);
        if j == ELBOW {
            // Band k holds ((2k-1)π, (2k+1)π].
            let band = |v: f64| (v / std::f64::consts::TAU).round();
            let v = q[j] + (band(seed[j]) - band(q[j])) * std::f64::consts::TAU;
            if lo <= v && v <= hi {
                out[j] = v;
                continue;
            }
        }
        // The nearest in-limit value to the seed is the nearest to the
        // seed clamped into the limits.
        let target = seed[j].max(lo).min(hi);
        let turns = ((target - q[j]) / std::f64::consts::TAU).round();
        let mut v = q[j] + turns * std::f64::consts::TAU;
        if v > hi {
            v -= std::f64::consts::TAU;
        } else if v < lo {
            v += std::f64::consts::TAU;
        }
        if !(lo <= v && v <= hi) {
            return None;
        }
        out[j] = v;
    }
    Some(out)
}

fn max_abs_difference(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn squared_distance(a: &Joints, b: &Joints) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[cfg(test)]
#[path = "ik_tests.rs"]
mod tests;
