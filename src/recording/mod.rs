//! The run's recording: `run.mcap` in the run folder, every channel in
//! Foxglove's schemas, written by Foxglove's SDK (the `foxglove` crate
//! writes the MCAP; nothing here encodes it by hand).
//!
//! The supervisor never waits on it. What it has to show goes as a
//! [`Sample`] down a bounded channel ([`Tape`], `try_send`: a full queue
//! drops the sample and counts it) to a thread of its own, at the lowest
//! priority, which turns samples into Foxglove messages (forward
//! kinematics, map cubes, clouds) and hands them to the SDK. A recording
//! that cannot be written loses only itself: the event record, the map,
//! the plan and the video are written elsewhere, and the run's summary
//! says what became of the recording.
//!
//! Timestamps are the run's own clock (tokio time since the run began, as
//! `events.jsonl` has them), as nanoseconds from zero.

mod live;
mod messages;
mod video;
pub(crate) mod writer;

pub use live::{Live, LiveError, LiveOptions};

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicU64;
use std::sync::mpsc;

use serde_json::{Value, json};
use tokio::time::Instant;

pub use crate::supervisor::tape::{Sample, Tap, Tape};

pub use messages::{
    FRAME_ARM_BASE, FRAME_BASE, FRAME_CAMERA, FRAME_FLANGE, FRAME_GRIPPER, FRAME_MAV, FRAME_WORLD,
    LINK_FRAMES, TOPICS,
};

/// The recording in the run folder.
pub const MCAP_FILE: &str = "run.mcap";

/// Samples queued for the recording thread at most; past that they are
/// dropped and counted, never waited for.
pub const QUEUE_CAPACITY: usize = 8192;

/// Why the recording could not start.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct RecordingError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// What the recording thread reports at the end.
#[derive(Debug, Clone, Default)]
pub struct WriterReport {
    /// Messages handed to the SDK, per topic.
    pub messages: std::collections::BTreeMap<String, u64>,
    /// Samples that could not be turned into messages (e.g. before the
    /// carrier was known).
    pub skipped: u64,
    /// The first error writing the file.
    pub error: Option<String>,
    /// CPU time the recording thread used (Linux), seconds.
    pub thread_cpu_s: Option<f64>,
    /// CPU time the whole process had used when the recording closed.
    pub process_cpu_s: Option<f64>,
    /// Where the thread's CPU went, when the environment asked
    /// (`MAVLAUNCH_RECORDING_PROFILE=1`).
    pub profile: Option<Value>,
}

/// The recording of one run: its thread and the tape that feeds it.
pub struct Recording {
    tape: Tape,
    path: PathBuf,
    thread: Option<std::thread::JoinHandle<WriterReport>>,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .finish()
    }
}

impl Recording {
    /// Creates `dir/run.mcap` and starts the thread that writes it; `start`
    /// is the run clock's zero. With `live`, the channels are made in the
    /// live view's context, so they stream as well.
    pub fn start(
        dir: &Path,
        start: Instant,
        live: Option<Arc<foxglove::Context>>,
    ) -> Result<Self, RecordingError> {
        let path = dir.join(MCAP_FILE);
        let err = |source| RecordingError {
            path: path.clone(),
            source,
        };
        let file = crate::state_fs::create_file(&path).map_err(err)?;
        let (tx, rx) = mpsc::sync_channel(QUEUE_CAPACITY);
        let dropped = Arc::new(AtomicU64::new(0));
        let counted = dropped.clone();
        let thread = std::thread::Builder::new()
            .name("recording".into())
            .spawn(move || {
                crate::supervisor::runtime::lower_current_thread_priority();
                writer::run(file, rx, counted, live)
            })
            .map_err(err)?;
        Ok(Self {
            tape: Tape::recording(tx, start, dropped),
            path,
            thread: Some(thread),
        })
    }

    pub fn tape(&self) -> Tape {
        self.tape.clone()
    }

    /// Closes the file once everything queued is in it, and says what it
    /// holds (for the run's summary).
    pub fn finish(mut self) -> Value {
        let report = self.close();
        let dropped = self.tape.dropped();
        json!({
            "file": MCAP_FILE,
            "messages": report.messages,
            "dropped": dropped,
            "skipped": report.skipped,
            "error": report.error,
            "thread_cpu_s": report.thread_cpu_s,
            "process_cpu_s": report.process_cpu_s,
            "profile": report.profile,
        })
    }

    fn close(&mut self) -> WriterReport {
        // Blocking: the mission is over, and Finish must not be dropped.
        self.tape.finish();
        // Out of its pause between batches now, not at its end.
        if let Some(thread) = &self.thread {
            thread.thread().unpark();
        }
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(report)) => report,
            Some(Err(_)) => WriterReport {
                error: Some("the recording thread panicked".into()),
                ..WriterReport::default()
            },
            None => WriterReport::default(),
        }
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.close();
        }
    }
}

/// A video sink that writes the stream where it went before and records
/// each piece as it arrives.
pub struct TeeVideo {
    inner: Box<dyn std::io::Write + Send>,
    tape: Tape,
}

impl TeeVideo {
    pub fn new(inner: Box<dyn std::io::Write + Send>, tape: Tape) -> Self {
        Self { inner, tape }
    }
}

impl std::io::Write for TeeVideo {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        if self.tape.is_on() && n > 0 {
            let _ = self.tape.send(Sample::Video {
                t_s: self.tape.t_s(),
                bytes: buf[..n].to_vec(),
            });
        }
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_end_wakes_the_thread_out_of_its_pause() {
        let dir = tempfile::tempdir().unwrap();
        let recording = Recording::start(dir.path(), Instant::now(), None).unwrap();
        let tape = recording.tape();
        assert!(tape.send(Sample::Video {
            t_s: 0.0,
            bytes: vec![0, 0, 0, 1, 0x09, 0x10],
        }));
        // The thread takes the sample, finds its queue empty and waits
        // its pause between batches (a second, with no live view).
        std::thread::sleep(std::time::Duration::from_millis(100));
        let began = std::time::Instant::now();
        let summary = recording.finish();
        let took = began.elapsed();
        assert!(
            took < writer::FILE_BATCH_PAUSE / 2,
            "finishing took {took:?}: the pause was waited out"
        );
        assert_eq!(summary["error"], Value::Null, "{summary}");
        assert_eq!(summary["messages"]["/scout/video"], 1, "{summary}");
    }
}
