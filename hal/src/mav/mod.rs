//! The MAV: its trait ([`Mav`]) and the Tello SDK 2.0 over UDP
//! ([`tello`], with its protocol simulator in `tello::sim`). The in-world
//! carrier has no MAV of its own: its MAV is the Tello simulator.

pub mod tello;

use async_trait::async_trait;
use nalgebra::Vector3;
use tokio::sync::watch;
use tokio::time::Instant;

use crate::Result;

/// The MAV's state as its telemetry reports it, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MavTelemetry {
    /// Height above the takeoff point (Tello: `h`, barometric and
    /// vision-fused, centimetres on the wire).
    pub height_m: f64,
    /// Distance to the ground below (Tello: `tof`, the time-of-flight
    /// sensor).
    pub tof_m: f64,
    pub battery_pct: u8,
    /// Velocity in the MAV's frame (x forward, y left, z up).
    pub velocity_m_s: Vector3<f64>,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    /// Total motor-on time (Tello: `time`, whole seconds).
    pub motor_time_s: f64,
    /// Whether the motors are running, as the driver infers it from the
    /// stream (see the driver's documentation).
    pub motors_running: bool,
    /// When this state was received, on tokio time.
    pub stamp: Instant,
}

/// A stick command: each channel in [-100, 100], as the Tello's `rc a b c d`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RcCommand {
    /// Left (-) / right (+).
    pub roll: i8,
    /// Back (-) / forward (+).
    pub pitch: i8,
    /// Down (-) / up (+).
    pub throttle: i8,
    /// Counter-clockwise (-) / clockwise (+).
    pub yaw: i8,
}

/// Where the video stream goes.
pub type VideoSink = Box<dyn std::io::Write + Send>;

/// What a video stream delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VideoStats {
    pub bytes: u64,
    /// Coded pictures (H.264 slices that start a picture).
    pub frames: u64,
    pub datagrams: u64,
}

/// The micro aerial vehicle (a RYZE Tello, SDK 2.0).
///
/// Real device: text commands over UDP to the drone's port 8889, each
/// answered `ok`, `error …` or a value; the state string streamed to the
/// client's port 8890 at about 10 Hz; H.264 to the client's port 11111
/// after `streamon`. The drone lands by itself 15 s after its last
/// command.
///
/// Cancel safety: every motion method says what dropping its future
/// does. Dropping `takeoff`, `move_by` or `rotate` before it returns
/// leaves the MAV commanded to stop (hover in place); `land` and
/// `emergency` are exempt, their command standing, since landing and
/// stopped are the safe states.
#[async_trait]
pub trait Mav: Send {
    /// Opens the link and enters SDK mode (Tello: `command` until `ok`),
    /// then waits for the first telemetry.
    async fn connect(&mut self) -> Result<()>;

    /// The battery charge, percent. Tello: `battery?` (retried: a read).
    async fn battery_pct(&mut self) -> Result<u8>;

    /// The latest telemetry, `None` before the first. The driver keeps it
    /// current in the background.
    fn telemetry(&self) -> watch::Receiver<Option<MavTelemetry>>;

    /// Takes off and returns once the telemetry shows the MAV airborne.
    /// Tello: `takeoff`, answered `ok` when the climb ends; never resent
    /// blindly — a lost answer is resolved from the telemetry.
    ///
    /// Cancel safety: dropping the future before it returns commands a
    /// stop (Tello: `stop`, sent as it drops): the MAV hovers where the
    /// climb was, or its motors run in the gripper. The supervisor
    /// follows with `land` or `emergency`.
    async fn takeoff(&mut self) -> Result<()>;

    /// Lands and returns once the motors have stopped. Tello: `land`, sent
    /// even when the telemetry is stale (the link is checked to confirm
    /// the landing, not to send it).
    ///
    /// Cancel safety: exempt from the stop on drop: the landing goes on,
    /// landed being the safe state.
    async fn land(&mut self) -> Result<()>;

    /// Stops the motors at once, wherever the MAV is. Returns when the
    /// telemetry shows them stopped. Tello: `emergency`, resent until
    /// then (the drone often does not answer it).
    ///
    /// Cancel safety: exempt from the stop on drop: what was sent stands,
    /// and dropping ends the resending.
    async fn emergency(&mut self) -> Result<()>;

    /// Moves by `offset_m` in the MAV's frame (x forward, y left, z up) at
    /// `speed_m_s`, and returns when there. Tello: `go x y z speed`, in
    /// centimetres in the same axes, each coordinate within ±500 and at
    /// least one beyond ±20 (shorter moves are `Rejected`), speed 10–100
    /// cm/s.
    ///
    /// Never resent blindly: a lost answer is resolved from the telemetry.
    ///
    /// Cancel safety: dropping the future before it returns stops the
    /// motion (Tello: `stop`, sent as it drops); the MAV hovers where it
    /// is.
    async fn move_by(&mut self, offset_m: Vector3<f64>, speed_m_s: f64) -> Result<()>;

    /// Turns by `yaw_rad` (counter-clockwise positive) on the spot. Tello:
    /// `ccw` or `cw` in whole degrees; never resent blindly, as `move_by`.
    ///
    /// Cancel safety: as `move_by`, dropping the future stops the turn.
    async fn rotate(&mut self, yaw_rad: f64) -> Result<()>;

    /// Stops any move and hovers where it is. Tello: `stop`, which the
    /// SDK accepts at any time (other commands are ignored during a move);
    /// idempotent, so retried.
    async fn hover(&mut self) -> Result<()>;

    /// Sends a stick command. Tello: `rc a b c d`, which is never answered.
    async fn rc(&mut self, command: RcCommand) -> Result<()>;

    /// Tells the MAV the mission still wants it flying, so its own
    /// auto-land timer does not fire. Only the supervisor's loop calls
    /// this: if the executive dies, the MAV lands by itself. Tello: any
    /// command resets the 15 s timer; the driver sends `command`.
    async fn keep_alive(&mut self) -> Result<()>;

    /// Starts the video stream into `sink`. Tello: `streamon`, then H.264
    /// datagrams on the video port.
    async fn video_on(&mut self, sink: VideoSink) -> Result<()>;

    /// Stops the video stream, flushes the sink and reports what arrived.
    /// Tello: `streamoff`.
    async fn video_off(&mut self) -> Result<VideoStats>;
}
