//! The daemon's core: the state shared with the socket (`Shared`), and
//! `Core`, which owns the devices between missions, opens each run (its
//! journal and its run folder, one directory under the state directory),
//! runs the mission's supervisor as a task and settles what follows it.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde_json::{Value, json};
use tokio::sync::{broadcast, mpsc, oneshot, watch};

use mavlaunch_hal::device::Devices;

use super::protocol::ProtocolError;
use super::record::{DeletedRun, JournalRecord};
use super::reply::{Answer, Status as StatusReply};
use crate::config::{self, Carrier};
use crate::journal::writer::{JournalWriter, WriteError};
use crate::journal::{self, Durability, Journal, JournalError};
use crate::mission_run::{self, Gates, Setup};
use crate::run_folder::{self, RunFolder};
use crate::supervisor::context::{Control, Heartbeat, Status};
use crate::supervisor::events::{Event, EventSink, SinkError};
use crate::supervisor::{AbortLine, Custody};

/// The mission name of the run that records an operator's way out of a
/// damaged journal's hold.
pub const RECOVERY_RUN: &str = "journal-recovery";

/// Events buffered per watcher before it counts as too slow.
pub const WATCH_BUFFER: usize = 1024;

/// A record of the run for watchers.
#[derive(Clone)]
pub struct Watchers {
    events: broadcast::Sender<Value>,
}

impl Default for Watchers {
    fn default() -> Self {
        Self {
            events: broadcast::channel(WATCH_BUFFER).0,
        }
    }
}

impl Watchers {
    pub fn publish(&self, event: Value) {
        // Nobody watching is fine.
        let _ = self.events.send(event);
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Value> {
        self.events.subscribe()
    }

    pub fn count(&self) -> usize {
        self.events.receiver_count()
    }
}

/// Forwards the supervisor's events to the watchers.
pub struct WatchSink(pub Watchers);

impl EventSink for WatchSink {
    fn write(&mut self, event: &Event, _durable: bool) -> Result<(), SinkError> {
        self.0
            .publish(serde_json::to_value(event).unwrap_or(Value::Null));
        Ok(())
    }
}

/// What the daemon is doing, as `status` reports it.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// Ready for a mission: the MAV on its dock, the arm at rest.
    Idle,
    /// A mission runs, its files in `run_dir`.
    Running { mission: String, run_dir: PathBuf },
    /// Waiting for an operator's decision before anything moves; the MAV's
    /// last known custody (`None`: unknown), and the run it concerns.
    Holding {
        reason: String,
        custody: Option<Custody>,
        run_dir: Option<PathBuf>,
        /// The run's journal is damaged: the way out is an operator's
        /// asserted custody, recorded in a new run.
        damaged: Option<DamagedJournal>,
    },
}

/// A journal found damaged in the middle at start.
#[derive(Debug, Clone, PartialEq)]
pub struct DamagedJournal {
    pub run_id: String,
    pub journal: PathBuf,
    pub offset_bytes: u64,
    pub damage: String,
}

/// The supervisor's events into the run's journal, through the one writer.
pub(crate) struct JournalSink(pub(crate) JournalWriter);

impl EventSink for JournalSink {
    fn write(&mut self, event: &Event, durable: bool) -> Result<(), SinkError> {
        let value = serde_json::to_value(event)?;
        let durability = if durable {
            Durability::Sync
        } else {
            Durability::Buffered
        };
        self.0
            .append_blocking(value, durability)
            .map(|_| ())
            .map_err(|e| SinkError::Storage(Box::new(e)))
    }
}

