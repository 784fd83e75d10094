//! The carrier file's `[tello]` table (where the MAV's SDK link is and how
//! patient to be with it) and its `[sim]` table (the simulated carrier's
//! sensor imperfections, the Tello simulator's link and the faults to
//! inject). Every key is optional.

use std::net::SocketAddr;
use std::time::Duration;

use mavlaunch_hal::Device;
use mavlaunch_hal::mav::tello::TelloConfig;
use mavlaunch_hal::sim::{FaultEffect, FaultSpec, SimBaseConfig, SimCameraConfig};
use serde::Deserialize;

use super::source::ConfigPath;
use super::validate::{Checker, MAX_DEVICE_TIMEOUT_SECS};

/// Most retries of an idempotent Tello command.
const MAX_READ_RETRIES: u64 = 20;
/// Most faults a file may inject.
const MAX_FAULTS: usize = 64;

/// The Tello simulator's link and battery, for the simulated carrier.
#[derive(Debug, Clone, PartialEq)]
pub struct TelloSimSettings {
    /// Datagrams lost, each direction, percent.
    pub loss_pct: f64,
    /// Datagrams duplicated, percent.
    pub duplicate_pct: f64,
    /// Datagrams held back behind the next one, percent.
    pub reorder_pct: f64,
    /// Added one-way delay.
    pub delay_secs: f64,
    /// The battery's charge at start.
    pub battery_pct: f64,
    /// The link goes silent this long after the simulator starts.
    pub link_loss_after_secs: Option<f64>,
    /// How often the simulated drone answers `emergency` (a real one often
    /// does not).
    pub emergency_reply_pct: f64,
}

impl Default for TelloSimSettings {
    fn default() -> Self {
        Self {
            loss_pct: 0.0,
            duplicate_pct: 0.0,
            reorder_pct: 0.0,
            delay_secs: 0.0,
            battery_pct: 90.0,
            link_loss_after_secs: None,
            emergency_reply_pct: 50.0,
        }
    }
}

/// The `[sim]` table: how the simulated carrier behaves.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimSettings {
    pub camera: SimCameraConfig,
    pub base: SimBaseConfig,
    pub tello: TelloSimSettings,
    /// Faults to inject, each on the nth call of a device method.
    pub faults: Vec<FaultSpec>,
    /// Boxes that appear in the simulated world during a mission
    /// (`effect = "obstacle"`).
    pub obstacles: Vec<SimObstacle>,
}

/// A box that appears in the simulated world while a mission runs: a hand
/// reaching in, a box moved into the way.
#[derive(Debug, Clone, PartialEq)]
pub struct SimObstacle {
    pub scene_box: mavlaunch_hal::SceneBox,
    pub when: ObstacleWhen,
}

/// When a [`SimObstacle`] appears.
#[derive(Debug, Clone, PartialEq)]
pub enum ObstacleWhen {
    /// As the supervisor enters this state, and this step of it if given.
    State {
        state: crate::supervisor::StateId,
        step: Option<String>,
    },
    /// This long after the mission starts (the run's clock).
    After(std::time::Duration),
}

/// Who may use the daemon's socket, by the peer's credentials.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Access {
    pub uids: Vec<u32>,
    pub gids: Vec<u32>,
}

impl Access {
    /// Whether a peer with user `uid`, primary group `gid` and
    /// supplementary `groups` is listed.
    pub fn admits(&self, uid: u32, gid: u32, groups: &[u32]) -> bool {
        self.uids.contains(&uid)
            || self.gids.contains(&gid)
            || groups.iter().any(|g| self.gids.contains(g))
    }
}

/// The `[daemon]` table: the operator socket's access and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonSettings {
    /// May do everything (start, abort, pause, resume, confirm). The
    /// daemon's own user and group always may.
    pub operate: Access,
    /// May only observe (status, watch).
    pub observe: Access,
    /// Clients connected at once; more are refused.
    pub max_clients: usize,
    /// A client that sends nothing for this long is disconnected (a
    /// `watch` stream is not idle).
    pub idle_timeout: Duration,
    /// Addresses the live view (`--live ADDR`) may bind besides loopback
    /// (`live_hosts`); none by default.
    pub live_hosts: Vec<std::net::IpAddr>,
    /// Live-view clients connected at once (`live_max_clients`); more are
    /// refused (HTTP 503).
    pub live_max_clients: usize,
    /// What one live-view client may have queued, in bytes
    /// (`live_queue_bytes`): beyond it the oldest messages are dropped, and
    /// counted.
    pub live_queue_bytes: usize,
    /// Runs kept under the state directory (`keep_runs`), the new one
    /// included: the oldest beyond it are deleted before a start.
    pub keep_runs: usize,
    /// Bytes the kept runs may take in all (`keep_bytes`): the oldest are
    /// deleted before a start until the rest fit.
    pub keep_bytes: u64,
    /// Free space a start needs on the state directory's file system
    /// (`min_free_bytes`); less is "disk full".
    pub min_free_bytes: u64,
}

