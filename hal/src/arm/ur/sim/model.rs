//! The simulated UR controller: robot and safety modes, the registers,
//! the program that runs (ours, or the stock client's), and the joints of
//! the simulated arm, stepped every 2 ms on tokio time.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use tokio::sync::{broadcast, watch};
use tokio::time::Instant;

use crate::arm::ur::rtde::REGISTERS;
use crate::arm::ur::script::{self, ProgramParams};
use crate::device::SafetyStatus;
use crate::models::kinematics::ArmKinematics;
use crate::sim::{SimArm, SimWorld};

use super::stock::StockProgram;

/// The controller's cycle: 500 Hz.
pub const CYCLE: Duration = Duration::from_millis(2);
/// Cycles a client's connection may fall behind before it loses any: the
/// model's catch-up limit (50 cycles) and as many again.
const SNAPSHOT_BACKLOG: usize = 128;
pub(crate) const CYCLE_S: f64 = 0.002;

/// UR robot modes (`robot_mode`).
pub mod robot_mode {
    pub const POWER_OFF: i32 = 3;
    pub const IDLE: i32 = 5;
    pub const RUNNING: i32 = 7;
}

/// UR safety modes (`safety_mode`).
pub mod safety_mode {
    pub const NORMAL: i32 = 1;
    pub const PROTECTIVE_STOP: i32 = 3;
    pub const ROBOT_EMERGENCY_STOP: i32 = 7;
}

/// `safety_status_bits`.
pub mod safety_bits {
    pub const NORMAL: u32 = 1 << 0;
    pub const PROTECTIVE_STOPPED: u32 = 1 << 2;
    pub const ROBOT_EMERGENCY_STOPPED: u32 = 1 << 6;
    pub const EMERGENCY_STOPPED: u32 = 1 << 7;
}

/// `runtime_state`.
pub mod runtime {
    pub const STOPPED: u32 = 1;
    pub const PLAYING: u32 = 2;
    pub const PAUSED: u32 = 4;
}

/// The faults the simulated controller plays out.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UrFaults {
    /// The controller is in local mode: programs sent to the script ports
    /// are refused, and the dashboard says it is not in remote control.
    pub local_mode: bool,
    /// A fieldbus owns input registers 0–23: setting them up is `IN_USE`.
    pub fieldbus_registers: bool,
    /// A protective stop this long after a set-point stream starts.
    pub protective_stop_after: Option<Duration>,
    /// A protective stop this long after the controller started (for
    /// clients that stream nothing of ours).
    pub protective_stop_at_uptime: Option<Duration>,
    /// A protective stop when a streamed motion has moved a joint this
    /// far from where the stream started, rad.
    pub protective_stop_at_distance_rad: Option<f64>,
    /// An emergency stop this long after a stream starts.
    pub emergency_stop_after: Option<Duration>,
    /// Every RTDE connection is dropped this long after a stream starts.
    pub drop_rtde_after: Option<Duration>,
    /// Cycles that run late, percent, each by up to `jitter_max`.
    pub jitter_pct: f64,
    pub jitter_max: Duration,
}

/// One set point our program took, for checking the stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointRecord {
    pub cycle: u64,
    pub sequence: i32,
    pub joints_rad: [f64; 6],
    /// Where the arm stood at the end of that cycle.
    pub actual_rad: [f64; 6],
    /// From the state package that reported the set point before taken
    /// to this one's arrival: under one cycle (2 ms) means it made the
    /// next cycle (the first of a stream counts from the last one taken).
    pub lateness: Duration,
}

/// A program the controller runs.
#[derive(Debug)]
pub(crate) enum Program {
    Ours(OurProgram),
    Stock(Box<StockProgram>),
}

#[derive(Debug)]
pub(crate) struct OurProgram {
    pub params: ProgramParams,
    last_seq: i32,
    silent_s: f64,
    started: bool,
}

/// How the arm moves this cycle.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Motion {
    Hold,
    /// `servoj` to this set point.
    Servo([f64; 6]),
    /// `stopj` / `speedj(0)`: decelerate every joint at this rate.
    Stop(f64),
    /// `speedj`: every joint towards its speed at this acceleration.
    Speed {
        qd: [f64; 6],
        accel: f64,
    },
    /// `movej`: a timed profile, sampled by time since its start.
    Profile {
        trajectory: crate::device::JointTrajectory,
        started_cycle: u64,
    },
}

