//! One run folder, whoever starts the run (`mavlaunch run` or the daemon):
//! `events.jsonl` (the run's event record), `map.bt`, `plan.json`,
//! `launch-region.png` and `.json`, `scout.h264` and `summary.json`. The
//! supervisor hands its products over as they exist; a writer thread of
//! its own, at the lowest priority, puts them on disk, so the supervisor
//! never waits on a file. `run.mcap` is the run's recording
//! (`crate::recording`), written by a thread of its own. The daemon's
//! folder is the run's journal folder (`<state-dir>/runs/<run>/`).
//!
//! Every product is written under a temporary name, synced and renamed,
//! so a file in the folder is whole or absent: a full disk leaves no
//! 0-byte `summary.json` nor half a `map.bt`. A product that could not be
//! written is said in the summary's `files_failed` and handed to the
//! folder's failure hook (the daemon journals it and shows it in
//! `status`).

use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};

use mavlaunch_hal::device::VideoSink;
use serde_json::{Value, json};

use crate::recording::{Recording, RecordingError, Sample, Tap, Tape, TeeVideo};
use crate::supervisor::Outcome;
use crate::supervisor::events::{Event, EventKind, Recorder};
use crate::supervisor::products::{Product, ProductSink};

/// The run's event record in the folder.
pub const EVENTS_FILE: &str = "events.jsonl";

/// Why the folder cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct RunFolderError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> RunFolderError + '_ {
    move |source| RunFolderError {
        path: path.to_owned(),
        source,
    }
}

/// Whether and how the run is recorded (`run.mcap`).
#[derive(Debug, Clone, Default)]
pub enum Record {
    /// `run.mcap` only.
    #[default]
    File,
    /// `run.mcap`, its channels in the live view's context too.
    Live(Arc<foxglove::Context>),
    /// No recording (to measure what recording costs).
    Off,
}

/// A product file that could not be written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileFailure {
    /// The file's name in the folder (`map.bt`, `plan.json`, …).
    pub file: String,
    pub error: String,
    /// It failed for want of space (the disk or the quota is full).
    pub out_of_space: bool,
}

impl std::fmt::Display for FileFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.file, self.error)
    }
}

/// Told of each product file that could not be written, from the thread
/// that tried.
pub type FailureHook = Box<dyn Fn(&FileFailure) + Send>;

type SharedHook = Arc<Mutex<Option<FailureHook>>>;

fn report(hook: &SharedHook, failure: &FileFailure) {
    tracing::error!("the run folder: {failure}");
    if let Some(h) = lock(hook).as_ref() {
        h(failure);
    }
}

fn failure(file: &str, e: &std::io::Error) -> FileFailure {
    FileFailure {
        file: file.to_owned(),
        error: crate::resources::describe_io(e),
        out_of_space: crate::resources::is_out_of_space(e),
    }
}

/// What the writer is told.
enum Msg {
    /// A product, and when (run clock) the supervisor handed it over.
    Product(f64, Product),
    /// Everything sent before is to be on disk; then stop.
    Finish,
}

/// A run's folder and the writer that fills it.
pub struct RunFolder {
    dir: PathBuf,
    tx: mpsc::Sender<Msg>,
    writer: Option<std::thread::JoinHandle<()>>,
    /// What the writer wrote, and what it could not.
    written: Arc<Mutex<Vec<Result<PathBuf, FileFailure>>>>,
    hook: SharedHook,
    /// The run's clock starts when its folder is made.
    start: tokio::time::Instant,
    /// `run.mcap`, or why there is none.
    recording: Result<Recording, NoRecording>,
    /// What the run's states and sinks record through: the recording's
    /// tape, feeding the tap (ROS 2) too when there is one.
    tape: Tape,
}

/// Why a run has no `run.mcap`, for its summary.
#[derive(Debug, thiserror::Error)]
enum NoRecording {
    #[error("recording off (--no-recording)")]
    Off,
    #[error("{0}")]
    Failed(RecordingError),
    #[error("closed")]
    Closed,
}

