//! A simulated Tello that speaks SDK 2.0 over UDP, as the real drone does.
//!
//! Protocol, as a real Tello:
//! - Text commands arrive on the command socket (a real Tello: port
//!   8889); every reply goes back to the sender's address and port.
//! - Until `command` (SDK mode) every other datagram is ignored without a
//!   reply. Once it has heard a client, the state string
//!   ([`TelloState`]) goes to the client's IP at the state port (8890) at
//!   about 10 Hz.
//! - Controls answer `ok` when done (a motion: when it has finished) or
//!   `error …` (an argument out of the SDK 2.0 range, not flying, already
//!   flying, battery too low); reads (`battery?` …) answer a value; `rc`
//!   is never answered; `emergency` often is not.
//! - A command that arrives while a motion executes is ignored without a
//!   reply, except `emergency`, `rc` and reads: this is what makes a
//!   duplicated datagram harmless.
//! - After `streamon`, H.264 goes to the client's IP at the video port
//!   (11111) in 1460-byte datagrams, until `streamoff`.
//! - It lands by itself 15 s after the last command received while flying.
//! - `h` (cm) is relative to the takeoff point, `tof` (cm) is the distance
//!   to the ground, `time` the whole seconds of motor-on time.
//!
//! Physics: a takeoff from the ground climbs to `takeoff_height_m`; a
//! takeoff while a [`Grip`] holds the drone starts the motors, the ground
//! as far below as the grip says, and on release the height follows
//! [`predict_takeoff`]: the dip below the release point, then hover. Thrust
//! starts `thrust_delay_secs` after release minus the time the motors have
//! already been spinning, never less than 0.
//!
//! Faults ([`FaultConfig`], seeded) apply to command datagrams in and out
//! and to the state stream, not to video.
//!
//! Everything runs on tokio time, so tests can pause the clock.

mod model;
mod server;

#[cfg(test)]
pub(super) use model::is_motion;

use std::collections::VecDeque;
use std::io;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use tokio::net::UdpSocket;
use tokio::sync::{oneshot, watch};
use tokio::time::Instant;

use crate::models::takeoff::TakeoffParams;

use model::{Activity, Drone, Phys};
use server::Sim;

/// The H.264 clip the simulated camera streams (20 pictures, 10 frame/s).
pub const VIDEO_CLIP: &[u8] = include_bytes!("../../../../fixtures/tello-clip.h264");
/// The clip's frame rate.
pub const VIDEO_CLIP_FPS: f64 = 10.0;
/// Pictures in the clip.
pub const VIDEO_CLIP_FRAMES: u64 = 20;
/// The payload of one video datagram, as the real Tello sends.
pub const VIDEO_DATAGRAM_LEN: usize = 1460;

/// The physics step.
const TICK: Duration = Duration::from_millis(20);
/// Longest time a reordered datagram is held back waiting for a next one.
const REORDER_HOLD: Duration = Duration::from_millis(200);

/// Fault injection, each direction of the command link and the state
/// stream; percentages in [0, 100].
#[derive(Debug, Clone, PartialEq)]
pub struct FaultConfig {
    pub loss_pct: f64,
    /// A duplicate of an inbound command arrives right after the original.
    pub dup_pct: f64,
    /// Fixed delay, seconds.
    pub delay_s: f64,
    /// Uniform extra delay in [0, jitter_s), seconds.
    pub jitter_s: f64,
    /// A datagram is held back behind the next one.
    pub reorder_pct: f64,
    /// From this time after start on, nothing is received or sent.
    pub link_loss_after_s: Option<f64>,
    /// How likely `emergency` is answered, in [0, 1].
    pub emergency_reply_prob: f64,
    pub seed: u64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            loss_pct: 0.0,
            dup_pct: 0.0,
            delay_s: 0.0,
            jitter_s: 0.0,
            reorder_pct: 0.0,
            link_loss_after_s: None,
            emergency_reply_prob: 0.5,
            seed: 0,
        }
    }
}

/// The simulator's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TelloSimConfig {
    /// The command socket (a real Tello: 192.168.10.1:8889).
    pub bind: SocketAddr,
    /// The client's state port.
    pub state_port: u16,
    /// The client's video port.
    pub video_port: u16,
    /// Charge at start, percent.
    pub battery_pct: f64,
    /// Drain per second of motor-on time, percent (a Tello flies about 13
    /// minutes).
    pub battery_drain_pct_per_s: f64,
    /// `takeoff` is refused below this charge.
    pub min_takeoff_battery_pct: f64,
    pub faults: FaultConfig,
    /// The takeoff model for a launch from the gripper.
    pub takeoff: TakeoffParams,
    /// Where a takeoff from the ground ends, metres.
    pub takeoff_height_m: f64,
    pub climb_speed_m_s: f64,
    pub descent_speed_m_s: f64,
    /// The speed of `up`, `forward` … until `speed` sets it.
    pub default_speed_cm_s: f64,
    pub yaw_rate_deg_s: f64,
    /// Auto-land after this long without a command while flying.
    pub auto_land_s: f64,
    pub state_period_s: f64,
    /// Stop the video after this many loops of the clip (`None`: loop
    /// until `streamoff`).
    pub video_loops: Option<u32>,
}

impl Default for TelloSimConfig {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 8889)),
            state_port: 8890,
            video_port: 11111,
            battery_pct: 87.0,
            battery_drain_pct_per_s: 100.0 / (13.0 * 60.0),
            min_takeoff_battery_pct: 10.0,
            faults: FaultConfig::default(),
            takeoff: TakeoffParams::default(),
            takeoff_height_m: 0.8,
            climb_speed_m_s: 0.4,
            descent_speed_m_s: 0.5,
            default_speed_cm_s: 50.0,
            yaw_rate_deg_s: 90.0,
            auto_land_s: 15.0,
            state_period_s: 0.1,
            video_loops: None,
        }
    }
}