/// The controller's whole state.
#[derive(Debug)]
pub(crate) struct Controller {
    pub cycle: u64,
    pub q: [f64; 6],
    pub qd: [f64; 6],
    pub target_q: [f64; 6],
    pub robot_mode: i32,
    pub safety_mode: i32,
    pub runtime_state: u32,
    pub protective_stop_at: Option<Instant>,
    pub input_int: [i32; REGISTERS as usize],
    pub input_double: [f64; REGISTERS as usize],
    pub output_int: [i32; REGISTERS as usize],
    pub output_double: [f64; REGISTERS as usize],
    pub program: Option<Program>,
    pub motion: Motion,
    pub faults: UrFaults,
    /// When the current set-point stream started, and where.
    pub stream_start: Option<(u64, [f64; 6])>,
    pub setpoints: Vec<SetpointRecord>,
    /// `stopj`s our program has executed (cycle, deceleration).
    pub stops: Vec<(u64, f64)>,
    pub loaded_program: String,
    /// When the state that reported the last set point taken went out,
    /// and when the last input package came in.
    pub published_at: Instant,
    pub input_at: Instant,
    /// When a stop command (our program's) arrived, each time.
    pub stop_commands_at: Vec<Instant>,
    pub last_command: i32,
    /// This cycle runs at its time, not in a burst catching up.
    pub on_time: bool,
    pub rng: ChaCha8Rng,
    pub max_velocity_rad_s: [f64; 6],
    pub protective_stop_hold: Duration,
}

/// What RTDE clients read each cycle.
#[derive(Debug, Clone)]
pub(crate) struct Snapshot {
    pub cycle: u64,
    pub q: [f64; 6],
    pub qd: [f64; 6],
    pub target_q: [f64; 6],
    pub target_qd: [f64; 6],
    pub robot_mode: i32,
    pub safety_mode: i32,
    pub safety_status_bits: u32,
    pub robot_status_bits: u32,
    pub runtime_state: u32,
    pub output_int: [i32; REGISTERS as usize],
    pub output_double: [f64; REGISTERS as usize],
    pub input_int: [i32; REGISTERS as usize],
    pub input_double: [f64; REGISTERS as usize],
    pub tcp_pose: [f64; 6],
}

/// The simulated controller (cloneable; every clone is the same one).
#[derive(Debug, Clone)]
pub struct UrModel {
    pub(crate) inner: Arc<Mutex<Controller>>,
    pub(crate) world: SimWorld,
    pub(crate) kinematics: ArmKinematics,
    /// Every cycle's snapshot, each one (not the latest only, as a watch
    /// channel would give): a burst of cycles run to catch up after the
    /// simulator was descheduled reaches every client as that many data
    /// packages, so the rate counted at the socket is the cycle's.
    pub(crate) snapshots: broadcast::Sender<Arc<Snapshot>>,
    pub(crate) messages: broadcast::Sender<(String, u8)>,
    pub(crate) generation: watch::Sender<u64>,
}

