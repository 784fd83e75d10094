//! The Tello driver: [`Mav`] over the SDK 2.0 text protocol.
//!
//! # Protocol
//! - Commands are UDP text datagrams to the drone's port 8889, from our
//!   command socket; the reply comes back to that socket: `ok`, `error …`
//!   or a value (`battery?` → `87`). `rc` is never answered. The drone
//!   attaches nothing to a reply that says which command it answers, so
//!   the driver has one command in flight at a time and drains stale
//!   datagrams from the socket before each send.
//! - The state string arrives on our state port (8890) at about 10 Hz
//!   once the drone is in SDK mode; see [`super::state`].
//! - After `streamon`, H.264 arrives on our video port (11111).
//!
//! # Retries
//! Only idempotent commands are retried (`command`, reads such as
//! `battery?`, `streamon`, `streamoff`), with `read_retries` extra attempts.
//! A motion (`takeoff`, `land`, `go`, `cw` …) is sent exactly once: a
//! resent motion the drone did hear would be flown twice. A lost answer is
//! resolved from the telemetry: `takeoff` succeeds when the motors are seen
//! running and the `ok` came, or without the `ok` once the height is above
//! [`AIRBORNE_HEIGHT_M`] and the climb has ended, or at the timeout if the
//! motors run (a launch from the gripper hovers at the release height);
//! `land` when the motors are seen stopped; a `go` or a turn whose `ok` has
//! not come by its timeout when the telemetry shows it done and the MAV
//! settled (under [`SETTLED_M_S`]): the height from `h`, the horizontal
//! move from the velocity integrated over the state stream, the turn from
//! the unwrapped yaw, each within a tolerance. Otherwise the move is not
//! confirmed: a [`crate::ErrorKind::Timeout`] error that says so.
//! `takeoff` never trusts the `ok` alone: a stale or duplicated `ok` must
//! not fake a takeoff; nor does a motion take an `ok` sooner than it could
//! have flown.
//!
//! `emergency` is the exception: it is resent every `emergency_resend`
//! until the telemetry shows the motors stopped (the drone often does not
//! answer it), for at most `emergency_timeout`.
//!
//! # Motors running
//! The state string has no motor flag. The driver infers it from `time`,
//! the whole seconds of motor-on time: the motors are running if `time`
//! increased within the last [`MOTOR_WINDOW`]. `time` ticks once a second
//! while they run, so a running motor is seen at most about a second after
//! it starts, and a stopped one [`MOTOR_WINDOW`] after the last tick. To
//! confirm a stop (`land`, `emergency`), the driver wants a state received
//! at least [`MOTOR_WINDOW`] after its command showing no tick; to confirm
//! a start (`takeoff`), a tick after the command.
//!
//! # Link loss
//! No state for `telemetry_timeout`: the link is lost ([`TelloDriver::link_alive`]),
//! and commands fail [`crate::ErrorKind::Disconnected`] at once or while waiting.
//! `land` and `stop` (hover) are the exceptions: the abort ladder's landing
//! must go out, so they are sent best-effort first and the link is checked
//! only to confirm them.
//!
//! # Cancel safety
//! A `takeoff`, `move_by` or `rotate` future dropped once its command is
//! sent and before it ends sends `stop` (hover in place) as it drops: one
//! non-blocking datagram, not answered for, not retried. `land` and
//! `emergency` are exempt: landing and stopped are the safe states, so
//! their commands stand. The other calls are single exchanges that move
//! nothing, or `stop` itself.
//!
//! Dropping the driver stops its background tasks.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use tokio::net::UdpSocket;
use tokio::sync::{oneshot, watch};
use tokio::task::JoinHandle;
use tokio::time::Instant;

use super::config::TelloConfig;
use super::state::TelloState;
use crate::device::{MavTelemetry, VideoSink, VideoStats};
use crate::types::error::{Device, Error, Result};

mod confirm;
mod mav;

use confirm::{Expected, Link, MotionWait, Odometry, StopOnDrop, motion_done};

