//! The carrier's devices as its carrier file chooses them: each device's
//! `backend` picks its driver, and the simulated carrier's one world
//! stands behind every simulated device and every protocol simulator
//! that `run` and the daemon start in-process on loopback.
//!
//! The world always exists (it is cheap): a simulated device moves in it
//! directly, an in-process protocol simulator (the UR controller's, the
//! Robotiq's, Nav2's and the Tello's) serves the same device models to
//! the real driver over the real protocol on loopback, and a real device
//! ignores it. The Robotiq simulator takes over the simulated gripper's
//! fingers, so the MAV is held by the real protocol's fingers.

use std::net::SocketAddr;

use mavlaunch_hal::arm::ur::{UrArm, UrFaults, UrModel, UrSim, UrSimConfig};
use mavlaunch_hal::device::{Arm, DepthCamera, Devices, Gripper, Mav, MobileBase};
use mavlaunch_hal::gripper::robotiq::{
    RobotiqGripper, RobotiqModel, RobotiqSim, RobotiqSimConfig, Scale, Transport,
};
use mavlaunch_hal::mav::tello::{
    FaultConfig, Grip, TelloDriver, TelloSim, TelloSimConfig, TelloSimHandle,
};
use mavlaunch_hal::sim::{
    CommandLog, SimArm, SimBase, SimCamera, SimCarrier, SimCarrierConfig, SimGripper, SimHandles,
};
use mavlaunch_hal::{Pose, Scene};

use crate::config::{
    ArmBackend, BaseBackend, CameraBackend, Carrier, Endpoint, GripperBackend, MavBackend,
};
use crate::launch::REST_JOINTS;

