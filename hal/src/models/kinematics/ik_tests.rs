//! Tests of the analytic inverse kinematics.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use proptest::prelude::*;

use super::super::test_util::pose_error;
use super::super::{DhFormError, DhParams};
use super::*;

const TOL: f64 = 1e-9;

fn arm(dh: DhParams) -> ArmKinematics {
    ArmKinematics::new(dh, JointLimits::ur_default(), Pose::identity())
}

fn assert_reaches(kin: &ArmKinematics, solutions: &[Joints], target: &Pose) {
    for q in solutions {
        let (dt, dr) = pose_error(&kin.base_from_flange(q), target);
        assert!(dt < TOL && dr < TOL, "{q:?} misses by {dt} m, {dr} rad");
        assert!(kin.limits.contains(q), "{q:?} outside the limits");
    }
}

/// `a - b` wrapped into `(-π, π]`.
fn angle_difference(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    if d > PI { d - TAU } else { d }
}

fn same_modulo_turns(a: &Joints, b: &Joints, tol: f64) -> bool {
    (0..6).all(|j| angle_difference(a[j], b[j]).abs() < tol)
}

/// A configuration whose pose has eight solutions on every model.
const GENERIC: Joints = [0.3, -1.2, 1.6, -1.4, 1.2, 0.5];

#[test]
fn a_generic_pose_has_eight_distinct_solutions_one_of_them_the_original() {
    for dh in [
        DhParams::ur3e(),
        DhParams::ur5e(),
        DhParams::ur10e(),
        DhParams::ur16e(),
    ] {
        let kin = arm(dh);
        let target = kin.base_from_flange(&GENERIC);
        let Ok(solutions) = kin.ik_flange(&target, None) else {
            panic!("reachable")
        };
        assert_eq!(solutions.len(), 8);
        assert_reaches(&kin, &solutions, &target);
        for (i, a) in solutions.iter().enumerate() {
            for b in &solutions[i + 1..] {
                assert!(max_abs_difference(a, b) > 1e-3, "{a:?} ~ {b:?}");
            }
        }
        // Every angle of GENERIC is within π of the zero seed, so the
        // original comes back unchanged.
        assert!(
            solutions
                .iter()
                .any(|q| max_abs_difference(q, &GENERIC) < 1e-9)
        );
    }
}

#[test]
fn solutions_come_nearest_the_seed_first() {
    let kin = arm(DhParams::ur5e());
    let target = kin.base_from_flange(&GENERIC);
    let Ok(all) = kin.ik_flange(&target, None) else {
        panic!("reachable")
    };
    let zeros = [0.0; 6];
    let keys: Vec<f64> = all.iter().map(|q| max_abs_difference(q, &zeros)).collect();
    assert!(keys.windows(2).all(|w| w[0] <= w[1]), "{keys:?}");
    for seed in &all {
        let Ok(sorted) = kin.ik_flange(&target, Some(seed)) else {
            panic!("reachable")
        };
        assert_eq!(sorted.len(), 8);
        assert!(max_abs_difference(&sorted[0], seed) < 1e-9);
        let keys: Vec<f64> = sorted.iter().map(|q| max_abs_difference(q, seed)).collect();
        assert!(keys.windows(2).all(|w| w[0] <= w[1]), "{keys:?}");
    }
}

#[test]
fn each_joint_takes_the_turn_nearest_the_seed() {
    let kin = arm(DhParams::ur5e());
    let q = [-2.0, -1.2, 1.6, -1.4, 1.2, 0.5];
    let target = kin.base_from_flange(&q);
    let seed = [-2.0 + TAU, -1.2, 1.6, -1.4 + TAU, 1.2, 0.5 - TAU];
    let Ok(solutions) = kin.ik_flange(&target, Some(&seed)) else {
        panic!("reachable")
    };
    assert!(
        max_abs_difference(&solutions[0], &seed) < 1e-9,
        "{:?}",
        solutions[0]
    );
    // One representative per branch, never two turns of one.
    assert_eq!(solutions.len(), 8);
    assert_reaches(&kin, &solutions, &target);
}

