//! The Tello SDK 2.0 state string, as the drone streams it to the client's
//! port 8890 at about 10 Hz.
//!
//! One datagram is one line of `key:value;` pairs ending in `\r\n`:
//!
//! ```text
//! mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;templ:60;temph:62;
//! tof:10;h:0;bat:87;baro:123.45;time:0;agx:0.00;agy:0.00;agz:-1000.00;\r\n
//! ```
//!
//! The mission-pad prefix (`mid`, `x`, `y`, `z`, `mpry`) is sent only by
//! firmware that supports the pads; `mid:-1` (or `-2`) means no pad in view.
//!
//! Units on the wire (SDK 2.0 User Guide):
//!
//! | field              | meaning                                   | unit          |
//! |--------------------|-------------------------------------------|---------------|
//! | `pitch roll yaw`   | attitude                                  | degrees       |
//! | `vgx vgy vgz`      | velocity, the flight controller's frame   | dm/s          |
//! | `templ temph`      | lowest and highest board temperature      | °C            |
//! | `tof`              | time-of-flight distance to the ground     | cm            |
//! | `h`                | height above the takeoff point            | cm            |
//! | `bat`              | battery charge                            | %             |
//! | `baro`             | barometric altitude                       | m             |
//! | `time`             | motor-on time                             | whole seconds |
//! | `agx agy agz`      | acceleration                              | 0.001 g       |
//! | `x y z` (pad)      | position relative to the mission pad      | cm            |
//! | `mpry` (pad)       | attitude relative to the pad              | degrees       |
//!
//! The flight controller's frame is north-east-down-like (x forward, y
//! right, z down; yaw clockwise): [`TelloState::to_telemetry`] turns it into
//! the MAV frame of [`MavTelemetry`] (x forward, y left, z up; yaw
//! counter-clockwise), so `y`, `z`, pitch and yaw change sign.
//!
//! Parsing is strict about what it reads and tolerant about what it does
//! not know: unknown keys are skipped, empty segments (the trailing `;`)
//! are fine, every SDK 2.0 field must be present and well-formed, and any
//! other input is a [`StateParseError`], never a panic.

use std::fmt;

use nalgebra::Vector3;
use tokio::time::Instant;

use crate::device::MavTelemetry;

/// The longest state datagram accepted, in bytes (a real one is about 150).
pub const MAX_STATE_LEN: usize = 1024;

/// The mission-pad part of the state (`mid`, `x`, `y`, `z`, `mpry`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MissionPad {
    /// The pad in view, or -1 / -2 for none.
    pub mid: i32,
    pub x_cm: i32,
    pub y_cm: i32,
    pub z_cm: i32,
    /// Pitch, roll and yaw relative to the pad, degrees.
    pub mpry_deg: [i32; 3],
}

/// One state datagram, in the units of the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TelloState {
    pub pad: Option<MissionPad>,
    pub pitch_deg: i32,
    pub roll_deg: i32,
    pub yaw_deg: i32,
    pub vgx_dm_s: i32,
    pub vgy_dm_s: i32,
    pub vgz_dm_s: i32,
    pub templ_c: i32,
    pub temph_c: i32,
    pub tof_cm: i32,
    pub h_cm: i32,
    pub bat_pct: u8,
    pub baro_m: f64,
    pub time_s: i32,
    pub agx_mg: f64,
    pub agy_mg: f64,
    pub agz_mg: f64,
}

/// Why a state datagram was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateParseError {
    #[error("state datagram is not UTF-8")]
    NotUtf8,
    #[error("state datagram of {0} bytes is longer than {MAX_STATE_LEN}")]
    TooLong(usize),
    #[error("state segment `{0}` is not `key:value`")]
    Malformed(String),
    #[error("state field `{field}` has an invalid value `{value}`")]
    InvalidValue { field: &'static str, value: String },
    #[error("state field `{0}` is missing")]
    Missing(&'static str),
}

/// At most 32 characters of `s`, for error messages.
fn excerpt(s: &str) -> String {
    s.chars().take(32).collect()
}

fn int(field: &'static str, value: &str) -> Result<i32, StateParseError> {
    value
        .trim()
        .parse::<i32>()
        .map_err(|_| StateParseError::InvalidValue {
            field,
            value: excerpt(value),
        })
}

fn float(field: &'static str, value: &str) -> Result<f64, StateParseError> {
    match value.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(StateParseError::InvalidValue {
            field,
            value: excerpt(value),
        }),
    }
}