fn lock(m: &Mutex<Controller>) -> MutexGuard<'_, Controller> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Controller {
    pub fn safety_bits(&self) -> u32 {
        match self.safety_mode {
            safety_mode::PROTECTIVE_STOP => safety_bits::PROTECTIVE_STOPPED,
            safety_mode::ROBOT_EMERGENCY_STOP => {
                safety_bits::ROBOT_EMERGENCY_STOPPED | safety_bits::EMERGENCY_STOPPED
            }
            _ => safety_bits::NORMAL,
        }
    }

    pub fn safety(&self) -> SafetyStatus {
        match self.safety_mode {
            safety_mode::PROTECTIVE_STOP => SafetyStatus::ProtectiveStop,
            safety_mode::ROBOT_EMERGENCY_STOP => SafetyStatus::EmergencyStop,
            _ => SafetyStatus::Normal,
        }
    }

    /// Whether a program may move the arm.
    pub fn can_move(&self) -> bool {
        self.robot_mode == robot_mode::RUNNING
            && self.safety_mode == safety_mode::NORMAL
            && self.runtime_state == runtime::PLAYING
    }

    /// Whether a paused program could go on (`play`).
    pub fn can_move_but_paused(&self) -> bool {
        self.robot_mode == robot_mode::RUNNING && self.safety_mode == safety_mode::NORMAL
    }

    /// A register index counted from `offset`, within the 48.
    pub fn reg(offset: u32, n: u32) -> usize {
        ((offset + n) as usize).min(REGISTERS as usize - 1)
    }

    fn protective_stop(&mut self, why: &str, world: &SimWorld) {
        if self.safety_mode != safety_mode::NORMAL {
            return;
        }
        self.safety_mode = safety_mode::PROTECTIVE_STOP;
        self.protective_stop_at = Some(Instant::now());
        self.qd = [0.0; 6];
        self.motion = Motion::Hold;
        if self.program.is_some() {
            self.runtime_state = runtime::PAUSED;
        }
        world.record_arm("protective stop", why.to_owned());
    }

    fn emergency_stop(&mut self, world: &SimWorld) {
        self.safety_mode = safety_mode::ROBOT_EMERGENCY_STOP;
        self.robot_mode = robot_mode::POWER_OFF;
        self.qd = [0.0; 6];
        self.motion = Motion::Hold;
        self.program = None;
        self.runtime_state = runtime::STOPPED;
        world.record_arm("emergency stop", String::new());
    }

    /// Ends the program (dashboard `stop`, or a new program replacing it).
    pub fn stop_program(&mut self) {
        self.program = None;
        self.runtime_state = runtime::STOPPED;
        if self.motion != Motion::Hold {
            self.motion = Motion::Stop(4.0);
        }
    }

    /// Runs our program's loop body for one cycle.
    fn step_ours(&mut self, p: &mut OurProgram, world: &SimWorld) {
        let off = p.params.reg_offset;
        let out_state = Self::reg(off, script::output_int::STATE);
        let out_seq = Self::reg(off, script::output_int::SEQUENCE);
        let cmd = self.input_int[Self::reg(off, script::input_int::COMMAND)];
        let seq = self.input_int[Self::reg(off, script::input_int::SEQUENCE)];
        if !p.started {
            p.started = true;
            p.last_seq = seq;
            self.output_int[out_seq] = seq;
            self.output_int[out_state] = script::state::READY;
            return;
        }
        match cmd {
            script::command::STOP => {
                if !matches!(self.motion, Motion::Stop(_) | Motion::Hold) {
                    self.stops.push((self.cycle, p.params.stop_decel_rad_s2));
                    world.record_arm("stopj", format!("{} rad/s²", p.params.stop_decel_rad_s2));
                }
                if self.motion != Motion::Hold {
                    self.motion = Motion::Stop(p.params.stop_decel_rad_s2);
                }
                self.output_int[out_state] = script::state::STOPPED;
                p.last_seq = seq;
                self.stream_start = None;
            }
            script::command::STREAM if seq != p.last_seq => {
                p.last_seq = seq;
                p.silent_s = 0.0;
                let target: [f64; 6] = std::array::from_fn(|j| {
                    self.input_double[Self::reg(off, script::SETPOINT_DOUBLES.start + j as u32)]
                });
                if self.stream_start.is_none() {
                    self.stream_start = Some((self.cycle, self.q));
                }
                self.setpoints.push(SetpointRecord {
                    cycle: self.cycle,
                    sequence: seq,
                    joints_rad: target,
                    actual_rad: self.q,
                    lateness: self.input_at.saturating_duration_since(self.published_at),
                });
                self.output_int[out_seq] = seq;
                self.output_int[out_state] = script::state::BUSY;
                self.motion = Motion::Servo(target);
            }
            script::command::STREAM => {
                // A cycle run to catch up (the simulator was descheduled)
                // gave the client no time to answer: it is not silence.
                if self.on_time {
                    p.silent_s += CYCLE_S;
                }
                if p.silent_s > p.params.watchdog_s
                    && self.output_int[out_state] != script::state::WATCHDOG_STOP
                {
                    self.stops.push((self.cycle, p.params.stop_decel_rad_s2));
                    world.record_arm("stopj", "(watchdog)".to_owned());
                    self.motion = Motion::Stop(p.params.stop_decel_rad_s2);
                    self.output_int[out_state] = script::state::WATCHDOG_STOP;
                    self.stream_start = None;
                }
            }
            _ => {
                if matches!(self.motion, Motion::Servo(_)) {
                    self.motion = Motion::Hold;
                    self.qd = [0.0; 6];
                }
                self.output_int[out_state] = script::state::READY;
                self.stream_start = None;
            }
        }
    }

    /// Moves the joints one cycle along the current motion.
    fn integrate(&mut self) {
        let previous = self.q;
        match &self.motion {
            Motion::Hold => {
                self.qd = [0.0; 6];
                self.target_q = self.q;
            }
            Motion::Servo(target) => {
                let target = *target;
                for ((q, goal), max_v) in self.q.iter_mut().zip(target).zip(self.max_velocity_rad_s)
                {
                    let max_step = max_v * CYCLE_S;
                    *q += (goal - *q).clamp(-max_step, max_step);
                }
                self.target_q = target;
            }
            Motion::Stop(decel) => {
                let dv = decel * CYCLE_S;
                let mut still = true;
                for (q, qd) in self.q.iter_mut().zip(self.qd.iter_mut()) {
                    let v = if *qd > 0.0 {
                        (*qd - dv).max(0.0)
                    } else {
                        (*qd + dv).min(0.0)
                    };
                    *q += v * CYCLE_S;
                    *qd = v;
                    still &= v == 0.0;
                }
                self.target_q = self.q;
                if still {
                    self.motion = Motion::Hold;
                }
                return;
            }
            Motion::Speed { qd, accel } => {
                let dv = accel * CYCLE_S;
                for ((q, v), want) in self.q.iter_mut().zip(self.qd.iter_mut()).zip(qd) {
                    *v += (want - *v).clamp(-dv, dv);
                    *q += *v * CYCLE_S;
                }
                self.target_q = self.q;
                return;
            }
            Motion::Profile {
                trajectory,
                started_cycle,
            } => {
                let t_s = (self.cycle - started_cycle) as f64 * CYCLE_S;
                self.q = trajectory.sample(t_s);
                self.target_q = trajectory.last();
                if t_s >= trajectory.duration_s() {
                    self.motion = Motion::Hold;
                }
            }
        }
        self.qd = std::array::from_fn(|j| (self.q[j] - previous[j]) / CYCLE_S);
    }
}

