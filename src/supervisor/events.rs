//! The run's event record: every transition, device command and result,
//! custody change, operator request and fault, in order, as JSON lines in
//! the run folder (`events.jsonl`) and in memory for the summary.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use mavlaunch_hal::Device;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use tokio::time::Instant;

use super::abort::{AbortCause, Severity};
use super::custody::Custody;
use super::graph::StateId;

/// One record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Event {
    /// Seconds since the run started (tokio time).
    pub t_s: f64,
    /// The state path when it happened (`PickUp/Grasp`).
    pub state: String,
    #[serde(flatten)]
    pub what: EventKind,
}

/// What happened. Each kind is typed, so that whoever reads the record
/// back (the daemon's recovery, `journal show`) reads values, not prose.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    /// The supervisor left `from` for `to` (`to` is the state entered).
    Transition {
        #[serde(with = "state_name")]
        from: StateId,
        #[serde(with = "state_name")]
        to: StateId,
        duration_s: f64,
        reason: String,
    },
    /// A step of the current state began: where its next physical action
    /// starts.
    Step {
        step: String,
    },
    /// A device command: `result` is [`SENT`] when it is recorded before
    /// it goes out (the gripper's: its outcome decides custody), then
    /// `ok` or `error: …`.
    Command {
        device: Device,
        command: String,
        result: String,
    },
    Custody {
        from: Custody,
        to: Custody,
    },
    Operator {
        request: String,
    },
    Fault {
        cause: AbortCause,
        action: String,
        attempt: u32,
        /// The kind of the device error behind the fault (`"timeout"`),
        /// when a device's error caused it: [`crate::supervisor::fault::Fault::kind`].
        /// Not `kind`, which names the event's own kind; absent in records
        /// older builds wrote.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error_kind: Option<mavlaunch_hal::ErrorKind>,
        error: String,
    },
    /// The abort ladder's plan: its actions as an operator reads them.
    Abort {
        actions: Vec<String>,
        severity: Severity,
        holds: bool,
    },
    Note {
        message: String,
        data: Value,
    },
}

/// A command's result while it is under way: recorded before it goes out.
pub const SENT: &str = "sent";

impl EventKind {
    /// Whether the record must be on disk before the next physical action:
    /// transitions, custody, operator requests, faults, aborts, and the
    /// gripper's commands (so recovery can tell a close under way from a
    /// grasp made or missed).
    pub fn is_durable(&self) -> bool {
        match self {
            // What the gripper did decides who has the MAV: its commands
            // are journaled durably before and after.
            EventKind::Command { device, .. } => *device == Device::Gripper,
            EventKind::Note { .. } | EventKind::Step { .. } => false,
            _ => true,
        }
    }
}

/// [`StateId`]s as their names (`"PickUp"`), as logs and paths show them.
mod state_name {
    use serde::{Deserialize, Deserializer, Serializer};

    use crate::supervisor::graph::StateId;

    pub fn serialize<S: Serializer>(state: &StateId, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(state.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<StateId, D::Error> {
        let name = String::deserialize(d)?;
        StateId::named(&name)
            .ok_or_else(|| serde::de::Error::custom(format!("no state is named {name:?}")))
    }
}

/// Somewhere else records go (the daemon's journal, its watchers).
pub trait EventSink: Send {
    /// Writes one event; `durable` ones must be on stable storage when this
    /// returns. An error stops the mission safely: it is not retried.
    ///
    /// # Errors
    /// The event could not be encoded or stored.
    fn write(&mut self, event: &Event, durable: bool) -> Result<(), SinkError>;
}

/// Why an [`EventSink`] did not take an event.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// The event could not be encoded.
    #[error(transparent)]
    Encode(#[from] serde_json::Error),
    /// The sink's storage did not take it (e.g. the journal's writer),
    /// with the storage's own error.
    #[error(transparent)]
    Storage(Box<dyn std::error::Error + Send + Sync>),
    /// A failure the sink describes in words only.
    #[error("{0}")]
    Other(String),
}

impl From<&str> for SinkError {
    fn from(message: &str) -> Self {
        Self::Other(message.to_owned())
    }
}

impl From<String> for SinkError {
    fn from(message: String) -> Self {
        Self::Other(message)
    }
}

/// Where events go: memory always, a file when the run has a folder, and
/// any sinks.
pub struct Recorder {
    start: Instant,
    events: Vec<Event>,
    file: Option<BufWriter<File>>,
    sinks: Vec<Box<dyn EventSink>>,
    /// The first write error, kept: the in-memory record is complete.
    write_error: Option<String>,
    /// The first sink error: the durable record is lost from there on.
    sink_error: Option<String>,
    failed_sinks: Vec<usize>,
    /// The run's recording (`run.mcap`): each event goes there too.
    tape: crate::supervisor::tape::Tape,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("events", &self.events.len())
            .field("sinks", &self.sinks.len())
            .field("write_error", &self.write_error)
            .field("sink_error", &self.sink_error)
            .finish()
    }
}

impl Recorder {
    pub fn in_memory() -> Self {
        Self {
            start: Instant::now(),
            events: Vec::new(),
            file: None,
            sinks: Vec::new(),
            write_error: None,
            sink_error: None,
            failed_sinks: Vec::new(),
            tape: crate::supervisor::tape::Tape::off(),
        }
    }

