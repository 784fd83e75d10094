//! The daemon: one mission at a time on the carrier's devices, started and
//! steered over a Unix socket, every run recorded.
//!
//! Tasks: the socket's acceptor and one task per client; the core, which
//! owns the devices between missions and starts each mission's supervisor
//! task; the signal handler. Clients never wait on the supervisor: aborts
//! go straight to the running mission's abort channel, watchers read a
//! broadcast that drops whoever falls behind.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{Semaphore, broadcast, mpsc, oneshot, watch};

use super::protocol::{self, ConfirmWhat, MAX_LINE_BYTES, ProtocolError, Request, Role};
use crate::config::{self, Carrier};
use crate::supervisor::context::{Control, Ctx, Devices, Heartbeat, Status, WAITING_FOR_CONFIRM};
use crate::supervisor::events::{Event, EventSink, Recorder};
use crate::supervisor::graph::StateId;
use crate::supervisor::{Custody, run_mission};

/// How long a watcher may take to accept one event before it is dropped.
const WATCH_WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// How long a client may take to accept a reply before it is dropped: one
/// that never reads must not keep its slot.
const REPLY_WRITE_TIMEOUT: Duration = Duration::from_secs(5);
/// Slots kept for operators beyond `max_clients`: observers and watchers
/// filling every slot must not keep an operator from `abort`.
pub const OPERATOR_RESERVE: usize = 2;
/// Events buffered per watcher before it counts as too slow.
const WATCH_BUFFER: usize = 1024;

/// Why the daemon cannot serve.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("{}: another daemon is listening there", .0.display())]
    InUse(PathBuf),
    #[error("{}: {source}", path.display())]
    Socket {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// A record of the run for watchers (and, through the daemon's sink, the
/// journal).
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
    /// Ready for a mission.
    Idle,
    /// A mission runs.
    Running { mission: String },
    /// Waiting for an operator's decision before anything moves; the MAV's
    /// last known custody, if known.
    Holding {
        reason: String,
        custody: Option<Custody>,
    },
}

/// State shared by the socket and the core.
pub struct Shared {
    pub phase: Mutex<Phase>,
    /// The running mission's status, if any.
    pub status: Mutex<Option<watch::Receiver<Status>>>,
    pub last_fault: Mutex<Option<String>>,
    /// The running mission's abort and control channels.
    pub abort: Mutex<Option<mpsc::UnboundedSender<String>>>,
    pub control: Mutex<Option<mpsc::UnboundedSender<Control>>>,
    pub pause: watch::Sender<bool>,
    pub watchers: Watchers,
    pub heartbeat: Arc<Heartbeat>,
    /// Writes an operator's request, with its peer, durably into the
    /// journal of the run it concerns (the running mission's, else the
    /// last run's) before the request is answered.
    pub journal_operator: Box<OperatorJournal>,
    /// What releasing a hold does to the world: on the simulated carrier,
    /// the person's part (the MAV back on its dock).
    pub on_release_hold: Mutex<Option<Box<dyn Fn() + Send>>>,
}

