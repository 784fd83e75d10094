//! The live view (`run --live ADDR`, `daemon --live ADDR`): every channel
//! of `run.mcap` streamed over the Foxglove WebSocket protocol
//! (subprotocol `foxglove.sdk.v1`) while the run goes on.
//!
//! The accept loop is ours, so that what a viewer may cost is bounded:
//! - at most `[daemon] live_max_clients` viewers at once; a newcomer
//!   beyond them is refused with HTTP 503 before anything is sent to it;
//! - each viewer's messages wait in a queue of at most
//!   `[daemon] live_queue_bytes`: a slow reader loses the oldest ones
//!   (counted, and told so in a status message), one that takes nothing
//!   for [`SEND_TIMEOUT`] is cut off, and a viewer's queue goes with it;
//! - a loopback peer is judged by its user as on the operator socket (the
//!   owner of its socket, from `/proc/self/net/tcp{,6}`: the daemon's own
//!   user, `operate_uids`, `observe_uids`); anyone else must pass the
//!   token (`ws://HOST:PORT/?token=...`) the daemon writes beside its
//!   socket, readable by the service's group.
//!
//! Read-only: no capability is offered, and of what a viewer sends only
//! subscribe and unsubscribe are read. It binds loopback unless the
//! carrier's `[daemon] live_hosts` names the address. Foxglove's SDK
//! encodes every message (its protocol types: server info, advertise,
//! unadvertise, message data, status) and delivers the recording's
//! messages to each viewer through its context's sink interface (as its
//! own server does); tokio-tungstenite speaks WebSocket. Messages are
//! logged from the recording thread, never from the supervisor.

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;

use foxglove::Context;
use foxglove::websocket::ws_protocol::server::{MessageData, ServerInfo, Status};
use foxglove::websocket::ws_protocol::{BinaryMessage as _, JsonMessage};
use futures::{SinkExt as _, StreamExt as _};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, watch};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};

mod peer;
mod viewer;

use peer::loopback_peer_uid;
use viewer::{Out, Viewer};

/// The one subprotocol served: channel advertisements carry their schema.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";
/// How long a viewer may take to accept one message before it is cut off.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(5);
/// How long the WebSocket handshake may take.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);
/// How often a viewer losing messages is told so.
const DROP_NOTE_PERIOD: Duration = Duration::from_secs(2);

/// Why the live view cannot start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error(
        "--live {0}: only loopback, or an address the carrier's [daemon] live_hosts allows, may serve the live view"
    )]
    NotAllowed(SocketAddr),
    #[error("--live {addr}: {}", crate::resources::describe_io(.source))]
    Bind {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
}

/// Who may view, and what a viewer may cost.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// Addresses it may bind besides loopback.
    pub live_hosts: Vec<IpAddr>,
    pub max_clients: usize,
    pub queue_bytes: usize,
    /// Users whose loopback connections need no token.
    pub uids: Vec<u32>,
    /// What any other viewer passes as `?token=`.
    pub token: String,
}

impl LiveOptions {
    /// The carrier's `[daemon]` rules: this process's user and the
    /// operate and observe users need no token; a fresh random one
    /// otherwise.
    ///
    /// # Errors
    /// When no randomness can be read for the token.
    pub fn from_carrier(daemon: &crate::config::DaemonSettings) -> std::io::Result<Self> {
        let mut uids = vec![rustix::process::getuid().as_raw()];
        uids.extend(&daemon.operate.uids);
        uids.extend(&daemon.observe.uids);
        Ok(Self {
            live_hosts: daemon.live_hosts.clone(),
            max_clients: daemon.live_max_clients,
            queue_bytes: daemon.live_queue_bytes,
            uids,
            token: random_token()?,
        })
    }
}

/// 128 random bits in hex, from the kernel's generator.
fn random_token() -> std::io::Result<String> {
    use std::io::Read as _;
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// What the live view has done, for its logs and tests.
#[derive(Debug, Default)]
struct Counters {
    refused_full: std::sync::atomic::AtomicU64,
    refused_peer: std::sync::atomic::AtomicU64,
    dropped: std::sync::atomic::AtomicU64,
}

/// The running server and the context the recordings log into.
pub struct Live {
    context: Arc<Context>,
    port: u16,
    stop: watch::Sender<bool>,
    counters: Arc<Counters>,
}

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Live").field("port", &self.port).finish()
    }
}

