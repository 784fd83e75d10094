//! The service manager's notification protocol (`sd_notify`), in safe Rust.
//!
//! A unit of `Type=notify` is started with `NOTIFY_SOCKET` in its
//! environment: the path of a Unix datagram socket, or an abstract socket
//! name when it starts with `@`. The service sends newline-separated
//! `KEY=value` assignments to it, one datagram per message: `READY=1` once
//! it serves, `STATUS=…` for `systemctl status`, `WATCHDOG=1` as its
//! heartbeat, `STOPPING=1` when it begins to shut down.
//!
//! Without `NOTIFY_SOCKET` there is no service manager to tell:
//! [`Notifier::from_env`] returns `Ok(None)` and the daemon runs the same.
//! Sending never panics; failures come back as [`NotifyError`] for the
//! caller to log.
//!
//! The assignments themselves are spelled by the `sd-notify` crate
//! ([`NotifyState`]). Three parts stay here because the crate does not cover
//! them:
//! - the socket: `sd_notify::notify` connects with a path only, so an
//!   abstract `NOTIFY_SOCKET` (`@name`) is not reached; it reads the address
//!   from the environment on every call, so a notifier cannot be aimed at a
//!   given socket; and it reports failures as a bare `io::Error` without the
//!   address or the message;
//! - the datagram: the crate ends every assignment with a newline, ours
//!   separates them, as `sd_notify(3)` callers do;
//! - the watchdog interval: `sd_notify::watchdog_enabled` returns a zero
//!   interval for `WATCHDOG_USEC=0` (a zero timer period) and treats a
//!   malformed `WATCHDOG_PID` as ours; [`parse_watchdog`] returns `None` for
//!   both.

use std::ffi::OsStr;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::Path;
use std::time::Duration;

use sd_notify::NotifyState;

/// The environment variable naming the notification socket.
pub const NOTIFY_SOCKET: &str = "NOTIFY_SOCKET";
/// The watchdog interval in microseconds, set when the unit has `WatchdogSec=`.
pub const WATCHDOG_USEC: &str = "WATCHDOG_USEC";
/// The process the watchdog interval is meant for, when set.
pub const WATCHDOG_PID: &str = "WATCHDOG_PID";

/// Why a notification could not be set up or sent.
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// `NOTIFY_SOCKET` is empty.
    #[error("the notification socket address is empty")]
    EmptyAddress,
    /// `NOTIFY_SOCKET` is neither an absolute path nor `@name`.
    #[error("unsupported notification socket address {0:?} (expected an absolute path or @name)")]
    UnsupportedAddress(String),
    /// The address is well-formed but the socket layer rejects it (too long).
    #[error("invalid notification socket address {address:?}: {source}")]
    InvalidAddress {
        /// The address as given.
        address: String,
        /// What the socket layer said.
        #[source]
        source: std::io::Error,
    },
    /// The local datagram socket could not be created.
    #[error("cannot create a datagram socket: {0}")]
    Socket(#[source] std::io::Error),
    /// The datagram could not be sent (no listener, permission, …).
    #[error("cannot send {message:?} to the service manager at {address:?}: {source}")]
    Send {
        /// The first line of the message.
        message: String,
        /// The socket address.
        address: String,
        /// What the socket layer said.
        #[source]
        source: std::io::Error,
    },
    /// Only part of the datagram was sent.
    #[error("sent {sent} of {len} bytes to the service manager at {address:?}")]
    Short {
        /// Bytes sent.
        sent: usize,
        /// Bytes in the message.
        len: usize,
        /// The socket address.
        address: String,
    },
}

/// A handle on the service manager's notification socket.
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
    addr: SocketAddr,
    /// The address as given, for error messages.
    address: String,
}

impl Notifier {
    /// The notifier named by `NOTIFY_SOCKET`; `Ok(None)` when it is unset
    /// (not started by a service manager, or not as `Type=notify`).
    ///
    /// # Errors
    /// When `NOTIFY_SOCKET` is set but unusable (see [`Notifier::new`]).
    pub fn from_env() -> Result<Option<Self>, NotifyError> {
        std::env::var_os(NOTIFY_SOCKET)
            .map(|addr| Self::new(&addr))
            .transpose()
    }

