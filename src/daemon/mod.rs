//! The carrier daemon: the operator socket and its protocol, the core that
//! runs one mission at a time, and the service manager's notifications.

pub mod notify;
pub mod peer;
pub mod protocol;
pub mod server;