/// Why a run could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenRunError {
    /// Its journal could not be created.
    #[error(transparent)]
    Journal(#[from] WriteError),
    /// Its folder (or the folder's event record) could not be made.
    #[error("{}: {}", .0.path.display(), crate::resources::describe_io(&.0.source))]
    Folder(#[from] run_folder::RunFolderError),
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The daemon's mutable state, behind [`Shared`]'s one lock. Its guard is
/// only ever held inside [`Shared`]'s methods, never across an `.await`.
struct State {
    phase: Phase,
    /// The running mission's status, if any.
    status: Option<watch::Receiver<Status>>,
    last_fault: Option<String>,
    /// The running mission's (or a release's) abort channel.
    abort: Option<AbortLine>,
    /// The running mission's control channel.
    control: Option<mpsc::UnboundedSender<Control>>,
    /// Why the disk counts as full (the journal's reserve could not be
    /// renewed, or a product found no space), until a hold is released
    /// with space back.
    disk_full: Option<String>,
    /// The product files of the current (or last) run that could not be
    /// written.
    files_failed: Vec<String>,
}

/// State shared by the socket and the core.
pub struct Shared {
    state: Mutex<State>,
    pub pause: watch::Sender<bool>,
    pub watchers: Watchers,
    pub heartbeat: Arc<Heartbeat>,
    state_dir: PathBuf,
    /// The one writer of the journals: the running mission's, else the
    /// last run's.
    pub journal: JournalWriter,
    /// What releasing a hold does to the world: on the simulated carrier,
    /// the person's part (the MAV taken out of the hand, back on its dock).
    /// A hook set once at start-up, not the daemon's state, so it has a
    /// lock of its own.
    pub on_release_hold: Mutex<Option<Box<dyn Fn() + Send>>>,
}

impl Shared {
    /// The state at start (`initial`, from recovery), over `state_dir`:
    /// between runs the journal writer appends to its last run's journal.
    ///
    /// # Errors
    /// The state directory's runs cannot be listed, or the journal's
    /// writer cannot start.
    pub fn new(initial: Phase, state_dir: &Path) -> std::io::Result<Arc<Self>> {
        let latest = journal::latest_run(state_dir)
            .map_err(|e| std::io::Error::other(e.to_string()))?
            .map(|r| r.journal);
        Ok(Arc::new(Self {
            state: Mutex::new(State {
                phase: initial,
                status: None,
                last_fault: None,
                abort: None,
                control: None,
                disk_full: None,
                files_failed: Vec::new(),
            }),
            pause: watch::channel(false).0,
            watchers: Watchers::default(),
            heartbeat: Arc::new(Heartbeat::default()),
            state_dir: state_dir.to_owned(),
            journal: JournalWriter::spawn(latest)?,
            on_release_hold: Mutex::new(None),
        }))
    }

    pub fn state_dir(&self) -> &Path {
        &self.state_dir
    }

    /// The disk is full (`why`): a running mission is stopped through its
    /// ladder (its closing records fit in the journal's reserve) and the
    /// daemon holds after it.
    pub fn disk_full(&self, why: &str) {
        let first = {
            let mut state = lock(&self.state);
            // The first reason stays: what filled the disk, not what failed
            // after it.
            let first = state.disk_full.is_none();
            if first {
                state.disk_full = Some(why.to_owned());
            }
            first.then(|| state.abort.clone())
        };
        if let Some(abort) = first {
            tracing::error!("disk full: {why}");
            if let Some(line) = abort {
                line.abort(&format!("disk full: {why}"));
            }
        }
    }

    /// Why the disk counts as full, if it does.
    pub fn disk_full_reason(&self) -> Option<String> {
        lock(&self.state).disk_full.clone()
    }

    /// Space is back (checked by whoever calls).
    pub(crate) fn clear_disk_full(&self) {
        lock(&self.state).disk_full = None;
    }

    /// A product file that could not be written: journaled (from the run
    /// folder's thread, so blocking), shown in `status`; a full disk is
    /// [`Shared::disk_full`].
    pub fn file_failed(&self, failure: &run_folder::FileFailure) {
        lock(&self.state).files_failed.push(failure.to_string());
        let record = JournalRecord::FileFailed {
            file: failure.file.clone(),
            error: failure.error.clone(),
            out_of_space: failure.out_of_space,
        };
        if let Err(e) = self
            .journal
            .append_blocking(record.to_value(), Durability::Sync)
        {
            tracing::error!("journaling that {} could not be written: {e}", failure.file);
        }
        if failure.out_of_space {
            self.disk_full(&format!(
                "{} could not be written: {}",
                failure.file, failure.error
            ));
        }
    }

    pub fn phase(&self) -> Phase {
        lock(&self.state).phase.clone()
    }

    pub fn set_phase(&self, phase: Phase) {
        lock(&self.state).phase = phase;
    }

    /// The running mission's status now, if a mission has run.
    pub fn live_status(&self) -> Option<Status> {
        lock(&self.state)
            .status
            .as_ref()
            .map(|s| s.borrow().clone())
    }

    /// The abort channel of what moves now (a mission, or a release
    /// bringing the arm home), if anything does.
    pub fn abort_line(&self) -> Option<AbortLine> {
        lock(&self.state).abort.clone()
    }

    /// Sets (or, with `None`, clears) the abort channel of a release.
    pub(crate) fn set_abort_line(&self, line: Option<AbortLine>) {
        lock(&self.state).abort = line;
    }

    /// The running mission's control channel, if one runs.
    pub fn control(&self) -> Option<mpsc::UnboundedSender<Control>> {
        lock(&self.state).control.clone()
    }

    /// A mission starts: its status, its channels, no fault yet, and the
    /// phase `running`, all at once.
    fn begin_run(
        &self,
        status: watch::Receiver<Status>,
        abort: AbortLine,
        control: mpsc::UnboundedSender<Control>,
        phase: Phase,
    ) {
        let mut state = lock(&self.state);
        state.status = Some(status);
        state.abort = Some(abort);
        state.control = Some(control);
        state.last_fault = None;
        state.phase = phase;
    }

    /// A mission has ended: its channels closed, its fault kept for
    /// `status`, and the phase it leaves, all at once.
    fn end_run(&self, last_fault: Option<String>, phase: Phase) {
        let mut state = lock(&self.state);
        state.abort = None;
        state.control = None;
        state.last_fault = last_fault;
        state.phase = phase;
    }

    /// The way out of a damaged journal's hold: a new run whose journal
    /// records the damage and the custody the operator asserts (the MAV on
    /// its dock), durably, before the damaged journal is set aside
    /// read-only; the new run's journal then takes every append. Returns
    /// the new run's folder.
    pub fn open_recovery_run(
        &self,
        damaged: &DamagedJournal,
        reason: &str,
        peer: &str,
    ) -> Result<PathBuf, JournalError> {
        let now_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let (mut run_journal, run) = Journal::create_next(&self.state_dir, now_s, RECOVERY_RUN)?;
        let kept = damaged
            .journal
            .with_file_name(journal::DAMAGED_JOURNAL_FILE);
        for record in [
            JournalRecord::JournalDamaged {
                run: damaged.run_id.clone(),
                journal: kept.display().to_string(),
                offset_bytes: damaged.offset_bytes,
                damage: damaged.damage.clone(),
                peer: peer.to_owned(),
            },
            JournalRecord::HoldReleased {
                reason: reason.to_owned(),
                peer: peer.to_owned(),
                custody: Some(Custody::Docked),
                arm: None,
            },
        ] {
            run_journal.append(&record.to_value(), Durability::Sync)?;
        }
        // The new run is the latest now, so a restart finds the release;
        // setting the damaged journal aside only keeps it from being read as
        // a run's journal again.
        self.journal.switch(run_journal);
        if let Err(e) = journal::set_aside_damaged(&damaged.journal) {
            tracing::error!(
                "setting the damaged journal of run {} aside: {e}; it stays where it was",
                damaged.run_id
            );
        }
        Ok(run.dir().to_owned())
    }

    /// Writes an operator's request, with its peer, durably into the
    /// journal of the run it concerns (the running mission's, else the
    /// last run's) before the request is answered.
    pub async fn journal_operator(&self, record: &JournalRecord) -> Result<(), WriteError> {
        let record = record.to_value();
        match self.journal.append(record.clone(), Durability::Sync).await {
            Ok(journal::writer::Appended::NoRun) => {
                tracing::debug!("no run to journal {record} in");
                Ok(())
            }
            Ok(_) => Ok(()),
            Err(e) => Err(e),
        }
    }

    /// The `status` reply.
    pub fn status(&self) -> StatusReply {
        let state = lock(&self.state);
        let phase = &state.phase;
        let status = state.status.as_ref().map(|s| s.borrow().clone());
        let paused = *self.pause.borrow();
        let (phase_name, mission, holding, custody, run_dir) = match phase {
            // Idle means the MAV is on its dock (a hold is released only
            // once an operator has put it back).
            Phase::Idle => ("idle", None, None, Some(Custody::Docked), None),
            Phase::Running { mission, run_dir } => (
                "running",
                Some(mission.clone()),
                status.as_ref().and_then(|s| s.holding.clone()),
                status.as_ref().map(|s| s.custody),
                Some(run_dir.clone()),
            ),
            Phase::Holding {
                reason,
                custody,
                run_dir,
                ..
            } => (
                "holding",
                None,
                Some(reason.clone()),
                Some(custody.unwrap_or(Custody::Unknown)),
                run_dir.clone(),
            ),
        };
        StatusReply {
            phase: phase_name.to_owned(),
            mission,
            state: status.as_ref().map(|s| s.state),
            state_path: status.as_ref().map(|s| {
                if s.step.is_empty() {
                    s.state.name().to_owned()
                } else {
                    format!("{}/{}", s.state.name(), s.step)
                }
            }),
            custody,
            holding,
            paused,
            progress: status.as_ref().and_then(|s| s.progress),
            last_fault: state
                .last_fault
                .clone()
                .or_else(|| status.and_then(|s| s.last_fault)),
            run_dir: run_dir.map(|d| d.display().to_string()),
            files_failed: state.files_failed.clone(),
            disk_full: state.disk_full.clone(),
        }
    }
}

/// A request to start a mission, for the core.
pub struct StartRequest {
    pub mission: PathBuf,
    /// Who asked, for the run's journal.
    pub peer: String,
    pub reply: oneshot::Sender<Result<String, ProtocolError>>,
}

/// An operator's release of the daemon's hold (`confirm --hold`), for the
/// core: it may have to bring the arm home first.
pub struct ReleaseRequest {
    pub peer: String,
    /// The MAV's custody as the operator asserts it (`--custody`).
    pub asserted: Option<Custody>,
    pub reply: oneshot::Sender<Result<Answer, ProtocolError>>,
}

/// What the socket asks of the main loop, which owns the devices.
pub enum LoopRequest {
    Start(StartRequest),
    ReleaseHold(ReleaseRequest),
}

/// A running mission: its task and its run.
pub struct Running {
    pub task: tokio::task::JoinHandle<Ended>,
    pub run_id: String,
    pub folder: RunFolder,
}

/// A mission's end: the context (the devices, the events), the outcome
/// and the supervisor loop's own time.
pub type Ended = crate::mission_run::Ran;

/// What the last mission of this daemon left that a hold's release needs
/// to bring the arm home: its mission, the state it ended in, and what
/// the ladder knew (the site, the map, the pick-up's joints).
pub struct LastRun {
    pub mission: Arc<config::Mission>,
    pub ended_in: crate::supervisor::StateId,
    pub recovery: crate::supervisor::context::Recovery,
}

/// What the core needs to run missions.
pub struct Core {
    pub carrier: Arc<Carrier>,
    pub devices: Option<Devices>,
    pub shared: Arc<Shared>,
    pub seed: u64,
    /// The live view's context: each run's recording streams there too.
    pub live: Option<Arc<foxglove::Context>>,
    /// The ROS 2 bridge's tap (`[ros2] enabled`): each run feeds it.
    pub tap: Option<crate::recording::Tap>,
    /// The last mission this daemon ran, if any.
    pub last: Option<LastRun>,
    /// The carrier file the daemon was started with, as it was read
    /// (`None`: the built-in carrier), for each run's replay record.
    pub carrier_source: Option<crate::replay::SourceFile>,
    /// Where each run's replay record attaches to the devices, which are
    /// wrapped for it once, here.
    capture: crate::replay::Capture,
    state_dir: PathBuf,
}

impl Core {
    pub fn new(carrier: Arc<Carrier>, devices: Devices, shared: Arc<Shared>, seed: u64) -> Self {
        let state_dir = shared.state_dir.clone();
        let (devices, capture) = crate::replay::capture(devices);
        Self {
            carrier,
            devices: Some(devices),
            shared,
            seed,
            live: None,
            tap: None,
            last: None,
            carrier_source: None,
            capture,
            state_dir,
        }
    }

    /// Starts `mission` (already read and checked against the carrier) for
    /// `peer` if the daemon is idle, after the retention policy has made
    /// room and only with the free space a run needs. The request, with
    /// its peer, is the run's first durable record after its start.
    pub fn start(
        &mut self,
        path: &Path,
        mission: config::Mission,
        peer: &str,
    ) -> Result<Running, ProtocolError> {
        self.check_idle()?;
        let deleted = super::retention::make_room(
            &self.state_dir,
            &self.carrier.daemon,
            &super::retention::protected(&self.shared.phase()),
        );
        self.check_space()?;
        // Space enough for a run: an earlier shortage is over.
        self.shared.clear_disk_full();
        let Some(devices) = self.devices.take() else {
            return Err(ProtocolError::new(
                "no_devices",
                "the devices are not connected",
            ));
        };
        let opened = self.open_run(&mission.name);
        let (run_id, journal, folder, recorder) = match opened {
            Ok(r) => r,
            Err(e) => {
                self.devices = Some(devices);
                return Err(ProtocolError::new(
                    "journal",
                    format!("cannot open the run: {e}"),
                ));
            }
        };
        self.shared.journal.switch(journal);
        lock(&self.shared.state).files_failed.clear();
        let shared = self.shared.clone();
        folder.on_failure(Box::new(move |failure| shared.file_failed(failure)));
        if !deleted.is_empty() {
            let record = JournalRecord::Retention {
                deleted: deleted
                    .iter()
                    .map(|d| DeletedRun {
                        run: d.run_id.clone(),
                        bytes: d.bytes,
                    })
                    .collect(),
                keep_runs: self.carrier.daemon.keep_runs,
                keep_bytes: self.carrier.daemon.keep_bytes,
            };
            if let Err(e) = self
                .shared
                .journal
                .append_blocking(record.to_value(), Durability::Buffered)
            {
                tracing::error!("journaling the runs retention deleted: {e}");
            }
        }
        let recorder = recorder
            .with_sink(Box::new(JournalSink(self.shared.journal.clone())))
            .with_sink(Box::new(WatchSink(self.shared.watchers.clone())));
        let (control_tx, control_rx) = mpsc::unbounded_channel();
        let setup = Setup {
            carrier: self.carrier.clone(),
            mission: Arc::new(mission.clone()),
            seed: self.seed,
            gates: Gates::Operator(control_rx),
            source: self.run_source(path),
            capture: Some(self.capture.clone()),
            started_by: Some(format!("start {} from {peer}", path.display())),
        };
        let mut prepared = mission_run::prepare(devices, &folder, recorder, setup);
        prepared.ctx.pause = self.shared.pause.subscribe();
        prepared.ctx.heartbeat = self.shared.heartbeat.clone();
        self.shared.pause.send_replace(false);
        self.shared.begin_run(
            prepared.status.clone(),
            prepared.abort_line.clone(),
            control_tx,
            Phase::Running {
                mission: mission.name.clone(),
                run_dir: folder.dir().to_owned(),
            },
        );
        let task = tokio::spawn(prepared.run());
        Ok(Running {
            task,
            run_id,
            folder,
        })
    }

    /// What the run is started from, for its replay record: the mission
    /// file as it is now (it was just read and checked) and the daemon's
    /// carrier file as it was read at start.
    fn run_source(&self, mission: &Path) -> Option<crate::replay::RunSource> {
        match crate::replay::RunSource::read(mission, None) {
            Ok(source) => Some(crate::replay::RunSource {
                carrier: self.carrier_source.clone(),
                ..source
            }),
            Err(e) => {
                tracing::warn!("no replay record for this run: {e}");
                None
            }
        }
    }

    /// Refuses a start unless the daemon is idle.
    pub fn check_idle(&self) -> Result<(), ProtocolError> {
        match self.shared.phase() {
            Phase::Idle => Ok(()),
            Phase::Running { mission, .. } => Err(ProtocolError::new(
                "busy",
                format!("mission {mission:?} is running"),
            )),
            Phase::Holding { reason, .. } => Err(ProtocolError::new(
                "holding",
                format!("holding for an operator's decision ({reason}); `confirm --hold` first"),
            )),
        }
    }

    /// Refuses what needs a run's worth of space ([`DaemonSettings`]'s
    /// `min_free_bytes`) when the state directory's file system has less:
    /// "disk full", before any run folder is made.
    ///
    /// [`DaemonSettings`]: crate::config::DaemonSettings
    pub fn check_space(&self) -> Result<(), ProtocolError> {
        let need = self.carrier.daemon.min_free_bytes;
        match crate::resources::free_bytes(&self.state_dir) {
            Ok(free) if free >= need => Ok(()),
            Ok(free) => Err(ProtocolError::new(
                "disk_full",
                format!(
                    "disk full: {:.1} MiB free under {}, and a run needs {:.1} MiB ([daemon] min_free_bytes): free space (`mavlaunch journal list` shows the runs kept; keep_runs and keep_bytes bound them), then try again",
                    mib(free),
                    self.state_dir.display(),
                    mib(need)
                ),
            )),
            Err(e) => Err(ProtocolError::new(
                "disk_full",
                format!(
                    "the free space under {} cannot be read: {}",
                    self.state_dir.display(),
                    crate::resources::describe_io(&e)
                ),
            )),
        }
    }

    /// The run's id, journal, folder (the journal's directory) and recorder.
    #[allow(clippy::type_complexity)]
    fn open_run(
        &self,
        mission: &str,
    ) -> Result<
        (
            String,
            Journal,
            RunFolder,
            crate::supervisor::events::Recorder,
        ),
        OpenRunError,
    > {
        let now_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        // The run id's sequence number, not its time, orders the runs.
        let (journal, run) = Journal::create_next(&self.state_dir, now_s, mission)
            .map_err(|e| WriteError::from(&e))?;
        let record = self
            .live
            .clone()
            .map_or(run_folder::Record::File, run_folder::Record::Live);
        let folder = RunFolder::create_tapped(run.dir(), record, self.tap.clone())?;
        let recorder = folder.recorder()?;
        Ok((run.run_id, journal, folder, recorder))
    }

    /// Takes the devices back after a mission: the run's end journaled,
    /// its folder's summary written, the phase settled (a full disk holds
    /// whatever the mission left). Then what the mission freed, its
    /// context and its run folder's writers included, goes back to the
    /// system, not only to the allocator's arenas
    /// (resources::return_free_memory).
    pub fn finish(&mut self, running: Running, ended: Ended) {
        self.settle(running, ended);
        crate::resources::return_free_memory();
    }

    fn settle(&mut self, running: Running, ended: Ended) {
        let mut ended = ended;
        let mut summary = ended.summary();
        let Ended { ctx, outcome, .. } = ended;
        let outcome = &outcome;
        let disk_full = self.shared.disk_full_reason();
        let hold = match (&outcome.hold, &disk_full) {
            (hold, Some(why)) => Some(format!(
                "disk full: {why}; free space under {} (`mavlaunch journal list` shows the runs kept), then `confirm --hold`{}",
                self.state_dir.display(),
                hold.as_ref()
                    .map_or(String::new(), |h| format!("; and: {h}"))
            )),
            (Some(hold), None) => Some(hold.clone()),
            (None, None) => None,
        };
        if let Err(e) = self.shared.journal.append_blocking(
            JournalRecord::RunEnd {
                state: Some(outcome.state),
                custody: outcome.custody,
                exit_code: outcome.exit_code,
                fault: outcome.fault.as_ref().map(ToString::to_string),
                hold: hold.clone(),
                disk_full: disk_full.clone(),
                run_dir: Some(running.folder.dir().display().to_string()),
            }
            .to_value(),
            Durability::Sync,
        ) {
            tracing::error!("journaling the run's end: {e}");
        }
        if let Some(o) = summary.as_object_mut()
            && let Some(why) = &disk_full
        {
            o.insert("disk_full".into(), json!(why));
        }
        let run_dir = running.folder.dir().to_owned();
        if let Err(e) = running.folder.finish(summary) {
            tracing::error!("the run folder of {}: {e}", running.run_id);
        }
        let phase = match hold {
            Some(reason) => Phase::Holding {
                reason,
                custody: Some(outcome.custody).filter(|c| *c != Custody::Unknown),
                run_dir: Some(run_dir),
                damaged: None,
            },
            None => Phase::Idle,
        };
        self.shared
            .end_run(outcome.fault.as_ref().map(ToString::to_string), phase);
        self.last = Some(LastRun {
            mission: ctx.mission.clone(),
            ended_in: outcome.state,
            recovery: ctx.recovery.clone(),
        });
        self.devices = Some(ctx.devices);
    }
}

/// Bytes in MiB, for messages.
pub(crate) fn mib(bytes: u64) -> f64 {
    bytes as f64 / f64::from(1u32 << 20)
}
