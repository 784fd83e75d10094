//! The Robotiq 2F's register behaviour over the simulated gripper's
//! fingers: activation, strokes at the commanded speed, contact on the MAV
//! (gOBJ 2), misses (gOBJ 3), slips, and the fault codes, all on tokio
//! time and computed from the command registers the way the gripper's
//! firmware acts on them.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use tokio::time::Instant;

use crate::gripper::robotiq::registers::{Command, Scale, Status, obj, sta};
use crate::sim::{FaultEffect, SimGripper, SimWorld};

/// How long an activation takes (a 2F homes its fingers: a few seconds).
pub const ACTIVATION_TIME: Duration = crate::sim::ACTIVATION_TIME;

/// The communication faults the servers play out; see
/// [`RobotiqModel::set_wire_faults`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WireFaults {
    /// No reply to anything (the device is silent).
    pub silent: bool,
    /// Frames with a corrupted byte, each direction, percent (Modbus RTU
    /// only: TCP carries the URCap's lines intact).
    pub crc_error_pct: f64,
    /// Replies delayed by `slow_reply`, percent.
    pub slow_reply_pct: f64,
    pub slow_reply: Duration,
}

/// The state of the gripper's firmware.
#[derive(Debug)]
struct State {
    /// The command registers as last written.
    command: Command,
    /// gACT, gGTO, gSTA, gOBJ, gFLT, gPR.
    act: bool,
    gto: bool,
    sta: u8,
    obj: u8,
    flt: u8,
    requested: u8,
    activation_done_at: Option<Instant>,
    /// Where the fingers are, m.
    opening_m: f64,
    motion: Option<Motion>,
    /// The fingers hold the MAV.
    holding: bool,
    /// The next close misses (injected).
    miss_next: bool,
    wire: WireFaults,
    /// Silent until then (an injected `Timeout`).
    silent_until: Option<Instant>,
    /// The link is down for good (an injected `Disconnect`).
    link_down: bool,
    /// Bumped to drop every open connection.
    generation: u64,
    rng: ChaCha8Rng,
    /// Frames corrupted so far.
    corrupted: u64,
}

#[derive(Debug, Clone, Copy)]
struct Motion {
    from_m: f64,
    to_m: f64,
    speed_m_s: f64,
    start: Instant,
    /// Where the fingers meet the MAV, closing.
    contact_m: Option<f64>,
}

impl Motion {
    fn at(&self, now: Instant) -> f64 {
        let travelled = self.speed_m_s * now.saturating_duration_since(self.start).as_secs_f64();
        if self.to_m >= self.from_m {
            (self.from_m + travelled).min(self.to_m)
        } else {
            (self.from_m - travelled).max(self.to_m)
        }
    }
}

/// A simulated Robotiq 2F: the registers of both protocols over the
/// simulated gripper's fingers in the simulated world (cloneable; every
/// clone is the same gripper).
///
/// Models: a reset (rACT 0) stops the fingers and clears the minor
/// faults; a rising edge on rACT clears every fault and activates over
/// [`ACTIVATION_TIME`] (gSTA 1, the fingers travel to fully open, then
/// gSTA 3); with rGTO set, a new rPR, rSP or rFR starts a stroke at rSP's
/// speed (30–250 mm/s on a 2F-140), gPO moving smoothly; a close stops on
/// the MAV where it lies between the fingers (gOBJ 2, the MAV held), and
/// otherwise reaches its position (gOBJ 3); an opening lets the MAV go at
/// once. A motion asked for while activating is fault 5, without
/// activation fault 7. Injected: any fault code (8 and 10–15 stop the
/// fingers; 10–15 only clear on a rising edge), a missed grasp, a slip (the
/// MAV leaves the fingers, which go on to their position: gOBJ 2 → 0 → 3),
/// and the communication faults of [`WireFaults`]. The simulated carrier's
/// `close` faults apply too: `grasp_miss` misses, `timeout` silences the
/// device for its time, `disconnect` drops the link for good.
///
/// Leaves out: the force's effect (any force holds the MAV), the current
/// beyond a rough figure, objects other than the MAV, and contact while
/// opening.
#[derive(Debug, Clone)]
pub struct RobotiqModel {
    state: Arc<Mutex<State>>,
    world: SimWorld,
    scale: Scale,
    activation_time: Duration,
}