impl std::fmt::Debug for RunFolder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunFolder").field("dir", &self.dir).finish()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl RunFolder {
    /// Creates `dir` (and its parents) and starts its writer and its
    /// recording. A recording that cannot start is logged and said in the
    /// summary; the run goes on without it.
    pub fn create(dir: &Path) -> Result<Self, RunFolderError> {
        Self::create_with(dir, Record::File)
    }

    /// [`RunFolder::create`], recorded as `record` says.
    pub fn create_with(dir: &Path, record: Record) -> Result<Self, RunFolderError> {
        Self::create_tapped(dir, record, None)
    }

    /// [`RunFolder::create_with`], every sample going to `tap` as well.
    pub fn create_tapped(
        dir: &Path,
        record: Record,
        tap: Option<Tap>,
    ) -> Result<Self, RunFolderError> {
        crate::state_fs::create_dir_all(dir).map_err(io_error(dir))?;
        let start = tokio::time::Instant::now();
        let live = match record {
            Record::Off => None,
            Record::File => Some(None),
            Record::Live(context) => Some(Some(context)),
        };
        let recording = match live {
            None => Err(NoRecording::Off),
            Some(live) => Recording::start(dir, start, live).map_err(|e| {
                tracing::error!("the run's recording: {e}");
                NoRecording::Failed(e)
            }),
        };
        let tape = recording
            .as_ref()
            .map_or_else(|_| Tape::off(), Recording::tape)
            .with_tap(tap);
        let run_tape = tape.clone();
        let (tx, rx) = mpsc::channel::<Msg>();
        let written = Arc::new(Mutex::new(Vec::new()));
        let hook: SharedHook = Arc::new(Mutex::new(None));
        let (out, log, told) = (dir.to_owned(), written.clone(), hook.clone());
        let writer = std::thread::Builder::new()
            .name("run-folder".into())
            .spawn(move || {
                crate::supervisor::runtime::lower_current_thread_priority();
                for msg in rx {
                    let Msg::Product(t_s, mut product) = msg else {
                        break;
                    };
                    // The figure's region, classified here rather than on
                    // the mission's way.
                    if let Product::Launch(launch) = &mut product {
                        launch.classify_rest();
                    }
                    let r = write_product(&out, &product);
                    // Recorded once on disk: the recording never holds
                    // up the plan files, and gets the products without a copy.
                    if let Product::Launch(launch) = product {
                        let _ = tape.send(Sample::Launch { t_s, launch });
                    }
                    if let Err(e) = &r {
                        report(&told, e);
                    }
                    lock(&log).extend(match r {
                        Ok(paths) => paths.into_iter().map(Ok).collect(),
                        Err(e) => vec![Err(e)],
                    });
                }
            })
            .map_err(io_error(dir))?;
        Ok(Self {
            dir: dir.to_owned(),
            tx,
            writer: Some(writer),
            written,
            hook,
            start,
            recording,
            tape: run_tape,
        })
    }

    /// The run's recording (off when it could not start), and the tap.
    pub fn tape(&self) -> Tape {
        self.tape.clone()
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The run clock's zero: when the folder was made.
    pub fn start(&self) -> tokio::time::Instant {
        self.start
    }

    /// A recorder that writes `events.jsonl` here (and each event into
    /// the recording), on the run's clock.
    pub fn recorder(&self) -> Result<Recorder, RunFolderError> {
        let path = self.dir.join(EVENTS_FILE);
        Recorder::to_file_from(&path, self.start)
            .map(|r| r.with_tape(self.tape()))
            .map_err(io_error(&path))
    }

    /// Where the supervisor's products go.
    pub fn sink(&self) -> Box<dyn ProductSink> {
        Box::new(FolderSink {
            dir: self.dir.clone(),
            tx: self.tx.clone(),
            tape: self.tape(),
            hook: self.hook.clone(),
        })
    }

    /// `hook` is told of every product file that cannot be written from
    /// now on (from the thread that tried).
    pub fn on_failure(&self, hook: FailureHook) {
        *lock(&self.hook) = Some(hook);
    }

    /// Waits for the writer to put every product on disk, then writes
    /// `summary.json`. Returns the files written; a product that could not
    /// be written is in the summary's `files_failed`.
    pub fn finish(mut self, summary: Value) -> Result<Vec<PathBuf>, RunFolderError> {
        let _ = self.tx.send(Msg::Finish);
        if let Some(w) = self.writer.take()
            && w.join().is_err()
        {
            lock(&self.written).push(Err(FileFailure {
                file: "(products)".into(),
                error: "the run folder's writer panicked".into(),
                out_of_space: false,
            }));
        }
        let (mut files, failed): (Vec<_>, Vec<_>) = std::mem::take(&mut *lock(&self.written))
            .into_iter()
            .partition(Result::is_ok);
        let failed: Vec<String> = failed
            .into_iter()
            .filter_map(Result::err)
            .map(|f| f.to_string())
            .collect();
        // Every product is recorded by now: the recording closes last.
        let recording = match std::mem::replace(&mut self.recording, Err(NoRecording::Closed)) {
            Ok(r) => r.finish(),
            Err(e) => json!({ "file": null, "error": e.to_string() }),
        };
        let mut summary = summary;
        if let Some(o) = summary.as_object_mut() {
            o.insert("files_failed".into(), json!(failed));
            o.insert("recording".into(), recording);
        }
        let path = self.dir.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
        if let Err(e) = crate::state_fs::write_atomically(&path, |f| f.write_all(text.as_bytes())) {
            report(&self.hook, &failure("summary.json", &e));
            return Err(io_error(&path)(e));
        }
        let mut out: Vec<PathBuf> = files.drain(..).filter_map(Result::ok).collect();
        if self.dir.join(crate::recording::MCAP_FILE).is_file() {
            out.push(self.dir.join(crate::recording::MCAP_FILE));
        }
        // The figures and plan files are written by code that picks its own
        // mode (plotters among it): narrowed here, inside the 0750 folder.
        for file in &out {
            if let Err(e) = crate::state_fs::narrow(file) {
                tracing::warn!("{}: {e}", file.display());
            }
        }
        out.push(path);
        Ok(out)
    }
}

