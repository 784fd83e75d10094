use proptest::prelude::*;

use super::*;

fn predict(params: &TakeoffParams) -> TakeoffPrediction {
    match predict_takeoff(params) {
        Ok(prediction) => prediction,
        Err(e) => panic!("expected a prediction for {params:?}, got {e}"),
    }
}

fn invalid_param(params: &TakeoffParams) -> &'static str {
    match params.validate() {
        Err(TakeoffError::InvalidParams { param, .. }) => param,
        other => panic!("expected invalid parameters for {params:?}, got {other:?}"),
    }
}

/// The dip for the defaults, in closed form.
///
/// Phase 1, free fall for the delay `d` (`T_ref = 0`, `T = 0`):
/// `v1 = −g d`, `z1 = −g d²/2`.
///
/// Phase 2, from `d` on (`s = t − d`): the loop asks for far more than it
/// has (`T_ref = g − k_p z − k_d z' = 9.81 + 16 · 0.11 + 8 · 1.47 ≈ 23 >
/// T_max = 17.66`), so `T_ref = T_max` and the lag gives
/// `T(s) = T_max (1 − e^{−s/τ})`. Integrating `z'' = T − g` with `a =
/// T_max − g`:
///
/// ```text
/// v(s) = v1 + a s − T_max τ (1 − e^{−s/τ})
/// z(s) = z1 + v1 s + a s²/2 − T_max τ (s − τ (1 − e^{−s/τ}))
/// ```
///
/// Once `s ≫ τ` the exponential has died out: `v(s) ≈ −b + a s` with
/// `b = g d + T_max τ` (the lag costs as much speed as `τ` more of free
/// fall at `T_max`), and `z(s) ≈ z1 + T_max τ² − b s + a s²/2`. The lowest
/// point is at `v = 0`, `s* = b / a`, where
///
/// ```text
/// dip ≈ g d²/2 − T_max τ² + b² / (2 a)                    (leading order)
///     + T_max τ² e^{−s*/τ}                                 (first correction)
/// ```
///
/// the correction being the exponential's term in `z` at `s*` (its term in
/// `v` moves the minimum's time by `T_max τ e^{−s*/τ} / a`, about 1 ms,
/// and its value only to second order, `(T_max τ e^{−s*/τ})² / (2a)`, 5 µm).
///
/// The premise, saturation until the lowest point: during phase 2 `T_ref =
/// g + k_p |z| + k_d |v|` falls (its rate `k_p |v| − k_d a` is negative while
/// `|v| < k_d a / k_p = 3.9 m/s`, and `|v| ≤ 1.5 m/s` there), so it is
/// lowest at the lowest point, where it is `g + k_p · dip`; the test checks
/// that this still exceeds `T_max` (17.67 > 17.66: the default `k_p` is
/// just stiff enough that the gains do not matter to the dip).
///
/// The simulation is exact while the command is saturated (exponential
/// integrator, step split at the delay), so what separates it from the
/// estimate is the 5 µm second-order term and sampling the minimum at 1 ms
/// steps (`a h²/8`, 1 µm): a tolerance of 0.05 mm is tight yet safe. The
/// leading-order formula alone is within 1 mm.
#[test]
fn the_default_dip_matches_the_closed_form() {
    let p = TakeoffParams::default();
    let prediction = predict(&p);
    let (g, d, tau) = (
        p.gravity_m_s2,
        p.thrust_delay_secs,
        p.thrust_time_constant_secs,
    );
    let t_max = p.max_thrust_m_s2();
    let a = t_max - g;
    let b = g * d + t_max * tau;
    let s_low = b / a;
    let leading_m = g * d * d / 2.0 - t_max * tau * tau + b * b / (2.0 * a);
    let decay = (-s_low / tau).exp();
    let estimate_m = leading_m + t_max * tau * tau * decay;
    let lowest_at_s = d + s_low - t_max * tau * decay / a;

    // The premise: the command stays saturated until the lowest point.
    assert!(g + p.kp_per_s2 * estimate_m > t_max);
    for sample in &prediction.samples {
        if sample.t_s > prediction.lowest_at_s {
            break;
        }
        let expected = if sample.t_s <= d {
            0.0
        } else {
            t_max * -(-(sample.t_s - d) / tau).exp_m1()
        };
        assert!(
            (sample.thrust_m_s2 - expected).abs() < 1e-9,
            "thrust {sample:?}, expected {expected}"
        );
        if sample.t_s <= d {
            // Free fall, exactly.
            assert!((sample.z_m + g * sample.t_s * sample.t_s / 2.0).abs() < 1e-12);
            assert!((sample.vz_m_s + g * sample.t_s).abs() < 1e-12);
        }
    }

    assert!(
        (prediction.dip_m - estimate_m).abs() < 5e-5,
        "dip {} m, closed form {estimate_m} m",
        prediction.dip_m
    );
    assert!((prediction.dip_m - leading_m).abs() < 1e-3);
    assert!((prediction.lowest_at_s - lowest_at_s).abs() <= p.step_secs);
    // The figures: a 0.49 m dip, lowest 0.49 s after release.
    assert!(
        (prediction.dip_m - 0.4915).abs() < 1e-4,
        "{}",
        prediction.dip_m
    );
    assert!((prediction.lowest_at_s - 0.494).abs() < 1.5e-3);
}

