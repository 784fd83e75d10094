//! The MAV's takeoff after release: model (1) of the paper, a first-order
//! thrust lag driving a vertical double integrator, closed by an altitude
//! hold around the release height.
//!
//! ```text
//! dT/dt = (T_ref − T) / τ_T              thrust per unit mass, m/s²
//! z''   = T − g                          z up, 0 at the release height
//! T_ref = 0                              until thrust_delay_secs after release
//! T_ref = clamp(g + k_p (0 − z) − k_d z', 0, T_max),  T_max = thrust_to_weight · g
//! ```
//!
//! The MAV is released at rest with its thrust at zero, so it falls freely
//! until the delay from release to thrust has passed, then recovers: the
//! prediction is the vertical dip the launch planner sweeps the MAV's body
//! along.
//!
//! Without saturation the loop's characteristic polynomial is
//! `τ_T s³ + s² + k_d s + k_p`; Routh–Hurwitz makes it stable if and only if
//! every coefficient is positive and `k_d > τ_T · k_p`, which
//! [`TakeoffParams::validate`] demands.
//!
//! # Integration
//! The altitude hold is a digital controller: it computes `T_ref` from
//! `(z, z')` at the start of every step of `step_secs` and holds it over the
//! step (zero-order hold). With `T_ref` constant the plant has an exact
//! solution, used here (an exponential integrator, exact for the lag
//! however small `τ_T` is): with `x = h / τ_T` and `e = T − T_ref`,
//!
//! ```text
//! T(h) = T_ref + e · exp(−x)
//! v(h) = v + (T_ref − g) h + e τ_T (1 − exp(−x))
//! z(h) = z + v h + (T_ref − g) h²/2 + e τ_T² (x − 1 + exp(−x))
//! ```
//!
//! The step that crosses `thrust_delay_secs` is split there, so the first
//! command is computed exactly at the delay. The only approximation is
//! therefore the controller's hold over a step; while the command is
//! saturated (the whole of the dip, for the defaults) the prediction is
//! exact to rounding.
//!
//! # Settling
//! The MAV is *settled* once, for `settle_hold_secs` without a break, the
//! altitude hold has been in control (after the delay, its command strictly
//! between 0 and `T_max`, not saturated) and `|z'| < settle_speed_m_s` at the
//! end of every step. `settle_time_s` is the end of that window, where the
//! prediction stops; a saturated loop (as with `thrust_to_weight ≤ 1`, which
//! can never hold the MAV up) never counts as settled, however slowly it
//! sinks.

use std::fmt;

/// Most steps one prediction may take (`horizon_secs / step_secs`); it bounds
/// time and memory (one sample per step).
pub const MAX_STEPS: f64 = 1.0e6;
/// Longest integration step, in seconds.
pub const MAX_STEP_S: f64 = 0.01;
/// Largest `kd_per_s · step_secs`: the step must resolve the damping's time
/// scale for the held command to be a fair model of a continuous loop.
pub const MAX_KD_STEP: f64 = 0.2;
/// Largest `kp_per_s2 · step_secs²`, for the same reason.
pub const MAX_KP_STEP2: f64 = 0.02;
/// Largest `thrust_to_weight` (and bound on `g · thrust_to_weight`).
pub const MAX_THRUST_TO_WEIGHT: f64 = 100.0;

/// Parameters of the takeoff model and of its simulation, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TakeoffParams {
    /// `τ_T`, the thrust's first-order time constant, in seconds.
    pub thrust_time_constant_secs: f64,
    /// From the release (and takeoff command) to the first thrust command,
    /// in seconds; the MAV falls freely meanwhile.
    pub thrust_delay_secs: f64,
    /// Largest thrust over weight: `T_max = thrust_to_weight · g`.
    pub thrust_to_weight: f64,
    /// The altitude hold's proportional gain, in 1/s² (m/s² per metre).
    pub kp_per_s2: f64,
    /// The altitude hold's derivative gain, in 1/s (m/s² per m/s).
    pub kd_per_s: f64,
    /// Horizontal drift allowed for during the dip, in metres. The vertical
    /// model does not use it; the swept volume does.
    pub drift_margin_m: f64,
    /// `g`, in m/s².
    pub gravity_m_s2: f64,
    /// The simulation step (and the altitude hold's period), in seconds.
    pub step_secs: f64,
    /// Longest simulated time after release, in seconds.
    pub horizon_secs: f64,
    /// Vertical speed under which the MAV counts as holding, in m/s.
    pub settle_speed_m_s: f64,
    /// How long it must hold, in seconds.
    pub settle_hold_secs: f64,
}

