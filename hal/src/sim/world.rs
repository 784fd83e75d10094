//! The one world every simulated device reads and moves: the base pose,
//! the arm's joints, the gripper and where the MAV is.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use nalgebra::{Point3, Vector3};
use tokio::sync::watch;
use tokio::time::Instant;

use crate::device::{ArmState, SafetyStatus};
use crate::{Device, Error, Pose, Result, Scene};

use super::config::{FaultEffect, SimCarrierConfig};
use super::faults::Faults;
use super::lock;
use super::log::CommandLog;

/// Where the MAV is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MavLocation {
    /// In the dock on the base: it moves with the base
    /// (`world_from_base · base_from_dock`).
    Docked,
    /// Between the gripper's fingers: it moves with the arm
    /// (`world_from_gripper · gripper_from_mav`).
    Held,
    /// Somewhere in the world (released away from the dock, or flown
    /// there): `world_from_mav`.
    Free(Pose),
}

/// The mutable state of the world.
#[derive(Debug, Clone)]
pub(crate) struct WorldState {
    pub world_from_base: Pose,
    pub base_moving: bool,
    pub joints_rad: [f64; 6],
    pub velocities_rad_s: [f64; 6],
    pub arm_moving: bool,
    /// Counts the stop line's stops: a motion that sees it change holds.
    pub arm_stops: u64,
    pub safety: SafetyStatus,
    /// When the current protective stop happened.
    pub protective_stop_at: Option<Instant>,
    pub gripper_active: bool,
    pub gripper_opening_m: f64,
    pub mav: MavLocation,
}

/// What every simulated device shares: the fixed configuration, the
/// world, the faults, the log and the published state.
#[derive(Debug)]
pub(crate) struct Shared {
    pub config: SimCarrierConfig,
    /// The world as it is now: the configuration's scene and the boxes that
    /// appeared since ([`Shared::add_box`]).
    scene: Mutex<Arc<Scene>>,
    pub world: Mutex<WorldState>,
    pub faults: Mutex<Faults>,
    pub log: CommandLog,
    pub mav_held: watch::Sender<bool>,
    pub arm_state: watch::Sender<ArmState>,
}

/// Seconds as a duration; negative or NaN is zero, too large is a year.
pub(crate) fn secs(s: f64) -> Duration {
    if s.is_nan() || s <= 0.0 {
        return Duration::ZERO;
    }
    Duration::try_from_secs_f64(s).unwrap_or(Duration::from_secs(365 * 24 * 3600))
}

impl Shared {
    pub(crate) fn new(config: SimCarrierConfig) -> Self {
        let state = WorldState {
            world_from_base: config.world_from_base_start,
            base_moving: false,
            joints_rad: config.rest_joints_rad,
            velocities_rad_s: [0.0; 6],
            arm_moving: false,
            arm_stops: 0,
            safety: SafetyStatus::Normal,
            protective_stop_at: None,
            gripper_active: false,
            gripper_opening_m: config.gripper_stroke_m,
            mav: MavLocation::Docked,
        };
        let (mav_held, _) = watch::channel(false);
        let (arm_state, _) = watch::channel(arm_state_of(&state));
        Self {
            faults: Mutex::new(Faults::new(&config.faults)),
            scene: Mutex::new(Arc::new(config.scene.clone())),
            config,
            world: Mutex::new(state),
            log: CommandLog::new(),
            mav_held,
            arm_state,
        }
    }

    /// The prologue of every device call: records it (when `detail` is
    /// given: commands, not status reads), counts it and plays out the
    /// fault it meets. A `Timeout` sleeps and fails, a dropped link fails;
    /// the device-specific effects are returned to the device.
    pub(crate) async fn enter(
        &self,
        device: Device,
        call: &str,
        detail: Option<String>,
    ) -> Result<Option<FaultEffect>> {
        if let Some(detail) = detail {
            self.log.record(device, call, detail);
        }
        let effect = lock(&self.faults).on_call(device, call)?;
        if let Some(FaultEffect::Timeout { after_s }) = effect {
            tokio::time::sleep(secs(after_s)).await;
            return Err(Error::timeout(
                device,
                format!("{call}: no answer within {after_s:.2} s (simulated)"),
            ));
        }
        Ok(effect)
    }

    /// The scene as it is now.
    pub(crate) fn scene(&self) -> Arc<Scene> {
        lock(&self.scene).clone()
    }

    /// A box appears in the world (an obstacle that was not there: a hand,
    /// a box moved into the way); every sensor sees it from now on.
    pub(crate) fn add_box(&self, b: crate::SceneBox) {
        let mut scene = lock(&self.scene);
        let mut next = scene.as_ref().clone();
        next.boxes.push(b);
        *scene = Arc::new(next);
    }

    pub(crate) fn world_from_gripper(&self, w: &WorldState) -> Pose {
        w.world_from_base
            * self.config.base_from_arm
            * self.config.kinematics.base_from_tool(&w.joints_rad)
    }

    pub(crate) fn world_from_camera(&self, w: &WorldState) -> Pose {
        self.world_from_gripper(w) * self.config.gripper_from_camera
    }

    pub(crate) fn world_from_dock(&self, w: &WorldState) -> Pose {
        w.world_from_base * self.config.base_from_dock
    }

