//! The simulated Robotiq 2F-140-class gripper.

use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;

use crate::device::{GraspOutcome, GripStatus, Gripper, GripperFault};
use crate::{Device, Error, Result};

use crate::sim::config::FaultEffect;
use crate::sim::lock;
use crate::sim::world::{MavLocation, Shared, SimWorld, secs};

/// The force range a close accepts, N (a 2F-140: 10–125 N).
pub const FORCE_RANGE_N: (f64, f64) = (10.0, 125.0);
/// The speed range a close accepts, m/s (a 2F-140: 30–250 mm/s).
pub const SPEED_RANGE_M_S: (f64, f64) = (0.03, 0.25);
/// The speed an `open` runs at.
pub const OPEN_SPEED_M_S: f64 = 0.15;
/// How long the first activation (homing) takes.
pub const ACTIVATION_TIME: Duration = Duration::from_millis(1500);
/// How far (m) the MAV's centre may be from where the fingers would hold
/// it for a close to grasp it.
pub const GRASP_POSITION_TOLERANCE_M: f64 = 0.02;
/// How far (rad) the MAV may be turned from how the fingers would hold it.
pub const GRASP_ANGLE_TOLERANCE_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;
/// How close (m, rad) to the dock a released MAV counts as docked again.
const DOCK_TOLERANCE: (f64, f64) = (0.02, GRASP_ANGLE_TOLERANCE_RAD);

/// The simulated gripper.
///
/// Models: activation before motion (`open` and `close` are `Rejected`
/// until `activate`; the status reads `position_m` and `fault` answer
/// anyway, as a Robotiq's registers do); strokes that take their length
/// over the speed; a grasp when the MAV lies between the fingers, that is
/// its centre within [`GRASP_POSITION_TOLERANCE_M`] and its attitude within
/// [`GRASP_ANGLE_TOLERANCE_RAD`] of `world_from_gripper · gripper_from_mav`
/// (at the dock or wherever it rests); the held MAV moves with the
/// gripper, and `open` lets it go where it is (back in the dock if it is
/// there). The hold state is published on
/// [`crate::sim::SimCarrier::mav_held`].
///
/// A slip is an injected fault (`Slip` on `grip_status`): the MAV leaves
/// the fingers where it is and they close on nothing.
///
/// Leaves out: other objects (the fingers close on nothing but the MAV),
/// force effects on the grasp, and device faults (`fault` is always
/// `None`; inject call faults instead). A dropped `open` or `close` future
/// completes the stroke at once (the real fingers go on to the commanded
/// position).
#[derive(Debug)]
pub struct SimGripper {
    pub(crate) shared: Arc<Shared>,
}

/// What a stroke leaves behind: applied at its end, or at once if its
/// future is dropped.
struct Stroke<'a> {
    shared: &'a Shared,
    opening_m: f64,
    hold: bool,
    armed: bool,
}

impl Stroke<'_> {
    fn apply(&mut self) {
        self.armed = false;
        let mut w = lock(&self.shared.world);
        w.gripper_opening_m = self.opening_m;
        if self.hold {
            w.mav = MavLocation::Held;
        }
        drop(w);
        if self.hold {
            self.shared.publish_held(true);
        }
    }
}

impl Drop for Stroke<'_> {
    fn drop(&mut self) {
        if self.armed {
            self.apply();
        }
    }
}

impl SimGripper {
    /// The world these fingers move in (another gripper model, the
    /// Robotiq simulator's, takes them over through it).
    pub fn world(&self) -> SimWorld {
        SimWorld {
            shared: self.shared.clone(),
        }
    }

    fn check_active(&self, call: &str) -> Result<()> {
        if lock(&self.shared.world).gripper_active {
            Ok(())
        } else {
            Err(Error::rejected(
                Device::Gripper,
                format!("{call}: the gripper is not activated"),
            ))
        }
    }

    /// Whether the MAV is where the closing fingers would hold it.
    fn mav_between_fingers(&self) -> bool {
        let w = lock(&self.shared.world);
        let held_at = self.shared.world_from_gripper(&w) * self.shared.config.gripper_from_mav;
        let actual = self.shared.world_from_mav(&w);
        let (dt, dr) = pose_error(&held_at, &actual);
        dt <= GRASP_POSITION_TOLERANCE_M && dr <= GRASP_ANGLE_TOLERANCE_RAD
    }
}

/// Translation distance and rotation angle between two poses.
pub(crate) fn pose_error(a: &crate::Pose, b: &crate::Pose) -> (f64, f64) {
    let dt = (a.translation.vector - b.translation.vector).norm();
    let dr = a.rotation.angle_to(&b.rotation);
    (dt, dr)
}

#[async_trait]
impl Gripper for SimGripper {
    async fn activate(&mut self) -> Result<()> {
        self.shared
            .enter(Device::Gripper, "activate", Some(String::new()))
            .await?;
        if lock(&self.shared.world).gripper_active {
            return Ok(());
        }
        tokio::time::sleep(ACTIVATION_TIME).await;
        lock(&self.shared.world).gripper_active = true;
        Ok(())
    }

    async fn open(&mut self) -> Result<()> {
        self.shared
            .enter(Device::Gripper, "open", Some(String::new()))
            .await?;
        self.check_active("open")?;
        let stroke_m = self.shared.config.gripper_stroke_m;
        let opening_m = {
            let mut w = lock(&self.shared.world);
            if w.mav == MavLocation::Held {
                // The fingers let go at once; the MAV stays where it is.
                let world_from_mav = self.shared.world_from_mav(&w);
                let (dt, dr) = pose_error(&world_from_mav, &self.shared.world_from_dock(&w));
                w.mav = if dt <= DOCK_TOLERANCE.0 && dr <= DOCK_TOLERANCE.1 {
                    MavLocation::Docked
                } else {
                    MavLocation::Free(world_from_mav)
                };
            }
            w.gripper_opening_m
        };
        self.shared.publish_held(false);
        let mut stroke = Stroke {
            shared: &self.shared,
            opening_m: stroke_m,
            hold: false,
            armed: true,
        };
        tokio::time::sleep(secs((stroke_m - opening_m) / OPEN_SPEED_M_S)).await;
        stroke.apply();
        Ok(())
    }

