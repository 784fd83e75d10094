//! RTDE (Real-Time Data Exchange, port 30004), protocol version 2: the
//! packages, the field table and the data packages' values.
//!
//! Every package is a big-endian `u16` size (the 3-byte header included),
//! a `u8` type and a payload. The same type letter means a request from
//! the client and a reply from the controller, so decoding is told which
//! side sent the bytes ([`Sender`]). Parsing is total: any byte string
//! gives a package or an [`RtdeError`], never a panic (fuzzed in the
//! tests).

use std::fmt;

use tokio::io::{AsyncRead, AsyncReadExt};

/// The protocol version this crate speaks.
pub const PROTOCOL_VERSION: u16 = 2;
/// The largest name list a setup package may carry (the controller's cap).
pub const MAX_SETUP_NAMES_BYTES: usize = 2048;
/// The header: size and type.
pub const HEADER_BYTES: usize = 3;

pub mod kind {
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    pub const GET_URCONTROL_VERSION: u8 = b'v';
    pub const TEXT_MESSAGE: u8 = b'M';
    pub const DATA_PACKAGE: u8 = b'U';
    pub const SETUP_OUTPUTS: u8 = b'O';
    pub const SETUP_INPUTS: u8 = b'I';
    pub const START: u8 = b'S';
    pub const PAUSE: u8 = b'P';
}

/// Which side sent a package.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sender {
    Client,
    Controller,
}

/// An RTDE field type, as the controller names it in setup replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FieldType {
    Bool,
    Uint8,
    Uint32,
    Uint64,
    Int32,
    Double,
    Vector3d,
    Vector6d,
    Vector6Int32,
    Vector6Uint32,
}

