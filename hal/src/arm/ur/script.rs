//! Our URScript control program (`mavlaunch_control.script`, embedded at
//! build time) and the register layout the driver and the program share.
//! A test reads the program's text for every register it touches, so the
//! two cannot drift apart.

/// The program's text as it is kept in the repository.
pub const PROGRAM: &str = include_str!("mavlaunch_control.script");
/// Its first line: how a controller (and the simulator) knows it.
pub const PROGRAM_HEADER: &str = "def mavlaunch_control():";
/// The version the text declares.
pub const PROGRAM_VERSION: u32 = 1;

/// Where the upper register range starts (the lower one may be owned by a
/// fieldbus).
pub const UPPER_RANGE_OFFSET: u32 = 24;

/// Input int registers (relative to the offset).
pub mod input_int {
    /// The command: [`super::command`].
    pub const COMMAND: u32 = 0;
    /// The set point's sequence number.
    pub const SEQUENCE: u32 = 1;
}
/// Input double registers 0..5: the set point.
pub const SETPOINT_DOUBLES: std::ops::Range<u32> = 0..6;

/// Output int registers.
pub mod output_int {
    /// The program's state: [`super::state`].
    pub const STATE: u32 = 0;
    /// The sequence number it last took.
    pub const SEQUENCE: u32 = 1;
}

pub mod command {
    pub const IDLE: i32 = 0;
    pub const STREAM: i32 = 1;
    pub const STOP: i32 = 2;
}

pub mod state {
    pub const READY: i32 = 1;
    pub const BUSY: i32 = 2;
    pub const STOPPED: i32 = 3;
    pub const WATCHDOG_STOP: i32 = 4;
}

/// What the driver sets in the program before it sends it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProgramParams {
    /// 0, or [`UPPER_RANGE_OFFSET`].
    pub reg_offset: u32,
    /// No fresh set point for this long while streaming: `stopj`.
    pub watchdog_s: f64,
    /// `stopj`'s deceleration.
    pub stop_decel_rad_s2: f64,
}

impl Default for ProgramParams {
    fn default() -> Self {
        Self {
            reg_offset: 0,
            watchdog_s: 0.02,
            stop_decel_rad_s2: 4.0,
        }
    }
}

const REG_OFFSET: &str = "  global reg_offset = ";
const WATCHDOG: &str = "  global watchdog_s = ";
const DECEL: &str = "  global stop_decel_rad_s2 = ";

/// The program with `params` substituted.
pub fn program(params: &ProgramParams) -> String {
    PROGRAM
        .lines()
        .map(|line| {
            if line.starts_with(REG_OFFSET) {
                format!("{REG_OFFSET}{}", params.reg_offset)
            } else if line.starts_with(WATCHDOG) {
                format!("{WATCHDOG}{:?}", params.watchdog_s)
            } else if line.starts_with(DECEL) {
                format!("{DECEL}{:?}", params.stop_decel_rad_s2)
            } else {
                line.to_owned()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

/// Recognises our program in `text` (its header, its version line) and
/// reads the parameters out of it; `None` for any other program.
pub fn parse_program(text: &str) -> Option<ProgramParams> {
    let mut lines = text.lines();
    if lines.next()?.trim_end() != PROGRAM_HEADER {
        return None;
    }
    let version = format!("version {PROGRAM_VERSION}.");
    if !text.lines().take(3).any(|l| l.contains(&version)) {
        return None;
    }
    let value = |prefix: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(prefix))
            .map(str::trim)
    };
    Some(ProgramParams {
        reg_offset: value(REG_OFFSET)?.parse().ok()?,
        watchdog_s: value(WATCHDOG)?.parse().ok().filter(|v: &f64| *v > 0.0)?,
        stop_decel_rad_s2: value(DECEL)?.parse().ok().filter(|v: &f64| *v > 0.0)?,
    })
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;

    /// Every `name(reg_offset + N` in the program.
    fn registers(function: &str) -> BTreeSet<u32> {
        let pattern = format!("{function}(reg_offset + ");
        PROGRAM
            .match_indices(&pattern)
            .filter_map(|(i, _)| {
                let rest = &PROGRAM[i + pattern.len()..];
                let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
                digits.parse().ok()
            })
            .collect()
    }

    #[test]
    fn the_program_uses_exactly_the_drivers_registers() {
        assert_eq!(
            registers("read_input_integer_register"),
            BTreeSet::from([input_int::COMMAND, input_int::SEQUENCE])
        );
        assert_eq!(
            registers("read_input_float_register"),
            SETPOINT_DOUBLES.collect::<BTreeSet<_>>()
        );
        assert_eq!(
            registers("write_output_integer_register"),
            BTreeSet::from([output_int::STATE, output_int::SEQUENCE])
        );
        // No register is addressed without the offset.
        for f in [
            "read_input_integer_register(",
            "read_input_float_register(",
            "write_output_integer_register(",
        ] {
            for (i, _) in PROGRAM.match_indices(f) {
                assert!(
                    PROGRAM[i + f.len()..].starts_with("reg_offset + "),
                    "{f} at {i}"
                );
            }
        }
    }

    #[test]
    fn the_program_names_its_commands_and_states() {
        for (what, v) in [("cmd == ", command::STREAM), ("cmd == ", command::STOP)] {
            assert!(PROGRAM.contains(&format!("{what}{v}")), "{what}{v}");
        }
        for s in [
            state::READY,
            state::BUSY,
            state::STOPPED,
            state::WATCHDOG_STOP,
        ] {
            assert!(
                PROGRAM.contains(&format!(
                    "write_output_integer_register(reg_offset + 0, {s})"
                )),
                "state {s}"
            );
        }
        assert!(PROGRAM.starts_with(PROGRAM_HEADER));
        assert!(PROGRAM.contains("stopj(stop_decel_rad_s2)"));
        assert!(PROGRAM.contains("servoj(q, t=0.002"));
    }

    #[test]
    fn parameters_are_substituted_and_read_back() {
        assert_eq!(parse_program(PROGRAM), Some(ProgramParams::default()));
        let p = ProgramParams {
            reg_offset: UPPER_RANGE_OFFSET,
            watchdog_s: 0.05,
            stop_decel_rad_s2: 2.5,
        };
        let text = program(&p);
        assert_eq!(parse_program(&text), Some(p));
        assert_eq!(text.lines().count(), PROGRAM.lines().count());
        assert_eq!(parse_program("def rtde_control():\nend\n"), None);
        assert_eq!(
            parse_program(&text.replace("version 1.", "version 7.")),
            None
        );
    }
}
