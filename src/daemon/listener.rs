//! The operator socket: binding it, judging each peer by its credentials,
//! a bounded number of clients, and one task per client: request lines in,
//! one reply each, or a stream of events for a watcher. Clients never wait
//! on the supervisor (see `requests`), and a client that stops reading, or
//! goes away while nothing is written to it, loses its slot at once.

use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{Semaphore, broadcast, mpsc, watch};
use tokio::task::JoinSet;

use super::connection::{AtEof, Connection, Incoming, SendError};
use super::core::{LoopRequest, Shared};
use super::protocol::{self, MAX_LINE_BYTES, ProtocolError, Request, Role};
use super::reply::{Answer, Reply};
use super::requests::{self, handle};
use crate::config;

/// How long a watcher may take to accept one event before it is dropped.
const WATCH_WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// How long a client may take to accept a reply before it is dropped: one
/// that never reads must not keep its slot.
const REPLY_WRITE_TIMEOUT: Duration = Duration::from_secs(5);
/// Slots kept for operators beyond `max_clients`: observers and watchers
/// filling every slot must not keep an operator from `abort`.
pub const OPERATOR_RESERVE: usize = 2;
/// How long a shutdown waits for the clients' tasks to end.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(2);
/// Refusals being written at once; beyond them a refused client is
/// closed without a word (a flood must not take descriptors).
const REFUSALS_IN_FLIGHT: usize = 32;
/// Descriptors kept out of the abort socket's reach whatever else is
/// counted: the journal, a run folder's files and recording, the devices'
/// sockets, the runtime's own, ROS 2's DDS sockets, logging.
pub const FD_RESERVE: u64 = 256;
/// The abort socket's cap, at the most.
const ABORT_CONNECTIONS_MAX: usize = 4096;
/// ... and at the least, however low the limit.
const ABORT_CONNECTIONS_MIN: usize = 8;
/// How often a line a flood repeats may be logged.
const FLOOD_LOG_PERIOD: Duration = Duration::from_secs(10);

static ACCEPT_FAILED: crate::resources::RateLimited =
    crate::resources::RateLimited::new(FLOOD_LOG_PERIOD);
static REFUSED: crate::resources::RateLimited =
    crate::resources::RateLimited::new(FLOOD_LOG_PERIOD);
static ABORT_FULL: crate::resources::RateLimited =
    crate::resources::RateLimited::new(FLOOD_LOG_PERIOD);

/// How many connections the abort socket serves at once, from the
/// process's open-file limit (`None`: unlimited): what is left after
/// [`FD_RESERVE`], the control socket's clients and refusals and the live
/// view's clients, within [8, 4096].
pub fn abort_connection_cap(fd_limit: Option<u64>, carrier: &config::DaemonSettings) -> usize {
    let Some(limit) = fd_limit else {
        return ABORT_CONNECTIONS_MAX;
    };
    let others =
        (carrier.max_clients + OPERATOR_RESERVE + REFUSALS_IN_FLIGHT + carrier.live_max_clients)
            as u64;
    let left = limit.saturating_sub(FD_RESERVE + others);
    usize::try_from(left)
        .unwrap_or(ABORT_CONNECTIONS_MAX)
        .clamp(ABORT_CONNECTIONS_MIN, ABORT_CONNECTIONS_MAX)
}

/// A descriptor kept free for the moment the limit is reached: given up
/// to accept (and close at once) the connection that would otherwise stay
/// in the listen queue, so a full table is said and drained, not spun on.
struct Spare(Option<std::fs::File>);

impl Spare {
    fn new() -> Self {
        Self(std::fs::File::open("/dev/null").ok())
    }

