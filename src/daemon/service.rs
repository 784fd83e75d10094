//! The daemon's main loop, as a library function so that tests drive it:
//! [`run`] serves the socket, starts each mission the socket asks for
//! (its file read and checked off the loop, within a time limit), settles
//! each mission's end, feeds the service manager's watchdog while the
//! supervisor's heartbeat is fresh, and stops through the abort ladder
//! when asked to stop. A stop ends the loop once no mission runs, then
//! the socket's clients are drained.

use std::sync::Arc;
use std::time::Duration;

use tokio::net::UnixListener;
use tokio::sync::{mpsc, watch};

use super::core::{Core, LoopRequest, Phase, Running, StartRequest};
use super::listener::{self, AccessPolicy};
use super::notify::{self, Notifier};
use super::protocol::ProtocolError;
use super::record::JournalRecord;
use crate::config::{self, Mission};

/// Each extension of the stop's time limit while the ladder runs.
const STOP_EXTEND_BY: Duration = Duration::from_secs(30);
/// The ladder's stop may be extended this much in all beyond
/// `TimeoutStopSec`.
const STOP_EXTENSION_MAX: Duration = Duration::from_secs(300);
/// How long reading and checking a mission file may take (off the loop).
pub const MISSION_LOAD_TIMEOUT: Duration = Duration::from_secs(5);

/// What the loop needs besides the core.
pub struct Options {
    pub access: AccessPolicy,
    /// The service manager, under systemd.
    pub notifier: Option<Notifier>,
    /// The abort socket, served beside the control socket.
    pub abort_listener: Option<UnixListener>,
}

/// A start whose mission file is being read.
struct Loading {
    task: tokio::task::JoinHandle<Result<Mission, (String, bool)>>,
    request: StartRequest,
    /// When the reading is given up: fixed at the start, since the loop's
    /// `select!` polls [`wait_loading`] afresh on every turn (the pulse
    /// turns it every second), and a timeout made there would restart.
    deadline: tokio::time::Instant,
}

