//! The simulated Tello's body: where it is, what it is doing (held in the
//! gripper, released and following the takeoff model, a straight motion,
//! a landing), the SDK 2.0 controls' meanings, the physics step and the
//! state string's fields. No sockets: the server (`server.rs`) feeds it
//! the commands that reach it and sends what it answers.

use std::net::SocketAddr;

use tokio::time::Instant;

use super::super::state::{MissionPad, TelloState};
use super::{Grip, SimState, TelloSimConfig};
use crate::models::takeoff::{TakeoffPrediction, predict_takeoff};

pub(super) struct Phys {
    /// World position, metres; z relative to the takeoff point.
    pub(super) x_m: f64,
    pub(super) y_m: f64,
    pub(super) z_m: f64,
    /// Clockwise, as the Tello reports it.
    pub(super) yaw_deg: f64,
    pub(super) ground_z_m: f64,
    pub(super) motors_on: bool,
    pub(super) flying: bool,
    pub(super) motor_time_s: f64,
    pub(super) battery_pct: f64,
    pub(super) speed_cm_s: f64,
    pub(super) velocity_m_s: [f64; 3],
    /// roll, pitch, throttle, yaw in [-100, 100].
    pub(super) rc: [i32; 4],
}

/// x, y, z (m), yaw (deg, clockwise).
pub(super) type Pose4 = [f64; 4];

pub(super) enum Activity {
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

/// Who a physics step answers.
pub(super) struct Answers {
    pub(super) done: Option<SocketAddr>,
    pub(super) failed: Option<SocketAddr>,
}

/// The drone: its physics, its activity and what it needs of the
/// simulator's settings.
pub(super) struct Drone {
    pub(super) config: TelloSimConfig,
    pub(super) grip: Option<Grip>,
    pub(super) phys: Phys,
    pub(super) activity: Activity,
    /// The last command received in SDK mode (the auto-land's clock).
    pub(super) last_command: Instant,
}

pub(super) fn parse_arg(word: Option<&str>, low: i32, high: i32) -> Option<i32> {
    word?
        .parse::<i32>()
        .ok()
        .filter(|v| (low..=high).contains(v))
}

/// Whether `word` is one of the SDK's motion commands.
pub(in crate::mav::tello) fn is_motion(word: &str) -> bool {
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

impl Drone {
    pub(super) fn pose(&self) -> Pose4 {
        [
            self.phys.x_m,
            self.phys.y_m,
            self.phys.z_m,
            self.phys.yaw_deg,
        ]
    }
    pub(super) fn busy(&self) -> bool {
        !matches!(self.activity, Activity::Idle)
    }
    pub(super) fn start_linear(&mut self, to: Pose4, speed_m_s: f64, reply_to: Option<SocketAddr>) {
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
    pub(super) fn start_landing(&mut self, reply_to: Option<SocketAddr>) {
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
    pub(super) fn stop_motors(&mut self) {
        self.phys.motors_on = false;
        self.phys.flying = false;
        self.phys.rc = [0; 4];
        self.phys.z_m = self.phys.ground_z_m;
        self.activity = Activity::Idle;
    }
    /// Moves by `(forward, left, up)` centimetres in the drone's frame.
    pub(super) fn body_target(&self, forward_cm: f64, left_cm: f64, up_cm: f64) -> Pose4 {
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
    pub(super) fn held_now(&self) -> bool {
        self.grip.as_ref().is_some_and(|g| *g.held.borrow())
    }
    pub(super) fn read_reply(&self, word: &str) -> Option<String> {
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
    pub(super) fn control(
        &mut self,
        word: &str,
        args: &[&str],
        from: SocketAddr,
        now: Instant,
    ) -> Control {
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
    /// One physics step of `dt` seconds, `held` telling whether the
    /// gripper holds the drone now: who to answer `ok` (a motion ended)
    /// and who `error Motor stop` (no takeoff after the release).
    pub(super) fn step(&mut self, now: Instant, dt: f64, held: bool) -> Answers {
        let before = self.pose();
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
                    params.thrust_delay_secs = (params.thrust_delay_secs - spinning_s).max(0.0);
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
        Answers {
            done: done_reply,
            failed: fail_reply,
        }
    }

    /// What the handle reports of the drone now.
    pub(super) fn sim_state(&self, held: bool) -> SimState {
        SimState {
            height_m: self.phys.z_m,
            ground_clearance_m: self.phys.z_m - self.phys.ground_z_m,
            motors_on: self.phys.motors_on,
            flying: self.phys.flying,
            held,
            busy: self.busy(),
            motor_time_s: self.phys.motor_time_s,
            battery_pct: self.phys.battery_pct,
        }
    }

    /// The state string's fields now.
    pub(super) fn tello_state(&self) -> TelloState {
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

pub(super) enum Control {
    /// A motion started; `ok` follows when it ends.
    Started,
    /// Done at once, with this reply.
    Done(&'static str),
    /// `error …`.
    Refused(&'static str),
}
