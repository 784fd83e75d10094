//! Where the Robotiq gripper is and how patient to be with it.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use super::registers::Scale;

/// How the driver reaches the gripper.
#[derive(Debug, Clone, PartialEq)]
pub enum Transport {
    /// The URCap's ASCII socket on the UR controller (port 63352).
    Urcap(SocketAddr),
    /// Modbus RTU on a serial device (`/dev/ttyUSB0`), 8N1.
    RtuSerial { path: PathBuf, baud_rate: u32 },
    /// Modbus RTU framing over TCP (the RS-485 URCap's tunnel, port 54321).
    RtuTcp(SocketAddr),
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Transport::Urcap(addr) => write!(f, "the URCap socket at {addr}"),
            Transport::RtuSerial { path, baud_rate } => {
                write!(f, "Modbus RTU on {} at {baud_rate} baud", path.display())
            }
            Transport::RtuTcp(addr) => write!(f, "Modbus RTU over TCP at {addr}"),
        }
    }
}

/// The Robotiq driver's settings (the carrier file's `[gripper]` table).
#[derive(Debug, Clone, PartialEq)]
pub struct RobotiqConfig {
    pub transport: Transport,
    /// The Modbus device id (a 2F: 9). Unused by the URCap.
    pub device_id: u8,
    /// The stroke and the speed and force ranges behind the bytes.
    pub scale: Scale,
    /// How long one request may wait for its reply.
    pub reply_timeout: Duration,
    /// Extra attempts at a Modbus request whose reply was lost or garbled
    /// (every request is idempotent: a whole command or a status read).
    pub retries: u32,
    /// How long an activation may take to reach gSTA 3.
    pub activation_timeout: Duration,
    /// A motion whose gPO has not changed for this long while gOBJ says
    /// moving is stuck.
    pub stall_timeout: Duration,
    /// How often a motion's status is read.
    pub poll_interval: Duration,
    /// `open`'s speed, m/s.
    pub open_speed_m_s: f64,
    /// `open`'s force, N.
    pub open_force_n: f64,
    /// A contact narrower than this is no object: closed fingers that
    /// report contact hold nothing.
    pub min_object_width_m: f64,
}

impl RobotiqConfig {
    /// The defaults for `transport` and a 2F-140.
    pub fn new(transport: Transport) -> Self {
        Self {
            transport,
            device_id: 9,
            scale: Scale::F2_140,
            reply_timeout: Duration::from_millis(500),
            retries: 3,
            activation_timeout: Duration::from_secs(10),
            stall_timeout: Duration::from_secs(1),
            poll_interval: Duration::from_millis(10),
            open_speed_m_s: 0.15,
            open_force_n: 10.0,
            min_object_width_m: 0.005,
        }
    }
}
