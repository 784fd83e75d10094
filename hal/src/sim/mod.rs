//! The simulated carrier: every device trait backed by models of the
//! hardware in one shared world, deterministic with a seed, on tokio time.
//! The world, its configuration, faults and command log are here; each
//! device's simulator is in its device's folder (`arm::sim`,
//! `gripper::sim`, `base::sim`, `camera::sim`) and re-exported here.
//!
//! [`SimCarrier::new`] checks a [`SimCarrierConfig`] and builds the four
//! devices ([`SimBase`], [`SimArm`], [`SimGripper`], [`SimCamera`]) over
//! one [`SimWorld`]. Every command they receive goes into the
//! [`CommandLog`]; faults from the configuration or
//! [`SimCarrier::inject`] fail chosen calls. Everything runs on tokio time,
//! so tests drive whole missions on a paused clock.
//!
//! World frames: `world_from_gripper = world_from_base · base_from_arm ·
//! kinematics.base_from_tool(q)` and `world_from_camera =
//! world_from_gripper · gripper_from_camera`. The MAV starts docked at
//! `world_from_base · base_from_dock` and, while gripped, sits at
//! `world_from_gripper · gripper_from_mav`.

pub mod config;
mod faults;
mod log;
pub(crate) mod world;

#[cfg(test)]
pub(crate) mod tests;

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use tokio::sync::watch;

use crate::Device;
use crate::device::ArmState;

pub(crate) use crate::arm::sim::joint_move;
pub use crate::arm::sim::{ARM_STEP, PROTECTIVE_STOP_HOLD, START_TOLERANCE_RAD, SimArm};
pub use crate::base::sim::{BASE_STEP, FOOTPRINT_HEIGHTS_M, SimBase};
pub use crate::camera::sim::SimCamera;
pub use crate::gripper::sim::{
    ACTIVATION_TIME, FORCE_RANGE_N, GRASP_ANGLE_TOLERANCE_RAD, GRASP_POSITION_TOLERANCE_M,
    OPEN_SPEED_M_S, SPEED_RANGE_M_S, SimGripper,
};
pub use config::{FaultEffect, FaultSpec, SimBaseConfig, SimCameraConfig, SimCarrierConfig};
pub use log::{CommandLog, CommandRecord};
pub use world::{MavLocation, SimWorld};

use world::Shared;

/// Locks a mutex, taking the data even if a holder panicked (the world's
/// state is plain data, valid after any partial update).
pub(crate) fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Why a simulator configuration is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimConfigError {
    #[error("camera resolution {width_px} × {height_px}: must be 640 × 480 or 320 × 240")]
    CameraResolution { width_px: u32, height_px: u32 },
    #[error("{what} must be positive and finite, not {value}")]
    NotPositive { what: &'static str, value: f64 },
    #[error("{what} must be finite")]
    NotFinite { what: &'static str },
    #[error("{what} must lie in [0, 1], not {value}")]
    NotAFraction { what: &'static str, value: f64 },
    #[error("the camera's range {min_m} m to {max_m} m is empty")]
    EmptyRange { min_m: f64, max_m: f64 },
    #[error("the field of view {value} rad must be in (0, π)")]
    FieldOfView { value: f64 },
    #[error("the rest joints are outside the joint limits")]
    RestOutsideLimits,
    #[error("the MAV ({width_m} m wide) does not fit the gripper's {stroke_m} m stroke")]
    MavTooWide { width_m: f64, stroke_m: f64 },
    #[error("fault {index}: {reason}")]
    Fault {
        index: usize,
        reason: FaultSpecError,
    },
}

fn positive(what: &'static str, value: f64) -> Result<(), SimConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SimConfigError::NotPositive { what, value })
    }
}

fn finite_pose(what: &'static str, pose: &crate::Pose) -> Result<(), SimConfigError> {
    let finite = pose
        .translation
        .vector
        .iter()
        .chain(pose.rotation.coords.iter())
        .all(|v| v.is_finite());
    if finite {
        Ok(())
    } else {
        Err(SimConfigError::NotFinite { what })
    }
}

fn fraction(what: &'static str, value: f64) -> Result<(), SimConfigError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(SimConfigError::NotAFraction { what, value })
    }
}

/// Why a fault spec is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultSpecError {
    #[error("the simulated {device} has no call `{call}`")]
    NoSuchCall { device: Device, call: String },
    #[error("nth counts from 1")]
    NthFromOne,
    #[error("a timeout after {after_s} s")]
    Timeout { after_s: f64 },
    #[error("a protective stop needs the arm's execute or move_to_named and a fraction in [0, 1]")]
    ProtectiveStop,
    #[error("a grasp miss needs the gripper's close")]
    GraspMiss,
    #[error("a slip needs the gripper's grip_status")]
    Slip,
    #[error("a dropped frame needs the camera's capture")]
    DropFrame,
}