#[test]
fn the_default_takeoff_settles_and_its_samples_are_consistent() {
    let p = TakeoffParams::default();
    let prediction = predict(&p);
    let samples = &prediction.samples;
    let Some(last) = samples.last() else {
        panic!("no samples")
    };
    assert_eq!(
        samples[0],
        TakeoffSample {
            t_s: 0.0,
            z_m: 0.0,
            vz_m_s: 0.0,
            thrust_m_s2: 0.0
        }
    );
    assert_eq!(last.t_s, prediction.settle_time_s);
    assert_eq!(last.z_m, prediction.hover_z_m);
    assert!(last.vz_m_s.abs() < p.settle_speed_m_s);
    assert!(prediction.settle_time_s >= prediction.lowest_at_s + p.settle_hold_secs);
    assert!(
        prediction.settle_time_s < 3.0,
        "{}",
        prediction.settle_time_s
    );
    // The loop holds the release height: it comes back to within a few mm,
    // from below (the slow real pole dominates), without overshoot.
    assert!(
        prediction.hover_z_m.abs() < 0.01,
        "{}",
        prediction.hover_z_m
    );
    assert_eq!(prediction.overshoot_m, 0.0);
    // Thrust settles at weight.
    assert!((last.thrust_m_s2 - p.gravity_m_s2).abs() < 0.1);

    // Time advances by the step (split once at the delay); z integrates vz
    // and vz integrates T − g (trapezoid rule: error ~ h³ |z'''| / 12 per
    // step, about 2e-8 m with z''' ≤ T_max / τ = 250 m/s³).
    let mut z_m = 0.0;
    let mut vz_m_s = 0.0;
    for w in samples.windows(2) {
        let h = w[1].t_s - w[0].t_s;
        assert!(h > 0.0 && h <= p.step_secs * (1.0 + 1e-9), "{w:?}");
        z_m += (w[0].vz_m_s + w[1].vz_m_s) * h / 2.0;
        vz_m_s += (w[0].thrust_m_s2 + w[1].thrust_m_s2 - 2.0 * p.gravity_m_s2) * h / 2.0;
        assert!((z_m - w[1].z_m).abs() < 1e-4, "{w:?}");
        assert!((vz_m_s - w[1].vz_m_s).abs() < 1e-3, "{w:?}");
    }
    assert!(samples.iter().any(|s| s.t_s == p.thrust_delay_secs));
    let lowest = samples.iter().map(|s| s.z_m).fold(f64::INFINITY, f64::min);
    assert_eq!(-lowest, prediction.dip_m);
}

#[test]
fn validation_demands_a_stable_loop() {
    let p = TakeoffParams::default();
    assert_eq!(p.validate(), Ok(()));
    let tau_kp = p.thrust_time_constant_secs * p.kp_per_s2;
    for kd_per_s in [tau_kp, 1.0, 0.5] {
        let bad = TakeoffParams { kd_per_s, ..p };
        assert_eq!(invalid_param(&bad), "kd_per_s");
        assert!(matches!(
            predict_takeoff(&bad),
            Err(TakeoffError::InvalidParams { .. })
        ));
    }
    let Err(e) = TakeoffParams { kd_per_s: 1.0, ..p }.validate() else {
        panic!("unstable")
    };
    assert_eq!(
        e.to_string(),
        "invalid takeoff parameter `kd_per_s`: must be greater than thrust_time_constant_secs * \
         kp_per_s2 (0.07 * 16 = 1.12) for a stable altitude hold (Routh-Hurwitz), got 1.0"
    );
    assert_eq!(
        TakeoffParams {
            kd_per_s: tau_kp * 1.01,
            ..p
        }
        .validate(),
        Ok(())
    );
    // The condition is stated for the defaults' slowest lag too.
    let slow = TakeoffParams {
        thrust_time_constant_secs: 0.6,
        ..p
    };
    assert_eq!(invalid_param(&slow), "kd_per_s");
}