impl Default for DaemonSettings {
    fn default() -> Self {
        Self {
            operate: Access::default(),
            observe: Access::default(),
            max_clients: 16,
            idle_timeout: Duration::from_secs(300),
            live_hosts: Vec::new(),
            live_max_clients: 4,
            live_queue_bytes: 4 << 20,
            keep_runs: 100,
            keep_bytes: 10 << 30,
            min_free_bytes: 64 << 20,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
pub(super) struct RawDaemon {
    operate_uids: Option<Vec<u32>>,
    operate_gids: Option<Vec<u32>>,
    observe_uids: Option<Vec<u32>>,
    observe_gids: Option<Vec<u32>>,
    max_clients: Option<u64>,
    idle_timeout_secs: Option<f64>,
    live_hosts: Option<Vec<String>>,
    live_max_clients: Option<u64>,
    live_queue_bytes: Option<u64>,
    keep_runs: Option<u64>,
    keep_bytes: Option<u64>,
    min_free_bytes: Option<u64>,
}

/// Validates the `[daemon]` table.
pub(super) fn daemon(ck: &mut Checker, at: &ConfigPath, raw: RawDaemon) -> DaemonSettings {
    let d = DaemonSettings::default();
    DaemonSettings {
        operate: Access {
            uids: raw.operate_uids.unwrap_or_default(),
            gids: raw.operate_gids.unwrap_or_default(),
        },
        observe: Access {
            uids: raw.observe_uids.unwrap_or_default(),
            gids: raw.observe_gids.unwrap_or_default(),
        },
        max_clients: raw.max_clients.map_or(d.max_clients, |n| {
            ck.count_between(&at.key("max_clients"), n, 1, 1024) as usize
        }),
        idle_timeout: ck.timeout(
            &at.key("idle_timeout_secs"),
            raw.idle_timeout_secs,
            d.idle_timeout,
        ),
        live_hosts: raw
            .live_hosts
            .unwrap_or_default()
            .iter()
            .enumerate()
            .filter_map(|(i, host)| match host.parse() {
                Ok(ip) => Some(ip),
                Err(_) => {
                    ck.invalid(
                        &at.key("live_hosts").index(i),
                        format!("{host:?} is not an IP address"),
                    );
                    None
                }
            })
            .collect(),
        live_max_clients: raw.live_max_clients.map_or(d.live_max_clients, |n| {
            ck.count_between(&at.key("live_max_clients"), n, 1, 64) as usize
        }),
        live_queue_bytes: raw.live_queue_bytes.map_or(d.live_queue_bytes, |n| {
            ck.count_between(&at.key("live_queue_bytes"), n, 64 << 10, 256 << 20) as usize
        }),
        keep_runs: raw.keep_runs.map_or(d.keep_runs, |n| {
            ck.count_between(&at.key("keep_runs"), n, 1, 1_000_000) as usize
        }),
        keep_bytes: raw.keep_bytes.map_or(d.keep_bytes, |n| {
            ck.count_between(&at.key("keep_bytes"), n, 1 << 20, 1 << 50)
        }),
        min_free_bytes: raw.min_free_bytes.map_or(d.min_free_bytes, |n| {
            ck.count_between(&at.key("min_free_bytes"), n, 0, 1 << 50)
        }),
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
pub(super) struct RawTello {
    drone_addr: Option<String>,
    command_bind: Option<String>,
    state_bind: Option<String>,
    video_bind: Option<String>,
    takeoff_land_timeout_secs: Option<f64>,
    command_timeout_secs: Option<f64>,
    read_retries: Option<u64>,
    emergency_resend_secs: Option<f64>,
    emergency_timeout_secs: Option<f64>,
    telemetry_timeout_secs: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
pub(super) struct RawSim {
    camera: Option<RawSimCamera>,
    base: Option<RawSimBase>,
    tello: Option<RawTelloSim>,
    faults: Option<Vec<RawFault>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawSimCamera {
    resolution: Option<String>,
    depth_noise_m: Option<f64>,
    dropout_pct: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawSimBase {
    speed_m_s: Option<f64>,
    yaw_rate_deg_s: Option<f64>,
    footprint_radius_m: Option<f64>,
    arrival_error_m: Option<f64>,
    arrival_yaw_error_deg: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawTelloSim {
    loss_pct: Option<f64>,
    duplicate_pct: Option<f64>,
    reorder_pct: Option<f64>,
    delay_secs: Option<f64>,
    battery_pct: Option<f64>,
    link_loss_after_secs: Option<f64>,
    emergency_reply_pct: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
struct RawFault {
    device: Option<String>,
    call: Option<String>,
    nth: Option<u64>,
    effect: Option<String>,
    after_secs: Option<f64>,
    at_fraction: Option<f64>,
    // effect = "obstacle"
    name: Option<String>,
    center_m: Option<[f64; 3]>,
    size_m: Option<[f64; 3]>,
    yaw_deg: Option<f64>,
    at_state: Option<String>,
    at_step: Option<String>,
    at_secs: Option<f64>,
}

fn address(
    ck: &mut Checker,
    path: &ConfigPath,
    raw: Option<String>,
    default: SocketAddr,
) -> SocketAddr {
    let Some(raw) = raw else { return default };
    match raw.parse::<SocketAddr>() {
        Ok(addr) => addr,
        Err(_) => {
            ck.invalid(
                path,
                format!(
                    "must be an IP address and port such as \"192.168.10.1:8889\", got {raw:?}"
                ),
            );
            default
        }
    }
}

/// Validates the `[tello]` table.
pub(super) fn tello(ck: &mut Checker, at: &ConfigPath, raw: RawTello) -> TelloConfig {
    let d = TelloConfig::default();
    TelloConfig {
        drone_addr: address(ck, &at.key("drone_addr"), raw.drone_addr, d.drone_addr),
        command_bind: address(
            ck,
            &at.key("command_bind"),
            raw.command_bind,
            d.command_bind,
        ),
        state_bind: address(ck, &at.key("state_bind"), raw.state_bind, d.state_bind),
        video_bind: address(ck, &at.key("video_bind"), raw.video_bind, d.video_bind),
        takeoff_land_timeout: ck.timeout(
            &at.key("takeoff_land_timeout_secs"),
            raw.takeoff_land_timeout_secs,
            d.takeoff_land_timeout,
        ),
        command_timeout: ck.timeout(
            &at.key("command_timeout_secs"),
            raw.command_timeout_secs,
            d.command_timeout,
        ),
        read_retries: raw.read_retries.map_or(d.read_retries, |n| {
            ck.count_between(&at.key("read_retries"), n, 0, MAX_READ_RETRIES) as u32
        }),
        emergency_resend: ck.timeout(
            &at.key("emergency_resend_secs"),
            raw.emergency_resend_secs,
            d.emergency_resend,
        ),
        emergency_timeout: ck.timeout(
            &at.key("emergency_timeout_secs"),
            raw.emergency_timeout_secs,
            d.emergency_timeout,
        ),
        telemetry_timeout: ck.timeout(
            &at.key("telemetry_timeout_secs"),
            raw.telemetry_timeout_secs,
            d.telemetry_timeout,
        ),
    }
}

/// Validates the `[sim]` table.
pub(super) fn sim(ck: &mut Checker, at: &ConfigPath, raw: RawSim) -> SimSettings {
    let d = SimSettings::default();
    let camera = raw.camera.map_or(d.camera, |raw| {
        sim_camera(ck, &at.key("camera"), raw, d.camera)
    });
    let base = raw.base.map_or(d.base, |raw| {
        let at = at.key("base");
        SimBaseConfig {
            speed_m_s: raw.speed_m_s.map_or(d.base.speed_m_s, |v| {
                ck.positive_at_most(&at.key("speed_m_s"), v, 5.0)
            }),
            yaw_rate_rad_s: raw.yaw_rate_deg_s.map_or(d.base.yaw_rate_rad_s, |v| {
                ck.positive_at_most(&at.key("yaw_rate_deg_s"), v, 360.0)
                    .to_radians()
            }),
            footprint_radius_m: raw
                .footprint_radius_m
                .map_or(d.base.footprint_radius_m, |v| {
                    ck.positive_at_most(&at.key("footprint_radius_m"), v, 5.0)
                }),
            arrival_error_m: raw.arrival_error_m.map_or(d.base.arrival_error_m, |v| {
                ck.between(&at.key("arrival_error_m"), v, 0.0, 0.5)
            }),
            arrival_yaw_error_rad: raw.arrival_yaw_error_deg.map_or(
                d.base.arrival_yaw_error_rad,
                |v| {
                    ck.between(&at.key("arrival_yaw_error_deg"), v, 0.0, 30.0)
                        .to_radians()
                },
            ),
        }
    });
    let tello = raw.tello.map_or_else(TelloSimSettings::default, |raw| {
        let at = at.key("tello");
        let dt = TelloSimSettings::default();
        let mut pct = |key: &str, v: Option<f64>, default: f64| {
            v.map_or(default, |v| ck.between(&at.key(key), v, 0.0, 100.0))
        };
        TelloSimSettings {
            loss_pct: pct("loss_pct", raw.loss_pct, dt.loss_pct),
            duplicate_pct: pct("duplicate_pct", raw.duplicate_pct, dt.duplicate_pct),
            reorder_pct: pct("reorder_pct", raw.reorder_pct, dt.reorder_pct),
            battery_pct: pct("battery_pct", raw.battery_pct, dt.battery_pct),
            emergency_reply_pct: pct(
                "emergency_reply_pct",
                raw.emergency_reply_pct,
                dt.emergency_reply_pct,
            ),
            delay_secs: raw.delay_secs.map_or(dt.delay_secs, |v| {
                ck.between(&at.key("delay_secs"), v, 0.0, 10.0)
            }),
            link_loss_after_secs: raw
                .link_loss_after_secs
                .map(|v| ck.between(&at.key("link_loss_after_secs"), v, 0.0, 86_400.0)),
        }
    });
    let faults = raw.faults.map_or_else(Vec::new, |list| {
        let path = at.key("faults");
        if list.len() > MAX_FAULTS {
            ck.invalid(
                &path,
                format!("at most {MAX_FAULTS} faults, got {}", list.len()),
            );
        }
        list
    });
    let (mut list, mut obstacles) = (Vec::new(), Vec::new());
    let path = at.key("faults");
    for (i, raw) in faults.into_iter().enumerate() {
        if raw.effect.as_deref() == Some("obstacle") {
            obstacles.extend(obstacle(ck, &path.index(i), raw));
        } else {
            list.extend(fault(ck, &path.index(i), raw));
        }
    }
    SimSettings {
        camera,
        base,
        tello,
        faults: list,
        obstacles,
    }
}

fn sim_camera(
    ck: &mut Checker,
    at: &ConfigPath,
    raw: RawSimCamera,
    d: SimCameraConfig,
) -> SimCameraConfig {
    let (width_px, height_px) = super::camera::resolution(
        ck,
        &at.key("resolution"),
        raw.resolution.as_deref(),
        (d.width_px, d.height_px),
    );
    SimCameraConfig {
        width_px,
        height_px,
        depth_noise_m: raw.depth_noise_m.map_or(d.depth_noise_m, |v| {
            ck.between(&at.key("depth_noise_m"), v, 0.0, 0.1)
        }),
        dropout: raw.dropout_pct.map_or(d.dropout, |v| {
            ck.between(&at.key("dropout_pct"), v, 0.0, 100.0) / 100.0
        }),
        ..d
    }
}

/// The devices and their methods a fault may name.
const FAULT_CALLS: &[(&str, Device, &[&str])] = &[
    ("base", Device::Base, &["navigate", "stop", "pose"]),
    (
        "arm",
        Device::Arm,
        &[
            "state",
            "execute",
            "stop",
            "move_to_named",
            "clear_protective_stop",
        ],
    ),
    (
        "gripper",
        Device::Gripper,
        &[
            "activate",
            "open",
            "close",
            "position_m",
            "fault",
            "grip_status",
        ],
    ),
    ("camera", Device::Camera, &["capture"]),
];

/// The most a scene coordinate of an obstacle may be, metres.
const MAX_OBSTACLE_M: f64 = 10_000.0;

/// `effect = "obstacle"`: a box (`center_m`, `size_m`, optional `yaw_deg`
/// and `name`) and when it appears: `at_state` (with `at_step`) or
/// `at_secs`.
fn obstacle(ck: &mut Checker, at: &ConfigPath, raw: RawFault) -> Option<SimObstacle> {
    for (key, given) in [
        ("device", raw.device.is_some()),
        ("call", raw.call.is_some()),
        ("nth", raw.nth.is_some()),
        ("after_secs", raw.after_secs.is_some()),
        ("at_fraction", raw.at_fraction.is_some()),
    ] {
        if given {
            ck.invalid(
                &at.key(key),
                "an obstacle appears at a state or a time (at_state, at_secs), not on a device's call",
            );
        }
    }
    let center = ck.required(at, "center_m", raw.center_m);
    let size = ck.required(at, "size_m", raw.size_m);
    let (center, size) = (center?, size?);
    let center = ck.each_between(&at.key("center_m"), center, -MAX_OBSTACLE_M, MAX_OBSTACLE_M);
    let size_at = at.key("size_m");
    for (i, v) in size.iter().enumerate() {
        ck.positive_at_most(&size_at.index(i), *v, 100.0);
    }
    let yaw_rad = raw
        .yaw_deg
        .map_or(0.0, |v| ck.between(&at.key("yaw_deg"), v, -360.0, 360.0))
        .to_radians();
    let when = match (raw.at_state, raw.at_secs) {
        (Some(name), None) => {
            let Some(state) = crate::supervisor::StateId::named(&name) else {
                let names: Vec<&str> = crate::supervisor::StateId::ALL
                    .iter()
                    .map(|s| s.name())
                    .collect();
                ck.invalid(
                    &at.key("at_state"),
                    format!(
                        "no state is named {name:?}; the states: {}",
                        names.join(", ")
                    ),
                );
                return None;
            };
            ObstacleWhen::State {
                state,
                step: raw.at_step,
            }
        }
        (None, Some(secs)) => {
            if raw.at_step.is_some() {
                ck.invalid(&at.key("at_step"), "a step goes with at_state");
            }
            let secs = ck.between(&at.key("at_secs"), secs, 0.0, 86_400.0);
            ObstacleWhen::After(std::time::Duration::try_from_secs_f64(secs).unwrap_or_default())
        }
        (Some(_), Some(_)) => {
            ck.invalid(at, "give one of `at_state` or `at_secs`, not both");
            return None;
        }
        (None, None) => {
            ck.invalid(
                at,
                "an obstacle needs `at_state` (a state's name) or `at_secs`",
            );
            return None;
        }
    };
    Some(SimObstacle {
        scene_box: mavlaunch_hal::SceneBox {
            name: raw.name.unwrap_or_else(|| "obstacle".to_owned()),
            center_m: nalgebra::Point3::from(center),
            size_m: nalgebra::Vector3::from(size),
            yaw_rad,
        },
        when,
    })
}

fn fault(ck: &mut Checker, at: &ConfigPath, raw: RawFault) -> Option<FaultSpec> {
    let device = ck.required(at, "device", raw.device);
    let call = ck.required(at, "call", raw.call);
    let effect = ck.required(at, "effect", raw.effect);
    let (device, call, effect) = (device?, call?, effect?);
    let names: Vec<&str> = FAULT_CALLS.iter().map(|(n, _, _)| *n).collect();
    let Some((_, device, calls)) = FAULT_CALLS.iter().find(|(n, _, _)| *n == device) else {
        ck.invalid(
            &at.key("device"),
            format!(
                "unknown device {device:?}; faults go to: {} (the MAV's are in [sim.tello])",
                names.join(", ")
            ),
        );
        return None;
    };
    if !calls.contains(&call.as_str()) {
        ck.invalid(
            &at.key("call"),
            format!(
                "{device} has no method {call:?}; it has: {}",
                calls.join(", ")
            ),
        );
        return None;
    }
    let nth = raw
        .nth
        .map_or(1, |n| ck.count_between(&at.key("nth"), n, 1, 1_000_000));
    let effect = match effect.as_str() {
        "timeout" => FaultEffect::Timeout {
            after_s: raw.after_secs.map_or(1.0, |v| {
                ck.positive_at_most(&at.key("after_secs"), v, MAX_DEVICE_TIMEOUT_SECS)
            }),
        },
        "disconnect" => FaultEffect::Disconnect,
        "protective_stop" if *device == Device::Arm => FaultEffect::ProtectiveStop {
            at_fraction: raw
                .at_fraction
                .map_or(0.5, |v| ck.between(&at.key("at_fraction"), v, 0.0, 1.0)),
        },
        "grasp_miss" if *device == Device::Gripper => FaultEffect::GraspMiss,
        "slip" if *device == Device::Gripper => FaultEffect::Slip,
        "drop_frame" if *device == Device::Camera => FaultEffect::DropFrame,
        other => {
            ck.invalid(
                &at.key("effect"),
                format!(
                    "unknown effect {other:?} for the {device}; effects: timeout, disconnect, \
                     protective_stop (arm), grasp_miss, slip (gripper), drop_frame (camera), \
                     obstacle (the world, at a state or a time)"
                ),
            );
            return None;
        }
    };
    Some(FaultSpec {
        device: *device,
        call,
        nth: nth as u32,
        effect,
    })
}