    /// A notifier sending to `address`: an absolute socket path, or `@name`
    /// for the abstract socket `name`.
    ///
    /// # Errors
    /// An empty, relative or over-long address, or no datagram socket.
    pub fn new(address: impl AsRef<OsStr>) -> Result<Self, NotifyError> {
        let raw = address.as_ref();
        let bytes = raw.as_bytes();
        let shown = raw.to_string_lossy().into_owned();
        let addr = match bytes.first() {
            None => return Err(NotifyError::EmptyAddress),
            Some(b'@') => SocketAddr::from_abstract_name(&bytes[1..]),
            Some(b'/') => SocketAddr::from_pathname(Path::new(raw)),
            Some(_) => return Err(NotifyError::UnsupportedAddress(shown)),
        }
        .map_err(|source| NotifyError::InvalidAddress {
            address: shown.clone(),
            source,
        })?;
        let socket = UnixDatagram::unbound().map_err(NotifyError::Socket)?;
        Ok(Self {
            socket,
            addr,
            address: shown,
        })
    }

    /// The address this notifier sends to, as given.
    #[must_use]
    pub fn address(&self) -> &str {
        &self.address
    }

    /// Sends a raw message: newline-separated `KEY=value` assignments.
    ///
    /// # Errors
    /// When the datagram cannot be sent whole.
    pub fn send(&self, message: &str) -> Result<(), NotifyError> {
        let sent = self
            .socket
            .send_to_addr(message.as_bytes(), &self.addr)
            .map_err(|source| NotifyError::Send {
                message: message.lines().next().unwrap_or_default().to_owned(),
                address: self.address.clone(),
                source,
            })?;
        if sent == message.len() {
            Ok(())
        } else {
            Err(NotifyError::Short {
                sent,
                len: message.len(),
                address: self.address.clone(),
            })
        }
    }

