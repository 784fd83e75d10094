//! Scout: the scouting flight with video, the landing, and the arm's
//! retract to rest so the carrier is ready for its next mission.

use mavlaunch_hal::Device;
use nalgebra::Vector3;
use serde_json::json;

use super::{Done, HoverReport, LaunchChoice, ScoutNext};
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::custody::Custody;
use crate::supervisor::motion::{Retracted, retract};

/// The scouting flight: waypoints, video, then land.
#[derive(Debug)]
pub struct Scout {
    pub choice: LaunchChoice,
    pub hover: HoverReport,
}

/// Tello `go` needs at least one axis beyond 20 cm.
const MIN_MOVE_M: f64 = 0.2;
const SCOUT_SPEED_M_S: f64 = 0.5;

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI { r - t } else { r }
}

impl Scout {
    pub async fn run(self, ctx: &mut Ctx) -> Result<ScoutNext, Fault> {
        ctx.enter_step("Fly").await?;
        let mission = ctx.mission.clone();
        let sink = if mission.scout.video {
            ctx.products.video()
        } else {
            None
        };
        let video = match sink {
            Some(sink) => {
                ctx.call(Device::Mav, "streamon", |d| d.mav.video_on(sink))
                    .await?;
                true
            }
            None => false,
        };
        // The video stops whatever happens to the flight.
        let flown = self.flight(ctx, &mission).await;
        let stats = if video {
            ctx.ask(Device::Mav, "streamoff", |d| d.mav.video_off())
                .await
                .ok()
        } else {
            None
        };
        flown?;
        ctx.note("scout flight done", json!({ "video": stats.map(|s| json!({ "bytes": s.bytes, "frames": s.frames, "datagrams": s.datagrams })) }));
        ctx.enter_step("Retract").await?;
        let hold = match retract(ctx).await? {
            Retracted::AtRest | Retracted::Moved => None,
            Retracted::Stays(why) => Some(why),
        };
        Ok(ScoutNext::Done(Done {
            hover: Some(self.hover),
            video: stats,
            launch: Some(self.choice),
            hold,
        }))
    }

    /// The waypoints and the landing.
    async fn flight(&self, ctx: &mut Ctx, mission: &crate::config::Mission) -> Result<(), Fault> {
        let mut yaw_rad = 0.0;
        let mut at = Vector3::zeros();
        for (i, w) in mission.scout.waypoints.iter().enumerate() {
            let n = i + 1;
            let target = w.launch_from_waypoint.translation.vector;
            let target_yaw = w.launch_from_waypoint.rotation.euler_angles().2;
            let delta_launch = target - at;
            // In the MAV's current frame (yaw only).
            let delta_mav =
                nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), -yaw_rad) * delta_launch;
            if delta_mav.iter().any(|v| v.abs() >= MIN_MOVE_M) {
                let what = format!(
                    "move to waypoint {n} ({:.2}, {:.2}, {:.2}) m",
                    delta_mav.x, delta_mav.y, delta_mav.z
                );
                ctx.call(Device::Mav, what, |d| {
                    d.mav.move_by(delta_mav, SCOUT_SPEED_M_S)
                })
                .await?;
                at = target;
            } else if delta_mav.norm() > 1e-9 {
                ctx.note(
                    format!(
                        "waypoint {n}: a move of {:.2} m is below the MAV's 0.2 m minimum; skipped",
                        delta_mav.norm()
                    ),
                    json!({}),
                );
            }
            let turn = wrap(target_yaw - yaw_rad);
            if turn.abs() >= 1f64.to_radians() {
                let what = format!("turn {:.0}° at waypoint {n}", turn.to_degrees());
                ctx.call(Device::Mav, what, |d| d.mav.rotate(turn)).await?;
                yaw_rad = target_yaw;
            }
            ctx.call(Device::Mav, "keep-alive", |d| d.mav.keep_alive())
                .await?;
        }
        ctx.enter_step("Land").await?;
        ctx.call(Device::Mav, "land", |d| d.mav.land()).await?;
        ctx.set_motors_commanded(false);
        ctx.set_custody(Custody::Landed);
        Ok(())
    }
}