/// A uniform number in [0, 1).
fn unit(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

fn lock(state: &Mutex<State>) -> MutexGuard<'_, State> {
    state.lock().unwrap_or_else(PoisonError::into_inner)
}

impl RobotiqModel {
    /// Takes over the simulated gripper's fingers; `scale` gives the
    /// stroke (the simulated carrier's) and the speed and force ranges.
    pub fn new(gripper: SimGripper, scale: Scale, seed: u64) -> Self {
        let world = gripper.world();
        let scale = Scale {
            stroke_m: world.config().gripper_stroke_m,
            ..scale
        };
        let opening_m = world.gripper_opening_m();
        let state = State {
            command: Command::default(),
            act: false,
            gto: false,
            sta: sta::RESET,
            obj: obj::MOVING,
            flt: 0,
            requested: 0,
            activation_done_at: None,
            opening_m,
            motion: None,
            holding: world.mav_held(),
            miss_next: false,
            wire: WireFaults::default(),
            silent_until: None,
            link_down: false,
            generation: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            corrupted: 0,
        };
        world.set_gripper_active(false);
        Self {
            state: Arc::new(Mutex::new(state)),
            world,
            scale,
            activation_time: ACTIVATION_TIME,
        }
    }

    /// The same model with activations taking `activation_time`.
    pub fn with_activation_time(mut self, activation_time: Duration) -> Self {
        self.activation_time = activation_time;
        self
    }

    pub fn scale(&self) -> Scale {
        self.scale
    }

    pub fn world(&self) -> &SimWorld {
        &self.world
    }

    /// The command registers as last written.
    pub fn command(&self) -> Command {
        lock(&self.state).command
    }

    /// The status registers now.
    pub fn status(&self) -> Status {
        let now = Instant::now();
        let mut s = lock(&self.state);
        self.advance(&mut s, now);
        let current = if s.motion.is_some() {
            25
        } else if s.holding {
            10 + s.command.force / 4
        } else {
            0
        };
        Status {
            act: s.act,
            gto: s.gto,
            sta: s.sta,
            obj: s.obj,
            flt: s.flt,
            kflt: 0,
            requested: s.requested,
            position: self.scale.position(s.opening_m),
            current,
        }
    }

    /// Moves time on (the servers call it on a tick, so the world follows
    /// the fingers without anyone asking).
    pub fn tick(&self) {
        let mut s = lock(&self.state);
        self.advance(&mut s, Instant::now());
    }

    /// The robot writes the command registers.
    pub fn write(&self, command: Command) {
        let now = Instant::now();
        let mut s = lock(&self.state);
        self.advance(&mut s, now);
        let before = s.command;
        s.command = command;
        if !command.act {
            if before.act || s.sta != sta::RESET {
                self.world.record_gripper("reset", "");
            }
            // Reset: the fingers stop where they are; minor faults clear.
            self.stop_fingers(&mut s, now);
            s.act = false;
            s.gto = false;
            s.sta = sta::RESET;
            s.activation_done_at = None;
            self.world.set_gripper_active(false);
            if matches!(s.flt, 5 | 7 | 8 | 9) {
                s.flt = 0;
            }
            if command.gto {
                s.flt = 7;
            }
            return;
        }
        if !before.act {
            // The rising edge: every fault clears, the activation starts.
            self.world.record_gripper("activate", "");
            s.flt = 0;
            s.act = true;
            s.gto = false;
            s.sta = sta::ACTIVATING;
            s.obj = obj::MOVING;
            s.activation_done_at = Some(now + self.activation_time);
            let from_m = s.opening_m;
            if s.holding {
                s.holding = false;
                self.world.let_go_of_mav();
            }
            s.motion = Some(Motion {
                from_m,
                to_m: self.scale.stroke_m,
                speed_m_s: (self.scale.stroke_m - from_m).max(0.0)
                    / self.activation_time.as_secs_f64().max(1e-3),
                start: now,
                contact_m: None,
            });
            if command.gto {
                s.flt = 5;
            }
            return;
        }
        if s.sta == sta::ACTIVATING {
            if command.gto {
                s.flt = 5;
            }
            return;
        }
        if s.sta != sta::ACTIVE || Self::blocking(s.flt) {
            return;
        }
        s.gto = command.gto;
        if !command.gto {
            self.stop_fingers(&mut s, now);
            return;
        }
        let changed = !before.gto
            || before.position != command.position
            || before.speed != command.speed
            || before.force != command.force;
        if changed {
            self.start_motion(&mut s, now);
        }
    }

