//! The carrier file's `[mav]` table: the micro aerial vehicle, how it is
//! held and docked, its size, and its takeoff model (model (1),
//! [`mavlaunch_hal::models::takeoff`]) with the margins of the takeoff's swept
//! volume. Every key is optional; the defaults are a RYZE Tello and
//! [`TakeoffParams::default`], so an absent table changes nothing.

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::takeoff::TakeoffParams;
use nalgebra::Vector3;
use serde::Deserialize;

use super::carrier::MAX_MOUNT_OFFSET_M;
use super::choices::{MavBackend, MavBackendWord};
use super::endpoint::{Endpoint, endpoint};
use super::source::ConfigPath;
use super::validate::{Checker, RawPose, pose_from_xyz_rpy_deg};

/// Largest edge of the MAV's box, in metres.
const MAX_SIZE_M: f64 = 1.0;
/// Largest MAV mass, in kilograms.
const MAX_MASS_KG: f64 = 5.0;
/// Longest thrust time constant, in seconds.
const MAX_THRUST_TIME_CONSTANT_SECS: f64 = 1.0;
/// Longest delay from release to thrust, in seconds.
const MAX_THRUST_DELAY_SECS: f64 = 2.0;
/// Thrust-to-weight must exceed this (else the MAV cannot hover)...
const MIN_THRUST_TO_WEIGHT: f64 = 1.0;
/// ...and be at most this.
const MAX_THRUST_TO_WEIGHT: f64 = 5.0;
/// Largest altitude-hold gains. The takeoff simulation's 1 ms step resolves
/// the loop up to `k_d ≤ 200 /s` and `k_p ≤ 20 000 /s²`
/// ([`mavlaunch_hal::models::takeoff::MAX_KD_STEP`], `MAX_KP_STEP2`); no real
/// altitude hold comes near these.
const MAX_ALTITUDE_KP_PER_S2: f64 = 1000.0;
const MAX_ALTITUDE_KD_PER_S: f64 = 100.0;
/// Largest horizontal drift margin, in metres.
const MAX_DRIFT_MARGIN_M: f64 = 0.5;
/// Largest propeller/guard margin, in metres.
const MAX_GUARD_MARGIN_M: f64 = 0.2;

/// The micro aerial vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct MavConfig {
    /// The MAV body frame `M` while grasped (`T_GM`).
    pub gripper_from_mav: Pose,
    /// The MAV's docked pose on the carrier body, in the mobile base frame.
    pub base_from_dock: Pose,
    /// Bounding box edges (length, width, height), in metres.
    pub size_m: Vector3<f64>,
    pub mass_kg: f64,
    /// The thrust's first-order time constant `τ_T`, in seconds.
    pub thrust_time_constant_secs: f64,
    /// From release (and the takeoff command) to the first thrust, in
    /// seconds; the MAV falls freely meanwhile.
    pub thrust_delay_secs: f64,
    /// Largest thrust over weight (above 1).
    pub thrust_to_weight: f64,
    /// The altitude hold's proportional gain, in 1/s².
    pub altitude_kp_per_s2: f64,
    /// The altitude hold's derivative gain, in 1/s; above
    /// `thrust_time_constant_secs · altitude_kp_per_s2` (stability).
    pub altitude_kd_per_s: f64,
    /// Horizontal drift allowed for during the takeoff, in metres.
    pub drift_margin_m: f64,
    /// Propellers and guards around the body box, for the takeoff's swept
    /// volume, in metres. (The grasped MAV's box is grown by
    /// `collision.mav_margin_m` instead.)
    pub guard_margin_m: f64,
    pub backend: MavBackend,
    /// The drone at `[tello] drone_addr`, or (`Endpoint::InProcess`) the
    /// Tello simulator that `run` and the daemon start on loopback.
    pub endpoint: Endpoint,
}

