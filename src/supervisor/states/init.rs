//! Init: connect the MAV, then preflight: the arm at rest and not
//! stopped, the gripper activated, the MAV docked with enough battery.

use mavlaunch_hal::Device;
use mavlaunch_hal::device::SafetyStatus;
use serde_json::json;

use super::{InitNext, Navigate};
use crate::supervisor::abort::AbortCause;
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::motion::{at_joints, rest_joints};

/// Preflight: devices linked, arm at rest and not stopped, gripper active,
/// MAV docked with enough battery.
#[derive(Debug)]
pub struct Init;

impl Init {
    pub async fn run(self, ctx: &mut Ctx) -> Result<InitNext, Fault> {
        ctx.enter_step("Connect").await?;
        ctx.call(Device::Mav, "connect", |d| d.mav.connect())
            .await?;

        ctx.enter_step("Preflight").await?;
        let arm = ctx
            .call(Device::Arm, "read the arm's state", |d| d.arm.state())
            .await?;
        ctx.tape.joints(arm.positions_rad);
        let refuse = |ctx: &Ctx, why: String| ctx.fail(AbortCause::Refused, "preflight", why);
        if arm.safety != SafetyStatus::Normal {
            return Err(refuse(ctx, format!("the arm is in {:?}", arm.safety)));
        }
        let rest = rest_joints(ctx);
        if !at_joints(&arm.positions_rad, &rest) {
            return Err(refuse(
                ctx,
                format!(
                    "the arm is not at rest: joints {:?}, rest {:?}",
                    arm.positions_rad, rest
                ),
            ));
        }
        // Activating a Robotiq re-homes its fingers (a full stroke): only
        // once the arm is known to be at rest and not stopped.
        ctx.call(Device::Gripper, "activate", |d| d.gripper.activate())
            .await?;
        let battery = ctx
            .call(Device::Mav, "battery?", |d| d.mav.battery_pct())
            .await?;
        let min = ctx.mission.scout.min_battery_pct;
        if f64::from(battery) < min {
            return Err(refuse(
                ctx,
                format!(
                    "the MAV's battery is at {battery} %, below the mission's minimum of {min} %"
                ),
            ));
        }
        let telemetry = *ctx.devices.mav.telemetry().borrow();
        if telemetry.is_some_and(|t| t.motors_running) {
            return Err(refuse(ctx, "the MAV's motors are running".into()));
        }
        ctx.note("preflight passed", json!({ "battery_pct": battery }));
        Ok(InitNext::Navigate(Navigate))
    }
}
