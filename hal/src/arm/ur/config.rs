//! The UR driver's configuration.

use std::time::Duration;

use super::sim::ports;

/// Where the controller is and how patient the driver is.
#[derive(Debug, Clone, PartialEq)]
pub struct UrConfig {
    /// The controller's host name or address.
    pub host: String,
    pub dashboard_port: u16,
    pub rtde_port: u16,
    /// Where programs go (30003; 30001 and 30002 take them too).
    pub script_port: u16,
    /// Each connection, and each setup step, within this.
    pub connect_timeout: Duration,
    /// Each dashboard reply within this (UR's clients use 2.5 s).
    pub dashboard_timeout: Duration,
    /// The program stops the arm by itself when no fresh set point came
    /// for this long while streaming.
    pub watchdog: Duration,
    /// `stopj`'s deceleration, rad/s².
    pub stop_deceleration_rad_s2: f64,
    /// Use input and output registers 24–47 (a fieldbus owns 0–23).
    pub upper_registers: bool,
    /// A motion ends when every joint is this close to its last set point.
    pub goal_tolerance_rad: f64,
    /// … within this long after the last set point was taken.
    pub settle_timeout: Duration,
    /// How far a trajectory's first sample may be from the joints.
    pub start_tolerance_rad: f64,
    /// The first wait between reconnection attempts; it doubles up to
    /// `reconnect_max_backoff`.
    pub reconnect_backoff: Duration,
    pub reconnect_max_backoff: Duration,
    /// Attempts per call that finds the link down.
    pub reconnect_attempts: u32,
    /// `rest`, and the joint move's limits.
    pub rest_joints_rad: [f64; 6],
    pub max_velocity_rad_s: [f64; 6],
    pub max_acceleration_rad_s2: [f64; 6],
}

impl UrConfig {
    /// A controller at `host` on the standard ports, UR5e limits.
    pub fn new(host: impl Into<String>) -> Self {
        let deg = std::f64::consts::PI / 180.0;
        Self {
            host: host.into(),
            dashboard_port: ports::DASHBOARD,
            rtde_port: ports::RTDE,
            script_port: ports::REALTIME,
            connect_timeout: Duration::from_secs(5),
            dashboard_timeout: Duration::from_millis(2500),
            watchdog: Duration::from_millis(20),
            stop_deceleration_rad_s2: 4.0,
            upper_registers: false,
            goal_tolerance_rad: 1e-3,
            settle_timeout: Duration::from_secs(2),
            start_tolerance_rad: 0.01,
            reconnect_backoff: Duration::from_millis(100),
            reconnect_max_backoff: Duration::from_secs(2),
            reconnect_attempts: 5,
            rest_joints_rad: [0.0, -90.0 * deg, 90.0 * deg, -90.0 * deg, -90.0 * deg, 0.0],
            max_velocity_rad_s: [180.0 * deg; 6],
            max_acceleration_rad_s2: [360.0 * deg; 6],
        }
    }
}