/// The motors count as running if `time` increased within this window.
pub const MOTOR_WINDOW: Duration = Duration::from_secs(2);
/// A takeoff whose `ok` is lost is also confirmed by this height.
pub const AIRBORNE_HEIGHT_M: f64 = 0.5;
/// ... once the climb has ended: the vertical speed under this.
pub const CLIMB_ENDED_M_S: f64 = 0.1;
/// A motion whose `ok` is lost is confirmed only once the speed is under
/// this (the state's velocities are whole dm/s: at most 1 dm/s).
pub const SETTLED_M_S: f64 = 0.15;
/// A turn whose `ok` is lost is confirmed within this of the commanded
/// angle (and within 40 % of it, so that no turn never passes).
pub const TURN_TOLERANCE_DEG: f64 = 5.0;
/// A state gap longer than this is integrated as this long.
const MAX_ODOMETRY_STEP: Duration = Duration::from_secs(1);
/// How often a wait re-checks the link.
const LINK_POLL: Duration = Duration::from_millis(100);
/// Rotation rate assumed when sizing a turn's timeout, degrees per second.
const SLOWEST_YAW_RATE_DEG_S: f64 = 30.0;
/// No Tello turns faster than this: a turn's own `ok` cannot come sooner.
const FASTEST_YAW_RATE_DEG_S: f64 = 360.0;

/// What the background receivers have counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TelloCounters {
    /// State datagrams parsed and published.
    pub state_datagrams: u64,
    /// State datagrams from the drone that did not parse, or carried a
    /// negative motor time.
    pub parse_errors: u64,
    /// Datagrams from another IP than the drone's, dropped.
    pub foreign_datagrams: u64,
}

#[derive(Debug, Default)]
struct Counters {
    state_datagrams: AtomicU64,
    parse_errors: AtomicU64,
    foreign_datagrams: AtomicU64,
}

struct VideoTask {
    stop: oneshot::Sender<()>,
    task: JoinHandle<(UdpSocket, VideoSink, VideoStats)>,
}

/// The Tello SDK 2.0 driver.
pub struct TelloDriver {
    config: TelloConfig,
    /// Shared with [`StopOnDrop`].
    command: Arc<UdpSocket>,
    command_addr: SocketAddr,
    state_port: u16,
    video_port: u16,
    state_socket: Option<UdpSocket>,
    video_socket: Option<UdpSocket>,
    telemetry_tx: watch::Sender<Option<MavTelemetry>>,
    link_tx: Option<watch::Sender<Link>>,
    link_rx: watch::Receiver<Link>,
    counters: Arc<Counters>,
    state_task: Option<JoinHandle<()>>,
    video: Option<VideoTask>,
    connected: bool,
}

fn mav_io(message: impl Into<String>, e: std::io::Error) -> Error {
    Error::disconnected(Device::Mav, message).with_cause(e)
}

/// What a reply means for a command that wants `ok`.
fn is_error_reply(reply: &str) -> bool {
    reply.starts_with("error") || reply.starts_with("unknown command")
}

impl TelloDriver {
    /// Binds the command, state and video sockets of `config` (port 0
    /// picks one: see [`Self::state_port`] and [`Self::video_port`]). The
    /// drone is not contacted until [`Mav::connect`].
    ///
    /// # Errors
    /// `Disconnected` with the bind's I/O error.
    pub async fn bind(config: TelloConfig) -> Result<Self> {
        let command = UdpSocket::bind(config.command_bind).await.map_err(|e| {
            mav_io(
                format!("bind the command socket {}", config.command_bind),
                e,
            )
        })?;
        let state = UdpSocket::bind(config.state_bind)
            .await
            .map_err(|e| mav_io(format!("bind the state socket {}", config.state_bind), e))?;
        let video = UdpSocket::bind(config.video_bind)
            .await
            .map_err(|e| mav_io(format!("bind the video socket {}", config.video_bind), e))?;
        let local = |s: &UdpSocket, what: &str| {
            s.local_addr()
                .map_err(|e| mav_io(format!("the {what} socket's address"), e))
        };
        let command_addr = local(&command, "command")?;
        let state_port = local(&state, "state")?.port();
        let video_port = local(&video, "video")?.port();
        let (telemetry_tx, _) = watch::channel(None);
        let (link_tx, link_rx) = watch::channel(Link::default());
        Ok(Self {
            config,
            command: Arc::new(command),
            command_addr,
            state_port,
            video_port,
            state_socket: Some(state),
            video_socket: Some(video),
            telemetry_tx,
            link_tx: Some(link_tx),
            link_rx,
            counters: Arc::new(Counters::default()),
            state_task: None,
            video: None,
            connected: false,
        })
    }

