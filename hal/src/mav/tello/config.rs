//! Where the Tello is and how patient to be with it.

use std::net::SocketAddr;
use std::time::Duration;

/// The Tello driver's settings, from the carrier file's `[mav.tello]`.
#[derive(Debug, Clone, PartialEq)]
pub struct TelloConfig {
    /// The drone's command address (a real Tello: 192.168.10.1:8889).
    pub drone_addr: SocketAddr,
    /// Our command socket (port 0: any).
    pub command_bind: SocketAddr,
    /// Where the state stream arrives (the Tello sends to our IP, port
    /// 8890; port 0 picks one, for a simulator told the port).
    pub state_bind: SocketAddr,
    /// Where the H.264 stream arrives (port 11111).
    pub video_bind: SocketAddr,
    /// `takeoff` and `land`.
    pub takeoff_land_timeout: Duration,
    /// Every other command.
    pub command_timeout: Duration,
    /// Extra attempts for idempotent commands (`command`, reads,
    /// `streamon`, `streamoff`).
    pub read_retries: u32,
    /// How often `emergency` is resent until the motors stop.
    pub emergency_resend: Duration,
    /// How long `emergency` keeps trying before it reports a fault.
    pub emergency_timeout: Duration,
    /// No state for this long: the link is lost.
    pub telemetry_timeout: Duration,
}

impl Default for TelloConfig {
    fn default() -> Self {
        Self {
            drone_addr: SocketAddr::from(([192, 168, 10, 1], 8889)),
            command_bind: SocketAddr::from(([0, 0, 0, 0], 0)),
            state_bind: SocketAddr::from(([0, 0, 0, 0], 8890)),
            video_bind: SocketAddr::from(([0, 0, 0, 0], 11111)),
            takeoff_land_timeout: Duration::from_secs(20),
            command_timeout: Duration::from_secs(7),
            read_retries: 3,
            emergency_resend: Duration::from_millis(300),
            emergency_timeout: Duration::from_secs(10),
            telemetry_timeout: Duration::from_secs(1),
        }
    }
}
