//! [`Mav`] for the Tello driver, and its video receiver.

use std::io::Write;
use std::sync::atomic::Ordering;
use std::time::Duration;

use async_trait::async_trait;
use nalgebra::Vector3;
use tokio::net::UdpSocket;
use tokio::sync::{oneshot, watch};
use tokio::time::Instant;

use super::super::video::FrameCounter;
use super::confirm::{Expected, MotionWait};
use super::{
    AIRBORNE_HEIGHT_M, CLIMB_ENDED_M_S, FASTEST_YAW_RATE_DEG_S, LINK_POLL, SLOWEST_YAW_RATE_DEG_S,
    TelloDriver, VideoTask, is_error_reply,
};
use crate::device::{Mav, MavTelemetry, RcCommand, VideoSink, VideoStats};
use crate::types::error::{Device, Error, Result};

async fn receive_video(
    socket: UdpSocket,
    mut sink: VideoSink,
    mut stop: oneshot::Receiver<()>,
) -> (UdpSocket, VideoSink, VideoStats) {
    let mut stats = VideoStats::default();
    let mut counter = FrameCounter::new();
    let mut buf = vec![0u8; 65_536];
    let mut write = |bytes: &[u8], stats: &mut VideoStats, sink: &mut VideoSink| {
        stats.datagrams += 1;
        stats.bytes += bytes.len() as u64;
        counter.feed(bytes);
        stats.frames = counter.frames();
        if let Err(e) = sink.write_all(bytes) {
            tracing::warn!("tello: video sink: {e}");
        }
    };
    loop {
        tokio::select! {
            _ = &mut stop => break,
            received = socket.recv_from(&mut buf) => match received {
                Ok((len, _)) => write(&buf[..len], &mut stats, &mut sink),
                Err(e) => tracing::debug!("tello: video receive: {e}"),
            },
        }
    }
    // What has already arrived belongs to the stream.
    while let Ok((len, _)) = socket.try_recv_from(&mut buf) {
        write(&buf[..len], &mut stats, &mut sink);
    }
    (socket, sink, stats)
}

#[async_trait]
impl Mav for TelloDriver {
    /// `command` (retried) until `ok`, then the first state within
    /// `command_timeout`.
    async fn connect(&mut self) -> Result<()> {
        self.spawn_state_task();
        let garbage_before = self.counters.parse_errors.load(Ordering::Relaxed);
        self.request_ok("command", false).await?;
        let mut link = self.link_rx.clone();
        let first = tokio::time::timeout(
            self.config.command_timeout,
            link.wait_for(|l| l.telemetry.is_some()),
        )
        .await;
        match first {
            Ok(Ok(_)) => {
                self.connected = true;
                Ok(())
            }
            _ => {
                let garbage = self
                    .counters
                    .parse_errors
                    .load(Ordering::Relaxed)
                    .saturating_sub(garbage_before);
                let what = if garbage == 0 {
                    "no state arrived".to_owned()
                } else {
                    format!(
                        "{garbage} state datagrams arrived but none was a valid state (garbage; see the debug log)"
                    )
                };
                Err(Error::disconnected(
                    Device::Mav,
                    format!(
                        "connect: `command` answered but {what} on port {} in {:?}",
                        self.state_port, self.config.command_timeout
                    ),
                ))
            }
        }
    }

    async fn battery_pct(&mut self) -> Result<u8> {
        self.request("battery?", true, |r| {
            r.parse::<u8>().ok().filter(|b| *b <= 100)
        })
        .await
    }

    fn telemetry(&self) -> watch::Receiver<Option<MavTelemetry>> {
        self.telemetry_tx.subscribe()
    }

    async fn takeoff(&mut self) -> Result<()> {
        self.ensure_link("`takeoff`")?;
        if self.link().telemetry.is_some_and(|t| t.motors_running) {
            return Err(Error::rejected(
                Device::Mav,
                "`takeoff`: the motors already run (not sent)",
            ));
        }
        let guard = self.stop_on_drop("takeoff");
        let sent_at = Instant::now();
        if let Err(e) = self.send_once("takeoff").await {
            guard.disarm();
            return Err(e);
        }
        let wait = MotionWait {
            command: "takeoff",
            sent_at,
            until: sent_at + self.config.takeoff_land_timeout,
            min_ok_after: Duration::ZERO,
        };
        let result = self
            .await_motion(
                wait,
                |driver, got_ok| {
                    let climbed = driver.link().telemetry.is_some_and(|t| {
                        t.height_m >= AIRBORNE_HEIGHT_M && t.velocity_m_s.z.abs() < CLIMB_ENDED_M_S
                    });
                    driver.started_since(sent_at) && (got_ok || climbed)
                },
                |driver, got_ok| {
                    if driver.started_since(sent_at) {
                        tracing::warn!("tello: `takeoff`: no `ok`, but the motors run");
                        return Ok(());
                    }
                    Err(Error::timeout(
                        Device::Mav,
                        format!(
                            "`takeoff`: not airborne after {:?} (ok {}); not resent",
                            driver.config.takeoff_land_timeout,
                            if got_ok { "received" } else { "not received" }
                        ),
                    ))
                },
            )
            .await;
        guard.disarm();
        result
    }