fn required<T>(field: &'static str, value: Option<T>) -> Result<T, StateParseError> {
    value.ok_or(StateParseError::Missing(field))
}

/// The fields as they are read; `None` until seen.
#[derive(Default)]
struct Fields {
    mid: Option<i32>,
    x: Option<i32>,
    y: Option<i32>,
    z: Option<i32>,
    mpry: Option<[i32; 3]>,
    pitch: Option<i32>,
    roll: Option<i32>,
    yaw: Option<i32>,
    vgx: Option<i32>,
    vgy: Option<i32>,
    vgz: Option<i32>,
    templ: Option<i32>,
    temph: Option<i32>,
    tof: Option<i32>,
    h: Option<i32>,
    bat: Option<u8>,
    baro: Option<f64>,
    time: Option<i32>,
    agx: Option<f64>,
    agy: Option<f64>,
    agz: Option<f64>,
}

impl TelloState {
    /// Parses one state datagram.
    ///
    /// # Errors
    /// [`StateParseError`] for anything that is not a complete SDK 2.0
    /// state string.
    pub fn parse_bytes(bytes: &[u8]) -> Result<Self, StateParseError> {
        if bytes.len() > MAX_STATE_LEN {
            return Err(StateParseError::TooLong(bytes.len()));
        }
        let text = std::str::from_utf8(bytes).map_err(|_| StateParseError::NotUtf8)?;
        Self::parse(text)
    }