impl Default for TakeoffParams {
    /// A Tello-class MAV: 70 ms thrust lag, 150 ms from release to thrust,
    /// thrust-to-weight 1.8. The gains `k_p = 16 /s²`, `k_d = 8 /s` are a
    /// critically damped PD without the lag (`(s + 4)²`); with it the poles
    /// are −2.8 and −5.8 ± 7.0j (damping 0.63), and `k_d = 8 > τ_T k_p =
    /// 1.12` leaves a wide stability margin.
    fn default() -> Self {
        TakeoffParams {
            thrust_time_constant_secs: 0.07,
            thrust_delay_secs: 0.15,
            thrust_to_weight: 1.8,
            kp_per_s2: 16.0,
            kd_per_s: 8.0,
            drift_margin_m: 0.05,
            gravity_m_s2: 9.81,
            step_secs: 0.001,
            horizon_secs: 5.0,
            settle_speed_m_s: 0.05,
            settle_hold_secs: 0.5,
        }
    }
}

/// The MAV's vertical state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TakeoffSample {
    /// Time since release, in seconds.
    pub t_s: f64,
    /// Height relative to the release height, in metres; negative below.
    pub z_m: f64,
    /// Vertical speed, in m/s; positive up.
    pub vz_m_s: f64,
    /// Thrust per unit mass, in m/s².
    pub thrust_m_s2: f64,
}

/// What the MAV does from release until it holds in hover.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeoffPrediction {
    /// The state at release (`t_s = 0`), at the end of every step and at
    /// the thrust delay, in time order, up to `settle_time_s`. Not
    /// decimated: one sample per `step_secs` (5 000 at most for the defaults).
    pub samples: Vec<TakeoffSample>,
    /// Depth of the lowest sample below the release height, in metres
    /// (≥ 0). Sampling at step ends misses at most `a h² / 8` of the true
    /// minimum (`a` the upward acceleration there): a micrometre at 1 ms.
    pub dip_m: f64,
    /// When the lowest sample is, in seconds after release.
    pub lowest_at_s: f64,
    /// Height of the highest sample after the lowest one above the release
    /// height, in metres (≥ 0; 0 when the MAV climbs back to hover from
    /// below without overshooting, as with the default gains).
    pub overshoot_m: f64,
    /// When the MAV counts as settled (the end of the hold window), in
    /// seconds after release; the last sample's time. Never before
    /// `lowest_at_s`.
    pub settle_time_s: f64,
    /// Height at `settle_time_s` relative to the release height, in
    /// metres (the loop holds the release height, so this is near 0).
    pub hover_z_m: f64,
}

/// Why there is no prediction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TakeoffError {
    /// A parameter is out of its domain.
    #[error("invalid takeoff parameter `{param}`: {message}")]
    InvalidParams {
        /// The [`TakeoffParams`] field.
        param: &'static str,
        /// What is wrong, with the value.
        message: String,
    },
    /// The MAV does not hold in hover within the horizon (too little
    /// thrust, too long a delay, or too short a horizon).
    #[error(
        "the MAV does not settle in hover within {horizon_secs} s: at the horizon it is {} \
         m from the release height at {} m/s, {} m below it at worst",
        Short(*final_z_m),
        Short(*final_vz_m_s),
        Short(*dip_m)
    )]
    NotSettled {
        horizon_secs: f64,
        /// The dip so far, in metres.
        dip_m: f64,
        /// The height at the horizon, relative to release, in metres.
        final_z_m: f64,
        /// The vertical speed at the horizon, in m/s.
        final_vz_m_s: f64,
    },
}

/// A number in messages: three decimals.
struct Short(f64);

impl fmt::Display for Short {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.3}", self.0)
    }
}

fn invalid(param: &'static str, message: String) -> Result<(), TakeoffError> {
    Err(TakeoffError::InvalidParams { param, message })
}

/// `value` finite and in `(0, high]` (`high` may be infinite).
fn positive(param: &'static str, value: f64, high: f64) -> Result<(), TakeoffError> {
    if !value.is_finite() {
        return invalid(param, format!("must be a finite number, got {value:?}"));
    }
    if value <= 0.0 {
        return invalid(param, format!("must be greater than 0, got {value:?}"));
    }
    if value > high {
        return invalid(param, format!("must be at most {high}, got {value:?}"));
    }
    Ok(())
}

