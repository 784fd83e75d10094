//! Release: the takeoff command, then the gripper opens at the release
//! delay while the takeoff runs on; the telemetry shows the dip.

use std::time::Duration;

use mavlaunch_hal::Device;
use mavlaunch_hal::device::Gripper;

use super::{ConfirmHover, LaunchChoice, ReleaseNext};
use crate::supervisor::abort::AbortCause;
use crate::supervisor::context::{Ctx, Fault, set_custody_fields};
use crate::supervisor::custody::Custody;
use crate::supervisor::events::{EventKind, SENT};
use crate::supervisor::graph::StateId;

/// Takeoff, then the gripper opens at the release delay.
#[derive(Debug)]
pub struct Release {
    pub choice: LaunchChoice,
}

/// How long a question to the gripper may take in the release.
const GRIPPER_ASK_TIMEOUT: Duration = Duration::from_millis(500);
/// The open fingers must stand this far wider than the MAV they held for
/// it to count as clear of them.
const RELEASE_CLEARANCE_M: f64 = 0.005;

/// How wide the MAV between the fingers is: as the grasp measured it, else
/// its nominal width.
pub(super) fn held_width_m(grasp_width_m: Option<f64>, carrier: &crate::config::Carrier) -> f64 {
    grasp_width_m.unwrap_or(carrier.mav.size_m.y)
}

/// The gripper's opening, asked within [`GRIPPER_ASK_TIMEOUT`].
pub(super) async fn ask_opening_m(
    gripper: &mut dyn Gripper,
) -> Result<mavlaunch_hal::Result<f64>, tokio::time::error::Elapsed> {
    tokio::time::timeout(GRIPPER_ASK_TIMEOUT, gripper.position_m()).await
}

/// Whether fingers `opening_m` apart stand clear of a MAV `width_m` wide.
pub(super) fn clear_of(opening_m: f64, width_m: f64) -> bool {
    opening_m > width_m + RELEASE_CLEARANCE_M
}

impl Release {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ReleaseNext, Fault> {
        if ctx.mission.confirm.before_release {
            ctx.enter_step("ConfirmRelease").await?;
            ctx.gate("the release").await?;
        }
        ctx.enter_step("Takeoff").await?;
        let delay_s = ctx
            .mission
            .release
            .delay_secs
            .unwrap_or(ctx.carrier.mav.thrust_delay_secs);
        let delay = Duration::try_from_secs_f64(delay_s).unwrap_or(Duration::ZERO);
        ctx.set_motors_commanded(true);
        ctx.record(EventKind::Command {
            device: Device::Mav,
            command: "takeoff".into(),
            result: SENT.into(),
        });
        let open_path = format!("{}/Open", StateId::Release);
        // The takeoff runs on while the gripper opens: only disjoint fields
        // of the context are touched until it ends.
        let mut telemetry = ctx.devices.mav.telemetry();
        let mut takeoff = Box::pin(ctx.devices.mav.takeoff());
        let early = tokio::select! {
            r = &mut takeoff => Some(r),
            () = tokio::time::sleep(delay) => None,
        };
        let opened = if early.is_none() {
            // Custody turns at the open command, before the fingers move:
            // from here an abort lands the MAV (it may be flying free) and
            // never cuts its motors. A failed open is a fault; it turns
            // custody back to Gripped unless the fingers stand clear of the
            // MAV, or to Unknown when they cannot be read.
            // The open's record goes with the custody change's fsync: one
            // sync between the thrust delay and the open, not two.
            let command = format!("open (release, {delay_s:.3} s after takeoff)");
            ctx.recorder.record_buffered(
                &open_path,
                EventKind::Command {
                    device: Device::Gripper,
                    command: command.clone(),
                    result: SENT.into(),
                },
            );
            set_custody_fields(
                &mut ctx.custody,
                &mut ctx.recorder,
                &ctx.status,
                &open_path,
                Custody::Released,
            );
            let r = ctx.devices.gripper.open().await;
            let result = match &r {
                Ok(()) => "ok".to_owned(),
                Err(e) => format!("error: {e}"),
            };
            ctx.recorder.record(
                &open_path,
                EventKind::Command {
                    device: Device::Gripper,
                    command,
                    result,
                },
            );
            if r.is_err() {
                // A failed open may have left the MAV in the hand with its
                // motors spinning: unless the fingers say they are clear of
                // it, it is in the hand (and the abort cuts its motors).
                let width_m = held_width_m(ctx.grasp_width_m, &ctx.carrier);
                let back = match ask_opening_m(ctx.devices.gripper.as_mut()).await {
                    Ok(Ok(p)) if clear_of(p, width_m) => None,
                    Ok(Ok(_)) => Some(Custody::Gripped),
                    Ok(Err(_)) | Err(_) => Some(Custody::Unknown),
                };
                if let Some(custody) = back {
                    set_custody_fields(
                        &mut ctx.custody,
                        &mut ctx.recorder,
                        &ctx.status,
                        &open_path,
                        custody,
                    );
                }
            }
            Some(r)
        } else {
            None
        };
        // While the takeoff completes, the telemetry shows the dip.
        let mut lowest_m = f64::INFINITY;
        let done = match (&early, &opened) {
            (None, Some(Ok(()))) => loop {
                tokio::select! {
                    r = &mut takeoff => break Some(r),
                    changed = telemetry.changed() => {
                        if changed.is_err() {
                            break Some((&mut takeoff).await);
                        }
                        if let Some(t) = *telemetry.borrow_and_update() {
                            lowest_m = lowest_m.min(t.height_m);
                        }
                    }
                }
            },
            _ => None,
        };
        drop(takeoff);
        if let Some(r) = early {
            // Takeoff ended before the gripper opened: it failed (a held
            // MAV cannot complete it). The motors may spin: the abort's
            // emergency handles it; the gripper stays closed.
            return Err(match r {
                Ok(()) => ctx.fail(
                    AbortCause::Unexpected,
                    "takeoff",
                    "the takeoff reported complete while the MAV was still gripped",
                ),
                Err(e) => ctx.device_fault("takeoff", 1, &e),
            });
        }
        ctx.enter_step("Open").await?;
        if let Some(Err(e)) = opened {
            return Err(ctx.device_fault("open the gripper at release", 1, &e));
        }
        if let Some(done) = done {
            ctx.command(Device::Mav, "takeoff (confirmed)", &done);
            done.map_err(|e| ctx.device_fault("takeoff", 1, &e))?;
        }
        Ok(ReleaseNext::ConfirmHover(ConfirmHover {
            choice: self.choice,
            lowest_m,
        }))
    }
}