    /// Sends `states` as one datagram, one assignment a line.
    ///
    /// # Errors
    /// As [`Notifier::send`].
    pub fn send_states(&self, states: &[NotifyState<'_>]) -> Result<(), NotifyError> {
        let lines: Vec<String> = states.iter().map(ToString::to_string).collect();
        self.send(&lines.join("\n"))
    }

    /// `READY=1`: start-up is complete; the service manager now reports the
    /// unit active.
    ///
    /// # Errors
    /// As [`Notifier::send`].
    pub fn ready(&self) -> Result<(), NotifyError> {
        self.send_states(&[NotifyState::Ready])
    }

    /// `READY=1` with a status line, in one datagram.
    ///
    /// # Errors
    /// As [`Notifier::send`].
    pub fn ready_with_status(&self, status: &str) -> Result<(), NotifyError> {
        let status = one_line(status);
        self.send_states(&[NotifyState::Ready, NotifyState::Status(&status)])
    }

    /// `STATUS=…`: a one-line status shown by `systemctl status`. Line breaks
    /// and NULs in `status` become spaces, so it cannot smuggle in other
    /// assignments.
    ///
    /// # Errors
    /// As [`Notifier::send`].
    pub fn status(&self, status: &str) -> Result<(), NotifyError> {
        self.send_states(&[NotifyState::Status(&one_line(status))])
    }

    /// `WATCHDOG=1`: the heartbeat; send it at least every half of
    /// [`watchdog_interval`].
    ///
    /// # Errors
    /// As [`Notifier::send`].
    pub fn watchdog(&self) -> Result<(), NotifyError> {
        self.send_states(&[NotifyState::Watchdog])
    }

    /// `STOPPING=1`: shutdown has begun (the abort ladder runs).
    ///
    /// # Errors
    /// As [`Notifier::send`].
    pub fn stopping(&self) -> Result<(), NotifyError> {
        self.send_states(&[NotifyState::Stopping])
    }

    /// `EXTEND_TIMEOUT_USEC=…`: asks for `by` more time in the current
    /// start-up or stop phase (e.g. a slow abort ladder), whatever the
    /// unit's timeout. The crate carries the value as a `u32` of
    /// microseconds, so `by` saturates at about 71 minutes.
    ///
    /// # Errors
    /// As [`Notifier::send`].
    pub fn extend_timeout(&self, by: Duration) -> Result<(), NotifyError> {
        let usec = u32::try_from(by.as_micros()).unwrap_or(u32::MAX);
        self.send_states(&[NotifyState::ExtendTimeoutUsec(usec)])
    }
}

/// `s` with line breaks and NULs replaced by spaces.
fn one_line(s: &str) -> String {
    s.replace(['\n', '\r', '\0'], " ")
}

/// The watchdog interval the service manager expects heartbeats within, from
/// `WATCHDOG_USEC`; `None` when unset, zero, malformed, or meant for another
/// process (`WATCHDOG_PID` set to a pid other than ours).
#[must_use]
pub fn watchdog_interval() -> Option<Duration> {
    parse_watchdog(
        std::env::var_os(WATCHDOG_USEC).as_deref(),
        std::env::var_os(WATCHDOG_PID).as_deref(),
        std::process::id(),
    )
}

/// [`watchdog_interval`] from explicit values of `WATCHDOG_USEC` and
/// `WATCHDOG_PID`, for a process whose pid is `our_pid`. Kept rather than
/// `sd_notify::watchdog_enabled`, which answers a zero interval for `0` and
/// ignores a malformed `WATCHDOG_PID`.
#[must_use]
pub fn parse_watchdog(usec: Option<&OsStr>, pid: Option<&OsStr>, our_pid: u32) -> Option<Duration> {
    if let Some(pid) = pid {
        let pid: u32 = pid.to_str()?.trim().parse().ok()?;
        if pid != our_pid {
            return None;
        }
    }
    let usec: u64 = usec?.to_str()?.trim().parse().ok()?;
    (usec > 0).then(|| Duration::from_micros(usec))
}

/// Whether this process runs under systemd: `JOURNAL_STREAM` (stdout or
/// stderr is connected to the journal) or `INVOCATION_ID` (started as a
/// unit) is set.
#[must_use]
pub fn under_systemd() -> bool {
    std::env::var_os("JOURNAL_STREAM").is_some() || std::env::var_os("INVOCATION_ID").is_some()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    /// A listening socket in a fresh directory, as the service manager's.
    fn listener() -> (tempfile::TempDir, std::path::PathBuf, UnixDatagram) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify.sock");
        let sock = UnixDatagram::bind(&path).unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        (dir, path, sock)
    }

    fn recv(sock: &UnixDatagram) -> String {
        let mut buf = [0u8; 4096];
        let n = sock.recv(&mut buf).unwrap();
        String::from_utf8(buf[..n].to_vec()).unwrap()
    }

    #[test]
    fn sends_each_message_as_one_datagram() {
        let (_dir, path, sock) = listener();
        let n = Notifier::new(&path).unwrap();
        assert_eq!(n.address(), path.to_str().unwrap());
        n.ready().unwrap();
        assert_eq!(recv(&sock), "READY=1");
        n.status("mapping the launch region").unwrap();
        assert_eq!(recv(&sock), "STATUS=mapping the launch region");
        n.watchdog().unwrap();
        assert_eq!(recv(&sock), "WATCHDOG=1");
        n.stopping().unwrap();
        assert_eq!(recv(&sock), "STOPPING=1");
        n.extend_timeout(Duration::from_secs(30)).unwrap();
        assert_eq!(recv(&sock), "EXTEND_TIMEOUT_USEC=30000000");
        n.ready_with_status("idle").unwrap();
        assert_eq!(recv(&sock), "READY=1\nSTATUS=idle");
        n.extend_timeout(Duration::from_secs(u64::MAX)).unwrap();
        assert_eq!(recv(&sock), format!("EXTEND_TIMEOUT_USEC={}", u32::MAX));
    }

    #[test]
    fn a_status_cannot_inject_assignments() {
        let (_dir, path, sock) = listener();
        let n = Notifier::new(&path).unwrap();
        n.status("a\nREADY=1\r\0b").unwrap();
        assert_eq!(recv(&sock), "STATUS=a READY=1  b");
    }