impl Drop for RunFolder {
    fn drop(&mut self) {
        let _ = self.tx.send(Msg::Finish);
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
    }
}

/// The supervisor's handle on the folder.
struct FolderSink {
    dir: PathBuf,
    tx: mpsc::Sender<Msg>,
    tape: Tape,
    hook: SharedHook,
}

impl ProductSink for FolderSink {
    fn put(&mut self, product: Product) {
        if self
            .tx
            .send(Msg::Product(self.tape.t_s(), product))
            .is_err()
        {
            tracing::error!("the run folder's writer is gone: a product is lost");
        }
    }

    fn video(&mut self) -> Option<VideoSink> {
        let path = self.dir.join("scout.h264");
        match crate::state_fs::create_file(&path) {
            Ok(f) => Some(Box::new(TeeVideo::new(
                Box::new(BufWriter::new(f)),
                self.tape.clone(),
            ))),
            Err(e) => {
                report(&self.hook, &failure("scout.h264", &e));
                None
            }
        }
    }
}

fn write_product(dir: &Path, product: &Product) -> Result<Vec<PathBuf>, FileFailure> {
    match product {
        Product::Map(map) => {
            let path = dir.join("map.bt");
            crate::state_fs::write_atomically(&path, |f| {
                crate::map::write_bt(map, BufWriter::new(f)).map(|_| ())
            })
            .map_err(|e| failure("map.bt", &e))?;
            Ok(vec![path])
        }
        Product::Launch(l) => {
            write_plan_files_atomically(dir, |tmp| l.report().write(tmp, l.extra.clone(), true))
        }
    }
}