/// Runs the daemon until a stop request arrives on `stops` (each a reason,
/// e.g. "SIGTERM") and no mission runs any more: a stop aborts the running
/// mission through its ladder; further stops change nothing.
pub async fn run(
    listener: UnixListener,
    mut core: Core,
    options: Options,
    mut stops: mpsc::UnboundedReceiver<String>,
) {
    let Options {
        access,
        notifier,
        abort_listener,
    } = options;
    let shared = core.shared.clone();
    let status = |text: &str| {
        if let Some(n) = &notifier
            && let Err(e) = n.status(text)
        {
            tracing::warn!("notify: {e}");
        }
    };
    let (start_tx, mut start_rx) = mpsc::channel(4);
    let (shutdown_tx, shutdown_rx) = watch::channel(false);
    let fd_limit = crate::resources::fd_soft_limit();
    let abort_cap = listener::abort_connection_cap(fd_limit, &access.carrier);
    tracing::info!(
        "open-file limit {}: the abort socket serves {abort_cap} connections at once",
        fd_limit.map_or("unlimited".to_owned(), |n| n.to_string())
    );
    let aborts = abort_listener.map(|l| {
        tokio::spawn(listener::serve_abort(
            l,
            shared.clone(),
            access.clone(),
            abort_cap,
            shutdown_rx.clone(),
        ))
    });
    let mut low_space = shared.journal.low_space();
    let server = tokio::spawn(listener::serve(
        listener,
        shared.clone(),
        access,
        start_tx,
        shutdown_rx,
    ));
    if let Some(n) = &notifier
        && let Err(e) = n.ready()
    {
        tracing::warn!("notify: {e}");
    }
    status("ready");
    let watchdog = notifier.as_ref().and(notify::watchdog_interval());
    let mut pulse = tokio::time::interval(watchdog.map_or(Duration::from_secs(1), |w| w / 3));
    let mut running: Option<Running> = None;
    let mut loading: Option<Loading> = None;
    let mut releasing: Option<super::release::Releasing> = None;
    let mut stopping = false;
    let mut stop_extended = Duration::ZERO;
    let mut shown_status = String::new();
    loop {
        tokio::select! {
            Some(request) = start_rx.recv() => match request {
                LoopRequest::ReleaseHold(request) => {
                    if stopping {
                        answer(request.reply, Err(ProtocolError::new("shutting_down", "the daemon is stopping")));
                    } else if releasing.is_some() {
                        answer(request.reply, Err(ProtocolError::new("busy", "the hold's release is under way: the arm is on its way home")));
                    } else {
                        releasing = core.begin_release(request);
                    }
                }
                LoopRequest::Start(request) => {
                    if stopping {
                        answer(request.reply, Err(ProtocolError::new("shutting_down", "the daemon is stopping")));
                    } else if loading.is_some() {
                        answer(request.reply, Err(ProtocolError::new("busy", "another start is being read")));
                    } else if let Err(e) = core.check_idle() {
                        refused(&core, &request, &e);
                        answer(request.reply, Err(e));
                    } else {
                        let (path, carrier) = (request.mission.clone(), core.carrier.clone());
                        let task = tokio::task::spawn_blocking(move || {
                            config::load_mission_for(&path, &carrier).map_err(|errors| {
                                let out_of_fds = errors.iter().any(|e| e.kind == config::ErrorKind::OutOfDescriptors);
                                let text = errors.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n");
                                (text, out_of_fds)
                            })
                        });
                        let deadline = tokio::time::Instant::now() + MISSION_LOAD_TIMEOUT;
                        loading = Some(Loading { task, request, deadline });
                    }
                }
            },
            released = super::release::wait_releasing(&mut releasing), if releasing.is_some() => {
                if let Some(r) = releasing.take() {
                    core.finish_release(r, released);
                }
                status(match shared.phase() { Phase::Holding { .. } => "holding", _ => "ready" });
                if stopping {
                    break;
                }
            }
            Ok(()) = low_space.changed() => {
                let why = low_space.borrow_and_update().clone();
                if let Some(why) = why {
                    shared.disk_full(&why);
                }
            }
            loaded = wait_loading(&mut loading), if loading.is_some() => {
                if let Some(Loading { request, .. }) = loading.take() {
                    let result = match loaded {
                        Ok(mission) => core.start(&request.mission, mission, &request.peer).map(|r| {
                            let id = r.run_id.clone();
                            status(&format!("running {id}"));
                            running = Some(r);
                            id
                        }),
                        Err(e) => Err(e),
                    };
                    if let Err(e) = &result {
                        refused(&core, &request, e);
                    }
                    answer(request.reply, result);
                }
            }
            done = wait_running(&mut running), if running.is_some() => {
                if let Some(r) = running.take() {
                    match done {
                        Ok(ended) => {
                            let (state, exit_code, custody) = (ended.outcome.state, ended.outcome.exit_code, ended.outcome.custody);
                            tracing::info!(
                                poll_cpu_s = ended.supervisor.poll_cpu_s.map(|s| format!("{s:.4}")),
                                polls = ended.supervisor.polls,
                                "the supervisor loop's polls"
                            );
                            core.finish(r, ended);
                            tracing::info!("mission ended in {state} (exit {exit_code}), MAV {custody}");
                        }
                        Err(e) => {
                            // The mission task panicked: the devices are gone with it.
                            tracing::error!("the mission task failed: {e}");
                            shared.set_phase(Phase::Holding {
                                reason: format!("the mission task failed: {e}"),
                                custody: None,
                                run_dir: Some(r.folder.dir().to_owned()),
                                damaged: None,
                            });
                        }
                    }
                }
                status(match shared.phase() { Phase::Holding { .. } => "holding", _ => "ready" });
                if stopping {
                    break;
                }
            }
            stop = stops.recv() => {
                let why = stop.unwrap_or_else(|| "the stop channel closed".to_owned());
                if stop_requested(&shared, &why, running.is_some() || releasing.is_some(), &mut stopping, notifier.as_ref()) {
                    break;
                }
            }
            _ = pulse.tick() => {
                if running.is_none() && releasing.is_none() {
                    shared.heartbeat.beat();
                }
                // Whoever fills the disk (the recording, a product, another
                // program), a mission stops while its closing records fit.
                if running.is_some()
                    && let Ok(free) = crate::resources::free_bytes(shared.state_dir())
                    && free < crate::journal::RESERVE_BYTES
                {
                    shared.disk_full(&format!(
                        "{} KiB left under {}",
                        free / 1024,
                        shared.state_dir().display()
                    ));
                }
                // STATUS= the current state, for `systemctl status`.
                let now = shared.status();
                let text = match (now.phase.as_str(), &now.state_path, now.custody) {
                    ("running", Some(s), Some(c)) => format!("{s} (MAV {c})"),
                    (p, _, _) => p.to_owned(),
                };
                if text != shown_status {
                    status(&text);
                    shown_status = text;
                }
                if let (Some(n), Some(w)) = (&notifier, watchdog)
                    && shared.heartbeat.age() < w
                    && let Err(e) = n.watchdog()
                {
                    tracing::warn!("notify: {e}");
                }
                // While the abort ladder runs (its loop beating), ask the
                // service manager for more time than TimeoutStopSec, up to
                // STOP_EXTENSION_MAX in all.
                if stopping
                    && let Some(n) = &notifier
                    && shared.heartbeat.age() < STOP_EXTEND_BY
                    && stop_extended < STOP_EXTENSION_MAX
                {
                    if let Err(e) = n.extend_timeout(STOP_EXTEND_BY) {
                        tracing::warn!("notify: {e}");
                    }
                    stop_extended += pulse.period();
                }
            }
        }
    }
    if let Some(n) = &notifier
        && !stopping
        && let Err(e) = n.stopping()
    {
        tracing::warn!("notify: {e}");
    }
    shutdown_tx.send_replace(true);
    if let Err(e) = server.await {
        tracing::error!("the socket's task failed: {e}");
    }
    if let Some(Err(e)) = match aborts {
        Some(a) => Some(a.await),
        None => None,
    } {
        tracing::error!("the abort socket's task failed: {e}");
    }
    tracing::info!("stopped");
}