    /// Sent whatever the telemetry says (a landing the drone hears is
    /// the safe outcome); the link is checked only to confirm it.
    async fn land(&mut self) -> Result<()> {
        let sent_at = Instant::now();
        self.send_once("land").await?;
        self.ensure_link("`land` (sent, unconfirmed)")?;
        let until = sent_at + self.config.takeoff_land_timeout;
        let mut refused: Option<String> = None;
        loop {
            if self.stopped_since(sent_at) {
                // Down, whether or not the drone said so (a refusal means
                // it was not flying).
                return Ok(());
            }
            if let Some(reply) = &refused
                && self.link().telemetry.is_some_and(|t| t.motors_running)
            {
                return Err(Error::rejected(
                    Device::Mav,
                    format!("`land`: the drone answered `{reply}`"),
                ));
            }
            let wake = until.min(Instant::now() + LINK_POLL);
            match self.next_reply("land", wake, true).await? {
                Some(reply) if is_error_reply(&reply) => refused = Some(reply),
                Some(_) => {}
                None if Instant::now() >= until => {
                    return Err(Error::timeout(
                        Device::Mav,
                        format!(
                            "`land`: the motors still run after {:?}; not resent",
                            self.config.takeoff_land_timeout
                        ),
                    ));
                }
                None => {}
            }
        }
    }

    async fn emergency(&mut self) -> Result<()> {
        let start = Instant::now();
        let until = start + self.config.emergency_timeout;
        let resend = self.config.emergency_resend.max(Duration::from_millis(10));
        let mut link = self.link_rx.clone();
        let mut link_closed = false;
        loop {
            if self.stopped_since(start) {
                return Ok(());
            }
            let now = Instant::now();
            if now >= until {
                break;
            }
            // A send that fails (the link re-associating) is tried again at
            // the next resend: giving up here would leave the motors on.
            if let Err(e) = self.send_once("emergency").await {
                tracing::warn!("`emergency` not sent ({e}); resending");
            }
            let next = until.min(now + resend);
            while Instant::now() < next {
                if self.stopped_since(start) {
                    return Ok(());
                }
                // A closed channel (the state receiver has ended) is no more
                // telemetry: wait for the next resend rather than spin.
                tokio::select! {
                    changed = link.changed(), if !link_closed => {
                        if changed.is_err() {
                            tracing::warn!("tello: `emergency`: the state receiver has ended");
                            link_closed = true;
                        }
                    }
                    _ = tokio::time::sleep_until(next) => {}
                }
            }
        }
        if self.link_alive() {
            Err(Error::fault(
                Device::Mav,
                format!(
                    "`emergency`: the motors still run after {:?}",
                    self.config.emergency_timeout
                ),
            ))
        } else {
            Err(Error::disconnected(
                Device::Mav,
                format!(
                    "`emergency`: no state to confirm the motors stopped in {:?}",
                    self.config.emergency_timeout
                ),
            ))
        }
    }

    /// `go x y z speed`, in cm and cm/s; the timeout is `command_timeout`
    /// plus the move's duration at that speed.
    async fn move_by(&mut self, offset_m: Vector3<f64>, speed_m_s: f64) -> Result<()> {
        let cm = offset_m.map(|v| (v * 100.0).round());
        let speed_cm_s = (speed_m_s * 100.0).round();
        let valid = cm.iter().all(|v| v.is_finite() && v.abs() <= 500.0)
            && cm.iter().any(|v| v.abs() >= 20.0)
            && (10.0..=100.0).contains(&speed_cm_s);
        if !valid {
            return Err(Error::rejected(
                Device::Mav,
                format!(
                    "move by {offset_m:?} m at {speed_m_s} m/s: the Tello's `go` takes \
                     coordinates within ±500 cm, one beyond ±20 cm, speed 10-100 cm/s"
                ),
            ));
        }
        let command = format!(
            "go {} {} {} {}",
            cm.x as i32, cm.y as i32, cm.z as i32, speed_cm_s as i32
        );
        let duration = Duration::from_secs_f64(cm.norm() / speed_cm_s);
        // The drone flies at most at the commanded speed: half the nominal
        // time is a safe floor for its own `ok`.
        self.motion(
            &command,
            Expected::Offset(cm / 100.0),
            self.config.command_timeout + duration,
            duration / 2,
        )
        .await
    }

