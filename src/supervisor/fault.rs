//! A mission's fault: where it happened, doing what, the device error's
//! kind, and the error chain, as the journal and the summary keep them.

use mavlaunch_hal::ErrorKind;
use serde::Serialize;

use super::abort::AbortCause;

/// A fault with its provenance: where, doing what, which attempt, the
/// device error's kind when a device's error caused it, and the error
/// chain.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fault {
    pub cause: AbortCause,
    pub state_path: String,
    pub action: String,
    pub attempt: u32,
    /// The kind of the first device error in the chain (`"timeout"`), if
    /// one is in it.
    pub kind: Option<ErrorKind>,
    pub chain: Vec<String>,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.state_path, self.action)?;
        if self.attempt > 1 {
            write!(f, " (attempt {})", self.attempt)?;
        }
        for c in &self.chain {
            write!(f, ": {c}")?;
        }
        Ok(())
    }
}

/// The error chain of `e`, outermost first.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> Vec<String> {
    let mut chain = vec![e.to_string()];
    let mut source = e.source();
    while let Some(s) = source {
        chain.push(s.to_string());
        source = s.source();
    }
    chain
}

/// The kind of the first device error in `e`'s chain, outermost first.
pub fn error_kind(e: &(dyn std::error::Error + 'static)) -> Option<ErrorKind> {
    let mut source = Some(e);
    while let Some(s) = source {
        if let Some(device) = s.downcast_ref::<mavlaunch_hal::Error>() {
            return Some(device.kind());
        }
        source = s.source();
    }
    None
}

/// A device error as a fault at `state_path`: an arm that reports a fault
/// is stopped by its own safety system.
pub(super) fn device_fault_at(
    state_path: String,
    action: String,
    attempt: u32,
    e: &mavlaunch_hal::Error,
) -> Fault {
    let arm_stopped = e.device() == mavlaunch_hal::Device::Arm && e.kind() == ErrorKind::Fault;
    Fault {
        cause: AbortCause::DeviceFault { arm_stopped },
        state_path,
        action,
        attempt,
        kind: Some(e.kind()),
        chain: error_chain(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("plan the launch")]
    struct Wrapper(#[source] mavlaunch_hal::Error);

    #[test]
    fn the_kind_is_found_down_the_chain() {
        let device = mavlaunch_hal::Error::timeout(mavlaunch_hal::Device::Camera, "capture");
        let wrapped = Wrapper(device);
        assert_eq!(error_kind(&wrapped), Some(ErrorKind::Timeout));
        assert_eq!(
            error_chain(&wrapped),
            ["plan the launch", "camera: timeout: capture"]
        );
        let io = std::io::Error::other("no disk");
        assert_eq!(error_kind(&io), None);
    }

    #[test]
    fn a_device_fault_keeps_its_kind_and_serializes_it() {
        let e = mavlaunch_hal::Error::fault(mavlaunch_hal::Device::Arm, "protective stop");
        let f = device_fault_at("PickUp/Grasp".into(), "execute".into(), 1, &e);
        assert_eq!(f.cause, AbortCause::DeviceFault { arm_stopped: true });
        assert_eq!(f.kind, Some(ErrorKind::Fault));
        let json = serde_json::to_value(&f).unwrap();
        assert_eq!(json["kind"], "fault");
        assert_eq!(json["chain"][0], "arm: fault: protective stop");
    }
}
