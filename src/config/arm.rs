//! The carrier file's `[arm]` keys of the UR backend (`backend = "ur"`):
//! where the controller is, or that `run` and the daemon start the UR
//! controller simulator in-process (`endpoint = "in-process"`), the register range
//! and how patient the driver is. Every key is optional; `host` is
//! required by a real controller.

use std::time::Duration;

use mavlaunch_hal::arm::ur::UrConfig;

use super::carrier::RawUr;
use super::choices::ArmBackend;
use super::endpoint::{Endpoint, endpoint};
use super::source::ConfigPath;
use super::validate::Checker;

/// The validated UR settings.
#[derive(Debug, Clone, PartialEq)]
pub struct UrSettings {
    /// The controller at `host`, or (`Endpoint::InProcess`) the UR
    /// controller simulator that `run` and the daemon start on loopback,
    /// backed by the simulated arm, with the driver pointed at it.
    pub endpoint: Endpoint,
    /// The controller's host name or IP address.
    pub host: Option<String>,
    pub dashboard_port: u16,
    pub rtde_port: u16,
    pub script_port: u16,
    pub connect_timeout: Duration,
    pub dashboard_timeout: Duration,
    pub watchdog: Duration,
    pub stop_deceleration_rad_s2: f64,
    pub upper_registers: bool,
    pub goal_tolerance_rad: f64,
    pub settle_timeout: Duration,
}

impl Default for UrSettings {
    fn default() -> Self {
        let d = UrConfig::new("");
        Self {
            endpoint: Endpoint::Device,
            host: None,
            dashboard_port: d.dashboard_port,
            rtde_port: d.rtde_port,
            script_port: d.script_port,
            connect_timeout: d.connect_timeout,
            dashboard_timeout: d.dashboard_timeout,
            watchdog: d.watchdog,
            stop_deceleration_rad_s2: d.stop_deceleration_rad_s2,
            upper_registers: d.upper_registers,
            goal_tolerance_rad: d.goal_tolerance_rad,
            settle_timeout: d.settle_timeout,
        }
    }
}

impl UrSettings {
    /// The driver's configuration for the controller at `host` (the
    /// file's, or the in-process simulator's), with the ports given.
    pub fn driver_config(
        &self,
        host: &str,
        ports: Option<(u16, u16, u16)>,
        rest_joints_rad: [f64; 6],
        max_velocity_rad_s: [f64; 6],
        max_acceleration_rad_s2: [f64; 6],
    ) -> UrConfig {
        let (dashboard_port, rtde_port, script_port) =
            ports.unwrap_or((self.dashboard_port, self.rtde_port, self.script_port));
        UrConfig {
            dashboard_port,
            rtde_port,
            script_port,
            connect_timeout: self.connect_timeout,
            dashboard_timeout: self.dashboard_timeout,
            watchdog: self.watchdog,
            stop_deceleration_rad_s2: self.stop_deceleration_rad_s2,
            upper_registers: self.upper_registers,
            goal_tolerance_rad: self.goal_tolerance_rad,
            settle_timeout: self.settle_timeout,
            rest_joints_rad,
            max_velocity_rad_s,
            max_acceleration_rad_s2,
            ..UrConfig::new(host)
        }
    }
}

fn port(ck: &mut Checker, path: &ConfigPath, raw: Option<u64>, default: u16) -> u16 {
    raw.map_or(default, |n| ck.count_between(path, n, 1, 65535) as u16)
}

/// A host name or IP address: letters, digits, `-`, `.` and `:` only.
fn host_ok(host: &str) -> bool {
    !host.is_empty()
        && host.len() <= 253
        && host
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '.' | ':'))
}