    /// After `accept` failed with `e`: a full descriptor table closes the
    /// waiting connection through the spare. Logged at most once per
    /// [`FLOOD_LOG_PERIOD`], naming EMFILE; other errors wait a little.
    async fn after_accept_error(
        &mut self,
        listener: &UnixListener,
        what: &str,
        e: &std::io::Error,
    ) {
        if let Some(suppressed) = ACCEPT_FAILED.check() {
            tracing::error!(
                "accepting on {what}: {}{}",
                crate::resources::describe_io(e),
                crate::resources::suppressed_note(suppressed, FLOOD_LOG_PERIOD)
            );
        }
        if crate::resources::is_out_of_fds(e) {
            self.0 = None;
            if let Ok(Ok((stream, _))) =
                tokio::time::timeout(Duration::from_millis(1), listener.accept()).await
            {
                drop(stream);
            }
            *self = Self::new();
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// A refused client, told why unless too many refusals are being written.
fn refuse_politely(
    clients: &mut JoinSet<()>,
    refusals: &Arc<Semaphore>,
    stream: UnixStream,
    e: ProtocolError,
) {
    match refusals.clone().try_acquire_owned() {
        Ok(permit) => {
            clients.spawn(async move {
                refuse(stream, e).await;
                drop(permit);
            });
        }
        Err(_) => drop(stream),
    }
}

/// Why the daemon cannot serve.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("{}: another daemon is listening there", .0.display())]
    InUse(PathBuf),
    #[error("{}: exists and is not a socket; not replacing it", .0.display())]
    NotASocket(PathBuf),
    #[error("{}: {source}", path.display())]
    Socket {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn socket_error(path: &Path) -> impl FnOnce(std::io::Error) -> DaemonError + '_ {
    move |source| DaemonError::Socket {
        path: path.to_owned(),
        source,
    }
}

/// Binds the socket at `path` with mode 0660, making its directory 0750
/// if it is missing. Only a stale socket (a socket that no daemon answers
/// on) is removed first; anything else at the path is left alone and
/// refused.
pub async fn bind(path: &Path) -> Result<UnixListener, DaemonError> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_socket() => {
            if UnixStream::connect(path).await.is_ok() {
                return Err(DaemonError::InUse(path.to_owned()));
            }
            std::fs::remove_file(path).map_err(socket_error(path))?;
        }
        Ok(_) => return Err(DaemonError::NotASocket(path.to_owned())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(socket_error(path)(e)),
    }
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        // 0750 for what it makes, like the state directory: only the
        // service's user and group reach the sockets.
        crate::state_fs::create_dir_all(dir).map_err(socket_error(dir))?;
    }
    let listener = UnixListener::bind(path).map_err(socket_error(path))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))
        .map_err(socket_error(path))?;
    Ok(listener)
}

/// The abort socket's default place: `abort.sock` beside the control
/// socket.
pub fn abort_socket_beside(control: &Path) -> std::path::PathBuf {
    control.with_file_name("abort.sock")
}

/// Until the shutdown flag turns true (or its sender goes).
async fn stopped(shutdown: &mut watch::Receiver<bool>) {
    // An error is the sender gone, which means stopping as well.
    let _ = shutdown.wait_for(|stop| *stop).await.map(|_| ());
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

/// Serves the socket until `shutdown` turns true, then stops accepting
/// and drains the clients: each ends at its next request or event, and
/// those that do not within a bound are cut.
pub async fn serve(
    listener: UnixListener,
    shared: Arc<Shared>,
    access: AccessPolicy,
    main_loop: mpsc::Sender<LoopRequest>,
    mut shutdown: watch::Receiver<bool>,
) {
    let slots = Arc::new(Semaphore::new(access.carrier.max_clients));
    let reserve = Arc::new(Semaphore::new(OPERATOR_RESERVE));
    let refusals = Arc::new(Semaphore::new(REFUSALS_IN_FLIGHT));
    let mut spare = Spare::new();
    let mut clients = JoinSet::new();
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            () = stopped(&mut shutdown) => break,
            // Reap finished clients as they go.
            Some(_) = clients.join_next(), if !clients.is_empty() => continue,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            Err(e) => {
                spare
                    .after_accept_error(&listener, "the control socket", &e)
                    .await;
                continue;
            }
        };
        let Some((peer, role)) = identify(&stream, &access) else {
            continue;
        };
        let Some(role) = role else {
            if let Some(suppressed) = REFUSED.check() {
                tracing::warn!(
                    "refused a client ({peer}): not in the allow-list{}",
                    crate::resources::suppressed_note(suppressed, FLOOD_LOG_PERIOD)
                );
            }
            let e = ProtocolError::new("forbidden", format!("{peer} may not use this daemon"));
            refuse_politely(&mut clients, &refusals, stream, e);
            continue;
        };
        // Operators may take a reserved slot when the others are taken.
        let permit = slots.clone().try_acquire_owned().or_else(|e| match role {
            Role::Operate => reserve.clone().try_acquire_owned(),
            Role::Observe => Err(e),
        });
        let Ok(permit) = permit else {
            if let Some(suppressed) = REFUSED.check() {
                tracing::warn!(
                    "refused a client ({peer}): {} clients already{}",
                    access.carrier.max_clients,
                    crate::resources::suppressed_note(suppressed, FLOOD_LOG_PERIOD)
                );
            }
            let e = ProtocolError::new(
                "too_many_clients",
                "the daemon serves no more clients at once; try again later",
            );
            refuse_politely(&mut clients, &refusals, stream, e);
            continue;
        };
        let (shared, main_loop, stop) = (shared.clone(), main_loop.clone(), shutdown.clone());
        let idle = access.carrier.idle_timeout;
        clients.spawn(async move {
            client(stream, peer, role, idle, &shared, main_loop, stop).await;
            drop(permit);
        });
    }
    drop(listener);
    if tokio::time::timeout(DRAIN_TIMEOUT, async {
        while clients.join_next().await.is_some() {}
    })
    .await
    .is_err()
    {
        tracing::warn!("{} clients cut at shutdown", clients.len());
        clients.shutdown().await;
    }
}

