//! ConfirmHover: the MAV stands clear of the open fingers and its
//! telemetry shows it settled near the predicted height.

use mavlaunch_hal::Device;
use std::time::Duration;

use serde_json::json;

use super::release::{ask_opening_m, clear_of, held_width_m};
use super::{ConfirmHoverNext, LaunchChoice, Scout};
use crate::supervisor::abort::AbortCause;
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::custody::Custody;

/// The telemetry shows the MAV settled near the predicted height.
#[derive(Debug)]
pub struct ConfirmHover {
    pub choice: LaunchChoice,
    /// The lowest height the telemetry showed from the release on,
    /// relative to the takeoff point.
    pub lowest_m: f64,
}

/// What the hover showed against the prediction.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct HoverReport {
    pub predicted_dip_m: f64,
    pub observed_dip_m: f64,
    pub predicted_hover_z_m: f64,
    pub observed_hover_z_m: f64,
}

/// A keep-alive this often while the hover is confirmed (the Tello lands
/// by itself after 15 s without a command).
const HOVER_KEEP_ALIVE: Duration = Duration::from_secs(5);

impl ConfirmHover {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ConfirmHoverNext, Fault> {
        // Clear of the gripper: the fingers stand open wider than the MAV.
        let width_m = held_width_m(ctx.grasp_width_m, &ctx.carrier);
        match ask_opening_m(ctx.devices.gripper.as_mut()).await {
            Ok(Ok(p)) if clear_of(p, width_m) => {}
            Ok(Ok(p)) => {
                return Err(ctx.fail(
                    AbortCause::Unexpected,
                    "check the MAV is clear of the gripper",
                    format!(
                        "the fingers stand {:.1} mm apart, not clear of the {:.1} mm MAV",
                        p * 1e3,
                        width_m * 1e3
                    ),
                ));
            }
            Ok(Err(e)) => return Err(ctx.device_fault("read the gripper's opening", 1, &e)),
            Err(_) => {
                return Err(ctx.fail(
                    AbortCause::DeviceFault { arm_stopped: false },
                    "read the gripper's opening",
                    "no answer in time",
                ));
            }
        }
        let mut rx = ctx.devices.mav.telemetry();
        let mut keep_alive = tokio::time::interval(HOVER_KEEP_ALIVE);
        keep_alive.tick().await;
        let tolerance = ctx.mission.release.hover_tolerance_m;
        let predicted = &self.choice.setup.takeoff;
        let mut lowest = self.lowest_m;
        let mut settled_for = 0;
        let hover = loop {
            let changed = tokio::select! {
                changed = rx.changed() => changed,
                _ = keep_alive.tick() => {
                    let r = ctx.devices.mav.keep_alive().await;
                    ctx.command(Device::Mav, "keepalive", &r);
                    continue;
                }
            };
            if changed.is_err() {
                return Err(ctx.fail(
                    AbortCause::Unexpected,
                    "watch the hover",
                    "the telemetry stream ended",
                ));
            }
            let Some(t) = *rx.borrow_and_update() else {
                continue;
            };
            lowest = lowest.min(t.height_m);
            let near = (t.height_m - predicted.hover_z_m).abs() <= tolerance;
            let still = t.velocity_m_s.z.abs() < 0.1;
            settled_for = if t.motors_running && near && still {
                settled_for + 1
            } else {
                0
            };
            // About a second of steady telemetry at 10 Hz.
            if settled_for >= 10 {
                break t;
            }
        };
        let report = HoverReport {
            predicted_dip_m: predicted.dip_m,
            observed_dip_m: (-lowest).max(0.0),
            predicted_hover_z_m: predicted.hover_z_m,
            observed_hover_z_m: hover.height_m,
        };
        ctx.set_custody(Custody::Airborne);
        ctx.note(
            format!(
                "hovering at {:.2} m (predicted {:.2} m); dip {:.3} m (predicted {:.3} m)",
                report.observed_hover_z_m,
                report.predicted_hover_z_m,
                report.observed_dip_m,
                report.predicted_dip_m
            ),
            json!({ "hover": report }),
        );
        Ok(ConfirmHoverNext::Scout(Scout {
            choice: self.choice,
            hover: report,
        }))
    }
}
