//! The simulated UR5e-class arm.

use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use tokio::sync::watch;
use tokio::time::Instant;

use crate::device::{Arm, ArmState, JointTrajectory, Progress, SafetyStatus, StopLine};
use crate::{Device, Error, Result};

use crate::sim::config::FaultEffect;
use crate::sim::lock;
use crate::sim::world::{Shared, SimWorld};

/// How far (rad, per joint) a trajectory's first sample may be from the
/// arm's joints.
pub const START_TOLERANCE_RAD: f64 = 0.01;

/// How often the simulated controller updates the joints: 250 Hz.
pub const ARM_STEP: Duration = Duration::from_millis(4);

/// How long a protective stop refuses to be cleared, like a UR controller.
pub const PROTECTIVE_STOP_HOLD: Duration = Duration::from_secs(5);

/// The sample period of the named moves' profiles.
const NAMED_MOVE_DT_S: f64 = 0.004;

/// The simulated arm.
///
/// Models: a perfect position-controlled arm that follows the set points
/// exactly at their timing, updating the shared world (and the watchers of
/// [`SimArm::watch_state`]) every [`ARM_STEP`]; velocities by finite
/// differences; the start check of `execute` ([`START_TOLERANCE_RAD`]);
/// protective stops (injected) that freeze the arm and refuse to clear for
/// [`PROTECTIVE_STOP_HOLD`]; stops that take effect at once (no
/// deceleration ramp); named moves (`rest`) as synchronized trapezoidal
/// joint moves within the configured velocity and acceleration limits.
///
/// Leaves out: dynamics, tracking error, collisions (nothing stops the
/// arm hitting the scene unless a fault is injected), emergency stops
/// (never entered), joint limit checks beyond the kinematics' limits.
#[derive(Debug)]
pub struct SimArm {
    pub(crate) shared: Arc<Shared>,
}

/// Marks the arm stopped if a motion's future is dropped.
struct MotionGuard<'a> {
    shared: &'a Shared,
    call: &'static str,
    armed: bool,
}

impl Drop for MotionGuard<'_> {
    fn drop(&mut self) {
        if !self.armed {
            return;
        }
        let mut w = lock(&self.shared.world);
        w.arm_moving = false;
        w.velocities_rad_s = [0.0; 6];
        self.shared.publish_arm(&w);
        drop(w);
        self.shared
            .log
            .record(Device::Arm, "stop", format!("(dropped {})", self.call));
    }
}

/// The simulated arm's stop line: stops it at once, from any thread.
#[derive(Debug)]
struct SimStopLine(Arc<Shared>);

impl StopLine for SimStopLine {
    fn stop_now(&self, reason: &str) {
        let mut w = lock(&self.0.world);
        w.arm_stops = w.arm_stops.wrapping_add(1);
        w.arm_moving = false;
        w.velocities_rad_s = [0.0; 6];
        self.0.publish_arm(&w);
        drop(w);
        self.0
            .log
            .record(Device::Arm, "stop", format!("(stop line: {reason})"));
    }
}

impl SimArm {
    /// The joint state, updated every [`ARM_STEP`] while the arm moves and
    /// on every change of its safety or motion status (the stamp is that
    /// of the last update).
    pub fn watch_state(&self) -> watch::Receiver<ArmState> {
        self.shared.arm_state.subscribe()
    }

    fn check_can_move(&self, call: &str) -> Result<()> {
        let w = lock(&self.shared.world);
        match w.safety {
            SafetyStatus::Normal => Ok(()),
            s => Err(Error::rejected(
                Device::Arm,
                format!("{call}: the arm is in {s:?}"),
            )),
        }
    }

