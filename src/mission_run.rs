//! The one place a mission is put together and run, for `run`, `replay`
//! and the daemon alike: the supervisor's context over the devices (wrapped
//! for the replay record when the run's files are known), its abort line,
//! its gates, its products and its recording in the run folder; then the
//! supervisor run to its end, timed, and the run's summary.
//!
//! Who calls it decides only what differs between them: where the devices
//! come from (started for one run, kept by the daemon, or served from a
//! record), who confirms the gates, and what else hears the events.

use std::sync::Arc;

use serde_json::Value;
use tokio::sync::{mpsc, watch};

use mavlaunch_hal::device::Devices;

use crate::config::{Carrier, Mission};
use crate::replay::{Capture, ReplayRecorder, RunSource};
use crate::run_folder::{self, RunFolder};
use crate::supervisor::context::{Control, Ctx, Status};
use crate::supervisor::events::{EventKind, Recorder};
use crate::supervisor::poll_time::{PollTime, PollTimed};
use crate::supervisor::{AbortLine, Outcome, run_mission};

/// Who passes the mission's gates.
pub enum Gates {
    /// They pass on their own, each pass recorded (a simulated carrier run
    /// without an operator).
    Themselves,
    /// An operator confirms each, down this channel (the daemon; a replay
    /// of a daemon's run, confirming as the record says).
    Operator(mpsc::UnboundedReceiver<Control>),
}

/// What a mission is made of, besides its devices and its folder.
pub struct Setup {
    pub carrier: Arc<Carrier>,
    pub mission: Arc<Mission>,
    pub seed: u64,
    pub gates: Gates,
    /// The files the run was started from: with them the run has its
    /// replay record (`replay.mlr`); without, the summary says there is
    /// none.
    pub source: Option<RunSource>,
    /// Where the record attaches when the devices are already wrapped for
    /// replay records (the daemon's, wrapped once); `None`: they are
    /// wrapped for this run.
    pub capture: Option<Capture>,
    /// Who started the run, as the operator's request (`start <file> from
    /// <peer>`): the run's first event.
    pub started_by: Option<String>,
}

/// A mission ready to run: its context, the status it shows and the line
/// its aborts come down.
pub struct Prepared {
    pub ctx: Ctx,
    pub status: watch::Receiver<Status>,
    pub abort_line: AbortLine,
    aborts: mpsc::UnboundedReceiver<String>,
    replay: Result<ReplayRecorder, NoReplayRecord>,
}

/// Puts the mission together over `devices` in `folder`, its events into
/// `recorder` (the folder's, with whatever other sinks the caller added).
/// The devices are wrapped for the replay record on the run clock's zero.
pub fn prepare(devices: Devices, folder: &RunFolder, recorder: Recorder, setup: Setup) -> Prepared {
    let Setup {
        carrier,
        mission,
        seed,
        gates,
        source,
        capture,
        started_by,
    } = setup;
    let (replay, devices) = match (source, capture) {
        (None, _) => (Err(NoReplayRecord::NoSource), devices),
        (Some(source), Some(capture)) => {
            let r = ReplayRecorder::attach(
                &capture,
                folder.dir(),
                folder.start(),
                source,
                seed,
                &devices,
            );
            (r.map_err(record_failed), devices)
        }
        (Some(source), None) => {
            match ReplayRecorder::start(folder.dir(), folder.start(), source, seed, devices) {
                Ok((r, d)) => (Ok(r), d),
                Err((e, d)) => (Err(record_failed(e)), d),
            }
        }
    };
    let (abort_line, aborts) = AbortLine::channel(devices.arm.stop_line().into_iter().collect());
    let (control, themselves) = match gates {
        Gates::Themselves => (mpsc::unbounded_channel().1, true),
        Gates::Operator(control) => (control, false),
    };
    let (ctx, status) = Ctx::new(devices, carrier, mission, recorder, control, seed);
    let ctx = if themselves {
        ctx.confirming_itself()
    } else {
        ctx
    };
    let mut ctx = ctx.with_products(folder.sink()).with_tape(folder.tape());
    if let Some(request) = started_by {
        ctx.record(EventKind::Operator { request });
    }
    Prepared {
        ctx,
        status,
        abort_line,
        aborts,
        replay,
    }
}

/// Why a run has no replay record (`replay.mlr`), for its summary.
#[derive(Debug, thiserror::Error)]
enum NoReplayRecord {
    #[error("no replay record: the run's files were not given")]
    NoSource,
    #[error("{0}")]
    Failed(std::io::Error),
    #[error("closed")]
    Closed,
}

/// A replay record that could not start: said once, kept for the summary.
fn record_failed(e: std::io::Error) -> NoReplayRecord {
    tracing::error!("the replay record: {e}");
    NoReplayRecord::Failed(e)
}

impl Prepared {
    /// Runs the supervisor to its end and records the run's closing note.
    pub async fn run(self) -> Ran {
        let Prepared {
            mut ctx,
            aborts,
            replay,
            ..
        } = self;
        // The supervisor loop's own time: its polls, not the computations
        // it hands to blocking threads nor the tasks and threads it feeds.
        let (outcome, supervisor) = PollTimed::new(run_mission(&mut ctx, aborts)).await;
        tracing::info!(
            poll_cpu_s = supervisor.poll_cpu_s.map(|s| format!("{s:.4}")),
            poll_wall_s = format!("{:.4}", supervisor.poll_wall_s),
            polls = supervisor.polls,
            "the supervisor loop's polls"
        );
        ctx.record(EventKind::Note {
            message: "run ended".into(),
            data: serde_json::json!({ "exit_code": outcome.exit_code }),
        });
        Ran {
            ctx,
            outcome,
            supervisor,
            replay,
        }
    }
}

/// A mission run to its end.
pub struct Ran {
    /// The supervisor's context: the devices, and the recorder with the
    /// run's events.
    pub ctx: Ctx,
    pub outcome: Outcome,
    /// The supervisor loop's own time.
    pub supervisor: PollTime,
    replay: Result<ReplayRecorder, NoReplayRecord>,
}

impl Ran {
    /// Closes the replay record (once everything queued is written) and
    /// gives the run's `summary.json`: the outcome, the events' tally, the
    /// supervisor loop's time and what the replay record holds.
    pub fn summary(&mut self) -> Value {
        let mut summary = run_folder::summary(
            &self.ctx.mission.name,
            &self.ctx.carrier.name,
            self.ctx.seed,
            &self.outcome,
            self.ctx.recorder.events(),
            self.ctx.recorder.write_error(),
        );
        let replay = match std::mem::replace(&mut self.replay, Err(NoReplayRecord::Closed)) {
            Ok(r) => r.finish(),
            Err(e) => serde_json::json!({ "file": null, "error": e.to_string() }),
        };
        if let Some(o) = summary.as_object_mut() {
            o.insert("supervisor".into(), serde_json::json!(self.supervisor));
            o.insert("replay".into(), replay);
        }
        summary
    }
}