#[test]
fn at_the_wrist_singularity_wrist_3_keeps_the_seed() {
    let kin = arm(DhParams::ur5e());
    for q5 in [0.0, PI, -PI, 1e-13] {
        let q = [0.4, -1.0, 1.2, 0.3, q5, 0.7];
        let target = kin.base_from_flange(&q);
        for seed_q6 in [0.7, 1.5, -3.0] {
            let seed = [0.0, 0.0, 0.0, 0.0, 0.0, seed_q6];
            let Ok(solutions) = kin.ik_flange(&target, Some(&seed)) else {
                panic!("reachable with q6 = {seed_q6}")
            };
            // The singularity is the branch's: on the other shoulder
            // branch the wrist is regular, with two wrist solutions.
            let singular: Vec<&Joints> = solutions
                .iter()
                .filter(|s| s[4].sin().abs() < 1e-9)
                .collect();
            assert!(!singular.is_empty() && singular.len() <= 2, "{solutions:?}");
            assert!(singular.iter().all(|s| s[5] == seed_q6), "{solutions:?}");
            assert!(solutions.len() <= 6, "{solutions:?}");
            assert_reaches(&kin, &solutions, &target);
            if seed_q6 == 0.7 {
                assert!(solutions.iter().any(|s| same_modulo_turns(s, &q, 1e-9)));
            }
        }
    }
}

#[test]
fn a_singular_wrist_on_a_stretched_arm_takes_a_q6_that_closes_the_elbow() {
    // Arm stretched out, wrist singular, wrist 1 along the arm: q6 swings
    // the wrist centre on a circle of radius d5 that touches the elbow's
    // reach at q6 = 0.7. With wrist 1 pointing out (q4 = π/2) the circle
    // lies inside the reach and the seed's q6 is kept; pointing in
    // (q4 = -π/2) it lies outside, and only q6 = 0.7 closes the elbow.
    let kin = arm(DhParams::ur5e());
    for (q4, kept) in [(FRAC_PI_2, true), (-FRAC_PI_2, false)] {
        let q = [0.4, -0.6, 0.0, q4, 0.0, 0.7];
        let target = kin.base_from_flange(&q);
        for seed_q6 in [0.7 - 2.0, 0.7 - 1.0, 0.7 + 1.0, 0.7 + 2.0] {
            let seed = [0.0, 0.0, 0.0, 0.0, 0.0, seed_q6];
            let Ok(solutions) = kin.ik_flange(&target, Some(&seed)) else {
                panic!("reachable with q6 = {seed_q6}")
            };
            assert_reaches(&kin, &solutions, &target);
            let singular: Vec<&Joints> = solutions
                .iter()
                .filter(|s| s[4].sin().abs() < 1e-9)
                .collect();
            assert!(!singular.is_empty());
            for s in singular {
                if kept {
                    assert_eq!(s[5], seed_q6);
                } else {
                    assert!(angle_difference(s[5], 0.7).abs() < 1e-6, "{s:?}");
                }
            }
        }
    }
}

/// Regressions: stretched arms with (nearly) singular wrists, where the
/// rounding in q6 once pushed the elbow out of reach.
#[test]
fn stretched_arms_with_nearly_singular_wrists() {
    let cases = [
        (
            DhParams::ur3e(),
            [
                0.0,
                0.0,
                0.0,
                6.0440280340805685,
                -1.0984391005534886e-9,
                0.0,
            ],
        ),
        (
            DhParams::ur16e(),
            [
                0.0,
                0.0,
                0.0,
                5.257421667673994,
                -2.971701854189115e-10,
                0.0,
            ],
        ),
        (
            DhParams::ur3e(),
            [
                0.0,
                0.0,
                0.0,
                -2.160003380330189,
                -3.1415926535897776,
                0.5442515929578134,
            ],
        ),
    ];
    for (dh, q) in cases {
        let kin = arm(dh);
        let target = kin.base_from_flange(&q);
        let Ok(solutions) = kin.ik_flange(&target, None) else {
            panic!("{q:?} reachable")
        };
        assert_reaches(&kin, &solutions, &target);
    }
}

