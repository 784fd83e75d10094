//! What the driver's own waits read from the state stream, and how a
//! single-shot motion whose `ok` is lost is resolved from it.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Vector3;
use tokio::net::UdpSocket;
use tokio::time::Instant;

use super::{MAX_ODOMETRY_STEP, SETTLED_M_S, TURN_TOLERANCE_DEG};
use crate::device::MavTelemetry;

/// What the telemetry task publishes for the driver's own waits.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Link {
    pub(super) telemetry: Option<MavTelemetry>,
    /// When `time` last increased.
    pub(super) last_tick: Option<Instant>,
    pub(super) odometry: Odometry,
}

/// Dead reckoning from the state stream, to resolve a motion whose `ok`
/// is lost.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Odometry {
    /// The velocity integrated over time (trapezoids between states), in
    /// the MAV frame: a displacement only across a stretch without turns,
    /// which a `go` is.
    pub(super) travel_m: Vector3<f64>,
    /// The yaw, unwrapped: a full turn adds 2π.
    pub(super) yaw_rad: f64,
}

impl Odometry {
    pub(super) fn advance(&mut self, previous: Option<&MavTelemetry>, now: &MavTelemetry) {
        let Some(previous) = previous else {
            self.yaw_rad = now.yaw_rad;
            return;
        };
        let dt_s = now
            .stamp
            .saturating_duration_since(previous.stamp)
            .min(MAX_ODOMETRY_STEP)
            .as_secs_f64();
        self.travel_m += (previous.velocity_m_s + now.velocity_m_s) * (0.5 * dt_s);
        self.yaw_rad += wrap_angle_rad(now.yaw_rad - previous.yaw_rad);
    }
}

/// `angle_rad` in (-π, π].
fn wrap_angle_rad(angle_rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let wrapped = angle_rad.rem_euclid(TAU);
    if wrapped > PI { wrapped - TAU } else { wrapped }
}

/// What a single-shot motion changes, to resolve its lost `ok`.
#[derive(Debug, Clone, Copy)]
pub(super) enum Expected {
    /// A `go`: this displacement in the MAV frame, metres.
    Offset(Vector3<f64>),
    /// A turn, counter-clockwise, radians.
    Turn(f64),
}

/// How far off a move may end and still count as done: 10 cm and 20 % of
/// its length, never 40 % of it (a move that did not happen must fail).
fn offset_tolerance_m(distance_m: f64) -> f64 {
    (0.1 + 0.2 * distance_m).min(0.4 * distance_m)
}

/// What the telemetry lacks for a motion to count as done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(super) enum NotDone {
    #[error("no telemetry")]
    NoTelemetry,
    #[error("the motors have stopped")]
    MotorsStopped,
    #[error("still moving at {speed_m_s:.2} m/s")]
    StillMoving { speed_m_s: f64 },
    #[error(
        "the telemetry shows a move by ({:.2}, {:.2}, {:.2}) m, {miss_m:.2} m off \
         (tolerance {tolerance_m:.2} m)",
        seen_m.x, seen_m.y, seen_m.z
    )]
    Offset {
        seen_m: Vector3<f64>,
        miss_m: f64,
        tolerance_m: f64,
    },
    #[error(
        "the telemetry shows a turn by {seen_deg:.1}°, {miss_deg:.1}° off (tolerance \
         {tolerance_deg:.1}°)"
    )]
    Turn {
        seen_deg: f64,
        miss_deg: f64,
        tolerance_deg: f64,
    },
}

/// Whether the telemetry `after` shows `expected` done since `before`,
/// and the MAV settled; `Err` says what is missing.
pub(super) fn motion_done(expected: Expected, before: &Link, after: &Link) -> Result<(), NotDone> {
    let (Some(b), Some(a)) = (before.telemetry, after.telemetry) else {
        return Err(NotDone::NoTelemetry);
    };
    if !a.motors_running {
        return Err(NotDone::MotorsStopped);
    }
    let speed_m_s = a.velocity_m_s.norm();
    if speed_m_s >= SETTLED_M_S {
        return Err(NotDone::StillMoving { speed_m_s });
    }
    match expected {
        Expected::Offset(offset_m) => {
            // Height from `h`; across from the integrated velocity.
            let travel_m = after.odometry.travel_m - before.odometry.travel_m;
            let seen_m = Vector3::new(travel_m.x, travel_m.y, a.height_m - b.height_m);
            let miss_m = (seen_m - offset_m).norm();
            let tolerance_m = offset_tolerance_m(offset_m.norm());
            if miss_m > tolerance_m {
                return Err(NotDone::Offset {
                    seen_m,
                    miss_m,
                    tolerance_m,
                });
            }
        }
        Expected::Turn(yaw_rad) => {
            let seen_rad = after.odometry.yaw_rad - before.odometry.yaw_rad;
            let miss_deg = (seen_rad - yaw_rad).abs().to_degrees();
            let tolerance_deg = TURN_TOLERANCE_DEG.min(0.4 * yaw_rad.abs().to_degrees());
            if miss_deg > tolerance_deg {
                return Err(NotDone::Turn {
                    seen_deg: seen_rad.to_degrees(),
                    miss_deg,
                    tolerance_deg,
                });
            }
        }
    }
    Ok(())
}

/// Sends `stop` (hover) if dropped armed: a motion future dropped before
/// it ends leaves the drone commanded to stop. The send cannot wait in
/// `drop`: it is one non-blocking try, logged if it fails.
pub(super) struct StopOnDrop {
    pub(super) socket: Arc<UdpSocket>,
    pub(super) drone_addr: SocketAddr,
    pub(super) command: String,
    pub(super) armed: bool,
}

impl StopOnDrop {
    /// The motion has ended (done or failed): nothing to do on drop.
    pub(super) fn disarm(mut self) {
        self.armed = false;
    }
}

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        if !self.armed {
            return;
        }
        match self.socket.try_send_to(b"stop", self.drone_addr) {
            Ok(_) => tracing::warn!(
                "tello: `{}` dropped before it ended: `stop` sent",
                self.command
            ),
            Err(e) => tracing::warn!(
                "tello: `{}` dropped before it ended; `stop` not sent: {e}",
                self.command
            ),
        }
    }
}

/// A sent motion's wait: its `ok` is wanted by `until`, and one sooner
/// than `min_ok_after` the send cannot be its own (the drone cannot have
/// got there): a late or duplicated answer to an earlier command.
pub(super) struct MotionWait<'a> {
    pub(super) command: &'a str,
    pub(super) sent_at: Instant,
    pub(super) until: Instant,
    pub(super) min_ok_after: Duration,
}