    /// Follows `trajectory` from now. `stop_at_fraction`: a protective stop
    /// at that fraction of the duration.
    async fn follow(
        &self,
        call: &'static str,
        trajectory: &JointTrajectory,
        progress: &Progress,
        stop_at_fraction: Option<f64>,
    ) -> Result<()> {
        let duration_s = trajectory.duration_s();
        let stop_at_s = stop_at_fraction.map(|f| f.clamp(0.0, 1.0) * duration_s);
        let start = Instant::now();
        let stops_before = {
            let mut w = lock(&self.shared.world);
            w.arm_moving = true;
            self.shared.publish_arm(&w);
            w.arm_stops
        };
        let mut guard = MotionGuard {
            shared: &self.shared,
            call,
            armed: true,
        };
        progress.report(0.0);
        let mut previous = (start, trajectory.first());
        let mut step: u32 = 0;
        loop {
            step += 1;
            let deadline = start + ARM_STEP * step;
            tokio::time::sleep_until(deadline).await;
            let t_s = (Instant::now() - start).as_secs_f64();
            let stopped = stop_at_s.filter(|&s| t_s >= s);
            let t_s = stopped.unwrap_or(t_s).min(duration_s);
            let q = trajectory.sample(t_s);
            let now = Instant::now();
            let dt_s = (now - previous.0).as_secs_f64();
            let finished = stopped.is_none() && t_s >= duration_s;
            {
                let mut w = lock(&self.shared.world);
                if w.arm_stops != stops_before {
                    // Stopped by the stop line: it holds where it was.
                    guard.armed = false;
                    return Err(Error::cancelled(
                        Device::Arm,
                        format!("{call}: stopped by the stop line"),
                    ));
                }
                w.joints_rad = q;
                w.velocities_rad_s = if stopped.is_some() || finished || dt_s <= 0.0 {
                    [0.0; 6]
                } else {
                    std::array::from_fn(|j| (q[j] - previous.1[j]) / dt_s)
                };
                if stopped.is_some() {
                    w.arm_moving = false;
                    w.safety = SafetyStatus::ProtectiveStop;
                    w.protective_stop_at = Some(now);
                } else if finished {
                    w.arm_moving = false;
                }
                self.shared.publish_arm(&w);
            }
            previous = (now, q);
            let fraction = if duration_s > 0.0 {
                t_s / duration_s
            } else {
                1.0
            };
            progress.report(fraction);
            if let Some(s) = stopped {
                guard.armed = false;
                let pct = if duration_s > 0.0 {
                    100.0 * s / duration_s
                } else {
                    100.0
                };
                return Err(Error::fault(
                    Device::Arm,
                    format!("{call}: protective stop at {pct:.0} % of the trajectory"),
                ));
            }
            if finished {
                guard.armed = false;
                return Ok(());
            }
        }
    }
}

/// A synchronized joint move from `from` to `to`: every joint follows the
/// same trapezoid (a quarter of the time accelerating, half cruising, a
/// quarter decelerating), its duration the shortest that keeps every joint
/// within its limits.
pub(crate) fn joint_move(
    from: [f64; 6],
    to: [f64; 6],
    max_velocity_rad_s: &[f64; 6],
    max_acceleration_rad_s2: &[f64; 6],
    dt_s: f64,
) -> Option<JointTrajectory> {
    // s(τ) on [0, 1]: peak slope 4/3, peak curvature 16/3.
    const ACCEL: f64 = 0.25;
    let peak_v = 1.0 / (1.0 - ACCEL);
    let peak_a = peak_v / ACCEL;
    let mut duration_s: f64 = 0.0;
    for j in 0..6 {
        let d = (to[j] - from[j]).abs();
        duration_s = duration_s
            .max(d * peak_v / max_velocity_rad_s[j])
            .max((d * peak_a / max_acceleration_rad_s2[j]).sqrt());
    }
    let s = |tau: f64| -> f64 {
        let tau = tau.clamp(0.0, 1.0);
        if tau < ACCEL {
            0.5 * peak_a * tau * tau
        } else if tau <= 1.0 - ACCEL {
            0.5 * peak_a * ACCEL * ACCEL + peak_v * (tau - ACCEL)
        } else {
            let r = 1.0 - tau;
            1.0 - 0.5 * peak_a * r * r
        }
    };
    let n = (duration_s / dt_s).ceil().max(1.0) as usize;
    let samples = (0..=n)
        .map(|k| {
            let u = s(k as f64 / n as f64);
            std::array::from_fn(|j| from[j] + u * (to[j] - from[j]))
        })
        .collect();
    JointTrajectory::new(duration_s.max(dt_s) / n as f64, samples).ok()
}

#[async_trait]
impl Arm for SimArm {
    async fn state(&mut self) -> Result<ArmState> {
        self.shared.enter(Device::Arm, "state", None).await?;
        let w = lock(&self.shared.world);
        Ok(crate::sim::world::arm_state_of(&w))
    }

    async fn execute(&mut self, trajectory: &JointTrajectory, progress: &Progress) -> Result<()> {
        let detail = format!(
            "{} samples {:.2} s",
            trajectory.positions_rad.len(),
            trajectory.duration_s()
        );
        let effect = self
            .shared
            .enter(Device::Arm, "execute", Some(detail))
            .await?;
        // The fields are public: check what the constructor would.
        let trajectory = JointTrajectory::new(trajectory.dt_s, trajectory.positions_rad.clone())
            .map_err(|e| Error::rejected(Device::Arm, format!("execute: {e}")).with_cause(e))?;
        self.check_can_move("execute")?;
        let limits = &self.shared.config.kinematics.limits;
        if let Some(k) = trajectory
            .positions_rad
            .iter()
            .position(|q| !limits.contains(q))
        {
            return Err(Error::rejected(
                Device::Arm,
                format!("execute: sample {k} is outside the joint limits"),
            ));
        }
        let current = lock(&self.shared.world).joints_rad;
        let first = trajectory.first();
        let off = (0..6)
            .map(|j| (first[j] - current[j]).abs())
            .fold(0.0, f64::max);
        if off > START_TOLERANCE_RAD {
            return Err(Error::rejected(
                Device::Arm,
                format!(
                    "execute: the trajectory starts {off:.4} rad from the arm's joints \
                     (tolerance {START_TOLERANCE_RAD} rad)"
                ),
            ));
        }
        let stop_at = match effect {
            Some(FaultEffect::ProtectiveStop { at_fraction }) => Some(at_fraction),
            _ => None,
        };
        self.follow("execute", &trajectory, progress, stop_at).await
    }