impl FieldType {
    pub const ALL: [FieldType; 10] = [
        FieldType::Bool,
        FieldType::Uint8,
        FieldType::Uint32,
        FieldType::Uint64,
        FieldType::Int32,
        FieldType::Double,
        FieldType::Vector3d,
        FieldType::Vector6d,
        FieldType::Vector6Int32,
        FieldType::Vector6Uint32,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FieldType::Bool => "BOOL",
            FieldType::Uint8 => "UINT8",
            FieldType::Uint32 => "UINT32",
            FieldType::Uint64 => "UINT64",
            FieldType::Int32 => "INT32",
            FieldType::Double => "DOUBLE",
            FieldType::Vector3d => "VECTOR3D",
            FieldType::Vector6d => "VECTOR6D",
            FieldType::Vector6Int32 => "VECTOR6INT32",
            FieldType::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    pub fn from_name(name: &str) -> Option<FieldType> {
        FieldType::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Bytes on the wire.
    pub fn size(self) -> usize {
        match self {
            FieldType::Bool | FieldType::Uint8 => 1,
            FieldType::Uint32 | FieldType::Int32 => 4,
            FieldType::Uint64 | FieldType::Double => 8,
            FieldType::Vector3d => 24,
            FieldType::Vector6d => 48,
            FieldType::Vector6Int32 | FieldType::Vector6Uint32 => 24,
        }
    }
}

impl fmt::Display for FieldType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Fixed-name output fields and their types (UR's RTDE guide, e-Series,
/// PolyScope 5.x). Numbered registers are in [`field_type`].
const OUTPUT_FIELDS: &[(&str, FieldType)] = {
    use FieldType::*;
    &[
        ("timestamp", Double),
        ("target_q", Vector6d),
        ("target_qd", Vector6d),
        ("target_qdd", Vector6d),
        ("target_current", Vector6d),
        ("target_moment", Vector6d),
        ("actual_q", Vector6d),
        ("actual_qd", Vector6d),
        ("actual_qdd", Vector6d),
        ("actual_current", Vector6d),
        ("actual_moment", Vector6d),
        ("joint_control_output", Vector6d),
        ("actual_TCP_pose", Vector6d),
        ("actual_TCP_speed", Vector6d),
        ("actual_TCP_force", Vector6d),
        ("target_TCP_pose", Vector6d),
        ("target_TCP_speed", Vector6d),
        ("actual_digital_input_bits", Uint64),
        ("joint_temperatures", Vector6d),
        ("actual_execution_time", Double),
        ("robot_mode", Int32),
        ("joint_mode", Vector6Int32),
        ("safety_mode", Int32),
        ("safety_status", Int32),
        ("actual_tool_accelerometer", Vector3d),
        ("speed_scaling", Double),
        ("target_speed_fraction", Double),
        ("actual_momentum", Double),
        ("actual_main_voltage", Double),
        ("actual_robot_voltage", Double),
        ("actual_robot_current", Double),
        ("actual_joint_voltage", Vector6d),
        ("actual_digital_output_bits", Uint64),
        ("runtime_state", Uint32),
        ("elbow_position", Vector3d),
        ("elbow_velocity", Vector3d),
        ("robot_status_bits", Uint32),
        ("safety_status_bits", Uint32),
        ("analog_io_types", Uint32),
        ("standard_analog_input0", Double),
        ("standard_analog_input1", Double),
        ("standard_analog_output0", Double),
        ("standard_analog_output1", Double),
        ("io_current", Double),
        ("euromap67_input_bits", Uint32),
        ("euromap67_output_bits", Uint32),
        ("euromap67_24V_voltage", Double),
        ("euromap67_24V_current", Double),
        ("tool_mode", Uint32),
        ("tool_analog_input_types", Uint32),
        ("tool_analog_input0", Double),
        ("tool_analog_input1", Double),
        ("tool_output_voltage", Int32),
        ("tool_output_current", Double),
        ("tool_temperature", Double),
        ("tcp_force_scalar", Double),
        ("output_bit_registers0_to_31", Uint32),
        ("output_bit_registers32_to_63", Uint32),
        ("input_bit_registers0_to_31", Uint32),
        ("input_bit_registers32_to_63", Uint32),
        ("tool_output_mode", Uint8),
        ("tool_digital_output0_mode", Uint8),
        ("tool_digital_output1_mode", Uint8),
        ("payload", Double),
        ("payload_cog", Vector3d),
        ("payload_inertia", Vector6d),
        ("script_control_line", Uint32),
        ("ft_raw_wrench", Vector6d),
        ("joint_position_deviation_ratio", Vector6d),
        ("collision_detection_ratio", Double),
        ("time_scale_source", Int32),
    ]
};

/// Fixed-name input fields and their types.
const INPUT_FIELDS: &[(&str, FieldType)] = {
    use FieldType::*;
    &[
        ("speed_slider_mask", Uint32),
        ("speed_slider_fraction", Double),
        ("standard_digital_output_mask", Uint8),
        ("standard_digital_output", Uint8),
        ("configurable_digital_output_mask", Uint8),
        ("configurable_digital_output", Uint8),
        ("tool_digital_output_mask", Uint8),
        ("tool_digital_output", Uint8),
        ("standard_analog_output_mask", Uint8),
        ("standard_analog_output_type", Uint8),
        ("standard_analog_output_0", Double),
        ("standard_analog_output_1", Double),
        ("input_bit_registers0_to_31", Uint32),
        ("input_bit_registers32_to_63", Uint32),
        ("external_force_torque", Vector6d),
    ]
};

/// How many numbered int and double registers each direction has.
pub const REGISTERS: u32 = 48;

/// A numbered register's index in `name` after `prefix`, within `range`.
fn register(name: &str, prefix: &str, range: std::ops::Range<u32>) -> Option<u32> {
    let digits = name.strip_prefix(prefix)?;
    if digits.is_empty() || (digits.len() > 1 && digits.starts_with('0')) {
        return None;
    }
    let n: u32 = digits.parse().ok()?;
    range.contains(&n).then_some(n)
}

/// A field the controller has, in the direction asked: its type, or
/// `None` (the controller answers `NOT_FOUND`).
pub fn field_type(name: &str, direction: Direction) -> Option<FieldType> {
    let (fixed, side) = match direction {
        Direction::Output => (OUTPUT_FIELDS, "output"),
        Direction::Input => (INPUT_FIELDS, "input"),
    };
    if let Some((_, t)) = fixed.iter().find(|(n, _)| *n == name) {
        return Some(*t);
    }
    // Registers: outputs may also read the input registers back.
    for side in [side, "input"] {
        let int = format!("{side}_int_register_");
        let double = format!("{side}_double_register_");
        let bit = format!("{side}_bit_register_");
        if register(name, &int, 0..REGISTERS).is_some() {
            return Some(FieldType::Int32);
        }
        if register(name, &double, 0..REGISTERS).is_some() {
            return Some(FieldType::Double);
        }
        if register(name, &bit, 64..128).is_some() {
            return Some(FieldType::Bool);
        }
    }
    None
}

/// Which recipe a field list is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Controller to client (`O`).
    Output,
    /// Client to controller (`I`).
    Input,
}

/// One value of a data package.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Bool(bool),
    Uint8(u8),
    Uint32(u32),
    Uint64(u64),
    Int32(i32),
    Double(f64),
    Vector3d([f64; 3]),
    Vector6d([f64; 6]),
    Vector6Int32([i32; 6]),
    Vector6Uint32([u32; 6]),
}

impl Value {
    pub fn field_type(&self) -> FieldType {
        match self {
            Value::Bool(_) => FieldType::Bool,
            Value::Uint8(_) => FieldType::Uint8,
            Value::Uint32(_) => FieldType::Uint32,
            Value::Uint64(_) => FieldType::Uint64,
            Value::Int32(_) => FieldType::Int32,
            Value::Double(_) => FieldType::Double,
            Value::Vector3d(_) => FieldType::Vector3d,
            Value::Vector6d(_) => FieldType::Vector6d,
            Value::Vector6Int32(_) => FieldType::Vector6Int32,
            Value::Vector6Uint32(_) => FieldType::Vector6Uint32,
        }
    }