impl MavConfig {
    /// A RYZE Tello: 98 x 92.5 x 41 mm, 80 g, held level when the gripper's
    /// approach axis is horizontal, with the fingers across its width;
    /// takeoff as [`TakeoffParams::default`].
    pub fn builtin() -> MavConfig {
        let takeoff = TakeoffParams::default();
        MavConfig {
            gripper_from_mav: pose_from_xyz_rpy_deg([0.0; 3], [0.0, -90.0, 0.0]),
            base_from_dock: pose_from_xyz_rpy_deg([-0.25, 0.0, 0.47], [0.0, 0.0, 90.0]),
            size_m: Vector3::new(0.098, 0.0925, 0.041),
            mass_kg: 0.080,
            thrust_time_constant_secs: takeoff.thrust_time_constant_secs,
            thrust_delay_secs: takeoff.thrust_delay_secs,
            thrust_to_weight: takeoff.thrust_to_weight,
            altitude_kp_per_s2: takeoff.kp_per_s2,
            altitude_kd_per_s: takeoff.kd_per_s,
            drift_margin_m: takeoff.drift_margin_m,
            guard_margin_m: 0.02,
            backend: MavBackend::Tello,
            endpoint: Endpoint::InProcess,
        }
    }

    /// The takeoff model's parameters: this MAV's, with the simulation's
    /// defaults (gravity, step, horizon, settling). A validated carrier's
    /// always pass [`TakeoffParams::validate`].
    pub fn takeoff_params(&self) -> TakeoffParams {
        TakeoffParams {
            thrust_time_constant_secs: self.thrust_time_constant_secs,
            thrust_delay_secs: self.thrust_delay_secs,
            thrust_to_weight: self.thrust_to_weight,
            kp_per_s2: self.altitude_kp_per_s2,
            kd_per_s: self.altitude_kd_per_s,
            drift_margin_m: self.drift_margin_m,
            ..TakeoffParams::default()
        }
    }
}