#[test]
fn near_the_wrist_singularity_the_pose_is_still_reproduced() {
    let kin = arm(DhParams::ur5e());
    for q5 in [1e-9, -1e-8, 1e-6, PI - 1e-9] {
        let q = [0.4, -1.0, 1.2, 0.3, q5, 0.7];
        let target = kin.base_from_flange(&q);
        let Ok(solutions) = kin.ik_flange(&target, Some(&q)) else {
            panic!("reachable")
        };
        assert_eq!(solutions.len(), 8);
        assert_reaches(&kin, &solutions, &target);
    }
}

#[test]
fn a_stretched_or_folded_elbow_is_solved() {
    let kin = arm(DhParams::ur5e());
    for q3 in [0.0, PI] {
        let q = [0.4, -1.0, q3, 0.3, 1.0, 0.7];
        let target = kin.base_from_flange(&q);
        let Ok(solutions) = kin.ik_flange(&target, Some(&q)) else {
            panic!("reachable")
        };
        assert_reaches(&kin, &solutions, &target);
        assert!(
            same_modulo_turns(&solutions[0], &q, 1e-6),
            "{:?}",
            solutions[0]
        );
    }
}

#[test]
fn unreachable_poses_say_why() {
    let kin = arm(DhParams::ur5e());
    let far = Pose::translation(2.0, 0.0, 0.5);
    match kin.ik_flange(&far, None) {
        Err(
            e @ IkError::Unreachable {
                reason:
                    UnreachableReason::ElbowReach {
                        distance_m, max_m, ..
                    },
                ..
            },
        ) => {
            assert!(distance_m > max_m);
            assert!((max_m - 0.8172).abs() < 1e-12);
            let text = e.to_string();
            assert!(
                text.starts_with("pose unreachable: the elbow would have to span"),
                "{text}"
            );
            assert!(
                text.ends_with("(flange at [2.0000, 0.0000, 0.5000] m in the arm's base frame)"),
                "{text}"
            );
        }
        other => panic!("expected ElbowReach, got {other:?}"),
    }
    // The flange on the base axis, pointing up: the wrist centre is on
    // the axis, closer than the shoulder offset.
    let on_axis = Pose::translation(0.0, 0.0, 0.5);
    assert_eq!(
        kin.ik_flange(&on_axis, None),
        Err(IkError::Unreachable {
            reason: UnreachableReason::NearBaseAxis {
                wrist_radius_m: 0.0,
                shoulder_offset_m: 0.1333,
            },
            flange_in_base_m: [0.0, 0.0, 0.5],
        })
    );
}

#[test]
fn limits_filter_solutions() {
    let mut kin = arm(DhParams::ur5e());
    let target = kin.base_from_flange(&GENERIC);
    // Elbow up only: q3 in [0, π].
    kin.limits.min_rad[2] = 0.0;
    kin.limits.max_rad[2] = PI;
    let Ok(solutions) = kin.ik_flange(&target, None) else {
        panic!("reachable")
    };
    assert_eq!(solutions.len(), 4);
    assert!(solutions.iter().all(|q| (0.0..=PI).contains(&q[2])));
    assert_reaches(&kin, &solutions, &target);
    // Limits narrower than any solution.
    kin.limits = JointLimits {
        min_rad: [0.0; 6],
        max_rad: [1e-6; 6],
    };
    assert_eq!(
        kin.ik_flange(&target, None),
        Err(IkError::OutsideLimits { solutions: 8 })
    );
    // Inverted limits contain nothing, and make nothing panic.
    kin.limits = JointLimits {
        min_rad: [1.0; 6],
        max_rad: [-1.0; 6],
    };
    assert!(matches!(
        kin.ik_flange(&target, None),
        Err(IkError::OutsideLimits { .. })
    ));
}

#[test]
fn bad_inputs_are_errors() {
    let kin = arm(DhParams::ur5e());
    let target = kin.base_from_flange(&GENERIC);
    let nan = Pose::translation(f64::NAN, 0.0, 0.0);
    assert_eq!(
        kin.ik_flange(&nan, None),
        Err(IkError::NonFinite { what: "pose" })
    );
    let seed = [0.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        kin.ik_flange(&target, Some(&seed)),
        Err(IkError::NonFinite { what: "seed" })
    );
    let mut odd = DhParams::ur5e();
    odd.alpha_rad[1] = 0.1;
    assert!(matches!(
        arm(odd).ik_flange(&target, None),
        Err(IkError::UnsupportedDh(DhFormError::Twist { joint: 1, .. }))
    ));
}