#[test]
fn validation_names_every_bad_parameter() {
    let p = TakeoffParams::default();
    let cases: [(&str, TakeoffParams); 16] = [
        (
            "thrust_time_constant_secs",
            TakeoffParams {
                thrust_time_constant_secs: 0.0,
                ..p
            },
        ),
        (
            "thrust_delay_secs",
            TakeoffParams {
                thrust_delay_secs: -0.1,
                ..p
            },
        ),
        (
            "thrust_delay_secs",
            TakeoffParams {
                thrust_delay_secs: f64::INFINITY,
                ..p
            },
        ),
        (
            "thrust_to_weight",
            TakeoffParams {
                thrust_to_weight: 0.0,
                ..p
            },
        ),
        (
            "thrust_to_weight",
            TakeoffParams {
                thrust_to_weight: 101.0,
                ..p
            },
        ),
        (
            "kp_per_s2",
            TakeoffParams {
                kp_per_s2: f64::NAN,
                ..p
            },
        ),
        (
            "kd_per_s",
            TakeoffParams {
                kd_per_s: -8.0,
                ..p
            },
        ),
        (
            "drift_margin_m",
            TakeoffParams {
                drift_margin_m: -0.01,
                ..p
            },
        ),
        (
            "gravity_m_s2",
            TakeoffParams {
                gravity_m_s2: 0.0,
                ..p
            },
        ),
        (
            "step_secs",
            TakeoffParams {
                step_secs: 0.0,
                ..p
            },
        ),
        (
            "step_secs",
            TakeoffParams {
                step_secs: 0.02,
                ..p
            },
        ),
        (
            "step_secs",
            TakeoffParams {
                kp_per_s2: 100.0,
                kd_per_s: 40.0,
                step_secs: 0.008,
                ..p
            },
        ),
        (
            "step_secs",
            TakeoffParams {
                kp_per_s2: 1000.0,
                kd_per_s: 10.0,
                thrust_time_constant_secs: 0.005,
                step_secs: 0.005,
                ..p
            },
        ),
        (
            "horizon_secs",
            TakeoffParams {
                horizon_secs: 1.0e4,
                ..p
            },
        ),
        (
            "settle_speed_m_s",
            TakeoffParams {
                settle_speed_m_s: 0.0,
                ..p
            },
        ),
        (
            "settle_hold_secs",
            TakeoffParams {
                settle_hold_secs: f64::NAN,
                ..p
            },
        ),
    ];
    for (param, params) in cases {
        assert_eq!(invalid_param(&params), param, "{params:?}");
    }
    // Zero delay, drift margin and hold are fine, and so is too little
    // thrust: that is a prediction (it never settles), not a bad input.
    let edge = TakeoffParams {
        thrust_delay_secs: 0.0,
        drift_margin_m: 0.0,
        settle_hold_secs: 0.0,
        thrust_to_weight: 0.5,
        ..p
    };
    assert_eq!(edge.validate(), Ok(()));
}

#[test]
fn a_shorter_delay_or_more_thrust_dips_less() {
    let p = TakeoffParams::default();
    let default_dip_m = predict(&p).dip_m;
    let immediate = predict(&TakeoffParams {
        thrust_delay_secs: 0.0,
        ..p
    });
    assert!(immediate.dip_m < default_dip_m);
    assert!(immediate.dip_m > 0.0);
    let mut previous_m = f64::INFINITY;
    for thrust_to_weight in [1.3, 1.8, 2.5, 4.0] {
        let dip_m = predict(&TakeoffParams {
            thrust_to_weight,
            ..p
        })
        .dip_m;
        assert!(dip_m < previous_m, "{thrust_to_weight}: {dip_m}");
        previous_m = dip_m;
    }
    let mut previous_m = 0.0;
    for thrust_delay_secs in [0.0, 0.05, 0.15, 0.3] {
        let dip_m = predict(&TakeoffParams {
            thrust_delay_secs,
            ..p
        })
        .dip_m;
        assert!(dip_m > previous_m, "{thrust_delay_secs}: {dip_m}");
        previous_m = dip_m;
    }
}

