//! The stock `ur-rtde` client's control script (`def rtde_control():`),
//! run in Rust: its register protocol as the controller runs the script.
//!
//! The script reads a command id from `input_int_register_0` (plus the
//! client's register offset), its arguments from the input double
//! registers and the async flag from `input_int_register_1`; it answers
//! on `output_int_register_0` (1 ready, 2 done with the command; the
//! realtime commands signal ready at once) and keeps an async progress
//! word on `output_int_register_2` (bit 15 running, bits 16–23 a write
//! count, bits 24–30 the operation id). Simulated: `moveJ` (1),
//! `speedJ` (9), `servoJ` (11), `speedStop` (15), `servoStop` (16),
//! `stopJ` (34) and `stopScript` (255); any other command is answered
//! done with a text message saying the simulator ignores it.

use crate::sim::SimWorld;

use super::model::{Controller, Motion};

/// The first line of the stock client's control script.
pub const HEADER: &str = "def rtde_control():";
/// The commands that signal ready at once (the script's realtime set).
const REALTIME: [i32; 10] = [24, 11, 9, 10, 6, 25, 26, 27, 38, 58];

/// What the script waits for before it reports a command done.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Blocking {
    /// A synchronous `movej` or `stopj` until the arm is still.
    UntilStill,
}

/// The stock control script's state.
#[derive(Debug)]
pub(crate) struct StockProgram {
    reg_int: u32,
    reg_float: u32,
    started: bool,
    executing: bool,
    blocking: Option<Blocking>,
    servo_target: Option<[f64; 6]>,
    speed: Option<([f64; 6], f64)>,
    /// An async `movej` or `stopj` runs.
    async_running: bool,
    async_wr_count: i32,
    async_op_id: i32,
    /// Commands this simulator does not run, and said so.
    pub ignored: Vec<i32>,
}