/// Validates the UR keys of `[arm]` for `backend`.
pub(super) fn ur(ck: &mut Checker, at: &ConfigPath, raw: RawUr, backend: ArmBackend) -> UrSettings {
    let d = UrSettings::default();
    if backend == ArmBackend::Sim {
        if let Some(key) = raw.any_set() {
            ck.invalid(
                &at.key(key),
                "is for the ur backend; the sim backend is simulated already",
            );
        }
        return d;
    }
    let endpoint = endpoint(ck, at, raw.endpoint, raw.in_process_sim, Endpoint::Device);
    let host_given = raw.host.is_some();
    let host = raw.host.and_then(|h| {
        if host_ok(&h) {
            Some(h)
        } else {
            ck.invalid(
                &at.key("host"),
                format!("must be a host name or IP address, such as \"192.168.1.20\", got {h:?}"),
            );
            None
        }
    });
    if endpoint == Endpoint::Device && !host_given {
        ck.required(at, "host", None::<()>);
    }
    let watchdog = ck.timeout(&at.key("watchdog_secs"), raw.watchdog_secs, d.watchdog);
    if watchdog < Duration::from_millis(4) || watchdog > Duration::from_secs(1) {
        ck.invalid(
            &at.key("watchdog_secs"),
            format!(
                "must be between 0.004 (two controller cycles) and 1, got {}",
                watchdog.as_secs_f64()
            ),
        );
    }
    UrSettings {
        endpoint,
        host,
        dashboard_port: port(
            ck,
            &at.key("dashboard_port"),
            raw.dashboard_port,
            d.dashboard_port,
        ),
        rtde_port: port(ck, &at.key("rtde_port"), raw.rtde_port, d.rtde_port),
        script_port: port(ck, &at.key("script_port"), raw.script_port, d.script_port),
        connect_timeout: ck.timeout(
            &at.key("connect_timeout_secs"),
            raw.connect_timeout_secs,
            d.connect_timeout,
        ),
        dashboard_timeout: ck.timeout(
            &at.key("dashboard_timeout_secs"),
            raw.dashboard_timeout_secs,
            d.dashboard_timeout,
        ),
        watchdog,
        stop_deceleration_rad_s2: raw.stop_deceleration_deg_s2.map_or(
            d.stop_deceleration_rad_s2,
            |v| {
                ck.positive_at_most(&at.key("stop_deceleration_deg_s2"), v, 2000.0)
                    .to_radians()
            },
        ),
        upper_registers: raw.upper_registers.unwrap_or(d.upper_registers),
        goal_tolerance_rad: raw.goal_tolerance_deg.map_or(d.goal_tolerance_rad, |v| {
            ck.positive_at_most(&at.key("goal_tolerance_deg"), v, 5.0)
                .to_radians()
        }),
        settle_timeout: ck.timeout(
            &at.key("settle_timeout_secs"),
            raw.settle_timeout_secs,
            d.settle_timeout,
        ),
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use crate::config::{ArmBackend, Endpoint};

    use crate::config::tests::carrier;

    #[test]
    fn the_ur_keys_validate_with_located_errors() {
        let c = carrier(
            "[arm]\nbackend = \"ur\"\nhost = \"192.168.1.20\"\nwatchdog_secs = 0.03\nupper_registers = true\n",
        )
        .expect("valid");
        assert_eq!(c.arm.backend, ArmBackend::Ur);
        assert_eq!(c.arm.ur.host.as_deref(), Some("192.168.1.20"));
        assert_eq!(c.arm.ur.watchdog, Duration::from_millis(30));
        assert!(c.arm.ur.upper_registers);
        let c = carrier("[arm]\nbackend = \"ur\"\nendpoint = \"in-process\"\n").expect("valid");
        assert_eq!(c.arm.ur.endpoint, Endpoint::InProcess);
        let e = carrier("[arm]\nbackend = \"ur\"\n").expect_err("no host");
        assert!(e.contains(": arm: missing required key `host`"), "{e}");
        let e = carrier("[arm]\nbackend = \"ur\"\nhost = \"ur 5e!\"\nrtde_port = 70000\nwatchdog_secs = 0.001\n")
            .expect_err("bad");
        assert!(
            e.contains("c.toml:3:8: arm.host: must be a host name or IP address"),
            "{e}"
        );
        assert!(
            e.contains("c.toml:4:13: arm.rtde_port: must be between 1 and 65535, got 70000"),
            "{e}"
        );
        assert!(
            e.contains("arm.watchdog_secs: must be between 0.004"),
            "{e}"
        );
        let e = carrier("[arm]\nhost = \"192.168.1.20\"\n").expect_err("sim");
        assert!(
            e.contains("c.toml:2:8: arm.host: is for the ur backend"),
            "{e}"
        );
    }
}