/// Checks one fault spec: a known call, `nth` ≥ 1, sane parameters, an
/// effect that fits the device.
pub fn check_fault(spec: &FaultSpec) -> Result<(), FaultSpecError> {
    if !faults::known_calls(spec.device).contains(&spec.call.as_str()) {
        return Err(FaultSpecError::NoSuchCall {
            device: spec.device,
            call: spec.call.clone(),
        });
    }
    if spec.nth == 0 {
        return Err(FaultSpecError::NthFromOne);
    }
    match spec.effect {
        FaultEffect::Timeout { after_s } if !(after_s.is_finite() && after_s >= 0.0) => {
            Err(FaultSpecError::Timeout { after_s })
        }
        FaultEffect::ProtectiveStop { at_fraction }
            if !(spec.device == Device::Arm
                && (spec.call == "execute" || spec.call == "move_to_named")
                && (0.0..=1.0).contains(&at_fraction)) =>
        {
            Err(FaultSpecError::ProtectiveStop)
        }
        FaultEffect::GraspMiss if !(spec.device == Device::Gripper && spec.call == "close") => {
            Err(FaultSpecError::GraspMiss)
        }
        FaultEffect::Slip if !(spec.device == Device::Gripper && spec.call == "grip_status") => {
            Err(FaultSpecError::Slip)
        }
        FaultEffect::DropFrame if !(spec.device == Device::Camera && spec.call == "capture") => {
            Err(FaultSpecError::DropFrame)
        }
        _ => Ok(()),
    }
}

/// Checks a configuration: what [`SimCarrier::new`] refuses.
pub fn check_config(config: &SimCarrierConfig) -> Result<(), SimConfigError> {
    let camera = &config.camera;
    if !matches!((camera.width_px, camera.height_px), (640, 480) | (320, 240)) {
        return Err(SimConfigError::CameraResolution {
            width_px: camera.width_px,
            height_px: camera.height_px,
        });
    }
    for fov in [camera.hfov_rad, camera.vfov_rad] {
        if !(fov.is_finite() && fov > 0.0 && fov < std::f64::consts::PI) {
            return Err(SimConfigError::FieldOfView { value: fov });
        }
    }
    positive("the camera's minimum range", camera.min_range_m)?;
    positive("the camera's maximum range", camera.max_range_m)?;
    if camera.min_range_m >= camera.max_range_m {
        return Err(SimConfigError::EmptyRange {
            min_m: camera.min_range_m,
            max_m: camera.max_range_m,
        });
    }
    positive("the camera's frame period", camera.frame_period_s)?;
    if !(camera.depth_noise_m.is_finite() && camera.depth_noise_m >= 0.0) {
        return Err(SimConfigError::NotFinite {
            what: "the depth noise (non-negative)",
        });
    }
    fraction("the dropout probability", camera.dropout)?;
    positive("the base's speed", config.base.speed_m_s)?;
    positive("the base's yaw rate", config.base.yaw_rate_rad_s)?;
    positive(
        "the base's footprint radius",
        config.base.footprint_radius_m,
    )?;
    positive("the gripper's stroke", config.gripper_stroke_m)?;
    for (&v, &a) in config
        .max_velocity_rad_s
        .iter()
        .zip(&config.max_acceleration_rad_s2)
    {
        positive("a joint velocity limit", v)?;
        positive("a joint acceleration limit", a)?;
    }
    for v in config.mav_size_m {
        positive("the MAV's size", v)?;
    }
    if config.mav_size_m[1] > config.gripper_stroke_m {
        return Err(SimConfigError::MavTooWide {
            width_m: config.mav_size_m[1],
            stroke_m: config.gripper_stroke_m,
        });
    }
    if !config.kinematics.limits.contains(&config.rest_joints_rad) {
        return Err(SimConfigError::RestOutsideLimits);
    }
    finite_pose("world_from_base_start", &config.world_from_base_start)?;
    finite_pose("base_from_arm", &config.base_from_arm)?;
    finite_pose("gripper_from_camera", &config.gripper_from_camera)?;
    finite_pose("gripper_from_mav", &config.gripper_from_mav)?;
    finite_pose("base_from_dock", &config.base_from_dock)?;
    for (index, spec) in config.faults.iter().enumerate() {
        check_fault(spec).map_err(|reason| SimConfigError::Fault { index, reason })?;
    }
    Ok(())
}

