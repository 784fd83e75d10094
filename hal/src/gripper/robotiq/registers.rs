//! The Robotiq 2F's registers, as both of its protocols carry them: the
//! robot's command (rACT, rGTO, rATR, rARD, rPR, rSP, rFR, Modbus registers
//! 1000–1002) and the gripper's status (gACT, gGTO, gSTA, gOBJ, gFLT, kFLT,
//! gPR, gPO, gCU, registers 2000–2002); the fault codes' meanings; and the
//! conversions between bytes and SI units. Pure: no I/O, no clock.

/// The first command register (rACT's byte); FC16 writes 1000–1002.
pub const COMMAND_REGISTER: u16 = 1000;
/// The first status register (gSTA's byte); FC04 reads 2000–2002.
pub const STATUS_REGISTER: u16 = 2000;
/// Registers in the command and in the status block.
pub const REGISTER_COUNT: u16 = 3;

/// gSTA: the activation status.
pub mod sta {
    /// Reset, or automatic release.
    pub const RESET: u8 = 0;
    /// Activation in progress.
    pub const ACTIVATING: u8 = 1;
    /// Activation completed.
    pub const ACTIVE: u8 = 3;
}

/// gOBJ: what the fingers found.
pub mod obj {
    /// Moving towards the requested position, nothing detected.
    pub const MOVING: u8 = 0;
    /// Stopped on contact while opening.
    pub const CONTACT_OPENING: u8 = 1;
    /// Stopped on contact while closing.
    pub const CONTACT_CLOSING: u8 = 2;
    /// At the requested position: nothing detected, or the object was lost.
    pub const AT_POSITION: u8 = 3;
}

/// The robot's command: what registers 1000–1002 hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Command {
    /// rACT: 1 activates, 0 resets.
    pub act: bool,
    /// rGTO: 1 goes to the requested position, 0 stops.
    pub gto: bool,
    /// rATR: automatic release (emergency).
    pub atr: bool,
    /// rARD: the automatic release's direction (1 opening).
    pub ard: bool,
    /// rPR: the requested position, 0 open to 255 closed.
    pub position: u8,
    /// rSP: the speed, 0 slowest to 255 fastest.
    pub speed: u8,
    /// rFR: the force, 0 least to 255 most.
    pub force: u8,
}

impl Command {
    /// The three command registers, 1000 first.
    pub fn to_registers(self) -> [u16; 3] {
        let action = u16::from(self.act)
            | u16::from(self.gto) << 3
            | u16::from(self.atr) << 4
            | u16::from(self.ard) << 5;
        [
            action << 8,
            u16::from(self.position),
            u16::from(self.speed) << 8 | u16::from(self.force),
        ]
    }

    /// The command the three registers hold (reserved bits ignored).
    pub fn from_registers(r: [u16; 3]) -> Self {
        let action = (r[0] >> 8) as u8;
        Self {
            act: action & 1 != 0,
            gto: action & (1 << 3) != 0,
            atr: action & (1 << 4) != 0,
            ard: action & (1 << 5) != 0,
            position: (r[1] & 0xff) as u8,
            speed: (r[2] >> 8) as u8,
            force: (r[2] & 0xff) as u8,
        }
    }
}

/// The gripper's status: what registers 2000–2002 hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status {
    /// gACT: the echo of rACT.
    pub act: bool,
    /// gGTO: the echo of rGTO.
    pub gto: bool,
    /// gSTA: see [`sta`].
    pub sta: u8,
    /// gOBJ: see [`obj`].
    pub obj: u8,
    /// gFLT: see [`fault_meaning`].
    pub flt: u8,
    /// kFLT: the controller's own fault (Robotiq's universal controller).
    pub kflt: u8,
    /// gPR: the echo of the requested position.
    pub requested: u8,
    /// gPO: the fingers' position from the encoders, 0 open to 255 closed.
    pub position: u8,
    /// gCU: the motor current, in units of 10 mA.
    pub current: u8,
}