    async fn stop(&mut self) -> Result<()> {
        self.shared
            .enter(Device::Arm, "stop", Some(String::new()))
            .await?;
        let mut w = lock(&self.shared.world);
        if w.arm_moving {
            w.arm_moving = false;
            w.velocities_rad_s = [0.0; 6];
            self.shared.publish_arm(&w);
        }
        Ok(())
    }

    fn stop_line(&self) -> Option<Arc<dyn StopLine>> {
        Some(Arc::new(SimStopLine(self.shared.clone())))
    }

    async fn clear_protective_stop(&mut self) -> Result<()> {
        self.shared
            .enter(Device::Arm, "clear_protective_stop", Some(String::new()))
            .await?;
        let mut w = lock(&self.shared.world);
        match w.safety {
            SafetyStatus::Normal => Ok(()),
            SafetyStatus::EmergencyStop => Err(Error::rejected(
                Device::Arm,
                "clear_protective_stop: the arm is emergency stopped",
            )),
            SafetyStatus::ProtectiveStop => {
                let since = w
                    .protective_stop_at
                    .map_or(PROTECTIVE_STOP_HOLD, |at| Instant::now() - at);
                if since < PROTECTIVE_STOP_HOLD {
                    return Err(Error::rejected(
                        Device::Arm,
                        format!(
                            "clear_protective_stop: refused {:.2} s after the stop (wait {} s)",
                            since.as_secs_f64(),
                            PROTECTIVE_STOP_HOLD.as_secs()
                        ),
                    ));
                }
                w.safety = SafetyStatus::Normal;
                w.protective_stop_at = None;
                self.shared.publish_arm(&w);
                Ok(())
            }
        }
    }

    fn named_configuration(&self, name: &str) -> Option<[f64; 6]> {
        (name == "rest").then_some(self.shared.config.rest_joints_rad)
    }

    async fn move_to_named(&mut self, name: &str, progress: &Progress) -> Result<()> {
        let effect = self
            .shared
            .enter(Device::Arm, "move_to_named", Some(name.to_owned()))
            .await?;
        let Some(goal) = self.named_configuration(name) else {
            return Err(Error::rejected(
                Device::Arm,
                format!("move_to_named: no configuration named `{name}`"),
            ));
        };
        self.check_can_move("move_to_named")?;
        let current = lock(&self.shared.world).joints_rad;
        let config = &self.shared.config;
        let Some(trajectory) = joint_move(
            current,
            goal,
            &config.max_velocity_rad_s,
            &config.max_acceleration_rad_s2,
            NAMED_MOVE_DT_S,
        ) else {
            return Err(Error::rejected(
                Device::Arm,
                "move_to_named: no valid joint move",
            ));
        };
        let stop_at = match effect {
            Some(FaultEffect::ProtectiveStop { at_fraction }) => Some(at_fraction),
            _ => None,
        };
        self.follow("move_to_named", &trajectory, progress, stop_at)
            .await
    }
}

impl SimArm {
    /// The world this arm moves in (another arm model, the UR controller
    /// simulator's, takes the joints over through it).
    pub fn world(&self) -> SimWorld {
        SimWorld {
            shared: self.shared.clone(),
        }
    }
}

/// The arm's side of the world, for an arm model other than [`SimArm`]
/// that moves the same joints (the UR controller simulator's).
impl SimWorld {
    /// Puts the joints at `joints_rad` moving at `velocities_rad_s`, with
    /// the safety system's state, and tells the arm's watchers.
    pub(crate) fn set_arm(
        &self,
        joints_rad: [f64; 6],
        velocities_rad_s: [f64; 6],
        moving: bool,
        safety: SafetyStatus,
    ) {
        let mut w = lock(&self.shared.world);
        w.joints_rad = joints_rad;
        w.velocities_rad_s = velocities_rad_s;
        w.arm_moving = moving;
        if w.safety != safety {
            w.protective_stop_at = (safety == SafetyStatus::ProtectiveStop).then(Instant::now);
        }
        w.safety = safety;
        self.shared.publish_arm(&w);
    }

    /// Records a command the arm received (for the command log).
    pub(crate) fn record_arm(&self, command: &str, detail: impl Into<String>) {
        self.shared.log.record(Device::Arm, command, detail);
    }
}