    /// The zero of a type.
    pub fn zero(t: FieldType) -> Value {
        match t {
            FieldType::Bool => Value::Bool(false),
            FieldType::Uint8 => Value::Uint8(0),
            FieldType::Uint32 => Value::Uint32(0),
            FieldType::Uint64 => Value::Uint64(0),
            FieldType::Int32 => Value::Int32(0),
            FieldType::Double => Value::Double(0.0),
            FieldType::Vector3d => Value::Vector3d([0.0; 3]),
            FieldType::Vector6d => Value::Vector6d([0.0; 6]),
            FieldType::Vector6Int32 => Value::Vector6Int32([0; 6]),
            FieldType::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
        }
    }

    fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Value::Bool(b) => out.push(u8::from(*b)),
            Value::Uint8(v) => out.push(*v),
            Value::Uint32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Uint64(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Int32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Double(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Vector3d(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6d(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Int32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Uint32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        }
    }

    fn decode(t: FieldType, r: &mut Reader<'_>) -> Result<Value, RtdeError> {
        Ok(match t {
            FieldType::Bool => Value::Bool(r.u8()? != 0),
            FieldType::Uint8 => Value::Uint8(r.u8()?),
            FieldType::Uint32 => Value::Uint32(r.u32()?),
            FieldType::Uint64 => Value::Uint64(r.u64()?),
            FieldType::Int32 => Value::Int32(r.u32()? as i32),
            FieldType::Double => Value::Double(r.f64()?),
            FieldType::Vector3d => Value::Vector3d([r.f64()?, r.f64()?, r.f64()?]),
            FieldType::Vector6d => {
                Value::Vector6d([r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?])
            }
            FieldType::Vector6Int32 => {
                let mut v = [0i32; 6];
                for x in &mut v {
                    *x = r.u32()? as i32;
                }
                Value::Vector6Int32(v)
            }
            FieldType::Vector6Uint32 => {
                let mut v = [0u32; 6];
                for x in &mut v {
                    *x = r.u32()?;
                }
                Value::Vector6Uint32(v)
            }
        })
    }
}

/// What a setup reply says of each field: its type, or that it cannot be
/// had.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SetupAnswer {
    Type(FieldType),
    NotFound,
    InUse,
    /// Anything else the controller wrote.
    Other(String),
}

impl SetupAnswer {
    pub fn parse(word: &str) -> SetupAnswer {
        match word {
            "NOT_FOUND" => SetupAnswer::NotFound,
            "IN_USE" => SetupAnswer::InUse,
            w => FieldType::from_name(w)
                .map_or_else(|| SetupAnswer::Other(w.to_owned()), SetupAnswer::Type),
        }
    }