impl Status {
    /// The status the three registers hold (reserved bits ignored).
    pub fn from_registers(r: [u16; 3]) -> Self {
        let gripper = (r[0] >> 8) as u8;
        let faults = (r[1] >> 8) as u8;
        Self {
            act: gripper & 1 != 0,
            gto: gripper & (1 << 3) != 0,
            sta: (gripper >> 4) & 0b11,
            obj: (gripper >> 6) & 0b11,
            flt: faults & 0x0f,
            kflt: faults >> 4,
            requested: (r[1] & 0xff) as u8,
            position: (r[2] >> 8) as u8,
            current: (r[2] & 0xff) as u8,
        }
    }

    /// The three status registers, 2000 first. Fields wider than their
    /// bits are cut to them.
    pub fn to_registers(self) -> [u16; 3] {
        let gripper = u16::from(self.act)
            | u16::from(self.gto) << 3
            | u16::from(self.sta & 0b11) << 4
            | u16::from(self.obj & 0b11) << 6;
        let faults = u16::from(self.flt & 0x0f) | u16::from(self.kflt & 0x0f) << 4;
        [
            gripper << 8,
            faults << 8 | u16::from(self.requested),
            u16::from(self.position) << 8 | u16::from(self.current),
        ]
    }
}

/// What it takes to clear a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recovery {
    /// Nothing: it clears by itself (or it is only a notice).
    None,
    /// Activate the gripper (set rACT) before commanding it.
    Activation,
    /// Wait (the gripper cools down), then reset.
    Wait,
    /// A rising edge on rACT: a reset, then an activation.
    RisingEdge,
    /// A code Robotiq does not document for the 2F.
    Unknown,
}

/// Robotiq's meaning of a gFLT code and what clears it.
pub fn fault_meaning(code: u8) -> (&'static str, Recovery) {
    match code {
        0 => ("no fault", Recovery::None),
        5 => (
            "action delayed: the activation must complete first",
            Recovery::Activation,
        ),
        7 => (
            "the activation bit must be set before an action",
            Recovery::Activation,
        ),
        8 => (
            "over temperature: wait for the gripper to cool down",
            Recovery::Wait,
        ),
        9 => ("no communication for at least 1 s", Recovery::None),
        10 => ("under voltage", Recovery::RisingEdge),
        11 => ("automatic release in progress", Recovery::RisingEdge),
        12 => ("internal fault", Recovery::RisingEdge),
        13 => ("activation fault", Recovery::RisingEdge),
        14 => ("overcurrent", Recovery::RisingEdge),
        15 => ("automatic release completed", Recovery::RisingEdge),
        _ => ("a code Robotiq does not document", Recovery::Unknown),
    }
}

/// A fault's message: its code, meaning and what clears it
/// (`gFLT 13: activation fault; clear it with a rising edge on rACT (reset, then activate)`).
pub fn describe_fault(code: u8) -> String {
    let (meaning, recovery) = fault_meaning(code);
    let clear = match recovery {
        Recovery::None => "",
        Recovery::Activation => "; activation is needed (set rACT)",
        Recovery::Wait => "; wait for it to cool down, then reset",
        Recovery::RisingEdge => "; clear it with a rising edge on rACT (reset, then activate)",
        Recovery::Unknown => "",
    };
    format!("gFLT {code}: {meaning}{clear}")
}

/// A 2F's geometry and speed and force ranges, for the byte conversions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    /// The opening at position 0 (fully open), m; 255 is closed.
    pub stroke_m: f64,
    /// The speeds at rSP 0 and 255, m/s.
    pub speed_range_m_s: (f64, f64),
    /// The forces at rFR 0 and 255, N.
    pub force_range_n: (f64, f64),
}

impl Scale {
    /// A 2F-140: 140 mm, 30–250 mm/s, 10–125 N.
    pub const F2_140: Scale = Scale {
        stroke_m: 0.140,
        speed_range_m_s: (0.030, 0.250),
        force_range_n: (10.0, 125.0),
    };

    /// The opening at position byte `position`, m.
    pub fn opening_m(&self, position: u8) -> f64 {
        self.stroke_m * f64::from(255 - position) / 255.0
    }

    /// The position byte nearest to `opening_m` (clamped to the stroke).
    pub fn position(&self, opening_m: f64) -> u8 {
        let fraction = if opening_m.is_nan() {
            0.0
        } else {
            (opening_m / self.stroke_m).clamp(0.0, 1.0)
        };
        (255.0 - (fraction * 255.0).round()) as u8
    }