/// See [`Shared::journal_operator`].
pub type OperatorJournal = dyn Fn(&Value) -> Result<(), String> + Send + Sync;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Shared {
    pub fn new(initial: Phase, journal_operator: Box<OperatorJournal>) -> Arc<Self> {
        Arc::new(Self {
            phase: Mutex::new(initial),
            status: Mutex::new(None),
            last_fault: Mutex::new(None),
            abort: Mutex::new(None),
            control: Mutex::new(None),
            pause: watch::channel(false).0,
            watchers: Watchers::default(),
            heartbeat: Arc::new(Heartbeat::default()),
            journal_operator,
            on_release_hold: Mutex::new(None),
        })
    }

    pub fn phase(&self) -> Phase {
        lock(&self.phase).clone()
    }

    pub fn set_phase(&self, phase: Phase) {
        *lock(&self.phase) = phase;
    }

    /// The `status` reply's fields.
    pub fn status_json(&self) -> Value {
        let phase = self.phase();
        let status = lock(&self.status).as_ref().map(|s| s.borrow().clone());
        let paused = *self.pause.borrow();
        let (phase_name, mission, holding, custody) = match &phase {
            // Idle means the MAV is on its dock (a hold is released only
            // once an operator has put it back).
            Phase::Idle => ("idle", None, None, Some(Custody::Docked)),
            Phase::Running { mission } => (
                "running",
                Some(mission.clone()),
                status.as_ref().and_then(|s| s.holding.clone()),
                status.as_ref().map(|s| s.custody),
            ),
            Phase::Holding { reason, custody } => ("holding", None, Some(reason.clone()), *custody),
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

/// Binds the socket at `path` with mode 0660, removing a stale socket file
/// (one nobody listens on).
pub async fn bind(path: &Path) -> Result<UnixListener, DaemonError> {
    if path.exists() {
        if UnixStream::connect(path).await.is_ok() {
            return Err(DaemonError::InUse(path.to_owned()));
        }
        std::fs::remove_file(path).map_err(|e| DaemonError::Socket {
            path: path.to_owned(),
            source: e,
        })?;
    }
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| DaemonError::Socket {
            path: dir.to_owned(),
            source: e,
        })?;
    }
    let listener = UnixListener::bind(path).map_err(|e| DaemonError::Socket {
        path: path.to_owned(),
        source: e,
    })?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660)).map_err(|e| {
        DaemonError::Socket {
            path: path.to_owned(),
            source: e,
        }
    })?;
    Ok(listener)
}

/// Who is allowed what.
#[derive(Debug, Clone)]
pub struct AccessPolicy {
    pub carrier: config::DaemonSettings,
    /// The daemon's own user and group: always operators.
    pub own_uid: u32,
    pub own_gid: u32,
}

impl AccessPolicy {
    /// The role of a peer with user `uid`, primary group `gid` and
    /// supplementary `groups`, if it has one.
    pub fn role(&self, uid: u32, gid: u32, groups: &[u32]) -> Option<Role> {
        let in_own_group = gid == self.own_gid || groups.contains(&self.own_gid);
        if uid == self.own_uid || in_own_group || self.carrier.operate.admits(uid, gid, groups) {
            Some(Role::Operate)
        } else if self.carrier.observe.admits(uid, gid, groups) {
            Some(Role::Observe)
        } else {
            None
        }
    }
}