    pub(crate) fn world_from_mav(&self, w: &WorldState) -> Pose {
        match w.mav {
            MavLocation::Docked => self.world_from_dock(w),
            MavLocation::Held => self.world_from_gripper(w) * self.config.gripper_from_mav,
            MavLocation::Free(pose) => pose,
        }
    }

    /// Publishes the arm's state to the watchers.
    pub(crate) fn publish_arm(&self, w: &WorldState) {
        self.arm_state.send_replace(arm_state_of(w));
    }

    /// Publishes whether the MAV is held, if it changed.
    pub(crate) fn publish_held(&self, held: bool) {
        self.mav_held.send_if_modified(|h| {
            let changed = *h != held;
            *h = held;
            changed
        });
    }
}

pub(crate) fn arm_state_of(w: &WorldState) -> ArmState {
    ArmState {
        positions_rad: w.joints_rad,
        velocities_rad_s: w.velocities_rad_s,
        safety: w.safety,
        moving: w.arm_moving,
        stamp: Instant::now(),
    }
}

/// A read handle on the simulated world (cloneable), for tests and for
/// the other simulators (the Tello's): where the base, the arm, the
/// gripper and the MAV are right now.
#[derive(Debug, Clone)]
pub struct SimWorld {
    pub(crate) shared: Arc<Shared>,
}

impl SimWorld {
    fn read<T>(&self, f: impl FnOnce(&Shared, &WorldState) -> T) -> T {
        let w = lock(&self.shared.world);
        f(&self.shared, &w)
    }

    /// The scene as it is now (boxes that appeared included).
    pub fn scene(&self) -> Arc<Scene> {
        self.shared.scene()
    }

    /// A box appears in the world now: every sensor sees it from here on.
    pub fn add_box(&self, b: crate::SceneBox) {
        self.shared.add_box(b);
    }

    pub fn config(&self) -> &SimCarrierConfig {
        &self.shared.config
    }

    pub fn world_from_base(&self) -> Pose {
        self.read(|_, w| w.world_from_base)
    }

    pub fn base_moving(&self) -> bool {
        self.read(|_, w| w.base_moving)
    }

    pub fn joints_rad(&self) -> [f64; 6] {
        self.read(|_, w| w.joints_rad)
    }

    pub fn arm_moving(&self) -> bool {
        self.read(|_, w| w.arm_moving)
    }

    pub fn safety(&self) -> SafetyStatus {
        self.read(|_, w| w.safety)
    }

    pub fn gripper_active(&self) -> bool {
        self.read(|_, w| w.gripper_active)
    }

    pub fn gripper_opening_m(&self) -> f64 {
        self.read(|_, w| w.gripper_opening_m)
    }

    /// `world_from_base · base_from_arm · base_from_tool(q)`.
    pub fn world_from_gripper(&self) -> Pose {
        self.read(|s, w| s.world_from_gripper(w))
    }

    /// `world_from_gripper · gripper_from_camera`.
    pub fn world_from_camera(&self) -> Pose {
        self.read(|s, w| s.world_from_camera(w))
    }

    /// `world_from_base · base_from_dock`.
    pub fn world_from_dock(&self) -> Pose {
        self.read(|s, w| s.world_from_dock(w))
    }

    pub fn mav_location(&self) -> MavLocation {
        self.read(|_, w| w.mav)
    }

    pub fn mav_held(&self) -> bool {
        self.read(|_, w| w.mav == MavLocation::Held)
    }

    /// Where the MAV is in the world, wherever it is.
    pub fn world_from_mav(&self) -> Pose {
        self.read(|s, w| s.world_from_mav(w))
    }

    /// How far the MAV is above the surface straight below it, metres:
    /// what its time-of-flight sensor reads (a ray cast down through the
    /// scene from the MAV's origin; the height above z = 0 when nothing is
    /// below).
    pub fn mav_clearance_m(&self) -> f64 {
        let origin = Point3::from(self.world_from_mav().translation.vector);
        self.scene()
            .ray_cast(&origin, &-Vector3::z())
            .unwrap_or(origin.z)
    }

    /// A person puts the MAV back on its dock (after a flight, or after an
    /// abort left it somewhere). Refused while the gripper holds it.
    pub fn redock(&self) -> bool {
        let mut w = lock(&self.shared.world);
        if w.mav == MavLocation::Held {
            return false;
        }
        w.mav = MavLocation::Docked;
        true
    }

    /// A person takes the MAV out of the hand (opening the fingers by
    /// hand, as the teach pendant's gripper control does) and sets it on
    /// its dock; wherever else it is, puts it back on the dock. What an
    /// operator asserts with `confirm --hold --custody docked`.
    pub fn hand_back_to_dock(&self) {
        let was_held = {
            let mut w = lock(&self.shared.world);
            let held = w.mav == MavLocation::Held;
            if held {
                w.gripper_opening_m = self.shared.config.gripper_stroke_m;
            }
            w.mav = MavLocation::Docked;
            held
        };
        if was_held {
            self.shared.publish_held(false);
        }
    }

    /// Puts the MAV somewhere in the world (the drone simulator, once it
    /// flies). Ignored while the gripper holds it: the fingers win.
    /// Returns whether the MAV was moved.
    pub fn set_world_from_mav(&self, world_from_mav: Pose) -> bool {
        let mut w = lock(&self.shared.world);
        if w.mav == MavLocation::Held {
            return false;
        }
        w.mav = MavLocation::Free(world_from_mav);
        true
    }
}
