//! The carrier daemon: the operator socket and its protocol, the core that
//! runs one mission at a time, recovery from the last run's journal, the
//! main loop, and the service manager's notifications.
//!
//! Tasks: the socket's acceptor and one task per client (`listener`,
//! `requests`); the main loop (`service::run`), which owns the `Core`
//! (the devices between missions) and starts each mission's supervisor as
//! a task. Clients never wait on the supervisor: aborts go straight to the
//! running mission's abort channel, watchers read a broadcast that drops
//! whoever falls behind.

pub mod connection;
pub mod core;
pub mod listener;
pub mod notify;
pub mod peer;
pub mod protocol;
pub mod record;
pub mod recovery;
pub mod release;
pub mod reply;
pub mod requests;
pub mod retention;
pub mod service;

pub use core::{Core, DamagedJournal, Phase, Shared};
pub use listener::{AccessPolicy, DaemonError, abort_socket_beside, bind};
pub use recovery::recover_last_run;
pub use service::{Options, run};