#[test]
fn too_little_thrust_never_settles() {
    let p = TakeoffParams::default();
    for thrust_to_weight in [1.0, 0.9, 0.2] {
        // With a tiny lag and no delay it would sink ever so slowly at
        // T_max = g: still not settled, since the loop is saturated.
        for (thrust_time_constant_secs, thrust_delay_secs) in [(0.07, 0.15), (0.001, 0.0)] {
            let params = TakeoffParams {
                thrust_to_weight,
                thrust_time_constant_secs,
                thrust_delay_secs,
                ..p
            };
            match predict_takeoff(&params) {
                Err(TakeoffError::NotSettled {
                    horizon_secs,
                    dip_m,
                    final_z_m,
                    final_vz_m_s,
                }) => {
                    assert_eq!(horizon_secs, p.horizon_secs);
                    assert!(final_vz_m_s < 0.0 && final_z_m < 0.0);
                    assert_eq!(dip_m, -final_z_m);
                }
                other => panic!("{params:?}: expected NotSettled, got {other:?}"),
            }
        }
    }
    let Err(e) = predict_takeoff(&TakeoffParams {
        thrust_to_weight: 1.0,
        ..p
    }) else {
        panic!("never settles")
    };
    assert!(
        e.to_string()
            .starts_with("the MAV does not settle in hover within 5 s: at the horizon it is -"),
        "{e}"
    );
    // A horizon too short for the hold is reported the same way.
    let short = TakeoffParams {
        horizon_secs: 1.0,
        ..p
    };
    assert!(matches!(
        predict_takeoff(&short),
        Err(TakeoffError::NotSettled { horizon_secs, .. }) if horizon_secs == 1.0
    ));
}

#[test]
fn the_lag_factor_has_no_cancellation() {
    for x in [1e-12, 1e-6, 1e-4, 9.99e-4, 1e-3, 1e-2, 1.0, 50.0] {
        let factor = lag_position_factor(x);
        assert!(factor > 0.0 && factor < x * x / 2.0 * (1.0 + 1e-12), "{x}");
    }
    // Both branches agree at the switch.
    let below = lag_position_factor(0.999_999e-3);
    let above = lag_position_factor(1.0e-3);
    assert!(((above - below) / above).abs() < 1e-5);
    // The series: x²/2 − x³/6 + …, to rounding.
    let x = 1e-6_f64;
    let series = x * x / 2.0 - x * x * x / 6.0;
    assert!(((lag_position_factor(x) - series) / series).abs() < 1e-12);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn predictions_are_sane_over_reasonable_parameters(
        thrust_time_constant_secs in 0.005..0.5_f64,
        thrust_delay_secs in 0.0..0.5_f64,
        thrust_to_weight in 0.5..5.0_f64,
        kp_per_s2 in 0.5..200.0_f64,
        kd_per_s in 0.1..60.0_f64,
        settle_speed_m_s in 0.01..0.2_f64,
        settle_hold_secs in 0.0..1.0_f64,
    ) {
        let params = TakeoffParams {
            thrust_time_constant_secs,
            thrust_delay_secs,
            thrust_to_weight,
            kp_per_s2,
            kd_per_s,
            settle_speed_m_s,
            settle_hold_secs,
            ..TakeoffParams::default()
        };
        match predict_takeoff(&params) {
            Ok(prediction) => {
                prop_assert!(prediction.dip_m >= 0.0);
                prop_assert!(prediction.overshoot_m >= 0.0);
                prop_assert!(prediction.settle_time_s >= prediction.lowest_at_s);
                prop_assert!(prediction.settle_time_s <= params.horizon_secs);
                prop_assert!(thrust_to_weight > 1.0);
                let last = prediction.samples.last().copied();
                prop_assert_eq!(last.map(|s| s.t_s), Some(prediction.settle_time_s));
                prop_assert!(last.is_some_and(|s| s.vz_m_s.abs() < settle_speed_m_s));
            }
            Err(TakeoffError::NotSettled { dip_m, .. }) => prop_assert!(dip_m >= 0.0),
            Err(TakeoffError::InvalidParams { param, .. }) => {
                prop_assert!(kd_per_s <= thrust_time_constant_secs * kp_per_s2, "{}", param);
            }
        }
    }

    #[test]
    fn no_input_panics(
        values in prop::array::uniform11(prop_oneof![
            Just(0.0), Just(-1.0), Just(f64::NAN), Just(f64::INFINITY),
            Just(f64::MIN_POSITIVE), Just(1e300), 0.0..10.0_f64, prop::num::f64::ANY,
        ]),
    ) {
        let [a, b, c, d, e, f, g, h, i, j, k] = values;
        let params = TakeoffParams {
            thrust_time_constant_secs: a,
            thrust_delay_secs: b,
            thrust_to_weight: c,
            kp_per_s2: d,
            kd_per_s: e,
            drift_margin_m: f,
            gravity_m_s2: g,
            step_secs: h.min(0.01),
            horizon_secs: i.min(5.0),
            settle_speed_m_s: j,
            settle_hold_secs: k,
        };
        if let Ok(prediction) = predict_takeoff(&params) {
            prop_assert!(prediction.dip_m >= 0.0);
            prop_assert!(prediction.settle_time_s >= prediction.lowest_at_s);
        }
    }
}