/// A command the simulator carried out (not one it ignored or refused).
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutedCommand {
    /// When it was received, tokio time.
    pub at: Instant,
    pub command: String,
}

/// The simulated drone's physical state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimState {
    /// Relative to the takeoff point, metres.
    pub height_m: f64,
    /// Above the ground, metres.
    pub ground_clearance_m: f64,
    pub motors_on: bool,
    /// Took off and has not landed (motors on in flight mode; it may still
    /// be held).
    pub flying: bool,
    /// The gripper holds it.
    pub held: bool,
    /// A motion command is executing.
    pub busy: bool,
    pub motor_time_s: f64,
    pub battery_pct: f64,
}

/// Counters for tests and logs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimCounters {
    pub received: u64,
    /// Commands ignored because a motion was executing.
    pub ignored_busy: u64,
    pub state_sent: u64,
    pub video_datagrams_sent: u64,
}

#[derive(Debug)]
struct Shared {
    executed: Vec<ExecutedCommand>,
    state: SimState,
    counters: SimCounters,
}

/// The running simulator; dropping it (or [`TelloSimHandle::shutdown`])
/// stops it.
#[derive(Debug)]
pub struct TelloSimHandle {
    addr: SocketAddr,
    shared: Arc<Mutex<Shared>>,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
}

fn lock(shared: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl TelloSimHandle {
    /// The command socket's address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Every command executed so far, in order.
    pub fn executed(&self) -> Vec<ExecutedCommand> {
        lock(&self.shared).executed.clone()
    }

    pub fn state(&self) -> SimState {
        lock(&self.shared).state
    }

    pub fn counters(&self) -> SimCounters {
        lock(&self.shared).counters
    }

    /// Stops the simulator and waits for it to finish.
    pub async fn shutdown(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            let _ = task.await;
        }
    }
}

impl Drop for TelloSimHandle {
    fn drop(&mut self) {
        if let Some(task) = self.task.take() {
            task.abort();
        }
    }
}

/// The gripper as the simulated drone feels it: whether it is held, and
/// how high above what is under it (asked when it takes off in the hand).
#[derive(Clone)]
pub struct Grip {
    /// True while a gripper holds the drone.
    pub held: watch::Receiver<bool>,
    clearance_m: Arc<dyn Fn() -> f64 + Send + Sync>,
}

impl Grip {
    /// `clearance_m` gives the held drone's height above the surface under
    /// it now, metres (on the simulated carrier: a ray cast down through
    /// the scene from where the gripper holds it).
    pub fn new(
        held: watch::Receiver<bool>,
        clearance_m: impl Fn() -> f64 + Send + Sync + 'static,
    ) -> Self {
        Self {
            held,
            clearance_m: Arc::new(clearance_m),
        }
    }

    /// A gripper that always holds the drone `height_m` above the ground.
    pub fn at_height(held: watch::Receiver<bool>, height_m: f64) -> Self {
        Self::new(held, move || height_m)
    }

    /// The held drone's clearance now, metres; never below 5 cm (a drone
    /// held lower would be resting on the surface).
    pub(super) fn clearance_now_m(&self) -> f64 {
        let c = (self.clearance_m)();
        if c.is_finite() { c.max(0.05) } else { 0.05 }
    }
}

impl std::fmt::Debug for Grip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Grip")
            .field("held", &*self.held.borrow())
            .finish_non_exhaustive()
    }
}

/// The simulator.
pub struct TelloSim;

impl TelloSim {
    /// Binds `config.bind` and runs the simulator in a spawned task.
    /// `grip` tells whether a gripper holds the drone and how high
    /// (`None`: nothing ever holds it).
    ///
    /// # Errors
    /// The bind's I/O error.
    pub async fn spawn(config: TelloSimConfig, grip: Option<Grip>) -> io::Result<TelloSimHandle> {
        let socket = UdpSocket::bind(config.bind).await?;
        let addr = socket.local_addr()?;
        let now = Instant::now();
        let shared = Arc::new(Mutex::new(Shared {
            executed: Vec::new(),
            state: SimState {
                height_m: 0.0,
                ground_clearance_m: 0.0,
                motors_on: false,
                flying: false,
                held: grip.as_ref().is_some_and(|g| *g.held.borrow()),
                busy: false,
                motor_time_s: 0.0,
                battery_pct: config.battery_pct,
            },
            counters: SimCounters::default(),
        }));
        let (stop_tx, stop_rx) = oneshot::channel();
        let drone = Drone {
            phys: Phys {
                x_m: 0.0,
                y_m: 0.0,
                z_m: 0.0,
                yaw_deg: 0.0,
                ground_z_m: 0.0,
                motors_on: false,
                flying: false,
                motor_time_s: 0.0,
                battery_pct: config.battery_pct.clamp(0.0, 100.0),
                speed_cm_s: config.default_speed_cm_s,
                velocity_m_s: [0.0; 3],
                rc: [0; 4],
            },
            config: config.clone(),
            grip,
            activity: Activity::Idle,
            last_command: now,
        };
        let sim = Sim {
            rng: ChaCha8Rng::seed_from_u64(config.faults.seed),
            drone,
            config,
            socket,
            shared: Arc::clone(&shared),
            started: now,
            sdk_mode: false,
            client: None,
            inbound: VecDeque::new(),
            outbound: VecDeque::new(),
            held_in: None,
            held_out: None,
            next_state: now,
            video: None,
        };
        let task = tokio::spawn(sim.run(stop_rx));
        Ok(TelloSimHandle {
            addr,
            shared,
            stop: Some(stop_tx),
            task: Some(task),
        })
    }
}