    /// Parses one state string (see the module documentation).
    ///
    /// # Errors
    /// [`StateParseError`] for anything that is not a complete SDK 2.0
    /// state string.
    pub fn parse(text: &str) -> Result<Self, StateParseError> {
        if text.len() > MAX_STATE_LEN {
            return Err(StateParseError::TooLong(text.len()));
        }
        let mut f = Fields::default();
        for segment in text.trim_end_matches(['\r', '\n', '\0']).split(';') {
            let segment = segment.trim();
            if segment.is_empty() {
                continue;
            }
            let Some((key, value)) = segment.split_once(':') else {
                return Err(StateParseError::Malformed(excerpt(segment)));
            };
            let key = key.trim();
            if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(StateParseError::Malformed(excerpt(segment)));
            }
            match key {
                "mid" => f.mid = Some(int("mid", value)?),
                "x" => f.x = Some(int("x", value)?),
                "y" => f.y = Some(int("y", value)?),
                "z" => f.z = Some(int("z", value)?),
                "mpry" => {
                    let parts: Vec<&str> = value.split(',').collect();
                    let [a, b, c] = parts.as_slice() else {
                        return Err(StateParseError::InvalidValue {
                            field: "mpry",
                            value: excerpt(value),
                        });
                    };
                    f.mpry = Some([int("mpry", a)?, int("mpry", b)?, int("mpry", c)?]);
                }
                "pitch" => f.pitch = Some(int("pitch", value)?),
                "roll" => f.roll = Some(int("roll", value)?),
                "yaw" => f.yaw = Some(int("yaw", value)?),
                "vgx" => f.vgx = Some(int("vgx", value)?),
                "vgy" => f.vgy = Some(int("vgy", value)?),
                "vgz" => f.vgz = Some(int("vgz", value)?),
                "templ" => f.templ = Some(int("templ", value)?),
                "temph" => f.temph = Some(int("temph", value)?),
                "tof" => f.tof = Some(int("tof", value)?),
                "h" => f.h = Some(int("h", value)?),
                "bat" => {
                    let bat = int("bat", value)?;
                    let bat = u8::try_from(bat)
                        .ok()
                        .filter(|b| *b <= 100)
                        .ok_or_else(|| StateParseError::InvalidValue {
                            field: "bat",
                            value: excerpt(value),
                        })?;
                    f.bat = Some(bat);
                }
                "baro" => f.baro = Some(float("baro", value)?),
                "time" => f.time = Some(int("time", value)?),
                "agx" => f.agx = Some(float("agx", value)?),
                "agy" => f.agy = Some(float("agy", value)?),
                "agz" => f.agz = Some(float("agz", value)?),
                _ => {} // Newer firmware's extra fields.
            }
        }
        // The pad part counts only when complete.
        let pad = match (f.mid, f.x, f.y, f.z, f.mpry) {
            (Some(mid), Some(x_cm), Some(y_cm), Some(z_cm), Some(mpry_deg)) => Some(MissionPad {
                mid,
                x_cm,
                y_cm,
                z_cm,
                mpry_deg,
            }),
            _ => None,
        };
        Ok(TelloState {
            pad,
            pitch_deg: required("pitch", f.pitch)?,
            roll_deg: required("roll", f.roll)?,
            yaw_deg: required("yaw", f.yaw)?,
            vgx_dm_s: required("vgx", f.vgx)?,
            vgy_dm_s: required("vgy", f.vgy)?,
            vgz_dm_s: required("vgz", f.vgz)?,
            templ_c: required("templ", f.templ)?,
            temph_c: required("temph", f.temph)?,
            tof_cm: required("tof", f.tof)?,
            h_cm: required("h", f.h)?,
            bat_pct: required("bat", f.bat)?,
            baro_m: required("baro", f.baro)?,
            time_s: required("time", f.time)?,
            agx_mg: required("agx", f.agx)?,
            agy_mg: required("agy", f.agy)?,
            agz_mg: required("agz", f.agz)?,
        })
    }

    /// The state in SI units and the MAV frame (x forward, y left, z up;
    /// yaw counter-clockwise), stamped `stamp`; `motors_running` is the
    /// driver's inference (the state string has no such field).
    pub fn to_telemetry(&self, stamp: Instant, motors_running: bool) -> MavTelemetry {
        const DM_S: f64 = 0.1;
        MavTelemetry {
            height_m: f64::from(self.h_cm) / 100.0,
            tof_m: f64::from(self.tof_cm) / 100.0,
            battery_pct: self.bat_pct,
            velocity_m_s: Vector3::new(
                f64::from(self.vgx_dm_s) * DM_S,
                -f64::from(self.vgy_dm_s) * DM_S,
                -f64::from(self.vgz_dm_s) * DM_S,
            ),
            roll_rad: f64::from(self.roll_deg).to_radians(),
            pitch_rad: -f64::from(self.pitch_deg).to_radians(),
            yaw_rad: -f64::from(self.yaw_deg).to_radians(),
            motor_time_s: f64::from(self.time_s),
            motors_running,
            stamp,
        }
    }
}

/// The wire format, as a Tello sends it (with the pad prefix when
/// present, `baro` and accelerations with two decimals, `\r\n` at the end).
impl fmt::Display for TelloState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(p) = &self.pad {
            write!(
                f,
                "mid:{};x:{};y:{};z:{};mpry:{},{},{};",
                p.mid, p.x_cm, p.y_cm, p.z_cm, p.mpry_deg[0], p.mpry_deg[1], p.mpry_deg[2]
            )?;
        }
        write!(
            f,
            "pitch:{};roll:{};yaw:{};vgx:{};vgy:{};vgz:{};templ:{};temph:{};tof:{};h:{};bat:{};\
             baro:{:.2};time:{};agx:{:.2};agy:{:.2};agz:{:.2};\r\n",
            self.pitch_deg,
            self.roll_deg,
            self.yaw_deg,
            self.vgx_dm_s,
            self.vgy_dm_s,
            self.vgz_dm_s,
            self.templ_c,
            self.temph_c,
            self.tof_cm,
            self.h_cm,
            self.bat_pct,
            self.baro_m,
            self.time_s,
            self.agx_mg,
            self.agy_mg,
            self.agz_mg
        )
    }
}

#[cfg(test)]
#[path = "state_tests.rs"]
mod tests;