    /// `ccw` (positive) or `cw` (negative), whole degrees, 1-360; a turn
    /// under half a degree does nothing.
    async fn rotate(&mut self, yaw_rad: f64) -> Result<()> {
        let deg = yaw_rad.to_degrees().round();
        if !deg.is_finite() || deg.abs() > 360.0 {
            return Err(Error::rejected(
                Device::Mav,
                format!("rotate by {yaw_rad} rad: the Tello turns 1-360 degrees"),
            ));
        }
        if deg == 0.0 {
            return Ok(());
        }
        let command = if deg > 0.0 {
            format!("ccw {}", deg as i32)
        } else {
            format!("cw {}", -deg as i32)
        };
        let duration = Duration::from_secs_f64(deg.abs() / SLOWEST_YAW_RATE_DEG_S);
        let fastest = Duration::from_secs_f64(deg.abs() / FASTEST_YAW_RATE_DEG_S);
        let expected = Expected::Turn(deg.to_radians());
        self.motion(
            &command,
            expected,
            self.config.command_timeout + duration,
            fastest,
        )
        .await
    }

    /// `rc roll pitch throttle yaw`, each clamped to ±100; not answered.
    async fn rc(&mut self, command: RcCommand) -> Result<()> {
        self.ensure_link("`rc`")?;
        let c = |v: i8| v.clamp(-100, 100);
        let text = format!(
            "rc {} {} {} {}",
            c(command.roll),
            c(command.pitch),
            c(command.throttle),
            c(command.yaw)
        );
        self.send_once(&text).await
    }

    /// Sends `command`: any command resets the drone's 15 s auto-land
    /// timer, and `command` does nothing else once in SDK mode (it is
    /// answered `ok`, so the link is checked too). Retried.
    async fn keep_alive(&mut self) -> Result<()> {
        self.request_ok("command", true).await
    }

    /// `stop`: SDK 2.0's hover-in-place, which works at any time, also
    /// during a move. Idempotent, so retried like a read. With the
    /// telemetry stale it is still sent, once, and the call fails
    /// `Disconnected`: a stop the drone hears is better than none.
    async fn hover(&mut self) -> Result<()> {
        if self.ensure_link("`stop`").is_err() {
            if let Err(e) = self.send_once("stop").await {
                tracing::warn!("tello: `stop` not sent: {e}");
            }
            // Should the state be back, the stop is confirmed below.
            self.ensure_link("`stop` (sent once, unconfirmed)")?;
        }
        self.request_ok("stop", true).await
    }

    /// `streamon` (retried), then a receiver writes every video datagram
    /// into `sink` as it arrives (the sink should be quick: a buffer, a
    /// file, a pipe).
    async fn video_on(&mut self, sink: VideoSink) -> Result<()> {
        if self.video.is_some() {
            return Err(Error::rejected(Device::Mav, "video on: already streaming"));
        }
        let Some(socket) = self.video_socket.take() else {
            return Err(Error::fault(
                Device::Mav,
                "video on: the video socket is gone",
            ));
        };
        let (stop, stop_rx) = oneshot::channel();
        let task = tokio::spawn(receive_video(socket, sink, stop_rx));
        self.video = Some(VideoTask { stop, task });
        let result = self.request_ok("streamon", true).await;
        if result.is_err() {
            let _ = self.video_off_receiver().await;
        }
        result
    }

    /// `streamoff` (retried); the receiver stops either way.
    async fn video_off(&mut self) -> Result<VideoStats> {
        let result = self.request_ok("streamoff", true).await;
        let stats = self.video_off_receiver().await?;
        result.map(|()| stats)
    }
}

impl TelloDriver {
    async fn video_off_receiver(&mut self) -> Result<VideoStats> {
        let Some(video) = self.video.take() else {
            return Err(Error::rejected(Device::Mav, "video off: not streaming"));
        };
        let _ = video.stop.send(());
        let (socket, mut sink, stats) = video.task.await.map_err(|e| {
            Error::fault(Device::Mav, "video off: the receiver failed").with_cause(e)
        })?;
        self.video_socket = Some(socket);
        sink.flush()
            .map_err(|e| Error::fault(Device::Mav, "video off: flush the sink").with_cause(e))?;
        tracing::debug!("tello: video: {stats:?}");
        Ok(stats)
    }
}
