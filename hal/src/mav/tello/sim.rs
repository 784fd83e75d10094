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
//! starts `thrust_delay_s` after release minus the time the motors have
//! already been spinning, never less than 0.
//!
//! Faults ([`FaultConfig`], seeded) apply to command datagrams in and out
//! and to the state stream, not to video.
//!
//! Everything runs on tokio time, so tests can pause the clock.

use std::collections::VecDeque;
use std::io;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use tokio::net::UdpSocket;
use tokio::sync::{oneshot, watch};
use tokio::time::Instant;

use crate::text::Escaped;

use super::state::{MissionPad, TelloState};
use crate::models::takeoff::{TakeoffParams, TakeoffPrediction, predict_takeoff};

/// The H.264 clip the simulated camera streams (20 pictures, 10 frame/s).
pub const VIDEO_CLIP: &[u8] = include_bytes!("../../../fixtures/tello-clip.h264");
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
    fn clearance_now_m(&self) -> f64 {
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
        let sim = Sim {
            rng: ChaCha8Rng::seed_from_u64(config.faults.seed),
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
            config,
            socket,
            grip,
            shared: Arc::clone(&shared),
            started: now,
            sdk_mode: false,
            client: None,
            last_command: now,
            activity: Activity::Idle,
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

struct Phys {
    /// World position, metres; z relative to the takeoff point.
    x_m: f64,
    y_m: f64,
    z_m: f64,
    /// Clockwise, as the Tello reports it.
    yaw_deg: f64,
    ground_z_m: f64,
    motors_on: bool,
    flying: bool,
    motor_time_s: f64,
    battery_pct: f64,
    speed_cm_s: f64,
    velocity_m_s: [f64; 3],
    /// roll, pitch, throttle, yaw in [-100, 100].
    rc: [i32; 4],
}

/// x, y, z (m), yaw (deg, clockwise).
type Pose4 = [f64; 4];

enum Activity {
    Idle,
    /// Motors on in the gripper, waiting for release.
    Held {
        motors_since: Instant,
        reply_to: SocketAddr,
    },
    /// Released: following the takeoff model.
    Release {
        prediction: TakeoffPrediction,
        t0: Instant,
        base_z_m: f64,
        reply_to: SocketAddr,
    },
    Linear {
        from: Pose4,
        to: Pose4,
        t0: Instant,
        duration_s: f64,
        reply_to: Option<SocketAddr>,
        /// A landing: the motors stop at the end.
        landing: bool,
    },
}

struct Datagram {
    due: Instant,
    payload: Vec<u8>,
    peer: SocketAddr,
}

struct Held {
    datagram: Datagram,
    since: Instant,
}

struct Video {
    to: SocketAddr,
    offset: usize,
    loops: u32,
    next: Instant,
}

struct Sim {
    config: TelloSimConfig,
    rng: ChaCha8Rng,
    socket: UdpSocket,
    grip: Option<Grip>,
    shared: Arc<Mutex<Shared>>,
    started: Instant,
    sdk_mode: bool,
    client: Option<SocketAddr>,
    last_command: Instant,
    phys: Phys,
    activity: Activity,
    inbound: VecDeque<Datagram>,
    outbound: VecDeque<Datagram>,
    held_in: Option<Held>,
    held_out: Option<Held>,
    next_state: Instant,
    video: Option<Video>,
}

fn parse_arg(word: Option<&str>, low: i32, high: i32) -> Option<i32> {
    word?
        .parse::<i32>()
        .ok()
        .filter(|v| (low..=high).contains(v))
}

fn is_motion(word: &str) -> bool {
    matches!(
        word,
        "takeoff"
            | "land"
            | "go"
            | "up"
            | "down"
            | "left"
            | "right"
            | "forward"
            | "back"
            | "cw"
            | "ccw"
            | "flip"
            | "curve"
    )
}

impl Sim {
    fn unit(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn chance_pct(&mut self, pct: f64) -> bool {
        pct > 0.0 && self.unit() * 100.0 < pct
    }

    fn link_lost(&self, now: Instant) -> bool {
        self.config
            .faults
            .link_loss_after_s
            .is_some_and(|after| now.duration_since(self.started).as_secs_f64() >= after)
    }

    fn delay(&mut self) -> Duration {
        let f = &self.config.faults;
        let (fixed, jitter) = (f.delay_s.max(0.0), f.jitter_s.max(0.0));
        let extra = if jitter > 0.0 {
            self.unit() * jitter
        } else {
            0.0
        };
        Duration::from_secs_f64((fixed + extra).min(3600.0))
    }

    async fn run(mut self, mut stop: oneshot::Receiver<()>) {
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut buf = vec![0u8; 2048];
        let mut last = Instant::now();
        loop {
            tokio::select! {
                _ = &mut stop => break,
                received = self.socket.recv_from(&mut buf) => {
                    match received {
                        Ok((len, from)) => {
                            let payload = buf[..len].to_vec();
                            self.inbound_datagram(payload, from).await;
                        }
                        Err(e) => tracing::debug!("tello sim: receive: {e}"),
                    }
                }
                _ = tick.tick() => {
                    let now = Instant::now();
                    let dt = now.duration_since(last).as_secs_f64();
                    last = now;
                    self.step(now, dt).await;
                }
            }
        }
    }

    /// A datagram from a client: faults, then execution (now or later).
    async fn inbound_datagram(&mut self, payload: Vec<u8>, from: SocketAddr) {
        let now = Instant::now();
        if self.link_lost(now) {
            return;
        }
        lock(&self.shared).counters.received += 1;
        let loss = self.config.faults.loss_pct;
        if self.chance_pct(loss) {
            return;
        }
        let dup = self.config.faults.dup_pct;
        let copies = if self.chance_pct(dup) { 2 } else { 1 };
        let due = now + self.delay();
        let reorder = self.config.faults.reorder_pct;
        let reordered = self.chance_pct(reorder);
        let mut batch = Vec::new();
        for _ in 0..copies {
            batch.push(Datagram {
                due,
                payload: payload.clone(),
                peer: from,
            });
        }
        if reordered && self.held_in.is_none() {
            let mut batch = batch.into_iter();
            if let Some(first) = batch.next() {
                self.held_in = Some(Held {
                    datagram: first,
                    since: now,
                });
            }
            self.inbound.extend(batch);
        } else {
            self.inbound.extend(batch);
            if let Some(held) = self.held_in.take() {
                let mut d = held.datagram;
                d.due = d.due.max(due);
                self.inbound.push_back(d);
            }
        }
        self.drain_inbound(now).await;
    }

    async fn drain_inbound(&mut self, now: Instant) {
        if self
            .held_in
            .as_ref()
            .is_some_and(|h| now.duration_since(h.since) >= REORDER_HOLD)
            && let Some(held) = self.held_in.take()
        {
            self.inbound.push_back(held.datagram);
        }
        // Execute in arrival order whatever is due.
        let mut pending = VecDeque::new();
        while let Some(d) = self.inbound.pop_front() {
            if d.due <= now {
                self.execute(&d.payload, d.peer, now).await;
            } else {
                pending.push_back(d);
            }
        }
        self.inbound = pending;
    }

    /// Sends with faults (the command link and the state stream).
    async fn send_faulty(&mut self, payload: Vec<u8>, to: SocketAddr) {
        let now = Instant::now();
        if self.link_lost(now) {
            return;
        }
        let loss = self.config.faults.loss_pct;
        if self.chance_pct(loss) {
            return;
        }
        let dup = self.config.faults.dup_pct;
        let copies = if self.chance_pct(dup) { 2 } else { 1 };
        let reorder = self.config.faults.reorder_pct;
        let reordered = self.chance_pct(reorder);
        for i in 0..copies {
            let due = now + self.delay();
            let d = Datagram {
                due,
                payload: payload.clone(),
                peer: to,
            };
            if i == 0 && reordered && self.held_out.is_none() {
                self.held_out = Some(Held {
                    datagram: d,
                    since: now,
                });
            } else {
                self.outbound.push_back(d);
            }
        }
        if !reordered && let Some(held) = self.held_out.take() {
            self.outbound.push_back(held.datagram);
        }
        self.drain_outbound(now).await;
    }

    async fn drain_outbound(&mut self, now: Instant) {
        if self
            .held_out
            .as_ref()
            .is_some_and(|h| now.duration_since(h.since) >= REORDER_HOLD)
            && let Some(held) = self.held_out.take()
        {
            self.outbound.push_back(held.datagram);
        }
        let mut pending = VecDeque::new();
        while let Some(d) = self.outbound.pop_front() {
            if d.due <= now {
                if self.link_lost(now) {
                    continue;
                }
                if let Err(e) = self.socket.send_to(&d.payload, d.peer).await {
                    tracing::debug!("tello sim: send to {}: {e}", d.peer);
                }
            } else {
                pending.push_back(d);
            }
        }
        self.outbound = pending;
    }

    async fn reply(&mut self, to: SocketAddr, text: &str) {
        tracing::info!("tello sim: reply to {to}: {}", Escaped(text));
        self.send_faulty(text.as_bytes().to_vec(), to).await;
    }

    fn log_executed(&mut self, at: Instant, command: &str) {
        lock(&self.shared).executed.push(ExecutedCommand {
            at,
            command: command.to_owned(),
        });
    }

    fn pose(&self) -> Pose4 {
        [
            self.phys.x_m,
            self.phys.y_m,
            self.phys.z_m,
            self.phys.yaw_deg,
        ]
    }

    fn busy(&self) -> bool {
        !matches!(self.activity, Activity::Idle)
    }

    fn start_linear(&mut self, to: Pose4, speed_m_s: f64, reply_to: Option<SocketAddr>) {
        let from = self.pose();
        let distance_m =
            ((to[0] - from[0]).powi(2) + (to[1] - from[1]).powi(2) + (to[2] - from[2]).powi(2))
                .sqrt();
        let turn_s = (to[3] - from[3]).abs() / self.config.yaw_rate_deg_s.max(1.0);
        let duration_s = (distance_m / speed_m_s.max(0.01)).max(turn_s);
        self.activity = Activity::Linear {
            from,
            to,
            t0: Instant::now(),
            duration_s,
            reply_to,
            landing: false,
        };
    }

    fn start_landing(&mut self, reply_to: Option<SocketAddr>) {
        let from = self.pose();
        let to = [from[0], from[1], self.phys.ground_z_m, from[3]];
        let duration_s = (from[2] - to[2]).abs() / self.config.descent_speed_m_s.max(0.01);
        self.activity = Activity::Linear {
            from,
            to,
            t0: Instant::now(),
            duration_s,
            reply_to,
            landing: true,
        };
    }

    fn stop_motors(&mut self) {
        self.phys.motors_on = false;
        self.phys.flying = false;
        self.phys.rc = [0; 4];
        self.phys.z_m = self.phys.ground_z_m;
        self.activity = Activity::Idle;
    }

    /// Moves by `(forward, left, up)` centimetres in the drone's frame.
    fn body_target(&self, forward_cm: f64, left_cm: f64, up_cm: f64) -> Pose4 {
        let heading = (-self.phys.yaw_deg).to_radians();
        let (s, c) = heading.sin_cos();
        let (f, l) = (forward_cm / 100.0, left_cm / 100.0);
        [
            self.phys.x_m + f * c - l * s,
            self.phys.y_m + f * s + l * c,
            self.phys.z_m + up_cm / 100.0,
            self.phys.yaw_deg,
        ]
    }

    fn held_now(&self) -> bool {
        self.grip.as_ref().is_some_and(|g| *g.held.borrow())
    }

    fn read_reply(&self, word: &str) -> Option<String> {
        let s = self.tello_state();
        Some(match word {
            "battery?" => format!("{}", s.bat_pct),
            "speed?" => format!("{:.1}", self.phys.speed_cm_s),
            "time?" => format!("{}s", s.time_s),
            "height?" => format!("{}dm", s.h_cm / 10),
            "temp?" => format!("{}~{}C", s.templ_c, s.temph_c),
            "attitude?" => format!(
                "pitch:{};roll:{};yaw:{};",
                s.pitch_deg, s.roll_deg, s.yaw_deg
            ),
            "baro?" => format!("{:.2}", s.baro_m),
            "tof?" => format!("{}mm", s.tof_cm * 10),
            "wifi?" => "90".to_owned(),
            "sdk?" => "20".to_owned(),
            "sn?" => "0TQZSIMULATED01".to_owned(),
            _ => return None,
        })
    }

    async fn execute(&mut self, payload: &[u8], from: SocketAddr, now: Instant) {
        let Ok(text) = std::str::from_utf8(payload) else {
            return;
        };
        let text = text.trim();
        // A datagram's text is anyone's: a newline in it must not forge a
        // line of this log.
        tracing::info!("tello sim: received from {from}: {}", Escaped(text));
        if self.client.is_none() {
            self.client = Some(from);
        }
        let mut words = text.split_whitespace();
        let Some(word) = words.next() else {
            return;
        };
        let args: Vec<&str> = words.collect();
        if !self.sdk_mode {
            if word == "command" {
                self.sdk_mode = true;
                self.client = Some(from);
                self.log_executed(now, text);
                self.reply(from, "ok").await;
            }
            return;
        }
        self.client = Some(from);
        self.last_command = now;
        if word.ends_with('?') {
            match self.read_reply(word) {
                Some(value) => {
                    self.log_executed(now, text);
                    self.reply(from, &value).await;
                }
                None => self.reply(from, &format!("unknown command: {word}")).await,
            }
            return;
        }
        match word {
            "emergency" => {
                self.stop_motors();
                self.log_executed(now, text);
                let p = self.config.faults.emergency_reply_prob;
                if self.unit() < p {
                    self.reply(from, "ok").await;
                }
                return;
            }
            "stop" => {
                // SDK 2.0: hover in place, at any time, also during a move
                // (the interrupted move is never answered).
                if matches!(self.activity, Activity::Linear { landing: false, .. }) {
                    self.activity = Activity::Idle;
                }
                self.phys.rc = [0; 4];
                self.log_executed(now, text);
                let reply = if self.phys.flying {
                    "ok"
                } else {
                    "error Motor stop"
                };
                self.reply(from, reply).await;
                return;
            }
            "rc" => {
                let values: Vec<Option<i32>> =
                    args.iter().map(|a| parse_arg(Some(a), -100, 100)).collect();
                if let [Some(a), Some(b), Some(c), Some(d)] = values.as_slice() {
                    if self.phys.flying && !self.busy() {
                        self.phys.rc = [*a, *b, *c, *d];
                    }
                    self.log_executed(now, text);
                }
                return;
            }
            _ => {}
        }
        if self.busy() {
            lock(&self.shared).counters.ignored_busy += 1;
            tracing::info!("tello sim: ignored while busy: {}", Escaped(text));
            return;
        }
        let reply = self.control(word, &args, from, now);
        match reply {
            Control::Started => self.log_executed(now, text),
            Control::Done(ok) => {
                self.log_executed(now, text);
                self.reply(from, ok).await;
            }
            Control::Refused(message) => {
                let message = format!("error {message}");
                self.reply(from, &message).await;
            }
        }
    }

    fn control(&mut self, word: &str, args: &[&str], from: SocketAddr, now: Instant) -> Control {
        let flying_needed = is_motion(word) && word != "takeoff";
        if flying_needed && !self.phys.flying {
            return Control::Refused("Motor stop");
        }
        if matches!(self.activity, Activity::Held { .. }) && flying_needed && word != "land" {
            return Control::Refused("Not airborne");
        }
        let speed = self.phys.speed_cm_s / 100.0;
        match (word, args) {
            ("command" | "keepalive", []) => Control::Done("ok"),
            ("streamon", []) => {
                if let Some(client) = self.client {
                    self.video = Some(Video {
                        to: SocketAddr::new(client.ip(), self.config.video_port),
                        offset: 0,
                        loops: 0,
                        next: now,
                    });
                }
                Control::Done("ok")
            }
            ("streamoff", []) => {
                self.video = None;
                Control::Done("ok")
            }
            ("takeoff", []) => {
                if self.phys.flying || self.phys.motors_on {
                    return Control::Refused("Already flying");
                }
                if self.phys.battery_pct < self.config.min_takeoff_battery_pct {
                    return Control::Refused("Not enough battery");
                }
                self.phys.motors_on = true;
                self.phys.flying = true;
                self.phys.z_m = 0.0;
                if let Some(grip) = self.grip.as_ref().filter(|g| *g.held.borrow()) {
                    self.phys.ground_z_m = -grip.clearance_now_m();
                    self.activity = Activity::Held {
                        motors_since: now,
                        reply_to: from,
                    };
                } else {
                    self.phys.ground_z_m = 0.0;
                    let mut to = self.pose();
                    to[2] = self.config.takeoff_height_m;
                    self.start_linear(to, self.config.climb_speed_m_s, Some(from));
                }
                Control::Started
            }
            ("land", []) => {
                self.start_landing(Some(from));
                Control::Started
            }
            ("speed", [v]) => match parse_arg(Some(v), 10, 100) {
                Some(v) => {
                    self.phys.speed_cm_s = f64::from(v);
                    Control::Done("ok")
                }
                None => Control::Refused("Out of range"),
            },
            ("go", [x, y, z, s]) => {
                let (x, y, z) = (
                    parse_arg(Some(x), -500, 500),
                    parse_arg(Some(y), -500, 500),
                    parse_arg(Some(z), -500, 500),
                );
                let s = parse_arg(Some(s), 10, 100);
                match (x, y, z, s) {
                    (Some(x), Some(y), Some(z), Some(s))
                        if x.abs() >= 20 || y.abs() >= 20 || z.abs() >= 20 =>
                    {
                        let to = self.body_target(f64::from(x), f64::from(y), f64::from(z));
                        self.start_linear(to, f64::from(s) / 100.0, Some(from));
                        Control::Started
                    }
                    _ => Control::Refused("Out of range"),
                }
            }
            ("up" | "down" | "left" | "right" | "forward" | "back", [d]) => {
                let Some(d) = parse_arg(Some(d), 20, 500).map(f64::from) else {
                    return Control::Refused("Out of range");
                };
                let to = match word {
                    "up" => self.body_target(0.0, 0.0, d),
                    "down" => self.body_target(0.0, 0.0, -d),
                    "left" => self.body_target(0.0, d, 0.0),
                    "right" => self.body_target(0.0, -d, 0.0),
                    "forward" => self.body_target(d, 0.0, 0.0),
                    _ => self.body_target(-d, 0.0, 0.0),
                };
                self.start_linear(to, speed, Some(from));
                Control::Started
            }
            ("cw" | "ccw", [a]) => {
                let Some(a) = parse_arg(Some(a), 1, 360).map(f64::from) else {
                    return Control::Refused("Out of range");
                };
                let mut to = self.pose();
                to[3] += if word == "cw" { a } else { -a };
                self.start_linear(to, speed, Some(from));
                Control::Started
            }
            _ if is_motion(word) || matches!(word, "command" | "streamon" | "streamoff") => {
                Control::Refused("Out of range")
            }
            _ => Control::Refused("unknown command"),
        }
    }

    /// One physics step, the state stream, video and queued datagrams.
    async fn step(&mut self, now: Instant, dt: f64) {
        let before = self.pose();
        let held = self.held_now();
        let mut done_reply: Option<SocketAddr> = None;
        let mut fail_reply: Option<SocketAddr> = None;
        match &self.activity {
            Activity::Idle => {
                if self.phys.flying {
                    let rc = self.phys.rc;
                    if rc != [0; 4] {
                        let target = self.body_target(
                            f64::from(rc[1]) * dt,
                            -f64::from(rc[0]) * dt,
                            f64::from(rc[2]) * dt,
                        );
                        self.phys.x_m = target[0];
                        self.phys.y_m = target[1];
                        self.phys.z_m = target[2].max(self.phys.ground_z_m);
                        self.phys.yaw_deg += f64::from(rc[3]) * dt;
                    }
                    if now.duration_since(self.last_command).as_secs_f64()
                        >= self.config.auto_land_s
                    {
                        tracing::info!(
                            "tello sim: no command for {} s: landing",
                            self.config.auto_land_s
                        );
                        self.start_landing(None);
                    }
                }
            }
            Activity::Held {
                motors_since,
                reply_to,
            } => {
                if !held {
                    let spinning_s = now.duration_since(*motors_since).as_secs_f64();
                    let mut params = self.config.takeoff;
                    params.thrust_delay_s = (params.thrust_delay_s - spinning_s).max(0.0);
                    let reply_to = *reply_to;
                    match predict_takeoff(&params) {
                        Ok(prediction) => {
                            self.activity = Activity::Release {
                                prediction,
                                t0: now,
                                base_z_m: self.phys.z_m,
                                reply_to,
                            };
                        }
                        Err(e) => {
                            tracing::warn!("tello sim: no takeoff after release: {e}");
                            self.stop_motors();
                            fail_reply = Some(reply_to);
                        }
                    }
                }
            }
            Activity::Release {
                prediction,
                t0,
                base_z_m,
                reply_to,
            } => {
                let t = now.duration_since(*t0).as_secs_f64();
                let samples = &prediction.samples;
                let index = samples.partition_point(|s| s.t_s <= t);
                let z = samples
                    .get(index.saturating_sub(1))
                    .map_or(prediction.hover_z_m, |s| s.z_m);
                let z = base_z_m + z;
                let settled = t >= prediction.settle_time_s;
                let reply_to = *reply_to;
                let ground = self.phys.ground_z_m;
                self.phys.z_m = z.max(ground);
                if settled {
                    self.activity = Activity::Idle;
                    done_reply = Some(reply_to);
                }
            }
            Activity::Linear {
                from,
                to,
                t0,
                duration_s,
                reply_to,
                landing,
            } => {
                let t = now.duration_since(*t0).as_secs_f64();
                let f = if *duration_s > 0.0 {
                    (t / duration_s).min(1.0)
                } else {
                    1.0
                };
                let (from, to, reply_to, landing) = (*from, *to, *reply_to, *landing);
                self.phys.x_m = from[0] + (to[0] - from[0]) * f;
                self.phys.y_m = from[1] + (to[1] - from[1]) * f;
                self.phys.z_m = from[2] + (to[2] - from[2]) * f;
                self.phys.yaw_deg = from[3] + (to[3] - from[3]) * f;
                if f >= 1.0 {
                    self.activity = Activity::Idle;
                    if landing {
                        self.stop_motors();
                    }
                    if let Some(r) = reply_to {
                        done_reply = Some(r);
                    }
                }
            }
        }
        // Keep the reported yaw in (-180, 180].
        let mut yaw = self.phys.yaw_deg % 360.0;
        if yaw > 180.0 {
            yaw -= 360.0;
        } else if yaw <= -180.0 {
            yaw += 360.0;
        }
        self.phys.yaw_deg = yaw;
        let after = self.pose();
        if dt > 0.0 {
            for (i, v) in self.phys.velocity_m_s.iter_mut().enumerate() {
                *v = (after[i] - before[i]) / dt;
            }
        }
        if self.phys.motors_on {
            self.phys.motor_time_s += dt;
            self.phys.battery_pct =
                (self.phys.battery_pct - self.config.battery_drain_pct_per_s * dt).max(0.0);
        }
        if self.phys.motors_on && self.phys.battery_pct <= 0.0 {
            self.stop_motors();
        }
        self.publish(held);
        if let Some(to) = done_reply {
            self.reply(to, "ok").await;
        }
        if let Some(to) = fail_reply {
            self.reply(to, "error Motor stop").await;
        }
        // The state stream.
        if let Some(client) = self.client
            && now >= self.next_state
        {
            self.next_state = now + Duration::from_secs_f64(self.config.state_period_s.max(0.01));
            let line = self.tello_state().to_string();
            let to = SocketAddr::new(client.ip(), self.config.state_port);
            lock(&self.shared).counters.state_sent += 1;
            self.send_faulty(line.into_bytes(), to).await;
        }
        self.send_video(now).await;
        self.drain_inbound(now).await;
        self.drain_outbound(now).await;
    }

    async fn send_video(&mut self, now: Instant) {
        let period = Duration::from_secs_f64(
            VIDEO_CLIP_FRAMES as f64 / VIDEO_CLIP_FPS * VIDEO_DATAGRAM_LEN as f64
                / VIDEO_CLIP.len() as f64,
        );
        let lost = self.link_lost(now);
        let Some(video) = &mut self.video else {
            return;
        };
        let mut sent = 0;
        while video.next <= now {
            if self.config.video_loops.is_some_and(|n| video.loops >= n) {
                break;
            }
            let end = (video.offset + VIDEO_DATAGRAM_LEN).min(VIDEO_CLIP.len());
            let chunk = &VIDEO_CLIP[video.offset..end];
            if !lost {
                if let Err(e) = self.socket.send_to(chunk, video.to).await {
                    tracing::debug!("tello sim: video to {}: {e}", video.to);
                }
                sent += 1;
            }
            video.offset = end;
            if video.offset >= VIDEO_CLIP.len() {
                video.offset = 0;
                video.loops += 1;
            }
            video.next += period;
        }
        lock(&self.shared).counters.video_datagrams_sent += sent;
    }

    fn publish(&self, held: bool) {
        let mut shared = lock(&self.shared);
        shared.state = SimState {
            height_m: self.phys.z_m,
            ground_clearance_m: self.phys.z_m - self.phys.ground_z_m,
            motors_on: self.phys.motors_on,
            flying: self.phys.flying,
            held,
            busy: self.busy(),
            motor_time_s: self.phys.motor_time_s,
            battery_pct: self.phys.battery_pct,
        };
    }

    /// The state string's fields now.
    fn tello_state(&self) -> TelloState {
        let p = &self.phys;
        let heading = (-p.yaw_deg).to_radians();
        let (s, c) = heading.sin_cos();
        let [vx, vy, vz] = p.velocity_m_s;
        let forward = vx * c + vy * s;
        let left = -vx * s + vy * c;
        let dm = |v: f64| (v * 10.0).round() as i32;
        let cm = |v: f64| (v * 100.0).round() as i32;
        TelloState {
            pad: Some(MissionPad {
                mid: -1,
                x_cm: 0,
                y_cm: 0,
                z_cm: 0,
                mpry_deg: [0, 0, 0],
            }),
            pitch_deg: 0,
            roll_deg: 0,
            yaw_deg: p.yaw_deg.round() as i32,
            vgx_dm_s: dm(forward),
            vgy_dm_s: dm(-left),
            vgz_dm_s: dm(-vz),
            templ_c: 60,
            temph_c: 62,
            tof_cm: cm(p.z_m - p.ground_z_m).max(10),
            h_cm: cm(p.z_m),
            bat_pct: p.battery_pct.clamp(0.0, 100.0).round() as u8,
            baro_m: ((100.0 + p.z_m) * 100.0).round() / 100.0,
            time_s: p.motor_time_s.floor() as i32,
            agx_mg: 0.0,
            agy_mg: 0.0,
            agz_mg: -1000.0,
        }
    }
}

enum Control {
    /// A motion started; `ok` follows when it ends.
    Started,
    /// Done at once, with this reply.
    Done(&'static str),
    /// `error …`.
    Refused(&'static str),
}
