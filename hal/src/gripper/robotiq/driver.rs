//! `RobotiqGripper: Gripper`: the trait's semantics on the Robotiq 2F's
//! registers, the same over the URCap socket and Modbus RTU.

use std::time::Duration;

use async_trait::async_trait;
use tokio::time::Instant;

use super::config::RobotiqConfig;
use super::link::Link;
use super::registers::{Command, Recovery, Status, describe_fault, fault_meaning, obj, sta};
use crate::device::{GraspOutcome, GripStatus, Gripper, GripperFault};
use crate::{Device, Error, Result};

/// The position `close` asks for (fully closed) and `open` (fully open).
const CLOSED: u8 = 255;
const OPEN: u8 = 0;

/// The real Robotiq 2F driver.
///
/// Every command is one write of the whole command (rACT, rGTO, rATR,
/// rPR, rSP, rFR): one `SET` line on the URCap, one function code 16
/// write of registers 1000–1002 on Modbus. A link task runs each request
/// to its end, so dropping a call's future never leaves half a command
/// on the wire, and the fingers go on to the position last written (a
/// stroke is under a second and has no safer stopping point).
#[derive(Debug)]
pub struct RobotiqGripper {
    link: Link,
    config: RobotiqConfig,
    /// The last status read showed the gripper activated: a move is then
    /// written at once, with no read before it (the release's latency).
    known_active: bool,
}

impl RobotiqGripper {
    /// Connects to the gripper (no command is sent).
    ///
    /// # Errors
    /// `Disconnected` if the socket, the serial device or the TCP
    /// address cannot be reached.
    pub async fn connect(config: RobotiqConfig) -> Result<Self> {
        let link = Link::connect(&config).await?;
        Ok(Self {
            link,
            config,
            known_active: false,
        })
    }

    pub fn config(&self) -> &RobotiqConfig {
        &self.config
    }

    /// Reads the raw status registers.
    ///
    /// # Errors
    /// The link's.
    pub async fn status(&mut self) -> Result<Status> {
        self.read().await
    }

    async fn read(&mut self) -> Result<Status> {
        let s = self.link.read().await?;
        self.known_active = s.sta == sta::ACTIVE && s.act;
        Ok(s)
    }

    fn opening_m(&self, s: &Status) -> f64 {
        self.config.scale.opening_m(s.position)
    }

    fn fault_error(call: &str, code: u8) -> Error {
        Error::fault(Device::Gripper, format!("{call}: {}", describe_fault(code)))
    }

    /// Waits until `pred` holds of the status, within `timeout`.
    async fn wait_for(
        &mut self,
        call: &str,
        what: &str,
        timeout: Duration,
        pred: impl Fn(&Status) -> bool,
    ) -> Result<Status> {
        let deadline = Instant::now() + timeout;
        loop {
            let s = self.read().await?;
            if pred(&s) {
                return Ok(s);
            }
            if s.flt != 0
                && fault_meaning(s.flt).1 == Recovery::RisingEdge
                && s.sta != sta::ACTIVATING
            {
                return Err(Self::fault_error(call, s.flt));
            }
            if Instant::now() >= deadline {
                return Err(Error::timeout(
                    Device::Gripper,
                    format!(
                        "{call}: {what} did not happen within {:.1} s (gSTA {}, gFLT {})",
                        timeout.as_secs_f64(),
                        s.sta,
                        s.flt
                    ),
                ));
            }
            tokio::time::sleep(self.config.poll_interval).await;
        }
    }

    /// Writes a move to `position` and waits until it ends: the echo shows
    /// the request and gOBJ is no longer 0. A fault is a `Fault`; a
    /// gripper not activated is `Rejected`; no change of gPO while gOBJ is
    /// 0 for the stall timeout is a `Timeout`.
    async fn stroke(&mut self, call: &str, position: u8, speed: u8, force: u8) -> Result<Status> {
        // rACT is part of every command: written to a gripper in reset it
        // would be the rising edge that activates (re-homes) it.
        if !self.known_active {
            let s = self.read().await?;
            if !self.known_active {
                return Err(Error::rejected(
                    Device::Gripper,
                    format!(
                        "{call}: the gripper is not activated (gSTA {}, gFLT {}); activate it first",
                        s.sta, s.flt
                    ),
                ));
            }
        }
        self.link
            .write(Command {
                act: true,
                gto: true,
                atr: false,
                ard: false,
                position,
                speed,
                force,
            })
            .await?;
        let mut last_position = None;
        let mut since = Instant::now();
        loop {
            let s = self.read().await?;
            if s.flt != 0 && s.flt != 9 {
                return Err(Self::fault_error(call, s.flt));
            }
            if s.sta != sta::ACTIVE {
                return Err(Error::rejected(
                    Device::Gripper,
                    format!("{call}: the gripper is not activated (gSTA {})", s.sta),
                ));
            }
            if s.requested == position && s.obj != obj::MOVING {
                return Ok(s);
            }
            if last_position != Some(s.position) {
                last_position = Some(s.position);
                since = Instant::now();
            } else if since.elapsed() > self.config.stall_timeout {
                return Err(Error::timeout(
                    Device::Gripper,
                    format!(
                        "{call}: the fingers are stuck at {:.1} mm (gPO {}, gOBJ {}, gPR {} for {position}) for {:.1} s",
                        self.opening_m(&s) * 1e3,
                        s.position,
                        s.obj,
                        s.requested,
                        self.config.stall_timeout.as_secs_f64()
                    ),
                ));
            }
            tokio::time::sleep(self.config.poll_interval).await;
        }
    }
}