    async fn close(&mut self, force_n: f64, speed_m_s: f64) -> Result<GraspOutcome> {
        let detail = format!("{force_n:.0} N {speed_m_s:.3} m/s");
        let effect = self
            .shared
            .enter(Device::Gripper, "close", Some(detail))
            .await?;
        self.check_active("close")?;
        let in_range = |v: f64, (lo, hi): (f64, f64)| v.is_finite() && v >= lo && v <= hi;
        if !in_range(force_n, FORCE_RANGE_N) || !in_range(speed_m_s, SPEED_RANGE_M_S) {
            return Err(Error::rejected(
                Device::Gripper,
                format!(
                    "close: {force_n} N at {speed_m_s} m/s is outside {:?} N, {:?} m/s",
                    FORCE_RANGE_N, SPEED_RANGE_M_S
                ),
            ));
        }
        let width_m = self.shared.config.mav_size_m[1];
        let opening_m = lock(&self.shared.world).gripper_opening_m;
        let grasp = effect != Some(FaultEffect::GraspMiss)
            && opening_m >= width_m
            && self.mav_between_fingers();
        let (final_m, outcome) = if grasp {
            (width_m, GraspOutcome::Grasped { width_m })
        } else {
            (0.0, GraspOutcome::Missed)
        };
        let mut stroke = Stroke {
            shared: &self.shared,
            opening_m: final_m,
            hold: grasp,
            armed: true,
        };
        tokio::time::sleep(secs((opening_m - final_m) / speed_m_s)).await;
        stroke.apply();
        Ok(outcome)
    }

    async fn position_m(&mut self) -> Result<f64> {
        self.shared
            .enter(Device::Gripper, "position_m", None)
            .await?;
        Ok(lock(&self.shared.world).gripper_opening_m)
    }

    async fn fault(&mut self) -> Result<Option<GripperFault>> {
        self.shared.enter(Device::Gripper, "fault", None).await?;
        Ok(None)
    }

    async fn grip_status(&mut self) -> Result<GripStatus> {
        let effect = self
            .shared
            .enter(Device::Gripper, "grip_status", None)
            .await?;
        if effect == Some(FaultEffect::Slip) {
            self.shared
                .log
                .record(Device::Gripper, "slip", "(injected)");
            let world = SimWorld {
                shared: self.shared.clone(),
            };
            if world.let_go_of_mav() {
                lock(&self.shared.world).gripper_opening_m = 0.0;
            }
        }
        let w = lock(&self.shared.world);
        let width_m = w.gripper_opening_m;
        Ok(if w.mav == MavLocation::Held {
            GripStatus::Holding { width_m }
        } else {
            GripStatus::Empty { width_m }
        })
    }
}

/// The fingers' side of the world, for a gripper model other than
/// [`SimGripper`] that moves the same fingers (the Robotiq simulator's).
impl SimWorld {
    /// The MAV's width if it lies between the fingers where they would
    /// hold it and they stand at least that wide open.
    pub(crate) fn mav_between_fingers_m(&self) -> Option<f64> {
        let gripper = SimGripper {
            shared: self.shared.clone(),
        };
        let width_m = self.shared.config.mav_size_m[1];
        let opening_m = lock(&self.shared.world).gripper_opening_m;
        (opening_m >= width_m && gripper.mav_between_fingers()).then_some(width_m)
    }

    /// Sets the opening between the fingers.
    pub(crate) fn set_gripper_opening_m(&self, opening_m: f64) {
        lock(&self.shared.world).gripper_opening_m = opening_m;
    }

    /// Sets whether the gripper is activated.
    pub(crate) fn set_gripper_active(&self, active: bool) {
        lock(&self.shared.world).gripper_active = active;
    }

    /// The fingers close on the MAV: it moves with them from now on.
    pub(crate) fn hold_mav(&self) {
        lock(&self.shared.world).mav = MavLocation::Held;
        self.shared.publish_held(true);
    }

    /// The fingers let go of the MAV where it is (back in the dock if it
    /// is there). Returns whether they held it.
    pub(crate) fn let_go_of_mav(&self) -> bool {
        let mut w = lock(&self.shared.world);
        if w.mav != MavLocation::Held {
            return false;
        }
        let world_from_mav = self.shared.world_from_mav(&w);
        let (dt, dr) = pose_error(&world_from_mav, &self.shared.world_from_dock(&w));
        w.mav = if dt <= DOCK_TOLERANCE.0 && dr <= DOCK_TOLERANCE.1 {
            MavLocation::Docked
        } else {
            MavLocation::Free(world_from_mav)
        };
        drop(w);
        self.shared.publish_held(false);
        true
    }

    /// Records a command the gripper received (for the command log).
    pub(crate) fn record_gripper(&self, command: &str, detail: impl Into<String>) {
        self.shared.log.record(Device::Gripper, command, detail);
    }

    /// Counts a gripper call and returns the injected fault it meets, as
    /// a [`SimGripper`] call would (a dropped link is an error).
    pub(crate) fn gripper_fault_on(&self, call: &str) -> Result<Option<FaultEffect>> {
        lock(&self.shared.faults).on_call(Device::Gripper, call)
    }
}
