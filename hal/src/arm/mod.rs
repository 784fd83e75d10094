//! The arm: its trait ([`Arm`]), the in-world simulator ([`sim`]) and the
//! UR e-Series protocol ([`ur`]: RTDE, URScript and the dashboard, with
//! its protocol simulator in `ur::sim`).

pub mod sim;
pub mod ur;

use async_trait::async_trait;
use tokio::time::Instant;

use crate::Result;

use crate::device::Progress;

/// The arm's safety state, as the controller's safety system reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SafetyStatus {
    /// Motion allowed.
    Normal,
    /// A protective stop (a collision was detected, a limit was violated):
    /// the arm halted in a controlled way. Cleared by
    /// [`Arm::clear_protective_stop`] once the cause is gone (UR
    /// controllers refuse it for the first 5 s).
    ProtectiveStop,
    /// An emergency stop (the red button or a safety input): power is cut.
    /// Software cannot clear it; a person must release the button and the
    /// arm must be re-powered.
    EmergencyStop,
}

/// A controlled stop that any thread can command at once, without waiting
/// for the arm's own task to be scheduled: the abort's first rung. The
/// operator's request handler calls it on its own thread, so no scheduler
/// wake-up stands between the request and the stop.
pub trait StopLine: Send + Sync + std::fmt::Debug {
    /// Commands the controlled stop now and returns; never blocks on I/O.
    /// Idempotent. A motion under way ends (its `execute` returns
    /// `Cancelled`), and the arm holds where it stopped.
    /// UR: a flag the RTDE writer sends as the script's stop register in
    /// the very next cycle (`stopj` with the configured deceleration).
    fn stop_now(&self, reason: &str);
}

/// A joint trajectory sampled at a fixed rate, as the controller streams
/// it: `positions_rad[k]` is the set point at `k · dt_s` after the start.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    pub dt_s: f64,
    pub positions_rad: Vec<[f64; 6]>,
}

/// Why a trajectory cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("a trajectory needs at least one sample")]
    Empty,
    #[error("the sample period must be positive and finite, not {0} s")]
    BadPeriod(f64),
    #[error("sample {0} holds a non-finite joint position")]
    NotFinite(usize),
}

impl JointTrajectory {
    pub fn new(dt_s: f64, positions_rad: Vec<[f64; 6]>) -> Result<Self, TrajectoryError> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(TrajectoryError::BadPeriod(dt_s));
        }
        if positions_rad.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        if let Some(k) = positions_rad
            .iter()
            .position(|q| q.iter().any(|v| !v.is_finite()))
        {
            return Err(TrajectoryError::NotFinite(k));
        }
        Ok(Self {
            dt_s,
            positions_rad,
        })
    }

    /// The trajectory's duration in seconds (zero for a single sample).
    pub fn duration_s(&self) -> f64 {
        self.dt_s * (self.positions_rad.len().saturating_sub(1)) as f64
    }

    pub fn first(&self) -> [f64; 6] {
        self.positions_rad.first().copied().unwrap_or([0.0; 6])
    }

    pub fn last(&self) -> [f64; 6] {
        self.positions_rad.last().copied().unwrap_or([0.0; 6])
    }

    /// The set point at `t_s` after the start, linearly interpolated and
    /// held at the ends.
    pub fn sample(&self, t_s: f64) -> [f64; 6] {
        let n = self.positions_rad.len();
        if n == 0 {
            return [0.0; 6];
        }
        let u = (t_s / self.dt_s).max(0.0);
        let k = u.floor() as usize;
        if k + 1 >= n {
            return self.positions_rad[n - 1];
        }
        let f = u - k as f64;
        let (a, b) = (self.positions_rad[k], self.positions_rad[k + 1]);
        std::array::from_fn(|j| a[j] + f * (b[j] - a[j]))
    }
}

/// The joint state as the controller last reported it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    pub positions_rad: [f64; 6],
    pub velocities_rad_s: [f64; 6],
    pub safety: SafetyStatus,
    /// Whether a trajectory or named move is being executed.
    pub moving: bool,
    pub stamp: Instant,
}

/// A 6-DoF industrial arm (a UR5e-class arm).
///
/// Real device (Universal Robots e-Series): the RTDE interface on port
/// 30004 streams the joint state at 500 Hz (`actual_q`, `actual_qd`,
/// `safety_status`, `robot_mode`) and takes set points through input
/// registers that a small URScript program running on the controller
/// turns into `servoj` calls each 2 ms cycle; the dashboard server on
/// port 29999 powers, brakes and unlocks (`unlock protective stop`,
/// `safetystatus`).
#[async_trait]
pub trait Arm: Send {
    /// The latest joint state. UR: the newest RTDE output package.
    async fn state(&mut self) -> Result<ArmState>;

    /// Executes a timed joint trajectory, reporting progress, and returns
    /// when the last set point is reached.
    ///
    /// The trajectory must start at the arm's current joints (within a
    /// small tolerance) or it is `Rejected` before anything moves. A
    /// protective stop during the motion ends it with a `Fault`.
    ///
    /// UR: each sample is written to the RTDE input registers at its time
    /// and the controller's script `servoj`s to it.
    ///
    /// Cancel safety: dropping the future commands a controlled stop
    /// (UR: `stopj` with the configured deceleration, through the script's
    /// stop register); the arm decelerates along its path and holds.
    async fn execute(&mut self, trajectory: &JointTrajectory, progress: &Progress) -> Result<()>;

    /// A controlled stop: decelerate and hold. Idempotent in every state:
    /// it succeeds when the arm is already still, protectively stopped or
    /// emergency stopped (there is nothing further to stop).
    /// UR: `stopj(a)` through the script, or the dashboard's `stop` when
    /// no script runs.
    async fn stop(&mut self) -> Result<()>;

    /// The arm's [`StopLine`], if its backend has one; `None` leaves the
    /// abort to [`Arm::stop`] through the supervisor.
    fn stop_line(&self) -> Option<std::sync::Arc<dyn StopLine>> {
        None
    }

    /// Clears a protective stop once its cause is gone. `Rejected` while
    /// the controller refuses (UR: in the first 5 s) or in an emergency
    /// stop. Succeeds in `Normal`. UR: dashboard `unlock protective stop`.
    async fn clear_protective_stop(&mut self) -> Result<()>;

    /// The joint configurations this arm knows by name (`rest`, …).
    fn named_configuration(&self, name: &str) -> Option<[f64; 6]>;

    /// Moves to a named configuration with a joint-space move at the arm's
    /// limits. Only for known-safe situations (the path is not checked
    /// against the map). `Rejected` for an unknown name.
    /// UR: `movej` to the taught waypoint.
    ///
    /// Cancel safety: as `execute`.
    async fn move_to_named(&mut self, name: &str, progress: &Progress) -> Result<()>;
}