#[async_trait]
impl Gripper for RobotiqGripper {
    /// Already active without a fault: nothing to do (re-homing would move
    /// the fingers round whatever they hold). Otherwise the reset (rACT
    /// 0, which with the activation after it is the rising edge that
    /// clears faults 10–15), then the activation, waiting for gSTA 3.
    async fn activate(&mut self) -> Result<()> {
        let s = self.read().await?;
        if s.sta == sta::ACTIVE && s.flt == 0 {
            return Ok(());
        }
        let timeout = self.config.activation_timeout;
        self.link.write(Command::default()).await?;
        self.wait_for("activate", "the reset (gSTA 0)", timeout, |s| {
            s.sta == sta::RESET && !s.act
        })
        .await?;
        self.link
            .write(Command {
                act: true,
                ..Command::default()
            })
            .await?;
        let s = self
            .wait_for("activate", "the activation (gSTA 3)", timeout, |s| {
                s.sta == sta::ACTIVE
            })
            .await?;
        if s.flt != 0 && s.flt != 9 {
            return Err(Self::fault_error("activate", s.flt));
        }
        Ok(())
    }

    async fn open(&mut self) -> Result<()> {
        let scale = self.config.scale;
        let (speed, force) = (
            scale.speed(self.config.open_speed_m_s),
            scale.force(self.config.open_force_n),
        );
        let s = self.stroke("open", OPEN, speed, force).await?;
        match s.obj {
            obj::AT_POSITION => Ok(()),
            _ => Err(Error::fault(
                Device::Gripper,
                format!(
                    "open: the fingers stopped on contact at {:.1} mm (gOBJ {})",
                    self.opening_m(&s) * 1e3,
                    s.obj
                ),
            )),
        }
    }

    async fn close(&mut self, force_n: f64, speed_m_s: f64) -> Result<GraspOutcome> {
        let scale = self.config.scale;
        let within = |v: f64, (lo, hi): (f64, f64)| v.is_finite() && v >= lo && v <= hi;
        if !within(force_n, scale.force_range_n) || !within(speed_m_s, scale.speed_range_m_s) {
            return Err(Error::rejected(
                Device::Gripper,
                format!(
                    "close: {force_n} N at {speed_m_s} m/s is outside {:?} N, {:?} m/s",
                    scale.force_range_n, scale.speed_range_m_s
                ),
            ));
        }
        let s = self
            .stroke(
                "close",
                CLOSED,
                scale.speed(speed_m_s),
                scale.force(force_n),
            )
            .await?;
        let width_m = self.opening_m(&s);
        match s.obj {
            // Contact while closing, with the fingers apart: an object.
            obj::CONTACT_CLOSING if width_m >= self.config.min_object_width_m => {
                Ok(GraspOutcome::Grasped { width_m })
            }
            // At the position, or "contact" with the fingers shut: nothing.
            obj::AT_POSITION | obj::CONTACT_CLOSING => Ok(GraspOutcome::Missed),
            _ => Err(Error::fault(
                Device::Gripper,
                format!("close: gOBJ {} (contact while opening) on a close", s.obj),
            )),
        }
    }

    async fn position_m(&mut self) -> Result<f64> {
        let s = self.read().await?;
        Ok(self.opening_m(&s))
    }

    async fn fault(&mut self) -> Result<Option<GripperFault>> {
        let s = self.read().await?;
        Ok((s.flt != 0).then(|| GripperFault {
            code: s.flt,
            description: describe_fault(s.flt),
        }))
    }

    async fn grip_status(&mut self) -> Result<GripStatus> {
        let s = self.read().await?;
        let width_m = self.opening_m(&s);
        Ok(match s.obj {
            obj::CONTACT_CLOSING | obj::CONTACT_OPENING
                if width_m >= self.config.min_object_width_m =>
            {
                GripStatus::Holding { width_m }
            }
            obj::MOVING => GripStatus::Moving { width_m },
            _ => GripStatus::Empty { width_m },
        })
    }
}