    /// The speed at byte `speed`, m/s.
    pub fn speed_m_s(&self, speed: u8) -> f64 {
        lerp(self.speed_range_m_s, speed)
    }

    /// The byte for `speed_m_s` (clamped to the range).
    pub fn speed(&self, speed_m_s: f64) -> u8 {
        unlerp(self.speed_range_m_s, speed_m_s)
    }

    /// The force at byte `force`, N.
    pub fn force_n(&self, force: u8) -> f64 {
        lerp(self.force_range_n, force)
    }

    /// The byte for `force_n` (clamped to the range).
    pub fn force(&self, force_n: f64) -> u8 {
        unlerp(self.force_range_n, force_n)
    }
}

fn lerp((lo, hi): (f64, f64), byte: u8) -> f64 {
    lo + (hi - lo) * f64::from(byte) / 255.0
}

fn unlerp((lo, hi): (f64, f64), value: f64) -> u8 {
    if value.is_nan() || hi <= lo {
        return 0;
    }
    ((value - lo) / (hi - lo) * 255.0).round().clamp(0.0, 255.0) as u8
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn registers_carry_the_documented_bits() {
        let c = Command {
            act: true,
            gto: true,
            position: 0xab,
            speed: 0x12,
            force: 0x34,
            ..Command::default()
        };
        // rACT bit 0 and rGTO bit 3 of the high byte of 1000.
        assert_eq!(c.to_registers(), [0x0900, 0x00ab, 0x1234]);
        let s = Status::from_registers([0xf900, 0x0dff, 0x8003]);
        assert!(s.act && s.gto);
        assert_eq!((s.sta, s.obj, s.flt, s.kflt), (3, 3, 13, 0));
        assert_eq!((s.requested, s.position, s.current), (255, 128, 3));
    }

    #[test]
    fn every_fault_code_has_its_meaning_and_recovery() {
        for code in 10..=15 {
            assert_eq!(fault_meaning(code).1, Recovery::RisingEdge, "{code}");
            assert!(describe_fault(code).contains("rising edge on rACT"));
        }
        for code in [5, 7] {
            assert_eq!(fault_meaning(code).1, Recovery::Activation);
            assert!(describe_fault(code).contains("activation is needed"));
        }
        assert_eq!(
            describe_fault(13),
            "gFLT 13: activation fault; clear it with a rising edge on rACT (reset, then activate)"
        );
        assert_eq!(fault_meaning(3).1, Recovery::Unknown);
    }

    #[test]
    fn bytes_convert_to_si_and_back() {
        let s = Scale::F2_140;
        assert_eq!(s.opening_m(0), 0.140);
        assert_eq!(s.opening_m(255), 0.0);
        assert_eq!(s.position(0.140), 0);
        assert_eq!(s.position(0.0), 255);
        assert_eq!(s.position(-1.0), 255);
        assert_eq!(s.position(f64::NAN), 255);
        assert_eq!(s.speed(0.030), 0);
        assert_eq!(s.speed(1.0), 255);
        assert_eq!(s.force(125.0), 255);
        assert!((s.speed_m_s(255) - 0.25).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn command_registers_round_trip(act: bool, gto: bool, atr: bool, ard: bool,
                                        position: u8, speed: u8, force: u8) {
            let c = Command { act, gto, atr, ard, position, speed, force };
            prop_assert_eq!(Command::from_registers(c.to_registers()), c);
        }

        #[test]
        fn any_status_registers_decode_and_reencode_to_their_bits(r0: u16, r1: u16, r2: u16) {
            let s = Status::from_registers([r0, r1, r2]);
            prop_assert!(s.sta <= 3 && s.obj <= 3 && s.flt <= 15 && s.kflt <= 15);
            // The reserved bits (low byte of 2000, bits 1-2 of gripper status) drop.
            let mask = [0xf900, 0xffff, 0xffff];
            let again = s.to_registers();
            for i in 0..3 {
                prop_assert_eq!(again[i], [r0, r1, r2][i] & mask[i]);
            }
        }

        #[test]
        fn positions_round_trip_through_metres(position: u8) {
            let s = Scale::F2_140;
            prop_assert_eq!(s.position(s.opening_m(position)), position);
        }
    }
}