/// Longest line the abort socket reads.
const ABORT_LINE_BYTES: usize = 4096;
/// How long the abort socket waits for its line.
const ABORT_READ_TIMEOUT: Duration = Duration::from_secs(1);

/// Serves the abort socket until `shutdown`: each connection from an
/// operator sends one abort request line, gets one reply and is closed.
/// It takes no slot and waits behind nothing, so no number of other
/// clients on the control socket (idle, slow, or watchers gone quiet) can
/// keep an operator from aborting. At most `cap` connections are served
/// at once ([`abort_connection_cap`]: below the descriptor limit, with a
/// reserve); a newcomer beyond them closes the oldest, which has had the
/// longest to send its line, so a flood of silent connections can neither
/// exhaust the descriptors nor keep a new abort waiting.
pub async fn serve_abort(
    listener: UnixListener,
    shared: Arc<Shared>,
    access: AccessPolicy,
    cap: usize,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut tasks = JoinSet::new();
    let mut order: std::collections::VecDeque<tokio::task::AbortHandle> =
        std::collections::VecDeque::new();
    let mut spare = Spare::new();
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            () = stopped(&mut shutdown) => break,
            Some(_) = tasks.join_next(), if !tasks.is_empty() => continue,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            Err(e) => {
                spare
                    .after_accept_error(&listener, "the abort socket", &e)
                    .await;
                continue;
            }
        };
        order.retain(|t| !t.is_finished());
        let mut closed = 0usize;
        while order.len() >= cap {
            if let Some(oldest) = order.pop_front() {
                oldest.abort();
                closed += 1;
            }
        }
        if closed > 0
            && let Some(suppressed) = ABORT_FULL.check()
        {
            tracing::warn!(
                "the abort socket serves {cap} connections at once (from the open-file limit): the oldest was closed for a newcomer{}",
                crate::resources::suppressed_note(suppressed, FLOOD_LOG_PERIOD)
            );
        }
        let Some((peer, role)) = identify(&stream, &access) else {
            continue;
        };
        let shared = shared.clone();
        let task = tasks.spawn(async move {
            let mut connection = Connection::new(stream, ABORT_LINE_BYTES, AtEof::EndsLine);
            if role != Some(Role::Operate) {
                if let Some(suppressed) = REFUSED.check() {
                    tracing::warn!(
                        "refused an abort from {peer}: not an operator{}",
                        crate::resources::suppressed_note(suppressed, FLOOD_LOG_PERIOD)
                    );
                }
                let e = ProtocolError::new("forbidden", format!("{peer} may not abort"));
                reply(&mut connection, &Reply::error(None, &e), &peer).await;
                return;
            }
            let mut sent = None;
            let answer = match read_abort_line(&mut connection).await {
                Err(e) => Reply::error(None, &e),
                Ok(line) => match protocol::parse(&line) {
                    (id, Ok(Request::Abort { reason })) => {
                        match requests::send_abort(&shared, &reason, &peer) {
                            Ok(fields) => {
                                sent = Some(reason);
                                Reply::ok(id.as_ref(), fields)
                            }
                            Err(e) => Reply::error(id.as_ref(), &e),
                        }
                    }
                    (id, Ok(other)) => Reply::error(
                        id.as_ref(),
                        &ProtocolError::new(
                            "abort_only",
                            format!(
                                "the abort socket takes `abort` only, not `{}`",
                                other.name()
                            ),
                        ),
                    ),
                    (id, Err(e)) => Reply::error(id.as_ref(), &e),
                },
            };
            // The reply first: the abort has landed; its record with the
            // peer follows, through the journal's one writer.
            reply(&mut connection, &answer, &peer).await;
            drop(connection);
            if let Some(reason) = sent {
                requests::journal_abort(&shared, &peer, &reason).await;
            }
        });
        order.push_back(task);
    }
    tasks.shutdown().await;
}