impl Default for MavConfig {
    fn default() -> Self {
        MavConfig::builtin()
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
pub(super) struct RawMav {
    gripper_from_mav: Option<RawPose>,
    base_from_dock: Option<RawPose>,
    size_m: Option<[f64; 3]>,
    mass_kg: Option<f64>,
    thrust_time_constant_secs: Option<f64>,
    thrust_delay_secs: Option<f64>,
    thrust_to_weight: Option<f64>,
    altitude_kp_per_s2: Option<f64>,
    altitude_kd_per_s: Option<f64>,
    drift_margin_m: Option<f64>,
    guard_margin_m: Option<f64>,
    backend: Option<String>,
    endpoint: Option<String>,
    // The old spellings of `thrust_time_constant_secs` and
    // `thrust_delay_secs`.
    thrust_time_constant_s: Option<f64>,
    thrust_delay_s: Option<f64>,
}

/// Validates the `[mav]` table at `at`; absent keys take `d`'s values.
pub(super) fn mav(ck: &mut Checker, at: &ConfigPath, raw: RawMav, d: &MavConfig) -> MavConfig {
    let size_m = raw.size_m.map_or(d.size_m, |size| {
        let path = at.key("size_m");
        for (i, v) in size.iter().enumerate() {
            ck.positive_at_most(&path.index(i), *v, MAX_SIZE_M);
        }
        Vector3::from(size)
    });
    let (tau_key, tau) = ck.renamed(
        at,
        ("thrust_time_constant_secs", raw.thrust_time_constant_secs),
        ("thrust_time_constant_s", raw.thrust_time_constant_s),
    );
    let (delay_key, delay) = ck.renamed(
        at,
        ("thrust_delay_secs", raw.thrust_delay_secs),
        ("thrust_delay_s", raw.thrust_delay_s),
    );
    let mut positive = |key: &str, value: Option<f64>, default: f64, high: f64| {
        value.map_or(default, |v| ck.positive_at_most(&at.key(key), v, high))
    };
    let thrust_time_constant_secs = positive(
        tau_key,
        tau,
        d.thrust_time_constant_secs,
        MAX_THRUST_TIME_CONSTANT_SECS,
    );
    let altitude_kp_per_s2 = positive(
        "altitude_kp_per_s2",
        raw.altitude_kp_per_s2,
        d.altitude_kp_per_s2,
        MAX_ALTITUDE_KP_PER_S2,
    );
    let altitude_kd_per_s = positive(
        "altitude_kd_per_s",
        raw.altitude_kd_per_s,
        d.altitude_kd_per_s,
        MAX_ALTITUDE_KD_PER_S,
    );
    stable_altitude_hold(
        ck,
        at,
        thrust_time_constant_secs,
        altitude_kp_per_s2,
        altitude_kd_per_s,
    );
    let (backend, endpoint) = backend_endpoint(ck, at, raw.backend, raw.endpoint, d);
    MavConfig {
        gripper_from_mav: ck.pose(
            &at.key("gripper_from_mav"),
            raw.gripper_from_mav,
            d.gripper_from_mav,
            MAX_MOUNT_OFFSET_M,
        ),
        base_from_dock: ck.pose(
            &at.key("base_from_dock"),
            raw.base_from_dock,
            d.base_from_dock,
            MAX_MOUNT_OFFSET_M,
        ),
        size_m,
        mass_kg: raw.mass_kg.map_or(d.mass_kg, |v| {
            ck.positive_at_most(&at.key("mass_kg"), v, MAX_MASS_KG)
        }),
        thrust_time_constant_secs,
        thrust_delay_secs: delay.map_or(d.thrust_delay_secs, |v| {
            ck.between(&at.key(delay_key), v, 0.0, MAX_THRUST_DELAY_SECS)
        }),
        thrust_to_weight: raw.thrust_to_weight.map_or(d.thrust_to_weight, |v| {
            ck.above_at_most(
                &at.key("thrust_to_weight"),
                v,
                MIN_THRUST_TO_WEIGHT,
                MAX_THRUST_TO_WEIGHT,
            )
        }),
        altitude_kp_per_s2,
        altitude_kd_per_s,
        drift_margin_m: raw.drift_margin_m.map_or(d.drift_margin_m, |v| {
            ck.between(&at.key("drift_margin_m"), v, 0.0, MAX_DRIFT_MARGIN_M)
        }),
        guard_margin_m: raw.guard_margin_m.map_or(d.guard_margin_m, |v| {
            ck.between(&at.key("guard_margin_m"), v, 0.0, MAX_GUARD_MARGIN_M)
        }),
        backend,
        endpoint,
    }
}

/// `backend` and `endpoint`: absent both, `d`'s; a backend without an
/// endpoint, the real device. `backend = "sim"` is the old spelling of
/// `backend = "tello"` with `endpoint = "in-process"`.
fn backend_endpoint(
    ck: &mut Checker,
    at: &ConfigPath,
    backend: Option<String>,
    endpoint_raw: Option<String>,
    d: &MavConfig,
) -> (MavBackend, Endpoint) {
    let word = backend.map(|raw| ck.choice(&at.key("backend"), Some(raw), MavBackendWord::Tello));
    let backend = match word {
        None => return (d.backend, endpoint(ck, at, endpoint_raw, None, d.endpoint)),
        Some(MavBackendWord::Tello) => MavBackend::Tello,
        Some(MavBackendWord::Sim) => {
            if endpoint_raw.is_some() {
                ck.invalid(
                    &at.key("endpoint"),
                    "give `backend = \"tello\"` with `endpoint`, or the old spelling `backend = \"sim\"` alone, not both",
                );
            } else {
                ck.deprecated(
                    &at.key("backend"),
                    "`backend = \"sim\"` is deprecated; write `backend = \"tello\"` and `endpoint = \"in-process\"`",
                );
            }
            return (MavBackend::Tello, Endpoint::InProcess);
        }
    };
    (
        backend,
        endpoint(ck, at, endpoint_raw, None, Endpoint::Device),
    )
}

/// Routh–Hurwitz for the altitude hold around the thrust lag
/// (`τ s³ + s² + k_d s + k_p`): `k_d > τ k_p`. Reported on
/// `altitude_kd_per_s` (at the `[mav]` table when the file leaves that key
/// out), once the three values are each in range.
fn stable_altitude_hold(ck: &mut Checker, at: &ConfigPath, tau_s: f64, kp: f64, kd: f64) {
    let in_range = |v: f64, high: f64| v.is_finite() && v > 0.0 && v <= high;
    let each_valid = in_range(tau_s, MAX_THRUST_TIME_CONSTANT_SECS)
        && in_range(kp, MAX_ALTITUDE_KP_PER_S2)
        && in_range(kd, MAX_ALTITUDE_KD_PER_S);
    if each_valid && kd <= tau_s * kp {
        ck.invalid(
            &at.key("altitude_kd_per_s"),
            format!(
                "must be greater than thrust_time_constant_secs * altitude_kp_per_s2 \
                 ({tau_s} * {kp} = {}) for a stable altitude hold (Routh-Hurwitz), got {kd:?}",
                tau_s * kp
            ),
        );
    }
}