#[test]
fn tool_ik_undoes_the_tool_offset() {
    let kin = ArmKinematics::new(
        DhParams::ur5e(),
        JointLimits::ur_default(),
        crate::pose_from_xyz_rpy([0.01, -0.02, 0.2], 0.1, -0.4, 0.3),
    );
    let target = kin.base_from_tool(&GENERIC);
    let Ok(solutions) = kin.ik_tool(&target, None) else {
        panic!("reachable")
    };
    assert_eq!(solutions.len(), 8);
    for q in &solutions {
        let (dt, dr) = pose_error(&kin.base_from_tool(q), &target);
        assert!(dt < TOL && dr < TOL);
    }
}

#[test]
fn displaced_d2_and_d3_join_the_shoulder_offset() {
    let mut dh = DhParams::ur5e();
    dh.d_m[1] = 0.02;
    dh.d_m[2] = -0.05;
    let kin = arm(dh);
    let target = kin.base_from_flange(&GENERIC);
    let Ok(solutions) = kin.ik_flange(&target, None) else {
        panic!("reachable")
    };
    assert_eq!(solutions.len(), 8);
    assert_reaches(&kin, &solutions, &target);
}

#[test]
fn wrapping_picks_the_nearest_turn_within_the_limits() {
    let limits = JointLimits::ur_default();
    let q = [3.0, -3.0, 0.5, 9.0, -9.0, 2.0];
    let Some(w) = wrap_into_limits(&q, &limits, &[0.0; 6]) else {
        panic!("fits")
    };
    let want = [3.0, -3.0, 0.5, 9.0 - TAU, -9.0 + TAU, 2.0];
    assert!(max_abs_difference(&w, &want) < 1e-12, "{w:?}");
    let Some(w) = wrap_into_limits(&q, &limits, &[6.0, -6.0, 6.0, 6.0, 6.0, -6.0]) else {
        panic!("fits")
    };
    let want = [3.0, -3.0, 0.5, 9.0 - TAU, -9.0 + 2.0 * TAU, 2.0 - TAU];
    assert!(max_abs_difference(&w, &want) < 1e-12, "{w:?}");
    // A seed beyond the limits: the in-limit turn nearest to it.
    let Some(w) = wrap_into_limits(&[-0.5; 6], &limits, &[100.0; 6]) else {
        panic!("fits")
    };
    assert!(w.iter().all(|v| (v - (TAU - 0.5)).abs() < 1e-12), "{w:?}");
    // Narrow limits: one turn or none.
    let narrow = JointLimits {
        min_rad: [-1.0; 6],
        max_rad: [1.0; 6],
    };
    assert!(wrap_into_limits(&[0.5 + TAU; 6], &narrow, &[0.0; 6]).is_some());
    assert!(wrap_into_limits(&[2.0; 6], &narrow, &[0.0; 6]).is_none());
}

/// The elbow never crosses its fold at ±π: from a seed's elbow at 2.7 rad,
/// an elbow of −2.77 rad stays there (5.5 rad away, through the straight
/// arm) rather than becoming 3.51 rad (0.8 rad away, but across the fold,
/// where the forearm would pass through the upper arm). The other joints
/// still take the nearest turn.
#[test]
fn the_elbow_keeps_to_the_seeds_side_of_its_fold() {
    let limits = JointLimits::ur_default();
    let seed = [2.7; 6];
    let q = [-2.77; 6];
    let Some(w) = wrap_into_limits(&q, &limits, &seed) else {
        panic!("fits")
    };
    assert!((w[2] - -2.77).abs() < 1e-12, "{w:?}");
    assert!((w[0] - (-2.77 + TAU)).abs() < 1e-12, "{w:?}");
    // A seed just beyond the fold (3.3 rad) keeps its elbows there where
    // the limits allow (±3π): 2.9 rad becomes 2.9 + 2π, not 2.9 (0.4 rad
    // away, across the fold).
    let wide = JointLimits {
        min_rad: [-3.0 * PI; 6],
        max_rad: [3.0 * PI; 6],
    };
    let Some(w) = wrap_into_limits(&[2.9; 6], &wide, &[3.3; 6]) else {
        panic!("fits")
    };
    assert!((w[2] - (2.9 + TAU)).abs() < 1e-12, "{w:?}");
    assert!((w[0] - 2.9).abs() < 1e-12, "{w:?}");
    // No representative on the seed's side within the limits: the nearest.
    let narrow = JointLimits {
        min_rad: [-4.0; 6],
        max_rad: [4.0; 6],
    };
    let Some(w) = wrap_into_limits(&[0.5; 6], &narrow, &[4.0; 6]) else {
        panic!("fits")
    };
    assert!((w[2] - 0.5).abs() < 1e-12, "{w:?}");
}