    #[test]
    fn abstract_socket_address() {
        let name = format!("mavlaunch-notify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let sock = UnixDatagram::bind_addr(&addr).unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let n = Notifier::new(format!("@{name}")).unwrap();
        n.ready().unwrap();
        assert_eq!(recv(&sock), "READY=1");
    }

    #[test]
    fn bad_addresses_are_errors() {
        assert!(matches!(Notifier::new(""), Err(NotifyError::EmptyAddress)));
        assert!(matches!(
            Notifier::new("relative/notify.sock"),
            Err(NotifyError::UnsupportedAddress(_))
        ));
        assert!(matches!(
            Notifier::new("vsock:2:1234"),
            Err(NotifyError::UnsupportedAddress(_))
        ));
        let long = format!("/{}", "x".repeat(200));
        assert!(matches!(
            Notifier::new(&long),
            Err(NotifyError::InvalidAddress { .. })
        ));
        let long_abstract = format!("@{}", "x".repeat(200));
        assert!(matches!(
            Notifier::new(&long_abstract),
            Err(NotifyError::InvalidAddress { .. })
        ));
    }

    #[test]
    fn sending_to_nobody_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let n = Notifier::new(dir.path().join("absent.sock")).unwrap();
        let err = n.ready().unwrap_err();
        assert!(matches!(err, NotifyError::Send { .. }), "{err}");
        assert!(err.to_string().contains("READY=1"), "{err}");
    }

    #[test]
    fn watchdog_interval_parsing() {
        let os = |s: &'static str| Some(OsStr::new(s));
        let me = 4242;
        assert_eq!(
            parse_watchdog(os("10000000"), None, me),
            Some(Duration::from_secs(10))
        );
        assert_eq!(
            parse_watchdog(os("500000"), os("4242"), me),
            Some(Duration::from_millis(500))
        );
        // Meant for another process (e.g. our parent's).
        assert_eq!(parse_watchdog(os("500000"), os("1"), me), None);
        assert_eq!(parse_watchdog(os("500000"), os("pid"), me), None);
        assert_eq!(parse_watchdog(None, None, me), None);
        assert_eq!(parse_watchdog(os("0"), None, me), None);
        assert_eq!(parse_watchdog(os("-5"), None, me), None);
        assert_eq!(parse_watchdog(os("ten"), None, me), None);
        assert_eq!(parse_watchdog(os(""), None, me), None);
    }

    /// Runs only as the child of [`from_env_reads_the_environment`], which
    /// sets the variables (the environment of this process is never changed).
    #[test]
    fn from_env_child() {
        if std::env::var_os("MAVLAUNCH_NOTIFY_TEST_CHILD").is_none() {
            return;
        }
        match std::env::var_os(NOTIFY_SOCKET) {
            Some(expected) => {
                let n = Notifier::from_env().unwrap().unwrap();
                assert_eq!(OsStr::new(n.address()), expected);
                n.ready().unwrap();
            }
            None => assert!(Notifier::from_env().unwrap().is_none()),
        }
        assert_eq!(watchdog_interval(), Some(Duration::from_secs(3)));
        assert!(under_systemd());
    }

    #[test]
    fn from_env_reads_the_environment() {
        let (_dir, path, sock) = listener();
        let child = |notify: Option<&Path>| {
            let mut c = Command::new(std::env::current_exe().unwrap());
            c.args(["--exact", "daemon::notify::tests::from_env_child"])
                .args(["--test-threads", "1"])
                .env("MAVLAUNCH_NOTIFY_TEST_CHILD", "1")
                .env(WATCHDOG_USEC, "3000000")
                .env_remove(WATCHDOG_PID)
                .env_remove("JOURNAL_STREAM")
                .env("INVOCATION_ID", "0123456789abcdef");
            match notify {
                Some(p) => c.env(NOTIFY_SOCKET, p),
                None => c.env_remove(NOTIFY_SOCKET),
            };
            c.output().unwrap()
        };
        for notify in [Some(path.as_path()), None] {
            let out = child(notify);
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "{stdout}");
            // The child test ran (and was not filtered out).
            assert!(stdout.contains("1 passed"), "{stdout}");
        }
        assert_eq!(recv(&sock), "READY=1");
    }
}