/// `value` finite and `>= 0`.
fn non_negative(param: &'static str, value: f64) -> Result<(), TakeoffError> {
    if !value.is_finite() {
        return invalid(param, format!("must be a finite number, got {value:?}"));
    }
    if value < 0.0 {
        return invalid(param, format!("must not be negative, got {value:?}"));
    }
    Ok(())
}

impl TakeoffParams {
    /// `T_max`, in m/s².
    pub fn max_thrust_m_s2(&self) -> f64 {
        self.thrust_to_weight * self.gravity_m_s2
    }

    /// Checks every parameter; the first problem found is returned.
    ///
    /// Every value must be finite; time constant, thrust-to-weight, gains,
    /// gravity, step, horizon and settle speed positive; delay, drift margin
    /// and hold time non-negative. The gains must satisfy Routh–Hurwitz,
    /// `kd_per_s > thrust_time_constant_secs · kp_per_s2`. The step must
    /// resolve the loop (`step_secs ≤ 0.01`, `kd_per_s · step_secs ≤ 0.2`,
    /// `kp_per_s2 · step_secs² ≤ 0.02`) and take at most a million steps to
    /// the horizon. A thrust-to-weight of 1 or less is *valid*: such a MAV
    /// never settles, which [`predict_takeoff`] reports.
    ///
    /// # Errors
    /// [`TakeoffError::InvalidParams`] naming the field.
    pub fn validate(&self) -> Result<(), TakeoffError> {
        let p = self;
        positive(
            "thrust_time_constant_secs",
            p.thrust_time_constant_secs,
            f64::INFINITY,
        )?;
        non_negative("thrust_delay_secs", p.thrust_delay_secs)?;
        positive("thrust_to_weight", p.thrust_to_weight, MAX_THRUST_TO_WEIGHT)?;
        positive("kp_per_s2", p.kp_per_s2, f64::INFINITY)?;
        positive("kd_per_s", p.kd_per_s, f64::INFINITY)?;
        non_negative("drift_margin_m", p.drift_margin_m)?;
        positive("gravity_m_s2", p.gravity_m_s2, 100.0)?;
        positive("step_secs", p.step_secs, MAX_STEP_S)?;
        positive("horizon_secs", p.horizon_secs, f64::INFINITY)?;
        positive("settle_speed_m_s", p.settle_speed_m_s, f64::INFINITY)?;
        non_negative("settle_hold_secs", p.settle_hold_secs)?;
        let tau_kp = p.thrust_time_constant_secs * p.kp_per_s2;
        if p.kd_per_s <= tau_kp {
            return invalid(
                "kd_per_s",
                format!(
                    "must be greater than thrust_time_constant_secs * kp_per_s2 ({} * {} = {tau_kp}) \
                     for a stable altitude hold (Routh-Hurwitz), got {:?}",
                    p.thrust_time_constant_secs, p.kp_per_s2, p.kd_per_s
                ),
            );
        }
        if p.kd_per_s * p.step_secs > MAX_KD_STEP {
            return invalid(
                "step_secs",
                format!(
                    "must be at most {MAX_KD_STEP} / kd_per_s = {} to resolve the loop, got {:?}",
                    MAX_KD_STEP / p.kd_per_s,
                    p.step_secs
                ),
            );
        }
        if p.kp_per_s2 * p.step_secs * p.step_secs > MAX_KP_STEP2 {
            return invalid(
                "step_secs",
                format!(
                    "must be at most sqrt({MAX_KP_STEP2} / kp_per_s2) = {} to resolve the loop, \
                     got {:?}",
                    (MAX_KP_STEP2 / p.kp_per_s2).sqrt(),
                    p.step_secs
                ),
            );
        }
        let steps = p.horizon_secs / p.step_secs;
        if steps > MAX_STEPS {
            return invalid(
                "horizon_secs",
                format!(
                    "must be at most {MAX_STEPS} steps of step_secs ({} s), got {:?}",
                    MAX_STEPS * p.step_secs,
                    p.horizon_secs
                ),
            );
        }
        Ok(())
    }
}

/// The vertical state the model integrates.
#[derive(Debug, Clone, Copy)]
struct State {
    z_m: f64,
    vz_m_s: f64,
    thrust_m_s2: f64,
}

/// `x − 1 + exp(−x)` without cancellation for small `x`.
fn lag_position_factor(x: f64) -> f64 {
    if x < 1e-3 {
        // Taylor series; the next term, x⁵/120, is below 1e-17 · x².
        x * x * (0.5 - x / 6.0 + x * x / 24.0)
    } else {
        x + (-x).exp_m1()
    }
}