    pub fn as_str(&self) -> &str {
        match self {
            SetupAnswer::Type(t) => t.name(),
            SetupAnswer::NotFound => "NOT_FOUND",
            SetupAnswer::InUse => "IN_USE",
            SetupAnswer::Other(w) => w,
        }
    }
}

/// The level of a text message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageLevel {
    Exception,
    Error,
    Warning,
    Info,
    /// A level this crate does not know.
    Other(u8),
}

impl MessageLevel {
    pub fn from_u8(v: u8) -> Self {
        match v {
            0 => MessageLevel::Exception,
            1 => MessageLevel::Error,
            2 => MessageLevel::Warning,
            3 => MessageLevel::Info,
            v => MessageLevel::Other(v),
        }
    }

    pub fn to_u8(self) -> u8 {
        match self {
            MessageLevel::Exception => 0,
            MessageLevel::Error => 1,
            MessageLevel::Warning => 2,
            MessageLevel::Info => 3,
            MessageLevel::Other(v) => v,
        }
    }
}

/// One RTDE package.
#[derive(Debug, Clone, PartialEq)]
pub enum Package {
    /// `V` from the client.
    RequestProtocolVersion { version: u16 },
    /// `V` from the controller.
    ProtocolVersionAccepted { accepted: bool },
    /// `v` from the client.
    GetControllerVersion,
    /// `v` from the controller.
    ControllerVersion {
        major: u32,
        minor: u32,
        bugfix: u32,
        build: u32,
    },
    /// `O` from the client.
    SetupOutputs {
        frequency_hz: f64,
        names: Vec<String>,
    },
    /// `I` from the client.
    SetupInputs { names: Vec<String> },
    /// `O` or `I` from the controller: the recipe's id (0 when refused)
    /// and one answer per field.
    SetupReply {
        direction: Direction,
        recipe_id: u8,
        answers: Vec<SetupAnswer>,
    },
    /// `S` from the client.
    Start,
    /// `P` from the client.
    Pause,
    /// `S` or `P` from the controller.
    Accepted { kind: u8, accepted: bool },
    /// `U`: a recipe id and its values, still encoded.
    Data { recipe_id: u8, payload: Vec<u8> },
    /// `M`.
    Text {
        message: String,
        source: String,
        level: MessageLevel,
    },
}

/// Why bytes are not an RTDE package.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RtdeError {
    #[error("a package of {size} bytes is shorter than its 3-byte header")]
    BadSize { size: u16 },
    #[error("package type {kind:#04x} is not an RTDE type")]
    UnknownType { kind: u8 },
    #[error("package `{}`: truncated: needs {needed} more bytes", *.kind as char)]
    Truncated { kind: u8, needed: usize },
    #[error("package `{}`: {extra} bytes left over", *.kind as char)]
    TrailingBytes { kind: u8, extra: usize },
    #[error("package `{}`: {what}", *.kind as char)]
    Malformed { kind: u8, what: String },
    #[error("data package for recipe {got}, expected recipe {expected}")]
    WrongRecipe { expected: u8, got: u8 },
    #[error("a setup's field list of {bytes} bytes exceeds {MAX_SETUP_NAMES_BYTES}")]
    SetupTooLong { bytes: usize },
    #[error("a package of {bytes} bytes exceeds the 65535 a size field holds")]
    TooLong { bytes: usize },
}

