//! Running as a long-lived service: what the daemon needs from its service
//! manager (readiness, status, watchdog) lives here.

pub mod notify;