    /// Our command socket's address (the drone replies here).
    pub fn command_addr(&self) -> SocketAddr {
        self.command_addr
    }

    /// The port the state stream must be sent to.
    pub fn state_port(&self) -> u16 {
        self.state_port
    }

    /// The port the video stream must be sent to.
    pub fn video_port(&self) -> u16 {
        self.video_port
    }

    /// Where the drone is; takes effect if called before [`Mav::connect`]
    /// (a test binds first, then starts a simulator that needs our ports).
    pub fn set_drone_addr(&mut self, addr: SocketAddr) {
        self.config.drone_addr = addr;
    }

    pub fn config(&self) -> &TelloConfig {
        &self.config
    }

    /// What the state receiver has counted.
    pub fn counters(&self) -> TelloCounters {
        TelloCounters {
            state_datagrams: self.counters.state_datagrams.load(Ordering::Relaxed),
            parse_errors: self.counters.parse_errors.load(Ordering::Relaxed),
            foreign_datagrams: self.counters.foreign_datagrams.load(Ordering::Relaxed),
        }
    }

    /// Whether a state arrived within `telemetry_timeout`.
    pub fn link_alive(&self) -> bool {
        self.link_rx.borrow().telemetry.is_some_and(|t| {
            Instant::now().saturating_duration_since(t.stamp) < self.config.telemetry_timeout
        })
    }

