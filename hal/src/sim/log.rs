//! The record of every command the simulated devices received.

use std::fmt;
use std::sync::{Arc, Mutex};

use tokio::time::Instant;

use crate::Device;

use super::lock;

/// One command a simulated device received.
///
/// Displayed as `arm: execute 1234 samples 2.47 s`, `arm: stop (dropped
/// execute)`, `gripper: close 40 N 0.050 m/s`, `base: navigate (2.00,
/// 0.00, 0°)`.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandRecord {
    /// When the device received it, on tokio time.
    pub at: Instant,
    pub device: Device,
    /// The trait method's name: `navigate`, `execute`, `stop`, `close`, …
    pub command: String,
    /// Its arguments in short, or why it was sent (`(dropped execute)` for
    /// the stop a dropped motion commands). May be empty.
    pub detail: String,
}

impl fmt::Display for CommandRecord {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.device, self.command)?;
        if !self.detail.is_empty() {
            write!(f, " {}", self.detail)?;
        }
        Ok(())
    }
}

/// A shared, cloneable handle on the command log of one simulated carrier.
///
/// Commands are recorded (motions, stops, activation, captures); status
/// reads (`state`, `pose`, `is_moving`, `position_m`, `fault`) are not, so
/// polling does not drown the log. A call that an injected fault fails is
/// still recorded: the device received it.
#[derive(Debug, Clone, Default)]
pub struct CommandLog {
    records: Arc<Mutex<Vec<CommandRecord>>>,
}

impl CommandLog {
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a command received now.
    pub fn record(&self, device: Device, command: &str, detail: impl Into<String>) {
        let record = CommandRecord {
            at: Instant::now(),
            device,
            command: command.to_owned(),
            detail: detail.into(),
        };
        tracing::debug!(target: "mavlaunch_hal::sim", "{record}");
        lock(&self.records).push(record);
    }

    /// Every record so far, oldest first.
    pub fn snapshot(&self) -> Vec<CommandRecord> {
        lock(&self.records).clone()
    }

    /// The records of one device, oldest first.
    pub fn of(&self, device: Device) -> Vec<CommandRecord> {
        lock(&self.records)
            .iter()
            .filter(|r| r.device == device)
            .cloned()
            .collect()
    }

    /// How many times `device` received `command`.
    pub fn count(&self, device: Device, command: &str) -> usize {
        lock(&self.records)
            .iter()
            .filter(|r| r.device == device && r.command == command)
            .count()
    }

    /// The records as text lines (`arm: stop`), oldest first.
    pub fn lines(&self) -> Vec<String> {
        lock(&self.records)
            .iter()
            .map(ToString::to_string)
            .collect()
    }

    /// Forgets every record.
    pub fn clear(&self) {
        lock(&self.records).clear();
    }
}