impl UrModel {
    /// A controller over `arm`'s joints in the simulated world, powered
    /// off, no program running.
    pub fn new(arm: &SimArm, faults: UrFaults, seed: u64) -> Self {
        let world = arm.world();
        let config = world.config();
        let q = world.joints_rad();
        let controller = Controller {
            cycle: 0,
            q,
            qd: [0.0; 6],
            target_q: q,
            robot_mode: robot_mode::POWER_OFF,
            safety_mode: safety_mode::NORMAL,
            runtime_state: runtime::STOPPED,
            protective_stop_at: None,
            input_int: [0; REGISTERS as usize],
            input_double: [0.0; REGISTERS as usize],
            output_int: [0; REGISTERS as usize],
            output_double: [0.0; REGISTERS as usize],
            program: None,
            motion: Motion::Hold,
            faults,
            stream_start: None,
            setpoints: Vec::new(),
            stops: Vec::new(),
            loaded_program: String::new(),
            published_at: Instant::now(),
            input_at: Instant::now(),
            stop_commands_at: Vec::new(),
            last_command: 0,
            on_time: true,
            rng: ChaCha8Rng::seed_from_u64(seed),
            max_velocity_rad_s: config.max_velocity_rad_s,
            protective_stop_hold: crate::sim::PROTECTIVE_STOP_HOLD,
        };
        let kinematics = config.kinematics.clone();
        Self {
            inner: Arc::new(Mutex::new(controller)),
            world,
            kinematics,
            snapshots: broadcast::channel(SNAPSHOT_BACKLOG).0,
            messages: broadcast::channel(64).0,
            generation: watch::channel(0).0,
        }
    }

