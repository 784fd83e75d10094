//! `UrArm`: the arm trait on a real UR e-Series controller, through the
//! dashboard (power, brakes, unlock), our control program (sent to the
//! script port) and RTDE (the state at 500 Hz, set points into the
//! program's input registers, one per controller cycle).

use std::net::SocketAddr;
use std::time::Duration;

use async_trait::async_trait;
use tokio::time::Instant;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use crate::device::{Arm, ArmState, JointTrajectory, Progress, SafetyStatus, StopLine};
use crate::{Device, Error, ErrorKind, Result};

use super::config::UrConfig;
use super::dashboard::Dashboard;
use super::link::{ControllerState, InputSender, RtdeLink};
use super::script::{self, ProgramParams, command, state};
use super::sim::{robot_mode, runtime, safety_bits};

mod connect;

/// A live connection: the dashboard and RTDE.
#[derive(Debug)]
struct Connection {
    dashboard: Dashboard,
    rtde: RtdeLink,
    script_addr: SocketAddr,
}

/// A UR e-Series arm (CB3 controllers at 125 Hz).
///
/// Lifecycle: [`UrArm::new`] does no I/O; [`UrArm::connect`] (or the
/// first call) runs the whole setup: the dashboard's greeting, the
/// version, remote control, power on and brake release, the RTDE
/// handshake, then our program. A lost link is `Disconnected`; the next
/// call reconnects with back-off and runs the whole setup again, and a
/// motion is never resumed by the driver itself.
#[derive(Debug)]
pub struct UrArm {
    config: UrConfig,
    params: ProgramParams,
    link: Option<Connection>,
    /// The set-point sequence number last sent.
    sequence: i32,
    /// Per set point of the last motion: from the state package that
    /// triggered it to its being queued for the wire.
    latencies: Vec<Duration>,
    /// The current link's input side, for the stop line.
    stop_line: Arc<UrStopLine>,
}

/// The UR arm's stop line: queues the program's stop command on the
/// current RTDE link from the caller's thread; the writer puts it on the
/// wire at once and the program `stopj`s in its next cycle. A motion under
/// way sees the stop counted and ends `Cancelled`, sending nothing more.
#[derive(Debug, Default)]
pub struct UrStopLine {
    link: Mutex<Option<InputSender>>,
    stops: AtomicU64,
}

impl UrStopLine {
    fn set_link(&self, sender: Option<InputSender>) {
        *self.link.lock().unwrap_or_else(PoisonError::into_inner) = sender;
    }

    fn stops(&self) -> u64 {
        self.stops.load(Ordering::SeqCst)
    }
}

impl StopLine for UrStopLine {
    fn stop_now(&self, reason: &str) {
        self.stops.fetch_add(1, Ordering::SeqCst);
        let sender = self
            .link
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        match sender.map(|s| s.send_command(command::STOP)) {
            Some(Ok(())) => tracing::info!(target: "ur", "stop line ({reason}): stopj queued"),
            Some(Err(e)) => {
                tracing::warn!(target: "ur", "stop line ({reason}): {e}; the supervisor's stop follows");
            }
            None => tracing::warn!(target: "ur", "stop line ({reason}): no RTDE link"),
        }
    }
}

/// Sends the stop if a motion's future is dropped.
struct StopOnDrop<'a> {
    rtde: &'a RtdeLink,
    sequence: i32,
    armed: bool,
}

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        if self.armed {
            let _ = self.rtde.send_input(command::STOP, self.sequence, [0.0; 6]);
            tracing::debug!(target: "ur", "motion dropped: stopj sent");
        }
    }
}

fn safety_of(s: &ControllerState) -> SafetyStatus {
    if s.safety_status_bits & safety_bits::EMERGENCY_STOPPED != 0 {
        SafetyStatus::EmergencyStop
    } else if s.safety_status_bits & safety_bits::PROTECTIVE_STOPPED != 0 {
        SafetyStatus::ProtectiveStop
    } else {
        SafetyStatus::Normal
    }
}

fn max_abs_diff(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    (0..6).map(|j| (a[j] - b[j]).abs()).fold(0.0, f64::max)
}

