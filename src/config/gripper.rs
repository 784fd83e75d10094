//! The carrier file's `[gripper]` keys of the Robotiq backends
//! (`robotiq-urcap`, `robotiq-rtu`): where the gripper is, or that `run`
//! and the daemon start its simulator in-process (`endpoint = "in-process"`), and
//! how patient the driver is. Every key is optional; the address keys are
//! required by a real gripper's backend.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use mavlaunch_hal::gripper::robotiq::urcap::DEFAULT_PORT;
use mavlaunch_hal::gripper::robotiq::{RobotiqConfig, Scale, Transport};

use super::carrier::RawRobotiq;
use super::choices::GripperBackend;
use super::endpoint::{Endpoint, endpoint};
use super::source::ConfigPath;
use super::validate::Checker;

/// The RS-485 URCap's RTU-over-TCP port.
pub const DEFAULT_RTU_TCP_PORT: u16 = 54321;

/// Where a Modbus RTU gripper is.
#[derive(Debug, Clone, PartialEq)]
pub enum RtuPlace {
    /// A serial device (`rtu_device`), at `baud_rate`.
    Serial(PathBuf),
    /// RTU framing over TCP (`rtu_tcp_addr`).
    Tcp(SocketAddr),
}

/// The validated Robotiq settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotiqSettings {
    /// The gripper at the address keys, or (`Endpoint::InProcess`) the
    /// Robotiq simulator that `run` and the daemon start on loopback,
    /// backed by the simulated gripper, with the driver pointed at it.
    pub endpoint: Endpoint,
    /// The URCap socket (`urcap_addr`, port 63352 if none is given).
    pub urcap_addr: Option<SocketAddr>,
    /// The Modbus RTU gripper (`rtu_device` or `rtu_tcp_addr`).
    pub rtu: Option<RtuPlace>,
    pub device_id: u8,
    pub baud_rate: u32,
    pub reply_timeout: Duration,
    pub retries: u32,
    pub activation_timeout: Duration,
    pub stall_timeout: Duration,
    pub poll_interval: Duration,
}

impl Default for RobotiqSettings {
    fn default() -> Self {
        let d = RobotiqConfig::new(Transport::RtuTcp(SocketAddr::from(([127, 0, 0, 1], 0))));
        Self {
            endpoint: Endpoint::Device,
            urcap_addr: None,
            rtu: None,
            device_id: d.device_id,
            baud_rate: 115_200,
            reply_timeout: d.reply_timeout,
            retries: d.retries,
            activation_timeout: d.activation_timeout,
            stall_timeout: d.stall_timeout,
            poll_interval: d.poll_interval,
        }
    }
}

impl RobotiqSettings {
    /// The driver's configuration over `transport`, for a gripper of
    /// `stroke_m`.
    pub fn driver_config(&self, transport: Transport, stroke_m: f64) -> RobotiqConfig {
        RobotiqConfig {
            device_id: self.device_id,
            scale: Scale {
                stroke_m,
                ..Scale::F2_140
            },
            reply_timeout: self.reply_timeout,
            retries: self.retries,
            activation_timeout: self.activation_timeout,
            stall_timeout: self.stall_timeout,
            poll_interval: self.poll_interval,
            ..RobotiqConfig::new(transport)
        }
    }

    /// The real gripper's transport for `backend` (`None` for `sim`, or
    /// for an in-process simulator).
    pub fn transport(&self, backend: GripperBackend) -> Option<Transport> {
        match backend {
            GripperBackend::Sim => None,
            _ if self.endpoint == Endpoint::InProcess => None,
            GripperBackend::RobotiqUrcap => self.urcap_addr.map(Transport::Urcap),
            GripperBackend::RobotiqRtu => match self.rtu.clone()? {
                RtuPlace::Serial(path) => Some(Transport::RtuSerial {
                    path,
                    baud_rate: self.baud_rate,
                }),
                RtuPlace::Tcp(addr) => Some(Transport::RtuTcp(addr)),
            },
        }
    }
}

/// `IP:port`, or a bare IP with `default_port`.
fn address(
    ck: &mut Checker,
    path: &ConfigPath,
    raw: &str,
    default_port: u16,
) -> Option<SocketAddr> {
    if let Ok(addr) = raw.parse::<SocketAddr>() {
        return Some(addr);
    }
    if let Ok(ip) = raw.parse::<IpAddr>() {
        return Some(SocketAddr::new(ip, default_port));
    }
    ck.invalid(
        path,
        format!("must be an IP address, with a port or without (port {default_port}), such as \"192.168.1.10:{default_port}\", got {raw:?}"),
    );
    None
}