    /// Records into `path` as well (created or truncated).
    pub fn to_file(path: &Path) -> std::io::Result<Self> {
        Self::to_file_from(path, Instant::now())
    }

    /// [`Recorder::to_file`] with its clock's zero at `start`.
    pub fn to_file_from(path: &Path, start: Instant) -> std::io::Result<Self> {
        let file = crate::state_fs::create_file(path)?;
        Ok(Self {
            file: Some(BufWriter::new(file)),
            start,
            ..Self::in_memory()
        })
    }

    /// Every later event goes to `tape` too.
    pub fn with_tape(mut self, tape: crate::supervisor::tape::Tape) -> Self {
        self.tape = tape;
        self
    }

    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    pub fn record(&mut self, state: &str, what: EventKind) {
        let durable = what.is_durable();
        self.record_as(state, what, durable);
    }

    /// Records an event that must be durable without its own sync: the
    /// durable record that the caller makes next syncs it too (a sink's
    /// sync covers every record written before it).
    pub fn record_buffered(&mut self, state: &str, what: EventKind) {
        self.record_as(state, what, false);
    }

    fn record_as(&mut self, state: &str, what: EventKind, durable: bool) {
        let event = Event {
            t_s: self.elapsed_s(),
            state: state.to_owned(),
            what,
        };
        if let Some(file) = &mut self.file {
            let written = serde_json::to_writer(&mut *file, &event)
                .map_err(std::io::Error::from)
                .and_then(|()| file.write_all(b"\n"))
                .and_then(|()| file.flush());
            if let Err(e) = written {
                tracing::error!("writing the event record: {e}");
                self.write_error.get_or_insert(e.to_string());
            }
        }
        for (i, sink) in self.sinks.iter_mut().enumerate() {
            // A failed sink is not written again (a failed fsync is never
            // retried); the others go on.
            if self.failed_sinks.contains(&i) {
                continue;
            }
            if let Err(e) = sink.write(&event, durable) {
                tracing::error!("the durable record failed: {e}");
                self.failed_sinks.push(i);
                self.sink_error.get_or_insert(e.to_string());
            }
        }
        if self.tape.is_on() {
            // False once the recording ended, which its own report says:
            // the run goes on without it.
            let _ = self
                .tape
                .send(crate::supervisor::tape::Sample::Event(event.clone()));
        }
        self.events.push(event);
    }

    /// Adds a sink for every later event.
    pub fn with_sink(mut self, sink: Box<dyn EventSink>) -> Self {
        self.sinks.push(sink);
        self
    }

    /// The first sink failure: from there on the durable record is lost and
    /// the mission must stop.
    pub fn sink_error(&self) -> Option<&str> {
        self.sink_error.as_deref()
    }

    pub fn events(&self) -> &[Event] {
        &self.events
    }

    pub fn write_error(&self) -> Option<&str> {
        self.write_error.as_deref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fault_record_of_an_older_build_reads_without_its_error_kind() {
        let old = r#"{"t_s":23.1,"state":"Release/Open","kind":"fault","cause":{"device_fault":{"arm_stopped":false}},"action":"open the gripper at release","attempt":1,"error":"gripper: timeout: open"}"#;
        let event: Event = serde_json::from_str(old).unwrap();
        let EventKind::Fault {
            error_kind, error, ..
        } = &event.what
        else {
            panic!("not a fault: {event:?}");
        };
        assert_eq!(*error_kind, None);
        assert_eq!(error, "gripper: timeout: open");
        // Written back, it is what it was: no kind is made up.
        let back: Value = serde_json::to_value(&event).unwrap();
        assert_eq!(back, serde_json::from_str::<Value>(old).unwrap());
    }

    #[test]
    fn a_fault_record_carries_its_error_kind_beside_its_own_kind() {
        let event = Event {
            t_s: 1.0,
            state: "Navigate".into(),
            what: EventKind::Fault {
                cause: AbortCause::DeviceFault { arm_stopped: false },
                action: "drive".into(),
                attempt: 1,
                error_kind: Some(mavlaunch_hal::ErrorKind::Timeout),
                error: "base: timeout: drive".into(),
            },
        };
        let v = serde_json::to_value(&event).unwrap();
        assert_eq!(v["kind"], "fault");
        assert_eq!(v["error_kind"], "timeout");
        let read: Event = serde_json::from_value(v).unwrap();
        assert!(matches!(
            read.what,
            EventKind::Fault {
                error_kind: Some(mavlaunch_hal::ErrorKind::Timeout),
                ..
            }
        ));
    }
}