impl UrArm {
    /// The driver for `config`; no I/O.
    pub fn new(config: UrConfig) -> Self {
        let params = ProgramParams {
            reg_offset: if config.upper_registers {
                script::UPPER_RANGE_OFFSET
            } else {
                0
            },
            watchdog_s: config.watchdog.as_secs_f64(),
            stop_decel_rad_s2: config.stop_deceleration_rad_s2,
        };
        Self {
            config,
            params,
            link: None,
            stop_line: Arc::new(UrStopLine::default()),
            sequence: 0,
            latencies: Vec::new(),
        }
    }

    /// The driver, connected and set up.
    pub async fn connect(config: UrConfig) -> Result<Self> {
        let mut arm = Self::new(config);
        arm.ensure().await?;
        Ok(arm)
    }

    pub fn config(&self) -> &UrConfig {
        &self.config
    }

    /// The controller version RTDE reported, once connected.
    pub fn controller_version(&self) -> Option<[u32; 4]> {
        self.link.as_ref().map(|c| c.rtde.controller_version)
    }

    /// The last motion's set-point latencies (state package in, set point
    /// queued out).
    pub fn setpoint_latencies(&self) -> &[Duration] {
        &self.latencies
    }

    fn drop_link(&mut self, e: &Error) {
        if e.kind() == ErrorKind::Disconnected {
            self.link = None;
        }
    }