/// A bounded cursor over a payload.
struct Reader<'a> {
    kind: u8,
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], RtdeError> {
        if self.bytes.len() < n {
            return Err(RtdeError::Truncated {
                kind: self.kind,
                needed: n - self.bytes.len(),
            });
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], RtdeError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    fn u8(&mut self) -> Result<u8, RtdeError> {
        Ok(self.array::<1>()?[0])
    }

    fn u16(&mut self) -> Result<u16, RtdeError> {
        Ok(u16::from_be_bytes(self.array()?))
    }

    fn u32(&mut self) -> Result<u32, RtdeError> {
        Ok(u32::from_be_bytes(self.array()?))
    }

    fn u64(&mut self) -> Result<u64, RtdeError> {
        Ok(u64::from_be_bytes(self.array()?))
    }

    fn f64(&mut self) -> Result<f64, RtdeError> {
        Ok(f64::from_be_bytes(self.array()?))
    }

    fn text(&mut self, n: usize) -> Result<String, RtdeError> {
        let bytes = self.take(n)?;
        Ok(String::from_utf8_lossy(bytes).into_owned())
    }

    fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.bytes)
    }

    fn finish(self) -> Result<(), RtdeError> {
        if self.bytes.is_empty() {
            Ok(())
        } else {
            Err(RtdeError::TrailingBytes {
                kind: self.kind,
                extra: self.bytes.len(),
            })
        }
    }
}

/// A comma-separated list; empty entries (a trailing comma, as the stock
/// `ur-rtde` client sends) are dropped, as the controller drops them.
fn names_of(text: &str) -> Vec<String> {
    text.split(',')
        .filter(|n| !n.is_empty())
        .map(str::to_owned)
        .collect()
}

impl Package {
    /// The package's type byte.
    pub fn kind(&self) -> u8 {
        match self {
            Package::RequestProtocolVersion { .. } | Package::ProtocolVersionAccepted { .. } => {
                kind::REQUEST_PROTOCOL_VERSION
            }
            Package::GetControllerVersion | Package::ControllerVersion { .. } => {
                kind::GET_URCONTROL_VERSION
            }
            Package::SetupOutputs { .. } => kind::SETUP_OUTPUTS,
            Package::SetupInputs { .. } => kind::SETUP_INPUTS,
            Package::SetupReply { direction, .. } => match direction {
                Direction::Output => kind::SETUP_OUTPUTS,
                Direction::Input => kind::SETUP_INPUTS,
            },
            Package::Start => kind::START,
            Package::Pause => kind::PAUSE,
            Package::Accepted { kind, .. } => *kind,
            Package::Data { .. } => kind::DATA_PACKAGE,
            Package::Text { .. } => kind::TEXT_MESSAGE,
        }
    }

    /// The package on the wire, header included.
    pub fn encode(&self) -> Result<Vec<u8>, RtdeError> {
        let mut out = vec![0, 0, self.kind()];
        match self {
            Package::RequestProtocolVersion { version } => {
                out.extend_from_slice(&version.to_be_bytes())
            }
            Package::ProtocolVersionAccepted { accepted } | Package::Accepted { accepted, .. } => {
                out.push(u8::from(*accepted))
            }
            Package::GetControllerVersion | Package::Start | Package::Pause => {}
            Package::ControllerVersion {
                major,
                minor,
                bugfix,
                build,
            } => {
                for v in [major, minor, bugfix, build] {
                    out.extend_from_slice(&v.to_be_bytes());
                }
            }
            Package::SetupOutputs {
                frequency_hz,
                names,
            } => {
                out.extend_from_slice(&frequency_hz.to_be_bytes());
                let list = names.join(",");
                if list.len() > MAX_SETUP_NAMES_BYTES {
                    return Err(RtdeError::SetupTooLong { bytes: list.len() });
                }
                out.extend_from_slice(list.as_bytes());
            }
            Package::SetupInputs { names } => {
                let list = names.join(",");
                if list.len() > MAX_SETUP_NAMES_BYTES {
                    return Err(RtdeError::SetupTooLong { bytes: list.len() });
                }
                out.extend_from_slice(list.as_bytes());
            }
            Package::SetupReply {
                recipe_id, answers, ..
            } => {
                out.push(*recipe_id);
                let list: Vec<&str> = answers.iter().map(SetupAnswer::as_str).collect();
                out.extend_from_slice(list.join(",").as_bytes());
            }
            Package::Data { recipe_id, payload } => {
                out.push(*recipe_id);
                out.extend_from_slice(payload);
            }
            Package::Text {
                message,
                source,
                level,
            } => {
                for text in [message, source] {
                    let bytes = &text.as_bytes()[..text.len().min(255)];
                    out.push(bytes.len() as u8);
                    out.extend_from_slice(bytes);
                }
                out.push(level.to_u8());
            }
        }
        let size = u16::try_from(out.len()).map_err(|_| RtdeError::TooLong { bytes: out.len() })?;
        out[..2].copy_from_slice(&size.to_be_bytes());
        Ok(out)
    }