    fn spawn_state_task(&mut self) {
        let (Some(socket), Some(link_tx)) = (self.state_socket.take(), self.link_tx.take()) else {
            return;
        };
        let drone_ip = self.config.drone_addr.ip();
        let telemetry_tx = self.telemetry_tx.clone();
        let counters = Arc::clone(&self.counters);
        self.state_task = Some(tokio::spawn(async move {
            let mut buf = vec![0u8; 2048];
            let mut max_time_s: Option<i32> = None;
            let mut last_tick: Option<Instant> = None;
            let mut previous: Option<MavTelemetry> = None;
            let mut odometry = Odometry::default();
            loop {
                let (len, from) = match socket.recv_from(&mut buf).await {
                    Ok(received) => received,
                    Err(e) => {
                        tracing::debug!("tello: state receive: {e}");
                        tokio::time::sleep(LINK_POLL).await;
                        continue;
                    }
                };
                if from.ip() != drone_ip {
                    counters.foreign_datagrams.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let state = match TelloState::parse_bytes(&buf[..len]) {
                    Ok(state) => state,
                    Err(e) => {
                        counters.parse_errors.fetch_add(1, Ordering::Relaxed);
                        tracing::debug!("tello: bad state datagram: {e}");
                        continue;
                    }
                };
                // Motor-on time is never negative: such a datagram is
                // garbage, and would fake a tick with the next good one.
                if state.time_s < 0 {
                    counters.parse_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!("tello: state with a negative time {}", state.time_s);
                    continue;
                }
                let now = Instant::now();
                match max_time_s {
                    Some(max) if state.time_s > max => {
                        last_tick = Some(now);
                        max_time_s = Some(state.time_s);
                    }
                    // A reordered datagram is a second behind at most; a
                    // bigger step back is a restarted drone.
                    Some(max) if state.time_s < max.saturating_sub(2) => {
                        max_time_s = Some(state.time_s);
                    }
                    Some(_) => {}
                    None => max_time_s = Some(state.time_s),
                }
                let running = last_tick.is_some_and(|t| now.duration_since(t) < MOTOR_WINDOW);
                let telemetry = state.to_telemetry(now, running);
                odometry.advance(previous.as_ref(), &telemetry);
                previous = Some(telemetry);
                counters.state_datagrams.fetch_add(1, Ordering::Relaxed);
                telemetry_tx.send_replace(Some(telemetry));
                link_tx.send_replace(Link {
                    telemetry: Some(telemetry),
                    last_tick,
                    odometry,
                });
            }
        }));
    }

    /// `Disconnected` unless connected and the state is fresh.
    fn ensure_link(&self, what: &str) -> Result<()> {
        if !self.connected {
            return Err(Error::disconnected(
                Device::Mav,
                format!("{what}: not connected"),
            ));
        }
        if !self.link_alive() {
            return Err(Error::disconnected(
                Device::Mav,
                format!(
                    "{what}: no state for {:?}: the link is lost",
                    self.config.telemetry_timeout
                ),
            ));
        }
        Ok(())
    }

    /// Drains stale datagrams, then sends `command` once.
    async fn send_once(&mut self, command: &str) -> Result<()> {
        let mut buf = [0u8; 512];
        while let Ok((_, from)) = self.command.try_recv_from(&mut buf) {
            tracing::trace!("tello: drained a stale datagram from {from}");
        }
        tracing::debug!("tello: send `{command}`");
        self.command
            .send_to(command.as_bytes(), self.config.drone_addr)
            .await
            .map_err(|e| mav_io(format!("send `{command}`"), e))?;
        Ok(())
    }

    /// The next reply from the drone before `until`; `None` at `until`.
    /// With `check_link`, fails `Disconnected` when the state stops.
    async fn next_reply(
        &mut self,
        command: &str,
        until: Instant,
        check_link: bool,
    ) -> Result<Option<String>> {
        let mut buf = [0u8; 512];
        loop {
            let now = Instant::now();
            if now >= until {
                return Ok(None);
            }
            if check_link {
                self.ensure_link(&format!("`{command}`"))?;
            }
            let wake = until.min(now + LINK_POLL);
            tokio::select! {
                received = self.command.recv_from(&mut buf) => {
                    let (len, from) = received.map_err(|e| mav_io(format!("receive the reply to `{command}`"), e))?;
                    if from != self.config.drone_addr {
                        self.counters.foreign_datagrams.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    let text = String::from_utf8_lossy(&buf[..len]).trim().to_owned();
                    tracing::debug!("tello: `{command}` → `{}`", crate::text::Escaped(&text));
                    return Ok(Some(text));
                }
                _ = tokio::time::sleep_until(wake) => {}
            }
        }
    }

    /// An idempotent command: sent up to `1 + read_retries` times until a
    /// reply `accept` takes (others are stale and skipped); `error …` is
    /// `Rejected`.
    async fn request<T>(
        &mut self,
        command: &str,
        check_link: bool,
        accept: impl Fn(&str) -> Option<T>,
    ) -> Result<T> {
        let attempts = 1 + self.config.read_retries;
        // Answers that came but were not one (garbage, or stale).
        let mut unusable = 0u64;
        let mut last_unusable = None;
        for attempt in 1..=attempts {
            if check_link {
                self.ensure_link(&format!("`{command}`"))?;
            }
            self.send_once(command).await?;
            let until = Instant::now() + self.config.command_timeout;
            while let Some(reply) = self.next_reply(command, until, check_link).await? {
                if let Some(value) = accept(&reply) {
                    return Ok(value);
                }
                if is_error_reply(&reply) {
                    return Err(Error::rejected(
                        Device::Mav,
                        format!(
                            "`{command}`: the drone answered `{}`",
                            crate::text::Escaped(&reply)
                        ),
                    ));
                }
                unusable += 1;
                last_unusable = Some(reply);
            }
            tracing::debug!("tello: `{command}`: no answer (attempt {attempt} of {attempts})");
        }
        let what = match last_unusable {
            None => "no answer".to_owned(),
            Some(last) => format!(
                "{unusable} answers came but none was one (the last: `{}`)",
                crate::text::Escaped(&last)
            ),
        };
        Err(Error::timeout(
            Device::Mav,
            format!(
                "`{command}`: {what} in {attempts} attempts of {:?}",
                self.config.command_timeout
            ),
        ))
    }

    async fn request_ok(&mut self, command: &str, check_link: bool) -> Result<()> {
        self.request(command, check_link, |r| (r == "ok").then_some(()))
            .await
    }

    /// Arms a [`StopOnDrop`] for `command`, about to be sent.
    fn stop_on_drop(&self, command: &str) -> StopOnDrop {
        StopOnDrop {
            socket: Arc::clone(&self.command),
            drone_addr: self.config.drone_addr,
            command: command.to_owned(),
            armed: true,
        }
    }

    /// Waits for a sent motion (`takeoff`, `go`, a turn) to end; never
    /// resends it. Each round `done(self, got_ok)` says whether it has; an
    /// `error …` answer is `Rejected`; at `until`, `at_deadline(self,
    /// got_ok)` resolves it from the telemetry.
    async fn await_motion(
        &mut self,
        wait: MotionWait<'_>,
        done: impl Fn(&Self, bool) -> bool,
        at_deadline: impl FnOnce(&Self, bool) -> Result<()>,
    ) -> Result<()> {
        let command = wait.command;
        let mut got_ok = false;
        loop {
            if done(self, got_ok) {
                return Ok(());
            }
            let wake = wait.until.min(Instant::now() + LINK_POLL);
            match self.next_reply(command, wake, true).await? {
                Some(reply) if reply == "ok" => {
                    let after = wait.sent_at.elapsed();
                    if after < wait.min_ok_after {
                        tracing::debug!(
                            "`{command}`: an `ok` after {after:?} is too soon to be its own; ignored"
                        );
                    } else {
                        got_ok = true;
                    }
                }
                Some(reply) if is_error_reply(&reply) => {
                    return Err(Error::rejected(
                        Device::Mav,
                        format!("`{command}`: the drone answered `{reply}`"),
                    ));
                }
                Some(_) => {}
                None if Instant::now() >= wait.until => return at_deadline(self, got_ok),
                None => {}
            }
        }
    }

    /// A motion other than takeoff and land: sent once, done at its `ok`
    /// within `timeout` (see [`MotionWait`] for `min_duration`). Without
    /// the `ok`, the telemetry decides: done if it shows `expected` and the
    /// MAV settled, else `Timeout`, the move not confirmed.
    async fn motion(
        &mut self,
        command: &str,
        expected: Expected,
        timeout: Duration,
        min_duration: Duration,
    ) -> Result<()> {
        self.ensure_link(&format!("`{command}`"))?;
        let before = self.link();
        let guard = self.stop_on_drop(command);
        let sent_at = Instant::now();
        if let Err(e) = self.send_once(command).await {
            guard.disarm();
            return Err(e);
        }
        let wait = MotionWait {
            command,
            sent_at,
            until: sent_at + timeout,
            min_ok_after: min_duration,
        };
        let result = self
            .await_motion(
                wait,
                |_, got_ok| got_ok,
                |driver, _| match motion_done(expected, &before, &driver.link()) {
                    Ok(()) => {
                        tracing::warn!(
                            "tello: `{command}`: no `ok`, but the telemetry shows it done"
                        );
                        Ok(())
                    }
                    Err(why) => Err(Error::timeout(
                        Device::Mav,
                        format!(
                            "`{command}`: no `ok` in {timeout:?} and the move was not confirmed: \
                         {why} (not resent)"
                        ),
                    )),
                },
            )
            .await;
        guard.disarm();
        result
    }

    fn link(&self) -> Link {
        *self.link_rx.borrow()
    }

    /// A state received at least [`MOTOR_WINDOW`] after `since` shows the
    /// motors stopped.
    fn stopped_since(&self, since: Instant) -> bool {
        self.link()
            .telemetry
            .is_some_and(|t| t.stamp >= since + MOTOR_WINDOW && !t.motors_running)
    }

    /// `time` ticked after `since`.
    fn started_since(&self, since: Instant) -> bool {
        self.link().last_tick.is_some_and(|t| t > since)
    }
}

#[cfg(test)]
impl TelloDriver {
    /// Ends the state receiver, as a crash of it would.
    pub(crate) fn end_state_task(&mut self) {
        if let Some(task) = self.state_task.take() {
            task.abort();
        }
    }
}

impl Drop for TelloDriver {
    fn drop(&mut self) {
        if let Some(task) = self.state_task.take() {
            task.abort();
        }
        if let Some(video) = self.video.take() {
            video.task.abort();
        }
    }
}