    async fn execute_on_link(
        &mut self,
        trajectory: &JointTrajectory,
        progress: &Progress,
    ) -> Result<()> {
        let trajectory = JointTrajectory::new(trajectory.dt_s, trajectory.positions_rad.clone())
            .map_err(|e| Error::rejected(Device::Arm, format!("execute: {e}")).with_cause(e))?;
        let config = self.config.clone();
        let stop_line = self.stop_line.clone();
        let stops_before = stop_line.stops();
        let c = self.ensure().await?;
        let s = c.rtde.latest()?;
        match safety_of(&s) {
            SafetyStatus::Normal => {}
            other => {
                return Err(Error::rejected(
                    Device::Arm,
                    format!("execute: the arm is in {other:?}"),
                ));
            }
        }
        if s.robot_mode != robot_mode::RUNNING {
            return Err(Error::rejected(
                Device::Arm,
                format!("execute: robot mode {}, not running", s.robot_mode),
            ));
        }
        let program_ok = s.runtime_state == runtime::PLAYING
            && matches!(
                s.program_state,
                state::READY | state::STOPPED | state::WATCHDOG_STOP
            );
        if !program_ok {
            let mut c = self
                .link
                .take()
                .ok_or_else(|| Error::disconnected(Device::Arm, "no link"))?;
            self.sequence = s.program_sequence;
            let started = self.start_program(&mut c).await;
            self.link = Some(c);
            started?;
        }
        let c = self
            .link
            .as_ref()
            .ok_or_else(|| Error::disconnected(Device::Arm, "no link"))?;
        let s = c.rtde.latest()?;
        let off = max_abs_diff(&trajectory.first(), &s.actual_q);
        if off > config.start_tolerance_rad {
            return Err(Error::rejected(
                Device::Arm,
                format!(
                    "execute: the trajectory starts {off:.4} rad from the arm's joints (tolerance {} rad)",
                    config.start_tolerance_rad
                ),
            ));
        }
        // One set point per controller cycle.
        let cycle_s = 1.0 / c.rtde.frequency_hz;
        let n = (trajectory.duration_s() / cycle_s).ceil() as usize + 1;
        let last = trajectory.last();
        let addr = c.rtde.addr;
        let mut rx = c.rtde.state.clone();
        rx.borrow_and_update();
        let mut sequence = s.program_sequence;
        let first_sequence = sequence;
        let mut guard = StopOnDrop {
            rtde: &c.rtde,
            sequence,
            armed: true,
        };
        let wait = Duration::from_secs_f64((cycle_s * 50.0).max(0.1));
        let mut latencies = Vec::with_capacity(n);
        let mut next = 0usize;
        let mut settle_deadline = None;
        progress.report(0.0);
        let outcome = loop {
            let s = match RtdeLink::next_state(&mut rx, addr, wait).await {
                Ok(s) => s,
                Err(e) => {
                    break Err(Error::new(
                        Device::Arm,
                        e.kind(),
                        format!("execute: at set point {next} of {n}: {}", e.message()),
                    ));
                }
            };
            let pct = 100.0 * next as f64 / n as f64;
            if stop_line.stops() != stops_before {
                // The stop line sent the stop; nothing more goes out.
                guard.armed = false;
                break Err(Error::cancelled(
                    Device::Arm,
                    format!("execute: stopped by the stop line at {pct:.0} % of the trajectory"),
                ));
            }
            match safety_of(&s) {
                SafetyStatus::Normal => {}
                SafetyStatus::ProtectiveStop => {
                    break Err(Error::fault(
                        Device::Arm,
                        format!("execute: protective stop at {pct:.0} % of the trajectory"),
                    ));
                }
                SafetyStatus::EmergencyStop => {
                    break Err(Error::fault(
                        Device::Arm,
                        format!("execute: emergency stop at {pct:.0} % of the trajectory"),
                    ));
                }
            }
            // A watchdog stop left over from an earlier motion does not
            // count until the program took one of this motion's set points.
            let taken_ours = s.program_sequence != first_sequence;
            if taken_ours && s.program_state == state::WATCHDOG_STOP {
                break Err(Error::fault(
                    Device::Arm,
                    format!(
                        "execute: the program's watchdog stopped the arm at {pct:.0} % (set points came late)"
                    ),
                ));
            }
            if s.runtime_state != runtime::PLAYING {
                break Err(Error::fault(
                    Device::Arm,
                    format!(
                        "execute: the control program stopped (runtime state {}) at {pct:.0} %",
                        s.runtime_state
                    ),
                ));
            }
            if s.program_sequence != sequence {
                // The controller has not taken the last set point yet.
                continue;
            }
            let q = if next < n {
                let q = trajectory.sample(next as f64 * cycle_s);
                next += 1;
                progress.report(next as f64 / n as f64);
                q
            } else {
                if max_abs_diff(&s.actual_q, &last) <= config.goal_tolerance_rad {
                    let _ = c.rtde.send_input(command::IDLE, sequence, last);
                    break Ok(());
                }
                let deadline =
                    *settle_deadline.get_or_insert(Instant::now() + config.settle_timeout);
                if Instant::now() >= deadline {
                    break Err(Error::timeout(
                        Device::Arm,
                        format!(
                            "execute: the arm did not settle within {} rad of the last set point",
                            config.goal_tolerance_rad
                        ),
                    ));
                }
                last
            };
            sequence = sequence.wrapping_add(1);
            latencies.push(s.received.elapsed());
            if let Err(e) = c.rtde.send_input(command::STREAM, sequence, q) {
                break Err(e);
            }
            guard.sequence = sequence;
        };
        if outcome.is_ok() {
            guard.armed = false;
        }
        drop(guard);
        self.sequence = sequence;
        self.latencies = latencies;
        outcome
    }