    /// One package from its type byte and payload (the header's size
    /// already taken off), as `sender` sends it.
    pub fn decode(kind: u8, payload: &[u8], sender: Sender) -> Result<Package, RtdeError> {
        let mut r = Reader {
            kind,
            bytes: payload,
        };
        let package = match (kind, sender) {
            (kind::REQUEST_PROTOCOL_VERSION, Sender::Client) => {
                Package::RequestProtocolVersion { version: r.u16()? }
            }
            (kind::REQUEST_PROTOCOL_VERSION, Sender::Controller) => {
                Package::ProtocolVersionAccepted {
                    accepted: r.u8()? != 0,
                }
            }
            (kind::GET_URCONTROL_VERSION, Sender::Client) => Package::GetControllerVersion,
            (kind::GET_URCONTROL_VERSION, Sender::Controller) => Package::ControllerVersion {
                major: r.u32()?,
                minor: r.u32()?,
                bugfix: r.u32()?,
                build: r.u32()?,
            },
            (kind::SETUP_OUTPUTS, Sender::Client) => {
                let frequency_hz = r.f64()?;
                let list = r.rest();
                if list.len() > MAX_SETUP_NAMES_BYTES {
                    return Err(RtdeError::SetupTooLong { bytes: list.len() });
                }
                Package::SetupOutputs {
                    frequency_hz,
                    names: names_of(&String::from_utf8_lossy(list)),
                }
            }
            (kind::SETUP_INPUTS, Sender::Client) => {
                let list = r.rest();
                if list.len() > MAX_SETUP_NAMES_BYTES {
                    return Err(RtdeError::SetupTooLong { bytes: list.len() });
                }
                Package::SetupInputs {
                    names: names_of(&String::from_utf8_lossy(list)),
                }
            }
            (kind::SETUP_OUTPUTS | kind::SETUP_INPUTS, Sender::Controller) => {
                let recipe_id = r.u8()?;
                let list = String::from_utf8_lossy(r.rest()).into_owned();
                Package::SetupReply {
                    direction: if kind == kind::SETUP_OUTPUTS {
                        Direction::Output
                    } else {
                        Direction::Input
                    },
                    recipe_id,
                    answers: names_of(&list)
                        .iter()
                        .map(|w| SetupAnswer::parse(w))
                        .collect(),
                }
            }
            (kind::START, Sender::Client) => Package::Start,
            (kind::PAUSE, Sender::Client) => Package::Pause,
            (kind::START | kind::PAUSE, Sender::Controller) => Package::Accepted {
                kind,
                accepted: r.u8()? != 0,
            },
            (kind::DATA_PACKAGE, _) => Package::Data {
                recipe_id: r.u8()?,
                payload: r.rest().to_vec(),
            },
            (kind::TEXT_MESSAGE, _) => {
                let n = usize::from(r.u8()?);
                let message = r.text(n)?;
                let n = usize::from(r.u8()?);
                let source = r.text(n)?;
                let level = MessageLevel::from_u8(r.u8()?);
                Package::Text {
                    message,
                    source,
                    level,
                }
            }
            (kind, _) => return Err(RtdeError::UnknownType { kind }),
        };
        r.finish()?;
        Ok(package)
    }

