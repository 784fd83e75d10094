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
use crate::config::{self, Carrier};
use crate::journal::{self, Durability, Journal};
use crate::run_folder::{self, RunFolder};
use crate::supervisor::context::{Control, Ctx, Heartbeat, Status};
use crate::supervisor::events::{Event, EventKind, EventSink};
use crate::supervisor::poll_time::{PollTime, PollTimed};
use crate::supervisor::{AbortLine, Custody, Outcome, run_mission};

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
    fn write(&mut self, event: &Event, _durable: bool) -> Result<(), String> {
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

/// The journal of the running mission, shared by its record sink and the
/// daemon (operator requests, the run's end).
pub type SharedJournal = Arc<Mutex<Journal>>;

/// The supervisor's events into the run's journal.
struct JournalSink(SharedJournal);

impl EventSink for JournalSink {
    fn write(&mut self, event: &Event, durable: bool) -> Result<(), String> {
        let value = serde_json::to_value(event).map_err(|e| e.to_string())?;
        let durability = if durable {
            Durability::Sync
        } else {
            Durability::Buffered
        };
        lock(&self.0)
            .append(&value, durability)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}

/// Appends `record` durably to a run's journal.
fn append(journal: &SharedJournal, record: &Value) -> Result<(), String> {
    lock(journal)
        .append(record, Durability::Sync)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// Appends `record` durably to the last run's journal (between missions:
/// a released hold must survive a restart); nothing to do before the
/// first run.
fn append_to_latest(state_dir: &Path, record: &Value) -> Result<(), String> {
    let opened = journal::latest_run(state_dir)
        .and_then(|run| run.map(|r| Journal::open_append(&r.journal)).transpose())
        .map_err(|e| e.to_string())?;
    match opened {
        Some((mut j, _)) => j
            .append(record, Durability::Sync)
            .map(|_| ())
            .map_err(|e| e.to_string()),
        None => {
            tracing::debug!("no run to journal {record} in");
            Ok(())
        }
    }
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// State shared by the socket and the core.
pub struct Shared {
    pub phase: Mutex<Phase>,
    /// The running mission's status, if any.
    pub status: Mutex<Option<watch::Receiver<Status>>>,
    pub last_fault: Mutex<Option<String>>,
    /// The running mission's abort and control channels.
    pub abort: Mutex<Option<AbortLine>>,
    pub control: Mutex<Option<mpsc::UnboundedSender<Control>>>,
    pub pause: watch::Sender<bool>,
    pub watchers: Watchers,
    pub heartbeat: Arc<Heartbeat>,
    state_dir: PathBuf,
    /// The running mission's journal, if one runs.
    current: Mutex<Option<SharedJournal>>,
    /// What releasing a hold does to the world: on the simulated carrier,
    /// the person's part (the MAV back on its dock).
    pub on_release_hold: Mutex<Option<Box<dyn Fn() + Send>>>,
}

impl Shared {
    pub fn new(initial: Phase, state_dir: &Path) -> Arc<Self> {
        Arc::new(Self {
            phase: Mutex::new(initial),
            status: Mutex::new(None),
            last_fault: Mutex::new(None),
            abort: Mutex::new(None),
            control: Mutex::new(None),
            pause: watch::channel(false).0,
            watchers: Watchers::default(),
            heartbeat: Arc::new(Heartbeat::default()),
            state_dir: state_dir.to_owned(),
            current: Mutex::new(None),
            on_release_hold: Mutex::new(None),
        })
    }

    pub fn phase(&self) -> Phase {
        lock(&self.phase).clone()
    }

    pub fn set_phase(&self, phase: Phase) {
        *lock(&self.phase) = phase;
    }

    /// The way out of a damaged journal's hold: a new run whose journal
    /// records the damage and the custody the operator asserts (the MAV on
    /// its dock), durably, before the damaged journal is set aside
    /// read-only. Returns the new run's folder.
    pub fn open_recovery_run(
        &self,
        damaged: &DamagedJournal,
        reason: &str,
        peer: &str,
    ) -> Result<PathBuf, String> {
        let now_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let (mut run_journal, run) = Journal::create_next(&self.state_dir, now_s, RECOVERY_RUN)
            .map_err(|e| e.to_string())?;
        let kept = damaged
            .journal
            .with_file_name(journal::DAMAGED_JOURNAL_FILE);
        for record in [
            json!({
                "kind": "journal_damaged",
                "run": damaged.run_id,
                "journal": kept.display().to_string(),
                "offset_bytes": damaged.offset_bytes,
                "damage": damaged.damage,
                "peer": peer,
            }),
            json!({ "kind": "hold_released", "reason": reason, "peer": peer, "custody": Custody::Docked }),
        ] {
            run_journal
                .append(&record, Durability::Sync)
                .map_err(|e| e.to_string())?;
        }
        // The new run is the latest now, so a restart finds the release;
        // setting the damaged journal aside only keeps it from being read as
        // a run's journal again.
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
    pub fn journal_operator(&self, record: &Value) -> Result<(), String> {
        let current = lock(&self.current).clone();
        match current {
            Some(j) => append(&j, record),
            None => append_to_latest(&self.state_dir, record),
        }
    }

    /// The `status` reply's fields.
    pub fn status_json(&self) -> Value {
        let phase = self.phase();
        let status = lock(&self.status).as_ref().map(|s| s.borrow().clone());
        let paused = *self.pause.borrow();
        let (phase_name, mission, holding, custody, run_dir) = match &phase {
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
        json!({
            "phase": phase_name,
            "mission": mission,
            "state": status.as_ref().map(|s| s.state),
            "state_path": status.as_ref().map(|s| if s.step.is_empty() { s.state.name().to_owned() } else { format!("{}/{}", s.state.name(), s.step) }),
            "custody": custody,
            "holding": holding,
            "paused": paused,
            "progress": status.as_ref().and_then(|s| s.progress),
            "last_fault": lock(&self.last_fault).clone().or_else(|| status.and_then(|s| s.last_fault)),
            "run_dir": run_dir.map(|d| d.display().to_string()),
        })
    }
}

/// A request to start a mission, for the core.
pub struct StartRequest {
    pub mission: PathBuf,
    /// Who asked, for the run's journal.
    pub peer: String,
    pub reply: oneshot::Sender<Result<String, ProtocolError>>,
}

/// A running mission: its task and its run.
pub struct Running {
    pub task: tokio::task::JoinHandle<Ended>,
    pub run_id: String,
    pub folder: RunFolder,
}

/// A mission's end: the context (the devices, the events), the outcome
/// and the supervisor loop's own time.
pub struct Ended {
    pub ctx: Ctx,
    pub outcome: Outcome,
    pub supervisor: PollTime,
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
    state_dir: PathBuf,
}

impl Core {
    pub fn new(carrier: Arc<Carrier>, devices: Devices, shared: Arc<Shared>, seed: u64) -> Self {
        let state_dir = shared.state_dir.clone();
        Self {
            carrier,
            devices: Some(devices),
            shared,
            seed,
            live: None,
            tap: None,
            state_dir,
        }
    }

    /// Starts `mission` (already read and checked against the carrier) for
    /// `peer` if the daemon is idle. The request, with its peer, is the
    /// run's first durable record after its start.
    pub fn start(
        &mut self,
        path: &Path,
        mission: config::Mission,
        peer: &str,
    ) -> Result<Running, ProtocolError> {
        self.check_idle()?;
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
        *lock(&self.shared.current) = Some(journal.clone());
        let recorder = recorder
            .with_sink(Box::new(JournalSink(journal)))
            .with_sink(Box::new(WatchSink(self.shared.watchers.clone())));
        let (control_tx, control_rx) = mpsc::unbounded_channel();
        let (abort_line, abort_rx) =
            AbortLine::channel(devices.arm.stop_line().into_iter().collect());
        let (ctx, status) = Ctx::new(
            devices,
            self.carrier.clone(),
            Arc::new(mission.clone()),
            recorder,
            control_rx,
            self.seed,
        );
        let mut ctx = ctx.with_products(folder.sink()).with_tape(folder.tape());
        ctx.record(EventKind::Operator {
            request: format!("start {} from {peer}", path.display()),
        });
        ctx.pause = self.shared.pause.subscribe();
        ctx.heartbeat = self.shared.heartbeat.clone();
        self.shared.pause.send_replace(false);
        *lock(&self.shared.status) = Some(status);
        *lock(&self.shared.abort) = Some(abort_line);
        *lock(&self.shared.control) = Some(control_tx);
        *lock(&self.shared.last_fault) = None;
        self.shared.set_phase(Phase::Running {
            mission: mission.name.clone(),
            run_dir: folder.dir().to_owned(),
        });
        let task = tokio::spawn(async move {
            let (outcome, supervisor) = PollTimed::new(run_mission(&mut ctx, abort_rx)).await;
            Ended {
                ctx,
                outcome,
                supervisor,
            }
        });
        Ok(Running {
            task,
            run_id,
            folder,
        })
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

    /// The run's id, journal, folder (the journal's directory) and recorder.
    #[allow(clippy::type_complexity)]
    fn open_run(
        &self,
        mission: &str,
    ) -> Result<
        (
            String,
            SharedJournal,
            RunFolder,
            crate::supervisor::events::Recorder,
        ),
        String,
    > {
        let now_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        // The run id's sequence number, not its time, orders the runs.
        let (journal, run) =
            Journal::create_next(&self.state_dir, now_s, mission).map_err(|e| e.to_string())?;
        let record = self
            .live
            .clone()
            .map_or(run_folder::Record::File, run_folder::Record::Live);
        let folder = RunFolder::create_tapped(run.dir(), record, self.tap.clone())
            .map_err(|e| e.to_string())?;
        let recorder = folder.recorder().map_err(|e| e.to_string())?;
        Ok((run.run_id, Arc::new(Mutex::new(journal)), folder, recorder))
    }

    /// Takes the devices back after a mission: the run's end journaled,
    /// its folder's summary written, the phase settled.
    pub fn finish(&mut self, running: Running, ended: Ended) {
        let Ended {
            ctx,
            outcome,
            supervisor,
        } = ended;
        let outcome = &outcome;
        let journal = lock(&self.shared.current).take();
        if let Some(j) = &journal
            && let Err(e) = append(
                j,
                &json!({
                    "kind": "run_end",
                    "state": outcome.state,
                    "custody": outcome.custody,
                    "exit_code": outcome.exit_code,
                    "fault": outcome.fault.as_ref().map(ToString::to_string),
                    "hold": outcome.hold,
                    "run_dir": running.folder.dir().display().to_string(),
                }),
            )
        {
            tracing::error!("journaling the run's end: {e}");
        }
        let mut summary = run_folder::summary(
            &ctx.mission.name,
            &ctx.carrier.name,
            ctx.seed,
            outcome,
            ctx.recorder.events(),
            ctx.recorder.write_error(),
        );
        if let Some(o) = summary.as_object_mut() {
            o.insert("supervisor".into(), json!(supervisor));
        }
        let run_dir = running.folder.dir().to_owned();
        if let Err(e) = running.folder.finish(summary) {
            tracing::error!("the run folder of {}: {e}", running.run_id);
        }
        *lock(&self.shared.abort) = None;
        *lock(&self.shared.control) = None;
        *lock(&self.shared.last_fault) = outcome.fault.as_ref().map(ToString::to_string);
        let phase = match &outcome.hold {
            Some(reason) => Phase::Holding {
                reason: reason.clone(),
                custody: Some(outcome.custody).filter(|c| *c != Custody::Unknown),
                run_dir: Some(run_dir),
                damaged: None,
            },
            None => Phase::Idle,
        };
        self.shared.set_phase(phase);
        self.devices = Some(ctx.devices);
    }
}