/// Serves the socket until the listener fails.
pub async fn serve(
    listener: UnixListener,
    shared: Arc<Shared>,
    access: AccessPolicy,
    starts: mpsc::Sender<StartRequest>,
) {
    let slots = Arc::new(Semaphore::new(access.carrier.max_clients));
    let reserve = Arc::new(Semaphore::new(OPERATOR_RESERVE));
    loop {
        let (stream, _) = match listener.accept().await {
            Ok(c) => c,
            Err(e) => {
                tracing::error!("accepting a client: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Some((peer, role)) = identify(&stream, &access) else {
            continue;
        };
        let Some(role) = role else {
            tracing::warn!("refused a client ({peer}): not in the allow-list");
            tokio::spawn(refuse(
                stream,
                ProtocolError::new("forbidden", format!("{peer} may not use this daemon")),
            ));
            continue;
        };
        // Operators may take a reserved slot when the others are taken.
        let permit = slots.clone().try_acquire_owned().or_else(|e| match role {
            Role::Operate => reserve.clone().try_acquire_owned(),
            Role::Observe => Err(e),
        });
        let Ok(permit) = permit else {
            tracing::warn!(
                "refused a client ({peer}): {} clients already",
                access.carrier.max_clients
            );
            tokio::spawn(refuse(
                stream,
                ProtocolError::new(
                    "too_many_clients",
                    "the daemon serves no more clients at once; try again later",
                ),
            ));
            continue;
        };
        let (shared, starts) = (shared.clone(), starts.clone());
        let idle = access.carrier.idle_timeout;
        tokio::spawn(async move {
            client(stream, peer, role, idle, shared, starts).await;
            drop(permit);
        });
    }
}

/// The peer's description for logs and the journal, and its role (`None`:
/// refused); `None` when the kernel gives no credentials.
fn identify(stream: &UnixStream, access: &AccessPolicy) -> Option<(String, Option<Role>)> {
    use std::os::fd::AsFd;
    let (uid, gid, pid) = match stream.peer_cred() {
        Ok(c) => (c.uid(), c.gid(), c.pid()),
        Err(e) => {
            tracing::warn!("a client without credentials: {e}");
            return None;
        }
    };
    let groups = super::peer::peer_groups(stream.as_fd()).unwrap_or_else(|e| {
        tracing::warn!("the supplementary groups of uid {uid}: {e}; judged without them");
        Vec::new()
    });
    let peer = format!(
        "uid {uid} gid {gid} pid {}",
        pid.map_or("?".into(), |p| p.to_string())
    );
    Some((peer, access.role(uid, gid, &groups)))
}

async fn refuse(mut stream: UnixStream, e: ProtocolError) {
    let _ = tokio::time::timeout(
        REPLY_WRITE_TIMEOUT,
        write_line(&mut stream, &protocol::error(None, &e)),
    )
    .await;
}

async fn write_line(stream: &mut UnixStream, value: &Value) -> std::io::Result<()> {
    let mut line = value.to_string();
    line.push('\n');
    stream.write_all(line.as_bytes()).await
}

/// A reply, within [`REPLY_WRITE_TIMEOUT`]; false when the client is to be
/// dropped.
async fn reply(stream: &mut UnixStream, value: &Value, peer: &str) -> bool {
    match tokio::time::timeout(REPLY_WRITE_TIMEOUT, write_line(stream, value)).await {
        Ok(Ok(())) => true,
        Ok(Err(_)) => false,
        Err(_) => {
            tracing::warn!(
                "dropped a client ({peer}): it took no reply for {} s",
                REPLY_WRITE_TIMEOUT.as_secs()
            );
            false
        }
    }
}

/// One client: requests in, one reply each.
async fn client(
    mut stream: UnixStream,
    peer: String,
    role: Role,
    idle: Duration,
    shared: Arc<Shared>,
    starts: mpsc::Sender<StartRequest>,
) {
    let too_long = ProtocolError::new(
        "line_too_long",
        format!("a request line is at most {MAX_LINE_BYTES} bytes"),
    );
    let mut buffer: Vec<u8> = Vec::with_capacity(1024);
    let mut chunk = [0u8; 4096];
    loop {
        while let Some(newline) = buffer.iter().position(|b| *b == b'\n') {
            if newline > MAX_LINE_BYTES {
                tracing::warn!("dropped a client ({peer}): a line over {MAX_LINE_BYTES} bytes");
                reply(&mut stream, &protocol::error(None, &too_long), &peer).await;
                return;
            }
            let line: Vec<u8> = buffer.drain(..=newline).collect();
            let line = &line[..line.len() - 1];
            if line.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            let (id, parsed) = protocol::parse(line);
            let answer = match parsed {
                Err(e) => protocol::error(id.as_ref(), &e),
                Ok(request) if request.role() > role => {
                    tracing::warn!("refused `{}` from {peer}: observe only", request.name());
                    protocol::error(
                        id.as_ref(),
                        &ProtocolError::new(
                            "forbidden",
                            format!(
                                "`{}` needs the operate role; {peer} may only observe",
                                request.name()
                            ),
                        ),
                    )
                }
                Ok(Request::Watch) => {
                    let ok = protocol::ok(id.as_ref(), json!({ "watching": true }));
                    if reply(&mut stream, &ok, &peer).await {
                        watch_stream(stream, &shared).await;
                    }
                    return;
                }
                Ok(request) => {
                    tracing::info!("{} from {peer}", request.name());
                    match handle(request, &shared, &starts, &peer).await {
                        Ok(fields) => protocol::ok(id.as_ref(), fields),
                        Err(e) => protocol::error(id.as_ref(), &e),
                    }
                }
            };
            if !reply(&mut stream, &answer, &peer).await {
                return;
            }
        }
        if buffer.len() > MAX_LINE_BYTES {
            tracing::warn!("dropped a client ({peer}): a line over {MAX_LINE_BYTES} bytes");
            reply(&mut stream, &protocol::error(None, &too_long), &peer).await;
            return;
        }
        match tokio::time::timeout(idle, stream.read(&mut chunk)).await {
            Err(_) => {
                let e = ProtocolError::new("idle", format!("no request for {} s", idle.as_secs()));
                reply(&mut stream, &protocol::error(None, &e), &peer).await;
                return;
            }
            Ok(Ok(0) | Err(_)) => return,
            Ok(Ok(n)) => buffer.extend_from_slice(&chunk[..n]),
        }
    }
}

/// Journals an operator's request durably; a request that cannot be
/// recorded is not carried out.
fn journal_first(shared: &Shared, record: &Value) -> Result<(), ProtocolError> {
    (shared.journal_operator)(record).map_err(|e| {
        tracing::error!("journaling an operator request: {e}");
        ProtocolError::new(
            "journal",
            format!("the request could not be recorded, so it was not carried out: {e}"),
        )
    })
}

/// Streams events to a watcher until it goes or falls behind.
async fn watch_stream(mut stream: UnixStream, shared: &Shared) {
    let mut events = shared.watchers.subscribe();
    loop {
        let message = match events.recv().await {
            Ok(event) => json!({ "v": protocol::VERSION, "event": event }),
            Err(broadcast::error::RecvError::Lagged(n)) => {
                let marker = json!({ "v": protocol::VERSION, "dropped": format!("too slow: {n} events missed") });
                let _ = tokio::time::timeout(WATCH_WRITE_TIMEOUT, write_line(&mut stream, &marker))
                    .await;
                return;
            }
            Err(broadcast::error::RecvError::Closed) => return,
        };
        match tokio::time::timeout(WATCH_WRITE_TIMEOUT, write_line(&mut stream, &message)).await {
            Ok(Ok(())) => {}
            Ok(Err(_)) => return,
            Err(_) => {
                let marker = json!({ "v": protocol::VERSION, "dropped": "too slow: an event waited over 1 s" });
                let _ = tokio::time::timeout(
                    Duration::from_millis(100),
                    write_line(&mut stream, &marker),
                )
                .await;
                return;
            }
        }
    }
}

async fn handle(
    request: Request,
    shared: &Shared,
    starts: &mpsc::Sender<StartRequest>,
    peer: &str,
) -> Result<Value, ProtocolError> {
    let record = |request: &str| json!({ "kind": "operator", "request": request, "peer": peer });
    match request {
        Request::Status => Ok(shared.status_json()),
        Request::Watch => Ok(json!({})),
        Request::Abort { reason } => {
            // The abort first: the supervisor records it itself, and this
            // record (with the peer) follows.
            let sender = lock(&shared.abort).clone();
            let sent = sender.is_some_and(|tx| tx.send(reason.clone()).is_ok());
            if let Err(e) = (shared.journal_operator)(&record(&format!("abort: {reason}"))) {
                tracing::error!("journaling the abort from {peer}: {e}");
            }
            if sent {
                Ok(json!({ "aborting": reason }))
            } else {
                Err(ProtocolError::new("not_running", "no mission is running"))
            }
        }
        Request::Start { mission } => {
            let (reply, answer) = oneshot::channel();
            starts
                .send(StartRequest {
                    mission: PathBuf::from(mission),
                    peer: peer.to_owned(),
                    reply,
                })
                .await
                .map_err(|_| ProtocolError::new("shutting_down", "the daemon is shutting down"))?;
            let run = answer.await.map_err(|_| {
                ProtocolError::new("shutting_down", "the daemon is shutting down")
            })??;
            Ok(json!({ "run": run }))
        }
        Request::Pause => {
            if !matches!(shared.phase(), Phase::Running { .. }) {
                return Err(ProtocolError::new("not_running", "no mission is running"));
            }
            // A flying MAV cannot wait on the ground's pause: it would land
            // by itself within 15 s while the mission believed it airborne;
            // nor can a launch, once its motors may spin in the hand. (The
            // supervisor holds only where `Ctx::may_pause` says it may.)
            let now = lock(&shared.status)
                .as_ref()
                .map(|s| (s.borrow().custody, s.borrow().state));
            if let Some((custody, state)) = now
                && (matches!(custody, Custody::Released | Custody::Airborne)
                    || matches!(
                        state,
                        StateId::Release | StateId::ConfirmHover | StateId::Scout
                    ))
            {
                return Err(ProtocolError::new(
                    "flying",
                    "the launch is under way or the MAV is flying: a pause is refused; abort lands it",
                ));
            }
            journal_first(shared, &record("pause"))?;
            shared.pause.send_replace(true);
            Ok(json!({ "paused": true, "note": PAUSE_NOTE }))
        }
        Request::Resume => {
            journal_first(shared, &record("resume"))?;
            shared.pause.send_replace(false);
            Ok(json!({ "paused": false }))
        }
        Request::Confirm { what } => {
            if let Phase::Holding { reason, custody } = shared.phase() {
                if what == Some(ConfirmWhat::Gate) {
                    return Err(ProtocolError::new(
                        "not_waiting",
                        format!(
                            "no gate waits: the daemon holds ({reason}); `confirm --hold` releases it"
                        ),
                    ));
                }
                // The operator's decision: the carrier is safe and the MAV is
                // back on its dock. Journaled first, so a restart does not
                // hold again and a hold whose release cannot be recorded
                // stays.
                journal_first(
                    shared,
                    &json!({ "kind": "hold_released", "reason": reason, "peer": peer }),
                )?;
                if let Some(f) = lock(&shared.on_release_hold).as_ref() {
                    f();
                }
                shared.set_phase(Phase::Idle);
                let custody = custody.map_or("unknown".to_owned(), |c| c.to_string());
                tracing::warn!(
                    "{peer} released the hold ({reason}; MAV last {custody}): missions may start"
                );
                return Ok(json!({ "released_hold": reason }));
            }
            if what == Some(ConfirmWhat::Hold) {
                return Err(ProtocolError::new(
                    "not_holding",
                    "the daemon holds for nothing; a gate is confirmed with `confirm`",
                ));
            }
            let waiting = lock(&shared.status)
                .as_ref()
                .and_then(|s| s.borrow().holding.clone())
                .filter(|h| h.starts_with(WAITING_FOR_CONFIRM));
            let sender = lock(&shared.control).clone();
            match (waiting, sender) {
                (Some(gate), Some(tx)) => {
                    journal_first(shared, &record(&format!("confirm: {gate}")))?;
                    if tx.send(Control::Confirm).is_ok() {
                        Ok(json!({ "confirmed": gate }))
                    } else {
                        Err(ProtocolError::new(
                            "nothing_to_confirm",
                            "the mission ended meanwhile",
                        ))
                    }
                }
                _ => Err(ProtocolError::new(
                    "nothing_to_confirm",
                    "nothing waits for a confirmation",
                )),
            }
        }
    }
}

/// What a `pause` reply says about when it takes effect.
pub const PAUSE_NOTE: &str = "the mission holds at its next step, once the current motion ends, the arm stopped; abort stops at once";

/// Opens a run's durable record for a mission's name: its id and sink.
pub type OpenRun = dyn FnMut(&str) -> Result<(String, Box<dyn EventSink>), String> + Send;

/// Why the daemon must hold after a mission, if it must: the ladder held
/// (a gripped MAV, a stopped arm), or the MAV is not on its dock (it landed
/// somewhere), so the next mission cannot start until a person re-docks it
/// and confirms. Idle always means: the MAV is docked.
pub fn hold_after(outcome: &crate::supervisor::Outcome) -> Option<String> {
    if outcome.abort.as_ref().is_some_and(|a| a.holds)
        || outcome
            .fault
            .as_ref()
            .is_some_and(|_| outcome.custody == Custody::Gripped)
    {
        return Some(format!(
            "the mission ended in {} holding, the MAV {}",
            outcome.state, outcome.custody
        ));
    }
    (outcome.custody != Custody::Docked).then(|| {
        format!(
            "the MAV is {} away from its dock: put it back on the dock, then confirm",
            outcome.custody
        )
    })
}

/// What the core needs to run missions.
pub struct Core {
    pub carrier: Arc<Carrier>,
    pub devices: Option<Devices>,
    pub shared: Arc<Shared>,
    pub seed: u64,
    /// Makes each run's record sink (the journal) and its id.
    pub open_run: Box<OpenRun>,
}

impl Core {
    /// Starts `mission` for `peer` if the daemon is idle; returns the
    /// run's id. The request, with its peer, is the run's first durable
    /// record after its start.
    pub fn start(
        &mut self,
        path: &Path,
        peer: &str,
    ) -> Result<
        (
            String,
            tokio::task::JoinHandle<(Ctx, crate::supervisor::Outcome)>,
        ),
        ProtocolError,
    > {
        match self.shared.phase() {
            Phase::Idle => {}
            Phase::Running { mission } => {
                return Err(ProtocolError::new(
                    "busy",
                    format!("mission {mission:?} is running"),
                ));
            }
            Phase::Holding { reason, .. } => {
                return Err(ProtocolError::new(
                    "holding",
                    format!("holding for an operator's decision ({reason}); `confirm` first"),
                ));
            }
        }
        let mission = config::load_mission(path).map_err(|errors| {
            ProtocolError::new(
                "bad_mission",
                errors
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join("\n"),
            )
        })?;
        let Some(devices) = self.devices.take() else {
            return Err(ProtocolError::new(
                "no_devices",
                "the devices are not connected",
            ));
        };
        let (run_id, sink) = match (self.open_run)(&mission.name) {
            Ok(r) => r,
            Err(e) => {
                self.devices = Some(devices);
                return Err(ProtocolError::new(
                    "journal",
                    format!("cannot open the run's journal: {e}"),
                ));
            }
        };
        let recorder = Recorder::in_memory()
            .with_sink(sink)
            .with_sink(Box::new(WatchSink(self.shared.watchers.clone())));
        let (control_tx, control_rx) = mpsc::unbounded_channel();
        let (abort_tx, abort_rx) = mpsc::unbounded_channel();
        let (mut ctx, status) = Ctx::new(
            devices,
            self.carrier.clone(),
            Arc::new(mission.clone()),
            recorder,
            control_rx,
            false,
            None,
            self.seed,
        );
        ctx.record(crate::supervisor::events::EventKind::Operator {
            request: format!("start {} from {peer}", path.display()),
        });
        ctx.pause = self.shared.pause.subscribe();
        ctx.heartbeat = self.shared.heartbeat.clone();
        self.shared.pause.send_replace(false);
        *lock(&self.shared.status) = Some(status);
        *lock(&self.shared.abort) = Some(abort_tx);
        *lock(&self.shared.control) = Some(control_tx);
        *lock(&self.shared.last_fault) = None;
        self.shared.set_phase(Phase::Running {
            mission: mission.name.clone(),
        });
        let task = tokio::spawn(async move {
            let outcome = run_mission(&mut ctx, abort_rx).await;
            (ctx, outcome)
        });
        Ok((run_id, task))
    }

    /// Takes the devices back after a mission and settles the phase.
    pub fn finish(&mut self, ctx: Ctx, outcome: &crate::supervisor::Outcome) {
        *lock(&self.shared.abort) = None;
        *lock(&self.shared.control) = None;
        *lock(&self.shared.last_fault) = outcome.fault.as_ref().map(ToString::to_string);
        let phase = match hold_after(outcome) {
            Some(reason) => Phase::Holding {
                reason,
                custody: Some(outcome.custody),
            },
            None => Phase::Idle,
        };
        self.shared.set_phase(phase);
        self.devices = Some(ctx.devices);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncBufReadExt, BufReader};

    async fn lines_until_closed(stream: UnixStream) -> Vec<Value> {
        let mut lines = BufReader::new(stream).lines();
        let mut out = Vec::new();
        while let Some(line) = lines.next_line().await.unwrap() {
            out.push(serde_json::from_str(&line).unwrap());
        }
        out
    }

    /// A daemon's shared state with one watcher streaming to the returned
    /// client end, subscribed before this returns.
    async fn subscribed_watcher() -> (Arc<Shared>, tokio::task::JoinHandle<()>, UnixStream) {
        let shared = Shared::new(Phase::Idle, Box::new(|_: &Value| Ok(())));
        let (server, client) = UnixStream::pair().unwrap();
        let watcher = tokio::spawn({
            let shared = Arc::clone(&shared);
            async move { watch_stream(server, &shared).await }
        });
        while shared.watchers.events.receiver_count() == 0 {
            tokio::task::yield_now().await;
        }
        (shared, watcher, client)
    }

    /// A watcher that stops reading fills its socket, falls behind the
    /// broadcast and is cut off: what it had, in order, then the marker,
    /// then the end of the stream. The publisher never waits on it.
    #[tokio::test(start_paused = true)]
    async fn a_watcher_that_stops_reading_is_dropped_with_a_marker() {
        let (shared, watcher, client) = subscribed_watcher().await;
        let published = 4 * WATCH_BUFFER;
        let pad = "x".repeat(512);
        for chunk in 0..published / 64 {
            for seq in chunk * 64..(chunk + 1) * 64 {
                // Synchronous: a send into the broadcast, whoever reads.
                shared.watchers.publish(json!({ "seq": seq, "pad": pad }));
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        // The client was away for a while; now it reads what is there.
        tokio::time::sleep(Duration::from_millis(300)).await;
        let lines = lines_until_closed(client).await;
        watcher.await.unwrap();

        let (marker, events) = lines.split_last().unwrap();
        assert_eq!(marker["v"], protocol::VERSION);
        let why = marker["dropped"].as_str().unwrap();
        assert!(why.starts_with("too slow"), "{why}");
        assert!(
            !events.is_empty() && events.len() < published,
            "{} of {published} events before the drop",
            events.len()
        );
        for (seq, line) in events.iter().enumerate() {
            assert_eq!(
                line["event"]["seq"], seq,
                "events arrive in order, none skipped"
            );
        }
    }

    /// A watcher that never reads again is still let go: the marker's
    /// write is bounded too, so its task ends and holds no receiver.
    #[tokio::test(start_paused = true)]
    async fn a_watcher_that_never_reads_again_is_let_go() {
        let (shared, watcher, _client) = subscribed_watcher().await;
        let pad = "x".repeat(512);
        for seq in 0..4 * WATCH_BUFFER {
            shared.watchers.publish(json!({ "seq": seq, "pad": pad }));
            if seq % 64 == 0 {
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
        }
        tokio::time::timeout(Duration::from_secs(10), watcher)
            .await
            .expect("the stalled watcher's task ended")
            .unwrap();
        assert_eq!(shared.watchers.events.receiver_count(), 0);
    }
}