fn model() -> impl Strategy<Value = DhParams> {
    prop_oneof![
        Just(DhParams::ur3e()),
        Just(DhParams::ur5e()),
        Just(DhParams::ur10e()),
        Just(DhParams::ur16e()),
    ]
}

fn joints() -> impl Strategy<Value = Joints> {
    prop::array::uniform6(-TAU..TAU)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// IK(FK(q)) is never empty; every solution reproduces FK(q) within
    /// 1e-9 m and 1e-9 rad and lies within the limits; unless q is
    /// within 1e-6 of a singularity, one solution is q itself up to
    /// whole turns.
    #[test]
    fn ik_inverts_fk(dh in model(), q in joints(), seed in prop::option::of(joints())) {
        let kin = arm(dh);
        let target = kin.base_from_flange(&q);
        let solutions = kin.ik_flange(&target, seed.as_ref());
        prop_assert!(solutions.is_ok(), "{solutions:?}");
        let solutions = solutions.unwrap_or_default();
        prop_assert!(!solutions.is_empty() && solutions.len() <= 8);
        for s in &solutions {
            let (dt, dr) = pose_error(&kin.base_from_flange(s), &target);
            prop_assert!(dt < TOL && dr < TOL, "{s:?} misses by {dt} m, {dr} rad");
            prop_assert!(kin.limits.contains(s));
        }
        let seed = seed.unwrap_or([0.0; 6]);
        let keys: Vec<f64> = solutions.iter().map(|s| max_abs_difference(s, &seed)).collect();
        prop_assert!(keys.windows(2).all(|w| w[0] <= w[1]));
        let wrist = kin.link_frames(&q)[4].translation.vector;
        let d4 = kin.dh.shoulder_offset_m();
        let shoulder_margin = wrist.x.hypot(wrist.y) - d4.abs();
        let regular = q[4].sin().abs() > 1e-6 && q[2].sin().abs() > 1e-6 && shoulder_margin > 1e-6;
        if regular {
            prop_assert!(
                solutions.iter().any(|s| same_modulo_turns(s, &q, 1e-6)),
                "{q:?} not among {solutions:?}"
            );
        }
    }
}

/// An angle within a tiny distance of a multiple of π: `k·π ± 10^e`.
fn near_multiple_of_pi() -> impl Strategy<Value = f64> {
    (-2i32..=2, -14.0f64..-3.0, prop::bool::ANY)
        .prop_map(|(k, e, neg)| f64::from(k) * PI + if neg { -1.0 } else { 1.0 } * 10f64.powf(e))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// Near (and at) the wrist singularity, the elbow singularity, or both,
    /// whatever the seed, the pose is solved and every solution reproduces
    /// it.
    #[test]
    fn ik_inverts_fk_near_singularities(
        dh in model(),
        q in joints(),
        near in 0usize..3,
        q3 in near_multiple_of_pi(),
        q5 in near_multiple_of_pi(),
        seed in prop::option::of(joints()),
    ) {
        let mut q = q;
        if near != 1 { q[2] = q3; }
        if near != 0 { q[4] = q5; }
        let kin = arm(dh);
        let target = kin.base_from_flange(&q);
        let solutions = kin.ik_flange(&target, seed.as_ref());
        prop_assert!(solutions.is_ok(), "{solutions:?}");
        for s in solutions.unwrap_or_default() {
            let (dt, dr) = pose_error(&kin.base_from_flange(&s), &target);
            prop_assert!(dt < TOL && dr < TOL, "{s:?} misses by {dt} m, {dr} rad");
        }
    }
}