    /// Whether a fault stops the fingers.
    fn blocking(flt: u8) -> bool {
        matches!(flt, 8 | 10..=15)
    }

    fn stop_fingers(&self, s: &mut State, now: Instant) {
        if let Some(m) = s.motion.take() {
            s.opening_m = m.at(now);
            self.world.set_gripper_opening_m(s.opening_m);
        }
    }

    fn start_motion(&self, s: &mut State, now: Instant) {
        let c = s.command;
        self.stop_fingers(s, now);
        let from_m = s.opening_m;
        let to_m = self.scale.opening_m(c.position);
        let speed_m_s = self.scale.speed_m_s(c.speed);
        s.requested = c.position;
        let detail = format!(
            "rPR {} rSP {} rFR {} ({:.1} mm at {:.0} mm/s)",
            c.position,
            c.speed,
            c.force,
            to_m * 1e3,
            speed_m_s * 1e3
        );
        let mut contact_m = None;
        if to_m > from_m {
            self.world.record_gripper("open", detail);
            if s.holding {
                s.holding = false;
                self.world.let_go_of_mav();
            }
        } else if to_m < from_m || s.holding {
            self.world.record_gripper("close", detail);
            let effect = self.world.gripper_fault_on("close");
            let miss = std::mem::take(&mut s.miss_next);
            match effect {
                Ok(Some(FaultEffect::Timeout { after_s })) => {
                    s.silent_until = Some(now + Duration::from_secs_f64(after_s.max(0.0)));
                }
                Err(_) => {
                    s.link_down = true;
                    s.generation += 1;
                }
                _ => {}
            }
            let miss = miss || matches!(effect, Ok(Some(FaultEffect::GraspMiss)));
            if s.holding {
                contact_m = Some(from_m);
            } else if !miss {
                contact_m = self.world.mav_between_fingers_m().filter(|&w| to_m < w);
            }
        }
        s.obj = obj::MOVING;
        s.motion = Some(Motion {
            from_m,
            to_m,
            speed_m_s,
            start: now,
            contact_m,
        });
        self.advance(s, now);
    }

    fn advance(&self, s: &mut State, now: Instant) {
        if let Some(done) = s.activation_done_at
            && now >= done
        {
            s.activation_done_at = None;
            s.motion = None;
            s.opening_m = self.scale.stroke_m;
            s.sta = sta::ACTIVE;
            s.obj = obj::AT_POSITION;
            s.requested = 0;
            self.world.set_gripper_active(true);
            self.world.set_gripper_opening_m(s.opening_m);
            if s.flt == 5 {
                s.flt = 0;
            }
            if s.command.gto {
                s.gto = true;
                self.start_motion(s, done);
                self.advance(s, now);
            }
            return;
        }
        let Some(m) = s.motion else { return };
        let at_m = m.at(now);
        if s.sta == sta::ACTIVATING {
            s.opening_m = at_m;
            self.world.set_gripper_opening_m(at_m);
            return;
        }
        if let Some(contact_m) = m.contact_m
            && at_m <= contact_m
        {
            s.opening_m = contact_m;
            s.motion = None;
            s.obj = obj::CONTACT_CLOSING;
            if !s.holding {
                s.holding = true;
                self.world.hold_mav();
            }
            self.world.set_gripper_opening_m(contact_m);
            return;
        }
        s.opening_m = at_m;
        if at_m == m.to_m {
            s.motion = None;
            s.obj = obj::AT_POSITION;
        }
        self.world.set_gripper_opening_m(at_m);
    }