/// The simulated carrier: four devices over one world.
///
/// The devices are public fields, so a caller can move them out and box
/// them (`Box::new(carrier.arm) as Box<dyn Arm>`); the handles
/// ([`SimCarrier::world`], [`SimCarrier::log`], …) stay valid afterwards
/// if taken first, or through [`SimCarrier::handles`].
#[derive(Debug)]
pub struct SimCarrier {
    pub base: SimBase,
    pub arm: SimArm,
    pub gripper: SimGripper,
    pub camera: SimCamera,
    shared: Arc<Shared>,
}

/// The carrier's handles without its devices (cloneable).
#[derive(Debug, Clone)]
pub struct SimHandles {
    shared: Arc<Shared>,
}

impl SimCarrier {
    /// Checks `config` ([`check_config`]) and builds the carrier: the base
    /// at `world_from_base_start`, the arm at `rest_joints_rad`, the
    /// gripper open and not activated, the MAV docked.
    pub fn new(config: SimCarrierConfig) -> Result<SimCarrier, SimConfigError> {
        check_config(&config)?;
        let shared = Arc::new(Shared::new(config));
        Ok(SimCarrier {
            base: SimBase {
                shared: shared.clone(),
                drives: 0,
            },
            arm: SimArm {
                shared: shared.clone(),
            },
            gripper: SimGripper {
                shared: shared.clone(),
            },
            camera: SimCamera {
                shared: shared.clone(),
                sequence: 0,
                dropped: 0,
            },
            shared,
        })
    }

    /// The handles, to keep after the devices are moved out.
    pub fn handles(&self) -> SimHandles {
        SimHandles {
            shared: self.shared.clone(),
        }
    }

    pub fn world(&self) -> SimWorld {
        self.handles().world()
    }

    pub fn log(&self) -> CommandLog {
        self.handles().log()
    }

    /// True while the gripper holds the MAV.
    pub fn mav_held(&self) -> watch::Receiver<bool> {
        self.handles().mav_held()
    }

    /// The arm's joint state, updated at 250 Hz while it moves.
    pub fn arm_state(&self) -> watch::Receiver<ArmState> {
        self.handles().arm_state()
    }

    /// Arms a fault at run time. See [`SimHandles::inject`].
    pub fn inject(&self, spec: FaultSpec) -> Result<(), SimConfigError> {
        self.handles().inject(spec)
    }
}

impl SimHandles {
    pub fn world(&self) -> SimWorld {
        SimWorld {
            shared: self.shared.clone(),
        }
    }

    pub fn log(&self) -> CommandLog {
        self.shared.log.clone()
    }

    /// True while the gripper holds the MAV; the drone simulator watches it
    /// to know when the drone is held and when it is let go.
    pub fn mav_held(&self) -> watch::Receiver<bool> {
        self.shared.mav_held.subscribe()
    }

    pub fn arm_state(&self) -> watch::Receiver<ArmState> {
        self.shared.arm_state.subscribe()
    }

    /// Arms a fault at run time. Its `nth` counts the calls of that
    /// method made *from now on*: `nth: 1` fails the next call. (Faults in
    /// the configuration count from the start, which is the same thing.)
    pub fn inject(&self, spec: FaultSpec) -> Result<(), SimConfigError> {
        check_fault(&spec).map_err(|reason| SimConfigError::Fault { index: 0, reason })?;
        lock(&self.shared.faults).inject(spec);
        Ok(())
    }
}