/// Why the carrier's devices did not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("the simulated carrier: {0}")]
    Config(String),
    #[error("the Tello simulator: {0}")]
    TelloSim(#[source] std::io::Error),
    #[error("the Tello driver: {0}")]
    Driver(#[source] mavlaunch_hal::Error),
    /// An in-process protocol simulator did not start.
    #[error("{what}: {source}")]
    Simulator {
        what: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// A device's backend is not in this build.
    #[error("{0}")]
    NotBuilt(String),
    /// A real device's driver did not connect.
    #[error("{what}: {source}")]
    Connect {
        what: &'static str,
        #[source]
        source: mavlaunch_hal::Error,
    },
    /// The camera's recording cannot be played.
    #[error("the camera's recording: {0}")]
    Recording(#[source] mavlaunch_hal::camera::realsense::BagError),
}

/// An in-process protocol simulator: its task ends when this is dropped.
#[derive(Debug)]
pub struct SimServer {
    /// What it simulates, for logs (`"UR controller"`).
    pub what: &'static str,
    pub task: tokio::task::JoinHandle<()>,
}

impl Drop for SimServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// The carrier's devices and what stands behind the simulated ones.
pub struct CarrierDevices {
    pub devices: Devices,
    /// The simulated carrier's world, log and fault injection.
    pub sim: SimHandles,
    /// The protocol simulators started in-process, to keep while the
    /// devices are used.
    pub simulators: Simulators,
}

/// The protocol simulators `run` and the daemon start in-process.
#[derive(Default)]
pub struct Simulators {
    /// The Tello simulator, when the MAV's backend is `sim`.
    pub tello: Option<TelloSimHandle>,
    /// The others; each stops when dropped.
    pub servers: Vec<SimServer>,
}

impl Simulators {
    /// Stops them.
    pub async fn shutdown(self) {
        if let Some(tello) = self.tello {
            tello.shutdown().await;
        }
        drop(self.servers);
    }
}

impl CarrierDevices {
    /// The command log of the simulated base, arm, gripper and camera.
    pub fn log(&self) -> CommandLog {
        self.sim.log()
    }
}

/// The simulator's configuration for `carrier` in `scene`, the base
/// starting at `world_from_base_start`.
pub fn sim_config(
    carrier: &Carrier,
    scene: Scene,
    world_from_base_start: Pose,
    seed: u64,
) -> SimCarrierConfig {
    SimCarrierConfig {
        scene,
        world_from_base_start,
        kinematics: carrier.arm_kinematics(),
        base_from_arm: carrier.arm.base_from_arm,
        gripper_from_camera: carrier.camera.gripper_from_camera,
        gripper_from_mav: carrier.mav.gripper_from_mav,
        base_from_dock: carrier.mav.base_from_dock,
        mav_size_m: carrier.mav.size_m.into(),
        gripper_stroke_m: carrier.gripper.stroke_m,
        max_velocity_rad_s: carrier.arm.max_velocity_rad_s,
        max_acceleration_rad_s2: carrier.arm.max_acceleration_rad_s2,
        rest_joints_rad: REST_JOINTS,
        base: carrier.sim.base,
        camera: carrier.sim.camera,
        seed,
        faults: carrier.sim.faults.clone(),
    }
}

/// Starts the carrier's devices, each as its backend says, over a
/// simulated world in `scene` with the base at `world_from_base_start`.
pub async fn start(
    carrier: &Carrier,
    scene: Scene,
    world_from_base_start: Pose,
    seed: u64,
) -> Result<CarrierDevices, StartError> {
    let config = sim_config(carrier, scene, world_from_base_start, seed);
    let sim = SimCarrier::new(config).map_err(|e| StartError::Config(e.to_string()))?;
    let handles = sim.handles();
    let SimCarrier {
        base,
        arm,
        gripper,
        camera,
        ..
    } = sim;
    let mut servers = Vec::new();
    let base = base_device(carrier, base, &mut servers).await?;
    let arm = arm_device(carrier, arm, &mut servers).await?;
    let gripper = gripper_device(carrier, gripper, &mut servers).await?;
    let camera = camera_device(carrier, camera, &mut servers).await?;
    let (mav, tello) = mav_device(carrier, &handles, seed).await?;
    Ok(CarrierDevices {
        devices: Devices {
            base,
            arm,
            gripper,
            camera,
            mav,
        },
        sim: handles,
        simulators: Simulators { tello, servers },
    })
}

async fn base_device(
    carrier: &Carrier,
    sim: SimBase,
    servers: &mut Vec<SimServer>,
) -> Result<Box<dyn MobileBase>, StartError> {
    match carrier.base.backend {
        BaseBackend::Sim => Ok(Box::new(sim)),
        BaseBackend::Nav2 => nav2_base(carrier, sim, servers).await,
    }
}

/// The Nav2 base: the real driver against the ROS 2 graph on the carrier
/// file's domain, or, with `endpoint = "in-process"`, against the simulated Nav2
/// started here over the simulated base, on loopback only, under a
/// namespace of its own (so that runs side by side on one machine never
/// answer each other's goals). It waits for the first pose and odometry.
#[cfg(feature = "ros2")]
async fn nav2_base(
    carrier: &Carrier,
    sim: SimBase,
    servers: &mut Vec<SimServer>,
) -> Result<Box<dyn MobileBase>, StartError> {
    use std::sync::atomic::{AtomicU64, Ordering};

    use mavlaunch_hal::base::nav2::{Nav2Base, Nav2Sim, Nav2SimConfig};

    static INSTANCES: AtomicU64 = AtomicU64::new(0);
    let settings = &carrier.base.nav2;
    let mut config = settings.driver.clone();
    if settings.endpoint == Endpoint::InProcess {
        let namespace = format!(
            "/mavlaunch_sim_{}_{}",
            std::process::id(),
            INSTANCES.fetch_add(1, Ordering::Relaxed)
        );
        config.action = format!("{namespace}{}", absolute(&config.action));
        config.pose_topic = format!("{namespace}{}", absolute(&config.pose_topic));
        config.odom_topic = format!("{namespace}{}", absolute(&config.odom_topic));
        config.loopback_only = true;
        let simulator = Nav2Sim::spawn(
            sim,
            Nav2SimConfig {
                domain_id: config.domain_id,
                action: config.action.clone(),
                frame_id: config.frame_id.clone(),
                pose_topic: config.pose_topic.clone(),
                odom_topic: config.odom_topic.clone(),
                loopback_only: true,
                ..Nav2SimConfig::default()
            },
        )
        .map_err(|e| StartError::Simulator {
            what: "the simulated Nav2",
            source: std::io::Error::other(e.to_string()),
        })?;
        if let Some(task) = simulator.into_task() {
            servers.push(SimServer { what: "Nav2", task });
        }
    } else {
        drop(sim);
    }
    let wait = config.server_timeout;
    let driver = Nav2Base::connect(config).map_err(|source| StartError::Connect {
        what: "the Nav2 base",
        source,
    })?;
    let ready = async {
        driver.wait_for_pose(wait).await?;
        driver.wait_for_odometry(wait).await
    };
    ready.await.map_err(|source| StartError::Connect {
        what: "the Nav2 base",
        source,
    })?;
    Ok(Box::new(driver))
}

/// `name` with a leading `/`.
#[cfg(feature = "ros2")]
fn absolute(name: &str) -> String {
    if name.starts_with('/') {
        name.to_owned()
    } else {
        format!("/{name}")
    }
}

#[cfg(not(feature = "ros2"))]
async fn nav2_base(
    _carrier: &Carrier,
    _sim: SimBase,
    _servers: &mut Vec<SimServer>,
) -> Result<Box<dyn MobileBase>, StartError> {
    Err(StartError::NotBuilt(
        "base.backend = \"nav2\": this build has no ROS 2; build with the `ros2` feature (on by default)".into(),
    ))
}

/// The arm: the simulated one (`sim`), or the real UR driver (`ur`) at
/// the carrier file's `host` or, with `endpoint = "in-process"`, against the UR
/// controller simulator started here on ephemeral loopback ports, backed
/// by the simulated arm (powered up and brakes released, as an operator
/// leaves a controller).
async fn arm_device(
    carrier: &Carrier,
    sim: SimArm,
    servers: &mut Vec<SimServer>,
) -> Result<Box<dyn Arm>, StartError> {
    let settings = &carrier.arm.ur;
    let config = match carrier.arm.backend {
        ArmBackend::Sim => return Ok(Box::new(sim)),
        ArmBackend::Ur if settings.endpoint == Endpoint::InProcess => {
            let model = UrModel::new(&sim, UrFaults::default(), 0);
            let simulator = UrSim::bind(model, &UrSimConfig::loopback_ephemeral())
                .await
                .and_then(UrSim::spawn)
                .map_err(|source| StartError::Simulator {
                    what: "the UR controller simulator",
                    source,
                })?;
            let ports = (
                simulator.dashboard.port(),
                simulator.rtde.port(),
                simulator.script.first().map_or(0, |a| a.port()),
            );
            if let Some(task) = simulator.into_task() {
                servers.push(SimServer {
                    what: "UR controller",
                    task,
                });
            }
            settings.driver_config(
                "127.0.0.1",
                Some(ports),
                REST_JOINTS,
                carrier.arm.max_velocity_rad_s,
                carrier.arm.max_acceleration_rad_s2,
            )
        }
        ArmBackend::Ur => {
            let Some(host) = settings.host.as_deref() else {
                return Err(StartError::Config(
                    "arm.host: the ur backend has no controller host".into(),
                ));
            };
            settings.driver_config(
                host,
                None,
                REST_JOINTS,
                carrier.arm.max_velocity_rad_s,
                carrier.arm.max_acceleration_rad_s2,
            )
        }
    };
    let driver = UrArm::connect(config)
        .await
        .map_err(|source| StartError::Connect {
            what: "the UR arm",
            source,
        })?;
    Ok(Box::new(driver))
}

/// The gripper: the simulated one (`sim`), or the real Robotiq driver
/// (`robotiq-urcap`, `robotiq-rtu`) at the carrier file's address or,
/// with `endpoint = "in-process"`, against the Robotiq simulator started here on
/// an ephemeral loopback port (the URCap socket, or RTU over TCP), backed
/// by the simulated gripper.
async fn gripper_device(
    carrier: &Carrier,
    sim: SimGripper,
    servers: &mut Vec<SimServer>,
) -> Result<Box<dyn Gripper>, StartError> {
    let backend = carrier.gripper.backend;
    let settings = &carrier.gripper.robotiq;
    if backend == GripperBackend::Sim {
        return Ok(Box::new(sim));
    }
    let transport = match settings.transport(backend) {
        Some(transport) => transport,
        None => {
            let loopback = Some(SocketAddr::from(([127, 0, 0, 1], 0)));
            let urcap = backend == GripperBackend::RobotiqUrcap;
            let config = RobotiqSimConfig {
                socket: if urcap { loopback } else { None },
                rtu_tcp: if urcap { None } else { loopback },
                device_id: settings.device_id,
                ..RobotiqSimConfig::default()
            };
            let model = RobotiqModel::new(sim, Scale::F2_140, 0);
            let simulator =
                RobotiqSim::bind(model, &config)
                    .await
                    .map_err(|source| StartError::Simulator {
                        what: "the Robotiq simulator",
                        source,
                    })?;
            let handle = simulator.spawn();
            let transport = match (handle.socket, handle.rtu_tcp) {
                (Some(addr), _) if urcap => Transport::Urcap(addr),
                (_, Some(addr)) => Transport::RtuTcp(addr),
                _ => {
                    return Err(StartError::Config(
                        "the Robotiq simulator serves no address".into(),
                    ));
                }
            };
            if let Some(task) = handle.into_task() {
                servers.push(SimServer {
                    what: "Robotiq gripper",
                    task,
                });
            }
            transport
        }
    };
    let config = settings.driver_config(transport, carrier.gripper.stroke_m);
    let driver = RobotiqGripper::connect(config)
        .await
        .map_err(|source| StartError::Connect {
            what: "the Robotiq gripper",
            source,
        })?;
    Ok(Box::new(driver))
}

/// The camera: the simulated one; a librealsense recording played back
/// (`bag`: frames in order, one per capture, whatever the arm does; the
/// recording must have been made along the same viewpoints); or the live
/// L515 (`realsense`, in builds with that feature).
async fn camera_device(
    carrier: &Carrier,
    sim: SimCamera,
    _servers: &mut Vec<SimServer>,
) -> Result<Box<dyn DepthCamera>, StartError> {
    let driver = &carrier.camera.driver;
    match carrier.camera.backend {
        CameraBackend::Sim => Ok(Box::new(sim)),
        CameraBackend::Bag => {
            let Some(bag) = &driver.bag else {
                return Err(StartError::Config(
                    "camera.path: the bag backend has no recording".into(),
                ));
            };
            let camera = mavlaunch_hal::camera::realsense::BagCamera::open(
                &bag.path,
                driver.range_m,
                bag.pace,
            )
            .map_err(StartError::Recording)?;
            Ok(Box::new(camera))
        }
        CameraBackend::Realsense => realsense_camera(carrier).await,
    }
}

#[cfg(feature = "realsense")]
async fn realsense_camera(carrier: &Carrier) -> Result<Box<dyn DepthCamera>, StartError> {
    use mavlaunch_hal::camera::realsense::live::{LiveCamera, LiveConfig};
    let driver = &carrier.camera.driver;
    let r = &driver.realsense;
    let config = LiveConfig {
        serial: r.serial.clone(),
        width_px: r.width_px,
        height_px: r.height_px,
        frame_rate_hz: r.frame_rate_hz,
        frame_timeout: r.frame_timeout,
        range_m: driver.range_m,
    };
    let camera = LiveCamera::connect(config)
        .await
        .map_err(|source| StartError::Connect {
            what: "the RealSense L515",
            source,
        })?;
    Ok(Box::new(camera))
}

#[cfg(not(feature = "realsense"))]
async fn realsense_camera(_carrier: &Carrier) -> Result<Box<dyn DepthCamera>, StartError> {
    Err(StartError::NotBuilt(
        "camera.backend = \"realsense\": this build has no librealsense; build with `--features realsense` (README: a real L515)".into(),
    ))
}

/// The MAV: the real Tello driver, against the Tello simulator started
/// here on an ephemeral loopback port (`endpoint = "in-process"`), or
/// against the drone at `[tello] drone_addr`. The simulated drone feels the simulated
/// gripper: held while the fingers hold it, and a takeoff in the hand
/// starts as high above the surface under it as the arm has carried it.
async fn mav_device(
    carrier: &Carrier,
    sim: &SimHandles,
    seed: u64,
) -> Result<(Box<dyn Mav>, Option<TelloSimHandle>), StartError> {
    match (carrier.mav.backend, carrier.mav.endpoint) {
        (MavBackend::Tello, Endpoint::Device) => {
            let driver = TelloDriver::bind(carrier.tello.clone())
                .await
                .map_err(StartError::Driver)?;
            Ok((Box::new(driver), None))
        }
        (MavBackend::Tello, Endpoint::InProcess) => {
            let world = sim.world();
            let grip = Grip::new(sim.mav_held(), move || world.mav_clearance_m());
            let loopback = |port| SocketAddr::from(([127, 0, 0, 1], port));
            let mut tello_config = carrier.tello.clone();
            tello_config.command_bind = loopback(0);
            tello_config.state_bind = loopback(0);
            tello_config.video_bind = loopback(0);
            let mut driver = TelloDriver::bind(tello_config)
                .await
                .map_err(StartError::Driver)?;
            let s = &carrier.sim.tello;
            let tello_sim = TelloSimConfig {
                bind: loopback(0),
                state_port: driver.state_port(),
                video_port: driver.video_port(),
                battery_pct: s.battery_pct,
                takeoff: carrier.mav.takeoff_params(),
                faults: FaultConfig {
                    loss_pct: s.loss_pct,
                    dup_pct: s.duplicate_pct,
                    delay_s: s.delay_secs,
                    reorder_pct: s.reorder_pct,
                    link_loss_after_s: s.link_loss_after_secs,
                    emergency_reply_prob: s.emergency_reply_pct / 100.0,
                    seed,
                    ..FaultConfig::default()
                },
                ..TelloSimConfig::default()
            };
            let tello = TelloSim::spawn(tello_sim, Some(grip))
                .await
                .map_err(StartError::TelloSim)?;
            driver.set_drone_addr(tello.addr());
            Ok((Box::new(driver), Some(tello)))
        }
    }
}

/// Makes the carrier file's obstacles (`[[sim.faults]] effect =
/// "obstacle"`) appear in the simulated world as the mission reaches their
/// state (and step), or their time after the start. The task ends once all
/// have appeared or the status ends with the mission; `None` when there are
/// none.
///
/// A state or step is seen as the supervisor enters it: a step brief
/// enough to pass between two polls of the status may be missed, so name
/// one that lasts (a motion, not the capture that follows it).
pub fn spawn_obstacles(
    obstacles: Vec<crate::config::SimObstacle>,
    world: mavlaunch_hal::sim::SimWorld,
    mut status: tokio::sync::watch::Receiver<crate::supervisor::context::Status>,
) -> Option<tokio::task::JoinHandle<()>> {
    use crate::config::ObstacleWhen;
    if obstacles.is_empty() {
        return None;
    }
    let start = tokio::time::Instant::now();
    Some(tokio::spawn(async move {
        let mut pending: Vec<_> = obstacles.into_iter().map(Some).collect();
        loop {
            let now = {
                let s = status.borrow_and_update();
                (s.state, s.step.clone())
            };
            let mut next_time: Option<tokio::time::Instant> = None;
            for slot in &mut pending {
                let Some(o) = slot else { continue };
                let due = match &o.when {
                    ObstacleWhen::State { state, step } => {
                        *state == now.0 && step.as_ref().is_none_or(|s| *s == now.1)
                    }
                    ObstacleWhen::After(after) => {
                        let at = start + *after;
                        if tokio::time::Instant::now() >= at {
                            true
                        } else {
                            next_time = Some(next_time.map_or(at, |t| t.min(at)));
                            false
                        }
                    }
                };
                if due {
                    tracing::info!(
                        name = %o.scene_box.name,
                        center_m = ?o.scene_box.center_m,
                        size_m = ?o.scene_box.size_m,
                        "the simulated world: an obstacle appears"
                    );
                    world.add_box(o.scene_box.clone());
                    *slot = None;
                }
            }
            if pending.iter().all(Option::is_none) {
                return;
            }
            let sleep = async {
                match next_time {
                    Some(t) => tokio::time::sleep_until(t).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                changed = status.changed() => {
                    if changed.is_err() {
                        return;
                    }
                }
                () = sleep => {}
            }
        }
    }))
}