    /// Splits the first whole package off `buf`: `Ok(None)` when more
    /// bytes are needed, else the package and how many bytes it took.
    pub fn parse(buf: &[u8], sender: Sender) -> Result<Option<(Package, usize)>, RtdeError> {
        if buf.len() < HEADER_BYTES {
            return Ok(None);
        }
        let size = u16::from_be_bytes([buf[0], buf[1]]);
        if usize::from(size) < HEADER_BYTES {
            return Err(RtdeError::BadSize { size });
        }
        let size = usize::from(size);
        if buf.len() < size {
            return Ok(None);
        }
        let package = Package::decode(buf[2], &buf[HEADER_BYTES..size], sender)?;
        Ok(Some((package, size)))
    }
}

/// Why no package could be read from a stream.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("the connection closed")]
    Closed,
    #[error("reading: {0}")]
    Io(#[from] std::io::Error),
    #[error("a bad package: {0}")]
    Bad(#[from] RtdeError),
}

/// Reads one package from `reader`.
///
/// Cancel safety: not cancel safe (a package may be half read); callers
/// read from one task that owns the stream.
pub async fn read_package<R: AsyncRead + Unpin>(
    reader: &mut R,
    sender: Sender,
) -> Result<Package, ReadError> {
    let mut header = [0u8; HEADER_BYTES];
    match reader.read_exact(&mut header).await {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Err(ReadError::Closed),
        Err(e) => return Err(e.into()),
    }
    let size = u16::from_be_bytes([header[0], header[1]]);
    if usize::from(size) < HEADER_BYTES {
        return Err(RtdeError::BadSize { size }.into());
    }
    let mut payload = vec![0u8; usize::from(size) - HEADER_BYTES];
    match reader.read_exact(&mut payload).await {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            return Err(RtdeError::Truncated {
                kind: header[2],
                needed: payload.len(),
            }
            .into());
        }
        Err(e) => return Err(e.into()),
    }
    Ok(Package::decode(header[2], &payload, sender)?)
}

/// A recipe: the types of its fields in order, under the id the
/// controller gave it.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipe {
    pub id: u8,
    pub types: Vec<FieldType>,
}

impl Recipe {
    /// The bytes of one package's values.
    pub fn payload_bytes(&self) -> usize {
        self.types.iter().map(|t| t.size()).sum()
    }

    /// Decodes a data package's payload; its recipe id must be this one's.
    pub fn decode(&self, recipe_id: u8, payload: &[u8]) -> Result<Vec<Value>, RtdeError> {
        if recipe_id != self.id {
            return Err(RtdeError::WrongRecipe {
                expected: self.id,
                got: recipe_id,
            });
        }
        let mut r = Reader {
            kind: kind::DATA_PACKAGE,
            bytes: payload,
        };
        let values = self
            .types
            .iter()
            .map(|&t| Value::decode(t, &mut r))
            .collect::<Result<Vec<_>, _>>()?;
        r.finish()?;
        Ok(values)
    }

    /// A data package of `values`, which must match the recipe's types.
    pub fn encode(&self, values: &[Value]) -> Result<Package, RtdeError> {
        if values.len() != self.types.len() {
            return Err(RtdeError::Malformed {
                kind: kind::DATA_PACKAGE,
                what: format!(
                    "{} values for a recipe of {} fields",
                    values.len(),
                    self.types.len()
                ),
            });
        }
        let mut payload = Vec::with_capacity(self.payload_bytes());
        for (i, (v, t)) in values.iter().zip(&self.types).enumerate() {
            if v.field_type() != *t {
                return Err(RtdeError::Malformed {
                    kind: kind::DATA_PACKAGE,
                    what: format!("value {i} is {} for a {t} field", v.field_type()),
                });
            }
            v.encode(&mut payload);
        }
        Ok(Package::Data {
            recipe_id: self.id,
            payload,
        })
    }
}

#[cfg(test)]
#[path = "rtde_tests.rs"]
mod tests;