/// The plan files written into a fresh temporary directory inside `dir`,
/// then each renamed into `dir`: whole, or not there.
fn write_plan_files_atomically(
    dir: &Path,
    write: impl FnOnce(&Path) -> Result<Vec<PathBuf>, crate::launch::FigureError>,
) -> Result<Vec<PathBuf>, FileFailure> {
    const FILES: &str = "plan.json, launch-region.png, launch-region.json";
    let tmp = dir.join(".plan.tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    crate::state_fs::create_dir(&tmp).map_err(|e| failure(FILES, &e))?;
    let written = write(&tmp).map_err(|e| match &e {
        crate::launch::FigureError::Io { source, .. } => FileFailure {
            file: FILES.to_owned(),
            error: format!(
                "writing the plan and the launch region's figure: {}",
                crate::resources::describe_io(source)
            ),
            out_of_space: crate::resources::is_out_of_space(source),
        },
        other => FileFailure {
            file: FILES.to_owned(),
            error: format!("writing the plan and the launch region's figure: {other}"),
            out_of_space: false,
        },
    });
    let renamed = written.and_then(|files| {
        files
            .into_iter()
            .map(|file| {
                let name = file.file_name().map(ToOwned::to_owned).unwrap_or_default();
                let to = dir.join(&name);
                std::fs::File::open(&file)
                    .and_then(|f| f.sync_all())
                    .and_then(|()| std::fs::rename(&file, &to))
                    .map(|()| to)
                    .map_err(|e| failure(&name.to_string_lossy(), &e))
            })
            .collect()
    });
    let _ = std::fs::remove_dir_all(&tmp);
    renamed
}

/// A run's `summary.json`: its outcome, per-state durations, custody
/// history, launch pose, predicted and observed dip, video, and the hold.
pub fn summary(
    mission: &str,
    carrier: &str,
    seed: u64,
    outcome: &Outcome,
    events: &[Event],
    record_error: Option<&str>,
) -> Value {
    let custody: Vec<_> = events
        .iter()
        .filter_map(|e| match &e.what {
            EventKind::Custody { from, to } => {
                Some(json!({ "t_s": e.t_s, "state": e.state, "from": from, "to": to }))
            }
            _ => None,
        })
        .collect();
    let outcome_name = match outcome.exit_code {
        0 => "completed",
        3 => "aborted safely",
        _ => "aborted on a fault",
    };
    json!({
        "format": "mavlaunch-run/1",
        "mission": mission,
        "carrier": carrier,
        "seed": seed,
        "outcome": outcome_name,
        "final_state": outcome.state,
        "final_custody": outcome.custody,
        "exit_code": outcome.exit_code,
        "hold": outcome.hold,
        "fault": outcome.fault.as_ref().map(|f| json!({ "cause": f.cause, "state_path": f.state_path, "action": f.action, "attempt": f.attempt, "kind": f.kind, "chain": f.chain })),
        "abort": outcome.abort,
        "durations_s": outcome.durations_s.iter().zip(&outcome.compute).map(|((s, d), (_, c))| json!({ "state": s, "seconds": d, "compute_cpu_s": c.cpu_s, "compute_wall_s": c.wall_s })).collect::<Vec<_>>(),
        "custody_history": custody,
        "repositions": outcome.repositions,
        "last_look": outcome.last_looks,
        "launch": { "xyz_m": outcome.launch_xyz_m, "yaw_deg": outcome.launch_yaw_rad.map(f64::to_degrees) },
        "dip_m": { "predicted": outcome.predicted_dip_m, "observed": outcome.hover.map(|h| h.observed_dip_m) },
        "hover": outcome.hover,
        "video": { "frames": outcome.video_frames, "bytes": outcome.video_bytes },
        "event_record_error": record_error,
    })
}
