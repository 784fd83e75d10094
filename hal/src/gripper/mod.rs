//! The gripper: its trait ([`Gripper`]), the in-world simulator ([`sim`])
//! and the Robotiq 2F protocol ([`robotiq`]: Modbus RTU and the URCap's
//! socket, with its protocol simulator in `robotiq::sim`).

pub mod robotiq;
pub mod sim;

use async_trait::async_trait;

use crate::Result;

/// What a closing gripper found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GraspOutcome {
    /// The fingers stopped on an object, this far apart.
    Grasped { width_m: f64 },
    /// The fingers closed fully: nothing between them.
    Missed,
}

/// What the fingers hold right now, as the device reports it (Robotiq:
/// `gOBJ` with `gPO`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GripStatus {
    /// The fingers are moving (`gOBJ = 0`).
    Moving { width_m: f64 },
    /// Stopped on an object, this far apart (`gOBJ` 1 or 2).
    Holding { width_m: f64 },
    /// At the requested position with nothing between them (`gOBJ = 3`):
    /// after a close, a miss, or an object that slipped out.
    Empty { width_m: f64 },
}

impl GripStatus {
    /// Whether the fingers hold an object.
    pub fn holding(&self) -> bool {
        matches!(self, GripStatus::Holding { .. })
    }

    /// The opening between the fingers, m.
    pub fn width_m(&self) -> f64 {
        match *self {
            GripStatus::Moving { width_m }
            | GripStatus::Holding { width_m }
            | GripStatus::Empty { width_m } => width_m,
        }
    }
}

/// A gripper fault, as the device reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GripperFault {
    /// The device's own code (Robotiq: the `gFLT` register).
    pub code: u8,
    pub description: String,
}

/// A two-finger adaptive gripper (Robotiq 2F-140-class).
///
/// Real device: Robotiq's URCap exposes an ASCII socket on the UR
/// controller's port 63352 (`SET ACT 1`, `SET GTO 1`, `SET POS n`,
/// `SET SPE n`, `SET FOR n`, `GET OBJ`, `GET POS`, `GET FLT`, each byte
/// 0–255); without the URCap the same registers are Modbus RTU over the
/// RS-485 adapter (`rACT`, `rGTO`, `rPR`, `rSP`, `rFR`; status `gOBJ`,
/// `gPO`, `gFLT`).
#[async_trait]
pub trait Gripper: Send {
    /// Activates (homes) the gripper. Idempotent. Robotiq: `SET ACT 1`,
    /// then wait for `gSTA = 3`.
    async fn activate(&mut self) -> Result<()>;

    /// Opens fully and returns when open. Robotiq: `SET POS 0`,
    /// `SET GTO 1`, wait for `gOBJ = 3`.
    ///
    /// Cancel safety: dropping the future leaves the fingers going to the
    /// commanded opening (a gripper stroke takes under a second and has no
    /// safer stopping point).
    async fn open(&mut self) -> Result<()>;

    /// Closes with at most `force_n` at `speed_m_s` and reports whether an
    /// object was grasped. Robotiq: `SET FOR`, `SET SPE`, `SET POS 255`,
    /// `SET GTO 1`, then `gOBJ`: 2 = contact while closing (grasped),
    /// 3 = reached the position (missed).
    ///
    /// Cancel safety: as `open`, the fingers keep closing.
    async fn close(&mut self, force_n: f64, speed_m_s: f64) -> Result<GraspOutcome>;

    /// The opening between the fingers, in metres. Robotiq: `gPO`.
    async fn position_m(&mut self) -> Result<f64>;

    /// The device's fault, if any. Robotiq: `gFLT` non-zero.
    async fn fault(&mut self) -> Result<Option<GripperFault>>;

    /// What the fingers hold now. Robotiq: `gOBJ` (2 holding after a
    /// close, 3 nothing: a miss or a slip) with `gPO`. A status read:
    /// cancel safe. The supervisor polls it while it carries the MAV (see
    /// [`watch_grip`]): a `Holding` that turns into anything else is a
    /// slip.
    async fn grip_status(&mut self) -> Result<GripStatus>;
}

/// Polls `gripper` every `period` and returns when it no longer holds an
/// object: `Ok(status)` with what it reports then, or the error that the
/// read failed with. Never returns while the grip holds, so the
/// supervisor races it against a motion that carries the MAV
/// (`tokio::select!` with the arm's `execute`) and turns its end into a
/// fault. Cancel safe (status reads only).
pub async fn watch_grip(
    gripper: &mut (dyn Gripper + '_),
    period: std::time::Duration,
) -> Result<GripStatus> {
    loop {
        let status = gripper.grip_status().await?;
        if !status.holding() {
            return Ok(status);
        }
        tokio::time::sleep(period).await;
    }
}
