//! The simulated carrier built from a carrier file and a mission's scene:
//! the HAL's simulated base, arm, gripper and camera in one world, and the
//! Tello simulator reached through the real Tello driver over loopback
//! UDP.

use std::net::SocketAddr;

use mavlaunch_hal::sim::{CommandLog, SimCarrier, SimCarrierConfig, SimHandles};
use mavlaunch_hal::tello::{
    FaultConfig, Grip, TelloDriver, TelloSim, TelloSimConfig, TelloSimHandle,
};
use mavlaunch_hal::{Pose, Scene};

use crate::config::Carrier;
use crate::launch::REST_JOINTS;
use crate::supervisor::context::Devices;

/// Why the simulated carrier did not start.
#[derive(Debug, thiserror::Error)]
pub enum SimStartError {
    #[error("the simulated carrier: {0}")]
    Config(String),
    #[error("the Tello simulator: {0}")]
    TelloSim(#[source] std::io::Error),
    #[error("the Tello driver: {0}")]
    Driver(#[source] mavlaunch_hal::Error),
}

/// The devices of a simulated carrier and the handles that watch them.
pub struct SimulatedCarrier {
    pub devices: Devices,
    pub sim: SimHandles,
    pub tello: TelloSimHandle,
}

impl SimulatedCarrier {
    /// The command log of the base, arm, gripper and camera.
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

/// Starts the simulated carrier: the devices, and the Tello simulator on
/// an ephemeral loopback port with the driver pointed at it. The drone
/// feels the simulated gripper: held while the fingers hold it, and a
/// takeoff in the hand starts as high above the surface under it as the
/// arm has carried it.
pub async fn start(
    carrier: &Carrier,
    scene: Scene,
    world_from_base_start: Pose,
    seed: u64,
) -> Result<SimulatedCarrier, SimStartError> {
    let config = sim_config(carrier, scene, world_from_base_start, seed);
    let sim = SimCarrier::new(config).map_err(|e| SimStartError::Config(e.to_string()))?;
    let handles = sim.handles();
    let world = handles.world();
    let grip = Grip::new(sim.mav_held(), move || world.mav_clearance_m());

    let loopback = |port| SocketAddr::from(([127, 0, 0, 1], port));
    let mut tello_config = carrier.tello.clone();
    tello_config.command_bind = loopback(0);
    tello_config.state_bind = loopback(0);
    tello_config.video_bind = loopback(0);
    let mut driver = TelloDriver::bind(tello_config)
        .await
        .map_err(SimStartError::Driver)?;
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
        .map_err(SimStartError::TelloSim)?;
    driver.set_drone_addr(tello.addr());
    let SimCarrier {
        base,
        arm,
        gripper,
        camera,
        ..
    } = sim;
    let devices = Devices {
        base: Box::new(base),
        arm: Box::new(arm),
        gripper: Box::new(gripper),
        camera: Box::new(camera),
        mav: Box::new(driver),
    };
    Ok(SimulatedCarrier {
        devices,
        sim: handles,
        tello,
    })
}