/// The abort socket's one line within [`ABORT_READ_TIMEOUT`], at most
/// [`ABORT_LINE_BYTES`]; end of stream ends the line.
async fn read_abort_line(connection: &mut Connection) -> Result<Vec<u8>, ProtocolError> {
    let read = async {
        match connection.next().await {
            Some(Incoming::Line(line)) => Ok(line.into_bytes()),
            // Not UTF-8 is not JSON: the parse says so.
            Some(Incoming::NotUtf8) => Ok(NOT_UTF8.to_vec()),
            Some(Incoming::TooLong) => Err(ProtocolError::new(
                "line_too_long",
                format!("an abort line is at most {ABORT_LINE_BYTES} bytes"),
            )),
            None => Ok(Vec::new()),
        }
    };
    tokio::time::timeout(ABORT_READ_TIMEOUT, read)
        .await
        .unwrap_or_else(|_| {
            Err(ProtocolError::new(
                "idle",
                format!("no abort line within {} ms", ABORT_READ_TIMEOUT.as_millis()),
            ))
        })
}

/// What stands for a line that is not UTF-8 when it is parsed: a byte no
/// JSON text holds, so the parse refuses it as `bad_json`, as it refuses
/// the line itself.
const NOT_UTF8: &[u8] = b"\xff";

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

async fn refuse(stream: UnixStream, e: ProtocolError) {
    let mut connection = Connection::new(stream, MAX_LINE_BYTES, AtEof::Drop);
    // A refused peer that cannot take the refusal is gone already.
    let _ = connection
        .send(&Reply::error(None, &e), REPLY_WRITE_TIMEOUT)
        .await;
}

/// A reply, within [`REPLY_WRITE_TIMEOUT`]; false when the client is to be
/// dropped.
async fn reply(connection: &mut Connection, value: &Reply, peer: &str) -> bool {
    match connection.send(value, REPLY_WRITE_TIMEOUT).await {
        Ok(()) => true,
        Err(SendError::Io(_)) => false,
        Err(SendError::TimedOut(_)) => {
            tracing::warn!(
                "dropped a client ({peer}): it took no reply for {} s",
                REPLY_WRITE_TIMEOUT.as_secs()
            );
            false
        }
    }
}