/// Validates the Robotiq keys of `[gripper]` for `backend`.
pub(super) fn robotiq(
    ck: &mut Checker,
    at: &ConfigPath,
    raw: RawRobotiq,
    backend: GripperBackend,
) -> RobotiqSettings {
    let d = RobotiqSettings::default();
    if backend == GripperBackend::Sim {
        let real_only = if raw.endpoint.is_some() {
            Some("endpoint")
        } else {
            (raw.in_process_sim == Some(true)).then_some("in_process_sim")
        };
        if let Some(key) = real_only {
            ck.invalid(
                &at.key(key),
                "is for a real driver's backend (robotiq-urcap, robotiq-rtu); the sim backend is simulated already",
            );
        }
    }
    let endpoint = endpoint(ck, at, raw.endpoint, raw.in_process_sim, Endpoint::Device);
    let urcap_addr = raw
        .urcap_addr
        .as_deref()
        .and_then(|a| address(ck, &at.key("urcap_addr"), a, DEFAULT_PORT));
    let serial = raw.rtu_device.map(|p| {
        if p.is_empty() {
            ck.invalid(
                &at.key("rtu_device"),
                "must be a serial device's path, such as \"/dev/ttyUSB0\"",
            );
        }
        PathBuf::from(p)
    });
    let tcp = raw
        .rtu_tcp_addr
        .as_deref()
        .and_then(|a| address(ck, &at.key("rtu_tcp_addr"), a, DEFAULT_RTU_TCP_PORT));
    let rtu = match (serial, tcp) {
        (Some(_), Some(_)) => {
            ck.invalid(
                &at.key("rtu_tcp_addr"),
                "give either rtu_device (a serial device) or rtu_tcp_addr (RTU over TCP), not both",
            );
            None
        }
        (Some(path), None) => Some(RtuPlace::Serial(path)),
        (None, Some(addr)) => Some(RtuPlace::Tcp(addr)),
        (None, None) => None,
    };
    if endpoint == Endpoint::Device {
        match backend {
            GripperBackend::RobotiqUrcap
                if urcap_addr.is_none() && raw_missing(&raw.urcap_addr) =>
            {
                ck.required(at, "urcap_addr", None::<()>);
            }
            GripperBackend::RobotiqRtu if rtu.is_none() && raw_missing(&raw.rtu_tcp_addr) => {
                ck.invalid(
                    &at.key("backend"),
                    "robotiq-rtu needs rtu_device (a serial device) or rtu_tcp_addr (RTU over TCP), or endpoint = \"in-process\"",
                );
            }
            _ => {}
        }
    }
    RobotiqSettings {
        endpoint,
        urcap_addr,
        rtu,
        device_id: raw.device_id.map_or(d.device_id, |n| {
            ck.count_between(&at.key("device_id"), n, 1, 247) as u8
        }),
        baud_rate: raw.baud_rate.map_or(d.baud_rate, |n| {
            ck.count_between(&at.key("baud_rate"), n, 1200, 1_000_000) as u32
        }),
        reply_timeout: ck.timeout(
            &at.key("reply_timeout_secs"),
            raw.reply_timeout_secs,
            d.reply_timeout,
        ),
        retries: raw.retries.map_or(d.retries, |n| {
            ck.count_between(&at.key("retries"), n, 0, 20) as u32
        }),
        activation_timeout: ck.timeout(
            &at.key("activation_timeout_secs"),
            raw.activation_timeout_secs,
            d.activation_timeout,
        ),
        stall_timeout: ck.timeout(
            &at.key("stall_timeout_secs"),
            raw.stall_timeout_secs,
            d.stall_timeout,
        ),
        poll_interval: ck.timeout(
            &at.key("poll_interval_secs"),
            raw.poll_interval_secs,
            d.poll_interval,
        ),
    }
}

/// Whether a key was absent (an invalid one was reported already).
fn raw_missing(raw: &Option<String>) -> bool {
    raw.is_none()
}

#[cfg(test)]
mod tests {
    use crate::config::{Endpoint, GripperBackend};

    use crate::config::tests::carrier;

    #[test]
    fn the_robotiq_keys_validate_with_located_errors() {
        let c = carrier("[gripper]\nbackend = \"robotiq-urcap\"\nurcap_addr = \"192.168.1.10\"\n")
            .expect("valid");
        assert_eq!(c.gripper.backend, GripperBackend::RobotiqUrcap);
        assert_eq!(
            c.gripper.robotiq.urcap_addr,
            Some("192.168.1.10:63352".parse().expect("addr"))
        );
        let c = carrier(
            "[gripper]\nbackend = \"robotiq-rtu\"\nrtu_device = \"/dev/ttyUSB0\"\ndevice_id = 9\n",
        )
        .expect("valid");
        assert!(matches!(
            c.gripper.robotiq.rtu,
            Some(super::RtuPlace::Serial(_))
        ));
        let c = carrier("[gripper]\nbackend = \"robotiq-rtu\"\nendpoint = \"in-process\"\n")
            .expect("valid");
        assert_eq!(c.gripper.robotiq.endpoint, Endpoint::InProcess);
        let e = carrier("[gripper]\nbackend = \"robotiq-urcap\"\n").expect_err("no address");
        assert!(
            e.starts_with("c.toml:1:")
                && e.contains(": gripper: missing required key `urcap_addr`"),
            "{e}"
        );
        let e = carrier("[gripper]\nbackend = \"robotiq-rtu\"\nrtu_tcp_addr = \"gripper.local\"\ndevice_id = 300\n").expect_err("bad");
        assert!(
            e.contains("c.toml:3:16: gripper.rtu_tcp_addr: must be an IP address"),
            "{e}"
        );
        assert!(
            e.contains("c.toml:4:13: gripper.device_id: must be between 1 and 247, got 300"),
            "{e}"
        );
        let e = carrier("[gripper]\nin_process_sim = true\n").expect_err("sim");
        assert!(
            e.contains("gripper.in_process_sim: is for a real driver's backend"),
            "{e}"
        );
    }
}