impl State {
    /// The state `h` seconds on, with the command held at `command_m_s2`.
    fn advance(self, h: f64, command_m_s2: f64, g: f64, tau: f64) -> State {
        let x = h / tau;
        let lag = self.thrust_m_s2 - command_m_s2;
        let net = command_m_s2 - g;
        State {
            z_m: self.z_m
                + self.vz_m_s * h
                + net * h * h / 2.0
                + lag * tau * tau * lag_position_factor(x),
            vz_m_s: self.vz_m_s + net * h - lag * tau * (-x).exp_m1(),
            thrust_m_s2: command_m_s2 + lag * crate::types::math::exp(-x),
        }
    }

    fn sample(self, t_s: f64) -> TakeoffSample {
        TakeoffSample {
            t_s,
            z_m: self.z_m,
            vz_m_s: self.vz_m_s,
            thrust_m_s2: self.thrust_m_s2,
        }
    }
}

/// Simulates the takeoff from release until the MAV settles in hover.
///
/// # Errors
/// [`TakeoffError::InvalidParams`] if `params` fail
/// [`TakeoffParams::validate`]; [`TakeoffError::NotSettled`] if the MAV does
/// not settle within `horizon_secs`.
pub fn predict_takeoff(params: &TakeoffParams) -> Result<TakeoffPrediction, TakeoffError> {
    params.validate()?;
    let p = params;
    let g = p.gravity_m_s2;
    let tau = p.thrust_time_constant_secs;
    let max_thrust = p.max_thrust_m_s2();
    // Validated: finite, positive and at most MAX_STEPS.
    let steps = (p.horizon_secs / p.step_secs).ceil() as u64;
    // Rounding slack for comparing sums of steps with the hold time.
    let slack_s = p.step_secs * 1e-6;

    let mut state = State {
        z_m: 0.0,
        vz_m_s: 0.0,
        thrust_m_s2: 0.0,
    };
    let mut samples = Vec::with_capacity(steps.min(8192) as usize + 2);
    samples.push(state.sample(0.0));
    let mut lowest_z_m = 0.0_f64;
    let mut lowest_at_s = 0.0_f64;
    // The highest height since the lowest point.
    let mut peak_z_m = 0.0_f64;
    let mut quiet_since_s: Option<f64> = None;
    let mut t_s = 0.0_f64;
    let mut k: u64 = 0;

    while k < steps {
        let t_grid_s = ((k + 1) as f64 * p.step_secs).min(p.horizon_secs);
        let falling = t_s < p.thrust_delay_secs;
        // The step that crosses the delay ends there.
        let t_end_s = if falling && p.thrust_delay_secs < t_grid_s {
            p.thrust_delay_secs
        } else {
            t_grid_s
        };
        if t_end_s >= t_grid_s {
            k += 1;
        }
        let (command_m_s2, in_control) = if falling {
            (0.0, false)
        } else {
            let wanted_m_s2 = g - p.kp_per_s2 * state.z_m - p.kd_per_s * state.vz_m_s;
            (
                wanted_m_s2.clamp(0.0, max_thrust),
                wanted_m_s2 > 0.0 && wanted_m_s2 < max_thrust,
            )
        };
        state = state.advance(t_end_s - t_s, command_m_s2, g, tau);
        let t_start_s = t_s;
        t_s = t_end_s;
        if !(state.z_m.is_finite() && state.vz_m_s.is_finite() && state.thrust_m_s2.is_finite()) {
            break;
        }
        samples.push(state.sample(t_s));
        if state.z_m < lowest_z_m {
            lowest_z_m = state.z_m;
            lowest_at_s = t_s;
            peak_z_m = state.z_m;
        } else {
            peak_z_m = peak_z_m.max(state.z_m);
        }
        if in_control && state.vz_m_s.abs() < p.settle_speed_m_s {
            let since_s = *quiet_since_s.get_or_insert(t_start_s);
            if t_s - since_s + slack_s >= p.settle_hold_secs {
                return Ok(TakeoffPrediction {
                    samples,
                    dip_m: (-lowest_z_m).max(0.0),
                    lowest_at_s,
                    overshoot_m: peak_z_m.max(0.0),
                    settle_time_s: t_s,
                    hover_z_m: state.z_m,
                });
            }
        } else {
            quiet_since_s = None;
        }
    }
    Err(TakeoffError::NotSettled {
        horizon_secs: p.horizon_secs,
        dip_m: (-lowest_z_m).max(0.0),
        final_z_m: state.z_m,
        final_vz_m_s: state.vz_m_s,
    })
}

#[cfg(test)]
#[path = "takeoff_tests.rs"]
mod tests;