/// One client: requests in, one reply each, until it goes, idles, sends a
/// line too long, or the daemon shuts down.
async fn client(
    stream: UnixStream,
    peer: String,
    role: Role,
    idle: Duration,
    shared: &Shared,
    main_loop: mpsc::Sender<LoopRequest>,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut connection = Connection::new(stream, MAX_LINE_BYTES, AtEof::Drop);
    // Only whole requests count as activity: a byte now and then keeps
    // no client alive.
    let mut deadline = tokio::time::Instant::now() + idle;
    loop {
        let read = tokio::select! {
            r = tokio::time::timeout_at(deadline, connection.next()) => r,
            () = stopped(&mut shutdown) => {
                let e = ProtocolError::new("shutting_down", "the daemon is shutting down");
                reply(&mut connection, &Reply::error(None, &e), &peer).await;
                return;
            }
        };
        let line = match read {
            Err(_) => {
                let e = ProtocolError::new("idle", format!("no request for {} s", idle.as_secs()));
                reply(&mut connection, &Reply::error(None, &e), &peer).await;
                return;
            }
            Ok(None) => return,
            Ok(Some(Incoming::TooLong)) => {
                tracing::warn!("dropped a client ({peer}): a line over {MAX_LINE_BYTES} bytes");
                let too_long = ProtocolError::new(
                    "line_too_long",
                    format!("a request line is at most {MAX_LINE_BYTES} bytes"),
                );
                reply(&mut connection, &Reply::error(None, &too_long), &peer).await;
                return;
            }
            Ok(Some(Incoming::NotUtf8)) => NOT_UTF8.to_vec(),
            Ok(Some(Incoming::Line(line))) => line.into_bytes(),
        };
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        deadline = tokio::time::Instant::now() + idle;
        let (id, parsed) = protocol::parse(&line);
        let answer = match parsed {
            Err(e) => Reply::error(id.as_ref(), &e),
            Ok(request) if request.role() > role => {
                tracing::warn!("refused `{}` from {peer}: observe only", request.name());
                Reply::error(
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
                let ok = Reply::ok(id.as_ref(), Answer::Watching { watching: true });
                if reply(&mut connection, &ok, &peer).await {
                    watch_stream(connection, shared, shutdown).await;
                }
                return;
            }
            Ok(request) => {
                tracing::info!("{} from {peer}", request.name());
                match handle(request, shared, &main_loop, &peer).await {
                    Ok(fields) => Reply::ok(id.as_ref(), fields),
                    Err(e) => Reply::error(id.as_ref(), &e),
                }
            }
        };
        if !reply(&mut connection, &answer, &peer).await {
            return;
        }
    }
}

/// Streams events to a watcher until it goes, falls behind, or the daemon
/// shuts down. The socket is read meanwhile: a watcher that hangs up is
/// let go at once, even while no event is written.
async fn watch_stream(
    mut connection: Connection,
    shared: &Shared,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut events = shared.watchers.subscribe();
    loop {
        let message = tokio::select! {
            got = events.recv() => match got {
                Ok(event) => Reply::event(event),
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    let marker = Reply::dropped(format!("too slow: {n} events missed"));
                    // The watcher is dropped either way; the marker is a courtesy.
                    let _ = connection.send(&marker, WATCH_WRITE_TIMEOUT).await;
                    return;
                }
                Err(broadcast::error::RecvError::Closed) => return,
            },
            // A watcher only listens: what it sends is ignored, and its
            // hang-up (end of stream) or a broken socket ends the watch.
            r = connection.next() => match r {
                None => return,
                Some(_) => continue,
            },
            () = stopped(&mut shutdown) => {
                let marker = Reply::dropped("the daemon is shutting down");
                // The watcher is dropped either way; the marker is a courtesy.
                let _ = connection.send(&marker, WATCH_WRITE_TIMEOUT).await;
                return;
            }
        };
        match connection.send(&message, WATCH_WRITE_TIMEOUT).await {
            Ok(()) => {}
            Err(SendError::Io(_)) => return,
            Err(SendError::TimedOut(_)) => {
                let marker = Reply::dropped("too slow: an event waited over 1 s");
                // The watcher is dropped either way; the marker is a courtesy.
                let _ = connection.send(&marker, Duration::from_millis(100)).await;
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_abort_cap_leaves_the_reserve_below_the_descriptor_limit() {
        let d = config::DaemonSettings::default();
        // systemd's default soft limit: what the flood test runs under.
        let at_1024 = abort_connection_cap(Some(1024), &d);
        let others = d.max_clients + OPERATOR_RESERVE + REFUSALS_IN_FLIGHT + d.live_max_clients;
        assert_eq!(at_1024 as u64, 1024 - FD_RESERVE - others as u64);
        // The unit's LimitNOFILE=4096.
        assert_eq!(
            abort_connection_cap(Some(4096), &d) as u64,
            4096 - FD_RESERVE - others as u64
        );
        assert_eq!(abort_connection_cap(Some(100), &d), ABORT_CONNECTIONS_MIN);
        assert_eq!(abort_connection_cap(None, &d), ABORT_CONNECTIONS_MAX);
        assert_eq!(
            abort_connection_cap(Some(1 << 40), &d),
            ABORT_CONNECTIONS_MAX
        );
    }

    #[tokio::test]
    async fn a_socket_directory_the_daemon_makes_is_0750() {
        let dir = tempfile::tempdir().unwrap();
        let socket = dir.path().join("run/mavlaunch/control.sock");
        let _listener = bind(&socket).await.unwrap();
        for made in [dir.path().join("run"), dir.path().join("run/mavlaunch")] {
            let mode = std::fs::metadata(&made).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o750, "{}", made.display());
        }
        let mode = std::fs::metadata(&socket).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o660);
    }
}
