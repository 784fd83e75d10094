//! Replay: a run's decisions re-run from what its devices answered.
//!
//! While a run goes, every call the supervisor makes to a device goes
//! through a recording wrapper of the device's trait (`capture`), which
//! writes the call, its arguments, its reply and its times, with the
//! camera's frames, the MAV's telemetry and its video, into
//! `replay.mlr` in the run folder (`record`: LZ4-compressed,
//! length-delimited, checksummed entries; bounded by a size cap).
//!
//! `mavlaunch replay RUN_DIR` (`run`) rebuilds the mission from the
//! files the run was started from (kept in the record's header), gives
//! the supervisor replay backends of the same traits (`serve`), which
//! answer each call from the record at its recorded time and answer
//! anything the run did not ask "replay diverged: …", runs it on a paused
//! tokio clock, and sets its events against `events.jsonl`: the same
//! transitions, steps, commands, custody and notes, and the same launch
//! pose as `summary.json`, or the first event that differs. What the
//! run's operator did (a daemon's start, its confirmations, an abort) is
//! played back where the supervisor takes it (`operator`).

mod calls;
mod capture;
mod operator;
pub mod record;
mod run;
mod serve;

pub use capture::{Capture, NAMED, ReplayRecorder, RunSource, capture};
pub use record::{REPLAY_FILE, RecordError, SourceFile};
pub use run::{
    Difference, Launch, Loaded, ReplayError, ReplayOptions, Replayed, apply_sets, comparable,
    configuration, first_difference, load, replay,
};
pub use serve::{Pace, Shared, devices};