    async fn stop_on_link(&mut self) -> Result<()> {
        let timeout = self.config.settle_timeout;
        let c = self.ensure().await?;
        let s = c.rtde.latest()?;
        // The program's own count: consistent even after a dropped motion.
        let sequence = s.program_sequence;
        if safety_of(&s) != SafetyStatus::Normal {
            return Ok(());
        }
        let still = s.actual_qd.iter().all(|v| v.abs() < 1e-6);
        if s.runtime_state != runtime::PLAYING {
            if still {
                return Ok(());
            }
            c.dashboard.expect("stop", "Stopped").await?;
            return Ok(());
        }
        c.rtde.send_input(command::STOP, sequence, [0.0; 6])?;
        let mut rx = c.rtde.state.clone();
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let s = RtdeLink::next_state(&mut rx, c.rtde.addr, left).await?;
            let still = s.actual_qd.iter().all(|v| v.abs() < 1e-6);
            if (s.program_state == state::STOPPED && still) || safety_of(&s) != SafetyStatus::Normal
            {
                return Ok(());
            }
        }
    }

    async fn clear_on_link(&mut self) -> Result<()> {
        let timeout = self.config.connect_timeout;
        let c = self.ensure().await?;
        let status = c.dashboard.safety_status().await?;
        match status.as_str() {
            "NORMAL" => return Ok(()),
            "PROTECTIVE_STOP" => {}
            s if s.contains("EMERGENCY") => {
                return Err(Error::rejected(
                    Device::Arm,
                    format!("clear_protective_stop: the arm is emergency stopped ({s})"),
                ));
            }
            s => {
                return Err(Error::rejected(
                    Device::Arm,
                    format!("clear_protective_stop: safety status {s}"),
                ));
            }
        }
        let reply = c.dashboard.command("unlock protective stop").await?;
        if !reply.contains("Protective stop releasing") {
            return Err(Error::rejected(
                Device::Arm,
                format!("clear_protective_stop: the controller refused: {reply}"),
            ));
        }
        let mut rx = c.rtde.state.clone();
        let deadline = Instant::now() + timeout;
        let sequence = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let s = RtdeLink::next_state(&mut rx, c.rtde.addr, left).await?;
            if safety_of(&s) == SafetyStatus::Normal {
                break s.program_sequence;
            }
        };
        c.dashboard.command("close safety popup").await?;
        self.sequence = sequence;
        // A protective stop only paused the program: start it afresh.
        let mut c = self
            .link
            .take()
            .ok_or_else(|| Error::disconnected(Device::Arm, "no link"))?;
        let _ = c.dashboard.command("stop").await;
        let started = self.start_program(&mut c).await;
        self.link = Some(c);
        started
    }
}

#[async_trait]
impl Arm for UrArm {
    fn stop_line(&self) -> Option<Arc<dyn StopLine>> {
        Some(self.stop_line.clone())
    }

    async fn state(&mut self) -> Result<ArmState> {
        let c = self.ensure().await?;
        let s = match c.rtde.latest() {
            Ok(s) => s,
            Err(e) => {
                self.drop_link(&e);
                return Err(e);
            }
        };
        Ok(ArmState {
            positions_rad: s.actual_q,
            velocities_rad_s: s.actual_qd,
            safety: safety_of(&s),
            moving: s.actual_qd.iter().any(|v| v.abs() > 1e-6) || s.program_state == state::BUSY,
            stamp: s.received,
        })
    }

    async fn execute(&mut self, trajectory: &JointTrajectory, progress: &Progress) -> Result<()> {
        tracing::debug!(target: "ur", "execute: {} samples, {:.2} s", trajectory.positions_rad.len(), trajectory.duration_s());
        let r = self.execute_on_link(trajectory, progress).await;
        if let Err(e) = &r {
            self.drop_link(e);
        }
        r
    }

    async fn stop(&mut self) -> Result<()> {
        tracing::debug!(target: "ur", "stop");
        let r = self.stop_on_link().await;
        if let Err(e) = &r {
            self.drop_link(e);
        }
        r
    }

    async fn clear_protective_stop(&mut self) -> Result<()> {
        tracing::debug!(target: "ur", "clear_protective_stop");
        let r = self.clear_on_link().await;
        if let Err(e) = &r {
            self.drop_link(e);
        }
        r
    }

    fn named_configuration(&self, name: &str) -> Option<[f64; 6]> {
        (name == "rest").then_some(self.config.rest_joints_rad)
    }

    async fn move_to_named(&mut self, name: &str, progress: &Progress) -> Result<()> {
        let Some(goal) = self.named_configuration(name) else {
            return Err(Error::rejected(
                Device::Arm,
                format!("move_to_named: no configuration named `{name}`"),
            ));
        };
        let current = self.state().await?.positions_rad;
        let Some(trajectory) = crate::sim::joint_move(
            current,
            goal,
            &self.config.max_velocity_rad_s,
            &self.config.max_acceleration_rad_s2,
            0.002,
        ) else {
            return Err(Error::rejected(
                Device::Arm,
                "move_to_named: no valid joint move",
            ));
        };
        self.execute(&trajectory, progress).await
    }
}