/// A refused start, journaled with its peer (off the loop: the journal's
/// writer answers it).
fn refused(core: &Core, request: &StartRequest, e: &ProtocolError) {
    let record = JournalRecord::operator(
        format!("start {} (refused: {})", request.mission.display(), e.code),
        request.peer.clone(),
    );
    let shared = core.shared.clone();
    tokio::spawn(async move {
        if let Err(e) = shared.journal_operator(&record).await {
            tracing::error!("journaling a refused start: {e}");
        }
    });
}

/// The mission file being read, within [`MISSION_LOAD_TIMEOUT`].
async fn wait_loading(loading: &mut Option<Loading>) -> Result<Mission, ProtocolError> {
    let Some(l) = loading else {
        return std::future::pending().await;
    };
    match tokio::time::timeout_at(l.deadline, &mut l.task).await {
        Ok(Ok(Ok(mission))) => Ok(mission),
        // The daemon, not the file, ran out of descriptors: said as such.
        Ok(Ok(Err((errors, true)))) => Err(ProtocolError::new("resources", errors)),
        Ok(Ok(Err((errors, false)))) => Err(ProtocolError::new("bad_mission", errors)),
        Ok(Err(e)) => Err(ProtocolError::new(
            "bad_mission",
            format!("reading the mission failed: {e}"),
        )),
        Err(_) => {
            l.task.abort();
            Err(ProtocolError::new(
                "bad_mission",
                format!(
                    "{}: reading and checking the file took over {} s; refused",
                    l.request.mission.display(),
                    MISSION_LOAD_TIMEOUT.as_secs()
                ),
            ))
        }
    }
}

/// The running mission's end (never, when none runs).
async fn wait_running(
    running: &mut Option<Running>,
) -> Result<super::core::Ended, tokio::task::JoinError> {
    match running {
        Some(r) => (&mut r.task).await,
        None => std::future::pending().await,
    }
}

/// A stop request: abort a running mission through its ladder (a second
/// request changes nothing: the ladder runs to its end); true when the
/// daemon may exit now. The service manager hears `STOPPING=1` at once.
fn stop_requested(
    shared: &Arc<super::core::Shared>,
    why: &str,
    running: bool,
    stopping: &mut bool,
    notifier: Option<&Notifier>,
) -> bool {
    if !running {
        return true;
    }
    if *stopping {
        tracing::warn!("already stopping: the abort ladder runs to its end");
        return false;
    }
    *stopping = true;
    if let Some(n) = notifier
        && let Err(e) = n.stopping()
    {
        tracing::warn!("notify: {e}");
    }
    tracing::warn!("stopping ({why}): aborting the mission through the abort ladder");
    if let Some(line) = shared.abort_line() {
        line.abort(&format!("the service is stopping ({why})"));
    }
    false
}

/// Sends a request's answer; a client that went away no longer needs it.
fn answer<T>(reply: tokio::sync::oneshot::Sender<T>, answer: T) {
    // The only error is the receiver gone, with the client.
    let _ = reply.send(answer);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The loop's shape: a pulse that turns the `select!` every second
    /// while a mission file is read. The reading is given up
    /// [`MISSION_LOAD_TIMEOUT`] after it started, however often the loop
    /// turned meanwhile.
    #[tokio::test(start_paused = true)]
    async fn a_mission_that_never_loads_is_refused_at_its_deadline() {
        let started = tokio::time::Instant::now();
        let (reply, _answer) = tokio::sync::oneshot::channel();
        let mut loading = Some(Loading {
            task: tokio::spawn(std::future::pending()),
            request: StartRequest {
                mission: "/nowhere/slow.yaml".into(),
                peer: "test".to_owned(),
                reply,
            },
            deadline: started + MISSION_LOAD_TIMEOUT,
        });
        let mut pulse = tokio::time::interval(Duration::from_secs(1));
        let outcome = loop {
            tokio::select! {
                _ = pulse.tick() => {}
                loaded = wait_loading(&mut loading) => break loaded,
            }
            assert!(
                started.elapsed() < MISSION_LOAD_TIMEOUT * 2,
                "never given up"
            );
        };
        let Err(e) = outcome else {
            panic!("a mission that never loads must be refused")
        };
        assert!(e.message.contains("took over 5 s"), "{}", e.message);
        assert_eq!(e.code, "bad_mission");
        assert_eq!(started.elapsed(), MISSION_LOAD_TIMEOUT);
    }
}
