//! The one error type of every device: a kind the supervisor acts on, the
//! device it came from, what was being done, and the underlying cause.

use std::fmt;

/// Which device an error comes from (and which device a replay record's
/// call went to: serialized by its lower-case name, as `Display` writes it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Device {
    Base,
    Arm,
    Gripper,
    Camera,
    Mav,
}

impl fmt::Display for Device {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Device::Base => "base",
            Device::Arm => "arm",
            Device::Gripper => "gripper",
            Device::Camera => "camera",
            Device::Mav => "mav",
        })
    }
}

/// What went wrong, as far as the supervisor's decisions go. Serialized
/// by its lower-case name (`"timeout"`), as [`fmt::Display`] writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ErrorKind {
    /// The device did not answer or finish in time. The outcome of the
    /// command may be unknown.
    Timeout,
    /// The link to the device is gone.
    Disconnected,
    /// The device refused the command (bad argument, wrong mode, goal
    /// unreachable). Nothing moved because of it.
    Rejected,
    /// The device reports a fault or a safety stop.
    Fault,
    /// The operation was cancelled before it finished.
    Cancelled,
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ErrorKind::Timeout => "timeout",
            ErrorKind::Disconnected => "disconnected",
            ErrorKind::Rejected => "rejected",
            ErrorKind::Fault => "fault",
            ErrorKind::Cancelled => "cancelled",
        })
    }
}

type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// A device error: `arm: fault: execute: protective stop at 42 % of the trajectory`.
#[derive(Debug, thiserror::Error)]
#[error("{device}: {kind}: {message}")]
pub struct Error {
    kind: ErrorKind,
    device: Device,
    message: String,
    #[source]
    cause: Option<Cause>,
}

impl Error {
    pub fn new(device: Device, kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            device,
            message: message.into(),
            cause: None,
        }
    }

    /// Attaches the underlying error (an I/O error, a parse error).
    pub fn with_cause(mut self, cause: impl Into<Cause>) -> Self {
        self.cause = Some(cause.into());
        self
    }

    pub fn timeout(device: Device, message: impl Into<String>) -> Self {
        Self::new(device, ErrorKind::Timeout, message)
    }

    pub fn disconnected(device: Device, message: impl Into<String>) -> Self {
        Self::new(device, ErrorKind::Disconnected, message)
    }

    pub fn rejected(device: Device, message: impl Into<String>) -> Self {
        Self::new(device, ErrorKind::Rejected, message)
    }

    pub fn fault(device: Device, message: impl Into<String>) -> Self {
        Self::new(device, ErrorKind::Fault, message)
    }

    pub fn cancelled(device: Device, message: impl Into<String>) -> Self {
        Self::new(device, ErrorKind::Cancelled, message)
    }

    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    pub fn device(&self) -> Device {
        self.device
    }

    pub fn message(&self) -> &str {
        &self.message
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_names_device_kind_and_message_and_keeps_the_cause() {
        let io = std::io::Error::new(std::io::ErrorKind::ConnectionRefused, "refused");
        let e = Error::disconnected(Device::Mav, "send `takeoff`").with_cause(io);
        assert_eq!(e.to_string(), "mav: disconnected: send `takeoff`");
        assert_eq!(e.kind(), ErrorKind::Disconnected);
        let source = std::error::Error::source(&e).map(|s| s.to_string());
        assert_eq!(source.as_deref(), Some("refused"));
    }

    #[test]
    fn kinds_serialize_by_the_names_display_writes() {
        for kind in [
            ErrorKind::Timeout,
            ErrorKind::Disconnected,
            ErrorKind::Rejected,
            ErrorKind::Fault,
            ErrorKind::Cancelled,
        ] {
            let json = serde_json::to_string(&kind).unwrap();
            assert_eq!(json, format!("\"{kind}\""));
            assert_eq!(serde_json::from_str::<ErrorKind>(&json).unwrap(), kind);
        }
    }
}