    pub(crate) fn lock(&self) -> MutexGuard<'_, Controller> {
        lock(&self.inner)
    }

    /// Powered on with the brakes released, as after the dashboard's
    /// `power on` and `brake release` (for a simulator started ready).
    pub fn power_up(&self) {
        self.lock().robot_mode = robot_mode::RUNNING;
    }

    pub fn set_faults(&self, faults: UrFaults) {
        self.lock().faults = faults;
    }

    pub fn faults(&self) -> UrFaults {
        self.lock().faults.clone()
    }

    /// How long a protective stop refuses to be unlocked (5 s on a real
    /// controller).
    pub fn set_protective_stop_hold(&self, hold: Duration) {
        self.lock().protective_stop_hold = hold;
    }

    /// A protective stop now.
    pub fn protective_stop(&self) {
        self.lock().protective_stop("injected", &self.world);
    }

    /// An emergency stop now.
    pub fn emergency_stop(&self) {
        self.lock().emergency_stop(&self.world);
    }

    /// The emergency stop button released: powered off, a person must
    /// power on again.
    pub fn release_emergency_stop(&self) {
        let mut c = self.lock();
        if c.safety_mode == safety_mode::ROBOT_EMERGENCY_STOP {
            c.safety_mode = safety_mode::NORMAL;
        }
    }

    /// Drops every RTDE, dashboard and script connection.
    pub fn drop_connections(&self) {
        self.generation.send_modify(|g| *g += 1);
    }

    /// Every set point our program has taken, in order.
    pub fn setpoints(&self) -> Vec<SetpointRecord> {
        self.lock().setpoints.clone()
    }

    /// When each of our program's stop commands arrived on RTDE.
    pub fn stop_commands_at(&self) -> Vec<Instant> {
        self.lock().stop_commands_at.clone()
    }

    /// Every `stopj` our program has executed: (cycle, deceleration).
    pub fn stops(&self) -> Vec<(u64, f64)> {
        self.lock().stops.clone()
    }

    pub fn joints_rad(&self) -> [f64; 6] {
        self.lock().q
    }

    pub fn velocities_rad_s(&self) -> [f64; 6] {
        self.lock().qd
    }

    pub fn safety(&self) -> SafetyStatus {
        self.lock().safety()
    }

    /// The controller's cycle count.
    pub fn cycle(&self) -> u64 {
        self.lock().cycle
    }

    /// Which program runs: `"mavlaunch_control"`, `"rtde_control"` or none.
    pub fn program_name(&self) -> Option<&'static str> {
        match self.lock().program {
            Some(Program::Ours(_)) => Some("mavlaunch_control"),
            Some(Program::Stock(_)) => Some("rtde_control"),
            None => None,
        }
    }

    /// An input package was written: notes when, and a stop command of
    /// our program's when one newly arrived.
    pub(crate) fn input_arrived(&self) {
        let mut c = self.lock();
        let now = Instant::now();
        c.input_at = now;
        if let Some(Program::Ours(p)) = &c.program {
            let at = Controller::reg(p.params.reg_offset, script::input_int::COMMAND);
            if c.input_int[at] == script::command::STOP && c.last_command != script::command::STOP {
                c.stop_commands_at.push(now);
            }
            c.last_command = c.input_int[at];
        }
    }

    /// Sends a text message to every RTDE client.
    pub(crate) fn message(&self, text: String, level: u8) {
        tracing::info!(target: "ur_sim", "{text}");
        let _ = self.messages.send((text, level));
    }

    /// A program's text arrived on a script port: run it, or refuse it.
    pub(crate) fn receive_program(&self, text: &str) {
        let header = text.lines().next().unwrap_or("").trim().to_owned();
        let mut c = self.lock();
        if c.faults.local_mode {
            drop(c);
            self.message(
                format!("script `{header}` refused: the controller is in local mode"),
                1,
            );
            return;
        }
        let program = if let Some(params) = script::parse_program(text) {
            Program::Ours(OurProgram {
                params,
                last_seq: 0,
                silent_s: 0.0,
                started: false,
            })
        } else if header == super::stock::HEADER {
            Program::Stock(Box::new(StockProgram::new(text)))
        } else {
            drop(c);
            self.message(format!("unknown program `{header}` refused"), 1);
            return;
        };
        if c.robot_mode != robot_mode::RUNNING || c.safety_mode != safety_mode::NORMAL {
            let why = format!(
                "program `{header}` not started: robot mode {}, safety mode {}",
                c.robot_mode, c.safety_mode
            );
            drop(c);
            self.message(why, 1);
            return;
        }
        c.stop_program();
        c.program = Some(program);
        c.runtime_state = runtime::PLAYING;
        c.stream_start = None;
        self.world.record_arm("program", header.clone());
        drop(c);
        self.message(format!("program `{header}` started"), 3);
    }

    /// One controller cycle: the program, the motion, the faults, the
    /// world, the snapshot for the RTDE clients.
    pub(crate) fn step(&self, on_time: bool) {
        let mut c = self.lock();
        c.cycle += 1;
        c.on_time = on_time;
        let before = c.setpoints.len();
        if c.can_move() {
            match c.program.take() {
                Some(Program::Ours(mut p)) => {
                    c.step_ours(&mut p, &self.world);
                    if c.program.is_none() && c.runtime_state == runtime::PLAYING {
                        c.program = Some(Program::Ours(p));
                    }
                }
                Some(Program::Stock(mut p)) => {
                    let keep = p.step(&mut c, &self.world);
                    if keep && c.program.is_none() && c.runtime_state == runtime::PLAYING {
                        c.program = Some(Program::Stock(p));
                    } else if !keep {
                        c.runtime_state = runtime::STOPPED;
                    }
                }
                None => {}
            }
        }
        if c.robot_mode == robot_mode::RUNNING && c.safety_mode == safety_mode::NORMAL {
            c.integrate();
        } else {
            c.qd = [0.0; 6];
        }
        let took = c.setpoints.len() > before;
        if took {
            let q = c.q;
            if let Some(last) = c.setpoints.last_mut() {
                last.actual_rad = q;
            }
        }
        self.play_faults(&mut c);
        let moving = c.qd.iter().any(|v| *v != 0.0);
        self.world.set_arm(c.q, c.qd, moving, c.safety());
        let snapshot = self.snapshot(&c);
        if took {
            c.published_at = Instant::now();
        }
        drop(c);
        // No client listening is no error.
        let _ = self.snapshots.send(Arc::new(snapshot));
    }

    fn play_faults(&self, c: &mut Controller) {
        let uptime = CYCLE * u32::try_from(c.cycle).unwrap_or(u32::MAX);
        if c.faults
            .protective_stop_at_uptime
            .is_some_and(|t| uptime >= t)
            && c.robot_mode == robot_mode::RUNNING
        {
            c.faults.protective_stop_at_uptime = None;
            c.protective_stop("at a time since start", &self.world);
        }
        let Some((start_cycle, start_q)) = c.stream_start else {
            return;
        };
        let since = CYCLE * (c.cycle - start_cycle) as u32;
        if c.faults.protective_stop_after.is_some_and(|t| since >= t) {
            c.faults.protective_stop_after = None;
            c.protective_stop("at a time", &self.world);
        }
        let moved = (0..6)
            .map(|j| (c.q[j] - start_q[j]).abs())
            .fold(0.0, f64::max);
        if c.faults
            .protective_stop_at_distance_rad
            .is_some_and(|d| moved >= d)
        {
            c.faults.protective_stop_at_distance_rad = None;
            c.protective_stop("at a joint distance", &self.world);
        }
        if c.faults.emergency_stop_after.is_some_and(|t| since >= t) {
            c.faults.emergency_stop_after = None;
            c.emergency_stop(&self.world);
        }
        if c.faults.drop_rtde_after.is_some_and(|t| since >= t) {
            c.faults.drop_rtde_after = None;
            self.world.record_arm("dropped connections", String::new());
            self.generation.send_modify(|g| *g += 1);
        }
    }

    fn snapshot(&self, c: &Controller) -> Snapshot {
        let pose = self.kinematics.base_from_flange(&c.q);
        let t = pose.translation.vector;
        let r = pose.rotation.scaled_axis();
        Snapshot {
            cycle: c.cycle,
            q: c.q,
            qd: c.qd,
            target_q: c.target_q,
            target_qd: c.qd,
            robot_mode: c.robot_mode,
            safety_mode: c.safety_mode,
            safety_status_bits: c.safety_bits(),
            robot_status_bits: u32::from(c.robot_mode != robot_mode::POWER_OFF)
                | (u32::from(c.runtime_state == runtime::PLAYING) << 1),
            runtime_state: c.runtime_state,
            output_int: c.output_int,
            output_double: c.output_double,
            input_int: c.input_int,
            input_double: c.input_double,
            tcp_pose: [t.x, t.y, t.z, r.x, r.y, r.z],
        }
    }

    /// How late this cycle runs (the jitter fault), or zero.
    pub(crate) fn jitter(&self) -> Duration {
        let mut c = self.lock();
        let pct = c.faults.jitter_pct;
        let max = c.faults.jitter_max;
        if pct <= 0.0 || max.is_zero() {
            return Duration::ZERO;
        }
        let u = (c.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        if u * 100.0 >= pct {
            return Duration::ZERO;
        }
        let v = (c.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        max.mul_f64(v)
    }

    /// Runs the controller's cycle until the task is dropped: 500 cycles a
    /// second on average; cycles missed while the process was descheduled
    /// run at once to catch up (up to 50; beyond that the clock resyncs).
    pub async fn run(self) {
        let mut next = Instant::now();
        loop {
            next += CYCLE;
            tokio::time::sleep_until(next).await;
            let late = self.jitter();
            if !late.is_zero() {
                tokio::time::sleep(late).await;
            }
            let now = Instant::now();
            self.step(now < next + CYCLE);
            if now > next + CYCLE * 50 {
                next = now;
            }
        }
    }
}