/// `global NAME = N` in the script, if the client wrote a number there.
fn global_number(text: &str, name: &str) -> Option<u32> {
    let prefix = format!("global {name} = ");
    text.lines()
        .find_map(|l| l.trim().strip_prefix(prefix.as_str()))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

impl StockProgram {
    pub fn new(text: &str) -> Self {
        Self {
            reg_int: global_number(text, "reg_offset_int").unwrap_or(0),
            reg_float: global_number(text, "reg_offset_float").unwrap_or(0),
            started: false,
            executing: false,
            blocking: None,
            servo_target: None,
            speed: None,
            async_running: false,
            async_wr_count: 0,
            async_op_id: 0,
            ignored: Vec::new(),
        }
    }

    fn int_in(&self, c: &Controller, n: u32) -> i32 {
        c.input_int[Controller::reg(self.reg_int, n)]
    }

    fn float_in(&self, c: &Controller, n: u32) -> f64 {
        c.input_double[Controller::reg(self.reg_float, n)]
    }

    fn q_in(&self, c: &Controller, first: u32) -> [f64; 6] {
        std::array::from_fn(|j| self.float_in(c, first + j as u32))
    }

    fn signal(&self, c: &mut Controller, value: i32) {
        c.output_int[Controller::reg(self.reg_int, 0)] = value;
    }

    /// The async progress word: 0 starts an operation, a negative value
    /// finishes it.
    fn write_async_progress(&mut self, c: &mut Controller, value: i32) {
        self.async_wr_count = (self.async_wr_count + 1) % 128;
        if value == 0 {
            self.async_op_id = (self.async_op_id + 1) % 128;
        }
        let mut word = self.async_wr_count * 65_536 + self.async_op_id * 16_777_216;
        if value >= 0 {
            word += value.min(32_767) + 32_768;
        }
        c.output_int[Controller::reg(self.reg_int, 2)] = word;
    }

    fn stop_async(&mut self, c: &mut Controller) {
        if self.async_running {
            self.async_running = false;
            self.write_async_progress(c, -1);
        }
    }

    /// One cycle. Returns whether the program goes on running.
    pub fn step(&mut self, c: &mut Controller, world: &SimWorld) -> bool {
        if !self.started {
            self.started = true;
            self.write_async_progress(c, -1);
            self.signal(c, 1);
            return true;
        }
        let still = c.motion == Motion::Hold;
        if self.async_running && still {
            self.async_running = false;
            self.write_async_progress(c, -1);
        }
        // The servo and speed threads.
        if let Some(target) = self.servo_target {
            c.motion = Motion::Servo(target);
        } else if let Some((qd, accel)) = self.speed {
            c.motion = Motion::Speed { qd, accel };
        }
        if let Some(Blocking::UntilStill) = self.blocking {
            if still {
                self.blocking = None;
                self.signal(c, 2);
            }
            return true;
        }
        let cmd = self.int_in(c, 0);
        if REALTIME.contains(&cmd) {
            let keep = self.process(cmd, c, world);
            self.signal(c, 1);
            return keep;
        }
        if cmd == 0 {
            self.executing = false;
            self.signal(c, 1);
            return true;
        }
        if !self.executing {
            self.executing = true;
            return self.process(cmd, c, world);
        }
        true
    }

    /// Runs one command; a blocking one reports done when it ends.
    fn process(&mut self, cmd: i32, c: &mut Controller, world: &SimWorld) -> bool {
        let mut done = true;
        match cmd {
            1 => {
                let q = self.q_in(c, 0);
                let (velocity, acceleration) = (self.float_in(c, 6), self.float_in(c, 7));
                let asynchronous = self.int_in(c, 1) == 1;
                self.stop_async(c);
                self.servo_target = None;
                self.speed = None;
                world.record_arm("movej", format!("{q:?}"));
                let profile = crate::sim::joint_move(
                    c.q,
                    q,
                    &[velocity.max(1e-3); 6],
                    &[acceleration.max(1e-3); 6],
                    super::model::CYCLE_S,
                );
                if let Some(trajectory) = profile {
                    c.motion = Motion::Profile {
                        trajectory,
                        started_cycle: c.cycle,
                    };
                }
                if asynchronous {
                    self.async_running = true;
                    self.write_async_progress(c, 0);
                } else {
                    self.blocking = Some(Blocking::UntilStill);
                    done = false;
                }
            }
            9 => {
                self.servo_target = None;
                self.speed = Some((self.q_in(c, 0), self.float_in(c, 6).max(1e-3)));
            }
            11 => {
                self.speed = None;
                self.servo_target = Some(self.q_in(c, 0));
            }
            15 | 16 => {
                let decel = self.float_in(c, 0).max(1e-3);
                self.speed = None;
                self.servo_target = None;
                c.motion = Motion::Stop(decel);
                world.record_arm("stopj", format!("{decel} rad/s²"));
            }
            34 => {
                let decel = self.float_in(c, 0).max(1e-3);
                let asynchronous = self.int_in(c, 1) == 1;
                self.stop_async(c);
                self.speed = None;
                self.servo_target = None;
                if c.motion != Motion::Hold {
                    c.motion = Motion::Stop(decel);
                }
                world.record_arm("stopj", format!("{decel} rad/s²"));
                if asynchronous {
                    self.async_running = true;
                    self.write_async_progress(c, 0);
                } else {
                    self.blocking = Some(Blocking::UntilStill);
                    done = false;
                }
            }
            255 => {
                world.record_arm("stop script", String::new());
                return false;
            }
            other => {
                self.ignored.push(other);
                world.record_arm(
                    "rtde_control",
                    format!("command {other} is not simulated: answered done, nothing done"),
                );
            }
        }
        if done {
            self.signal(c, 2);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn register_offsets_are_read_from_the_script() {
        let text = "def rtde_control():\n    global reg_offset_float = 24\n    global reg_offset_int = 24\nend\n";
        let p = StockProgram::new(text);
        assert_eq!((p.reg_int, p.reg_float), (24, 24));
        let p = StockProgram::new("def rtde_control():\nend\n");
        assert_eq!((p.reg_int, p.reg_float), (0, 0));
    }
}