    /// Sets gFLT to `code` as the firmware would on that fault: 8 and
    /// 10–15 stop the fingers; 10–15 stay until a rising edge on rACT;
    /// 13 (activation fault) also ends an activation, unfinished.
    pub fn inject_fault(&self, code: u8) {
        let now = Instant::now();
        let mut s = lock(&self.state);
        self.advance(&mut s, now);
        self.world
            .record_gripper("fault", format!("gFLT {code} (injected)"));
        s.flt = code & 0x0f;
        if Self::blocking(s.flt) {
            self.stop_fingers(&mut s, now);
        }
        if s.flt == 13 && s.sta == sta::ACTIVATING {
            s.activation_done_at = None;
            s.sta = sta::RESET;
        }
    }

    /// The next close misses the MAV (closes beside it).
    pub fn miss_next_grasp(&self) {
        lock(&self.state).miss_next = true;
    }

    /// The held MAV slips out: it is let go where it is, and the fingers
    /// go on to their requested position (gOBJ 2 → 0 → 3). Returns whether
    /// they held it.
    pub fn slip(&self) -> bool {
        let now = Instant::now();
        let mut s = lock(&self.state);
        self.advance(&mut s, now);
        if !s.holding {
            return false;
        }
        self.world.record_gripper("slip", "(injected)");
        s.holding = false;
        self.world.let_go_of_mav();
        let to_m = self.scale.opening_m(s.requested);
        s.obj = obj::MOVING;
        s.motion = Some(Motion {
            from_m: s.opening_m,
            to_m,
            speed_m_s: self.scale.speed_m_s(s.command.speed),
            start: now,
            contact_m: None,
        });
        true
    }

    /// Sets the communication faults.
    pub fn set_wire_faults(&self, wire: WireFaults) {
        lock(&self.state).wire = wire;
    }

    pub fn wire_faults(&self) -> WireFaults {
        lock(&self.state).wire.clone()
    }

    /// Drops every open connection (a cable pulled and plugged back).
    pub fn drop_connections(&self) {
        lock(&self.state).generation += 1;
    }

    /// Pulls the cable: every connection drops and new ones are closed at
    /// once, until [`RobotiqModel::reconnect`].
    pub fn disconnect(&self) {
        let mut s = lock(&self.state);
        s.link_down = true;
        s.generation += 1;
    }

    /// Plugs the cable back.
    pub fn reconnect(&self) {
        lock(&self.state).link_down = false;
    }

    /// Frames corrupted on the wire so far.
    pub fn corrupted_frames(&self) -> u64 {
        lock(&self.state).corrupted
    }

    /// The connection generation: a connection opened under an older one
    /// is dropped.
    pub(crate) fn generation(&self) -> u64 {
        lock(&self.state).generation
    }

    /// Whether the device answers now.
    pub(crate) fn answers(&self) -> bool {
        let s = lock(&self.state);
        !(s.wire.silent || s.link_down || s.silent_until.is_some_and(|t| Instant::now() < t))
    }

    /// Whether the link is down for good.
    pub(crate) fn link_down(&self) -> bool {
        lock(&self.state).link_down
    }

    /// How long to hold the next reply back.
    pub(crate) fn reply_delay(&self) -> Duration {
        let mut s = lock(&self.state);
        let pct = s.wire.slow_reply_pct;
        if pct > 0.0 && unit(&mut s.rng) * 100.0 < pct {
            s.wire.slow_reply
        } else {
            Duration::ZERO
        }
    }

    /// Whether to corrupt the next frame, and which bit of which of its
    /// `len` bytes.
    pub(crate) fn corruption(&self, len: usize) -> Option<(usize, u8)> {
        let mut s = lock(&self.state);
        let pct = s.wire.crc_error_pct;
        if len == 0 || pct <= 0.0 || unit(&mut s.rng) * 100.0 >= pct {
            return None;
        }
        s.corrupted += 1;
        let byte = (s.rng.next_u64() % len as u64) as usize;
        let bit = (s.rng.next_u32() % 8) as u8;
        Some((byte, bit))
    }
}