/// Whether `ip` may serve the live view.
pub fn allowed(ip: IpAddr, live_hosts: &[IpAddr]) -> bool {
    ip.is_loopback() || live_hosts.contains(&ip)
}

impl Live {
    /// Starts the server on `addr` (port 0: any) in the current runtime.
    ///
    /// # Errors
    /// The address is not allowed, or cannot be bound.
    pub async fn start(addr: SocketAddr, options: LiveOptions) -> Result<Self, LiveError> {
        if !allowed(addr.ip(), &options.live_hosts) {
            return Err(LiveError::NotAllowed(addr));
        }
        let listener = TcpListener::bind(addr)
            .await
            .map_err(|source| LiveError::Bind { addr, source })?;
        let port = listener
            .local_addr()
            .map_err(|source| LiveError::Bind { addr, source })?
            .port();
        let context = Context::new();
        let (stop, stopped) = watch::channel(false);
        let counters = Arc::new(Counters::default());
        tokio::spawn(serve(
            listener,
            Arc::downgrade(&context),
            Arc::new(options),
            stopped,
            counters.clone(),
        ));
        Ok(Self {
            context,
            port,
            stop,
            counters,
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The context recordings log into, so that their channels stream.
    pub fn context(&self) -> Arc<Context> {
        self.context.clone()
    }

    /// Messages dropped so far for viewers too slow to take them.
    pub fn dropped(&self) -> u64 {
        self.counters
            .dropped
            .load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        // Viewers are let go at once.
        self.stop.send_replace(true);
    }
}

async fn serve(
    listener: TcpListener,
    context: std::sync::Weak<Context>,
    options: Arc<LiveOptions>,
    mut stopped: watch::Receiver<bool>,
    counters: Arc<Counters>,
) {
    let slots = Arc::new(Semaphore::new(options.max_clients));
    let mut viewers = tokio::task::JoinSet::new();
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = stopped.wait_for(|s| *s) => break,
            Some(_) = viewers.join_next(), if !viewers.is_empty() => continue,
        };
        let (stream, peer) = match accepted {
            Ok(a) => a,
            Err(e) => {
                tracing::warn!(
                    "live view: accepting: {}",
                    crate::resources::describe_io(&e)
                );
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let permit = slots.clone().try_acquire_owned().ok();
        let (context, options, counters, stopped) = (
            context.clone(),
            options.clone(),
            counters.clone(),
            stopped.clone(),
        );
        viewers.spawn(async move {
            viewer(stream, peer, permit, context, &options, &counters, stopped).await;
        });
    }
    viewers.shutdown().await;
}

/// How a connection is judged before its handshake.
enum Admission {
    Admit,
    /// Only with the token.
    TokenNeeded,
    Full,
}

/// One viewer: judged, handshaken, then fed until it goes.
async fn viewer(
    stream: TcpStream,
    peer: SocketAddr,
    permit: Option<tokio::sync::OwnedSemaphorePermit>,
    context: std::sync::Weak<Context>,
    options: &LiveOptions,
    counters: &Counters,
    mut stopped: watch::Receiver<bool>,
) {
    use std::sync::atomic::Ordering::Relaxed;
    let admission = match (&permit, stream.local_addr()) {
        (None, _) => Admission::Full,
        (Some(_), Ok(local)) if peer.ip().is_loopback() => match loopback_peer_uid(peer, local) {
            Some(uid) if options.uids.contains(&uid) => Admission::Admit,
            _ => Admission::TokenNeeded,
        },
        (Some(_), _) => Admission::TokenNeeded,
    };
    let max = options.max_clients;
    let token = options.token.clone();
    let callback = move |request: &Request, mut response: Response| {
        let refuse = |status: StatusCode, why: String| {
            let mut r = ErrorResponse::new(Some(why));
            *r.status_mut() = status;
            r
        };
        if matches!(admission, Admission::Full) {
            return Err(refuse(
                StatusCode::SERVICE_UNAVAILABLE,
                format!("the live view serves {max} viewers at once ([daemon] live_max_clients)"),
            ));
        }
        let offered = request
            .headers()
            .get_all("sec-websocket-protocol")
            .iter()
            .filter_map(|h| h.to_str().ok())
            .flat_map(|h| h.split(','))
            .any(|p| p.trim() == SUBPROTOCOL);
        if !offered {
            return Err(refuse(
                StatusCode::BAD_REQUEST,
                format!("the live view speaks the {SUBPROTOCOL} subprotocol only"),
            ));
        }
        if matches!(admission, Admission::TokenNeeded) {
            let passed = request
                .uri()
                .query()
                .unwrap_or("")
                .split('&')
                .filter_map(|kv| kv.strip_prefix("token="))
                .any(|t| t == token);
            if !passed {
                return Err(refuse(
                    StatusCode::FORBIDDEN,
                    "this viewer's user may not view without the token (?token=...)".to_owned(),
                ));
            }
        }
        response.headers_mut().insert(
            "sec-websocket-protocol",
            HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(response)
    };
    let handshake = tokio::time::timeout(
        HANDSHAKE_TIMEOUT,
        tokio_tungstenite::accept_hdr_async(stream, callback),
    )
    .await;
    let ws = match handshake {
        Ok(Ok(ws)) => ws,
        Ok(Err(e)) => {
            if permit.is_none() {
                counters.refused_full.fetch_add(1, Relaxed);
                tracing::debug!("live view: refused {peer}: {max} viewers already");
            } else {
                counters.refused_peer.fetch_add(1, Relaxed);
                tracing::info!("live view: refused {peer}: {e}");
            }
            return;
        }
        Err(_) => {
            tracing::debug!("live view: {peer}: no handshake within {HANDSHAKE_TIMEOUT:?}");
            return;
        }
    };
    let Some(ctx) = context.upgrade() else {
        return;
    };
    let client = Arc::new(Viewer::new(options.queue_bytes));
    let (mut write, mut read) = ws.split();
    let info = JsonMessage::to_string(&ServerInfo::new("mavlaunch"));
    if write.send(Message::Text(info.into())).await.is_err() {
        return;
    }
    ctx.add_sink(client.clone());
    tracing::info!("live view: {peer} connected");
    let mut last_note: Option<tokio::time::Instant> = None;
    let mut told_dropped = 0u64;
    loop {
        let next = client.next();
        let out = tokio::select! {
            out = next => out,
            got = read.next() => match got {
                Some(Ok(message)) => {
                    client.read(&ctx, &message);
                    continue;
                }
                // Gone, or broken.
                _ => break,
            },
            _ = stopped.wait_for(|s| *s) => break,
        };
        let Some(out) = out else {
            break;
        };
        let message = match out {
            Out::Text(text) => Message::Text(text),
            Out::Data {
                subscription,
                log_time,
                payload,
            } => Message::Binary(
                MessageData::new(subscription, log_time, payload.as_slice())
                    .to_bytes()
                    .into(),
            ),
        };
        match tokio::time::timeout(SEND_TIMEOUT, write.send(message)).await {
            Ok(Ok(())) => {}
            Ok(Err(_)) => break,
            Err(_) => {
                tracing::warn!(
                    "live view: cut off {peer}: it took no message for {SEND_TIMEOUT:?}"
                );
                break;
            }
        }
        let dropped = client.dropped();
        if dropped > told_dropped && last_note.is_none_or(|t| t.elapsed() >= DROP_NOTE_PERIOD) {
            counters.dropped.fetch_add(dropped - told_dropped, Relaxed);
            told_dropped = dropped;
            last_note = Some(tokio::time::Instant::now());
            client.note(Status::warning(format!(
                "this viewer reads too slowly: {dropped} messages dropped so far (the oldest first)"
            )));
        }
    }
    ctx.remove_sink(client.sink_id);
    counters
        .dropped
        .fetch_add(client.dropped().saturating_sub(told_dropped), Relaxed);
    tracing::info!(
        "live view: {peer} left ({} messages dropped for it)",
        client.dropped()
    );
    // Its queue goes back to the system, not only to the allocator.
    drop(client);
    drop((write, read));
    crate::resources::return_free_memory();
    drop(permit);
}
#[cfg(test)]
mod tests;
