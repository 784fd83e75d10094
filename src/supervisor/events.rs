//! The run's event record: every transition, device command and result,
//! custody change, operator request and fault, in order, as JSON lines in
//! the run folder (`events.jsonl`) and in memory for the summary.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use serde::Serialize;
use serde_json::Value;
use tokio::time::Instant;

/// One record.
#[derive(Debug, Clone, Serialize)]
pub struct Event {
    /// Seconds since the run started (tokio time).
    pub t_s: f64,
    /// The state path when it happened (`PickUp/Grasp`).
    pub state: String,
    #[serde(flatten)]
    pub what: EventKind,
}

#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    Transition {
        from: String,
        to: String,
        duration_s: f64,
        reason: String,
    },
    Command {
        device: String,
        command: String,
        result: String,
    },
    Custody {
        from: String,
        to: String,
    },
    Operator {
        request: String,
    },
    Fault {
        cause: String,
        action: String,
        attempt: u32,
        error: String,
    },
    Abort {
        actions: Vec<String>,
        severity: String,
        holds: bool,
    },
    Note {
        message: String,
        data: Value,
    },
}

impl EventKind {
    /// Whether the record must be on disk before the next physical action
    /// (transitions, custody, operator requests, faults, aborts).
    pub fn is_durable(&self) -> bool {
        !matches!(self, EventKind::Command { .. } | EventKind::Note { .. })
    }
}

/// Somewhere else records go (the daemon's journal, its watchers).
pub trait EventSink: Send {
    /// Writes one event; `durable` ones must be on stable storage when this
    /// returns. An error stops the mission safely: it is not retried.
    fn write(&mut self, event: &Event, durable: bool) -> Result<(), String>;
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
        }
    }

    /// Records into `path` as well (created or truncated).
    pub fn to_file(path: &Path) -> std::io::Result<Self> {
        let file = File::create(path)?;
        Ok(Self {
            file: Some(BufWriter::new(file)),
            ..Self::in_memory()
        })
    }

    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    pub fn record(&mut self, state: &str, what: EventKind) {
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
        let durable = event.what.is_durable();
        for (i, sink) in self.sinks.iter_mut().enumerate() {
            // A failed sink is not written again (a failed fsync is never
            // retried); the others go on.
            if self.failed_sinks.contains(&i) {
                continue;
            }
            if let Err(e) = sink.write(&event, durable) {
                tracing::error!("the durable record failed: {e}");
                self.failed_sinks.push(i);
                self.sink_error.get_or_insert(e);
            }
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
