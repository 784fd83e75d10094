//! One whole mission in this process, as `mavlaunch run` does it: the
//! carrier's devices started (the simulated carrier by default), the
//! supervisor run to its end with its gates confirming themselves, and the
//! run folder written. Tests call it as `run` does.

use std::path::Path;
use std::sync::Arc;

use tokio::sync::{mpsc, watch};

use crate::config::{Carrier, Mission};
use crate::devices::{self, StartError};
use crate::replay::{ReplayRecorder, RunSource};
use crate::ros2::Ros2Link;
use crate::run_folder::{self, Record, RunFolder, RunFolderError};
use crate::supervisor::context::{Ctx, Status};
use crate::supervisor::events::EventKind;
use crate::supervisor::poll_time::{PollTime, PollTimed};
use crate::supervisor::{AbortLine, Outcome, run_mission};

/// Why a run could not be made (a mission that aborts is an outcome, not
/// an error).
#[derive(Debug, thiserror::Error)]
pub enum LocalRunError {
    #[error("starting the carrier's devices: {0}")]
    Devices(#[from] StartError),
    #[error("the run folder: {0}")]
    Folder(#[from] RunFolderError),
    #[error(transparent)]
    Ros2(#[from] crate::ros2::Ros2Error),
}

/// Runs `mission` on `carrier` in `scene`, its files in `out`. `started`
/// gets the supervisor's status as it changes (for a progress display) and
/// the mission's abort line: an abort down it stops the arm at once and
/// runs the abort ladder; with the line dropped, no abort can come.
pub async fn run_local(
    carrier: Carrier,
    mission: Mission,
    scene: mavlaunch_hal::Scene,
    out: &Path,
    seed: u64,
    started_with: impl FnOnce(watch::Receiver<Status>, AbortLine),
) -> Result<Outcome, LocalRunError> {
    run_local_with(
        carrier,
        mission,
        scene,
        out,
        seed,
        Record::File,
        None,
        started_with,
    )
    .await
}

/// [`run_local`], recorded as `record` says (`run.mcap`, live, or not),
/// and, given the files it was started from, with its replay record
/// (`replay.mlr`: what every device answered, for `mavlaunch replay`).
#[allow(clippy::too_many_arguments)]
pub async fn run_local_with(
    carrier: Carrier,
    mission: Mission,
    scene: mavlaunch_hal::Scene,
    out: &Path,
    seed: u64,
    record: Record,
    source: Option<RunSource>,
    started_with: impl FnOnce(watch::Receiver<Status>, AbortLine),
) -> Result<Outcome, LocalRunError> {
    // On the ROS 2 graph before the devices start, so that subscribers
    // have found the node by the time the mission begins.
    let ros2 = if carrier.ros2.enabled {
        Some(Ros2Link::start(&carrier.ros2, false)?)
    } else {
        None
    };
    let started = devices::start(&carrier, scene, mavlaunch_hal::Pose::identity(), seed).await?;
    let (abort_line, aborts) =
        AbortLine::channel(started.devices.arm.stop_line().into_iter().collect());
    if let Some(link) = &ros2 {
        let (line, service) = (abort_line.clone(), ros2_abort_name(&carrier));
        link.set_abort(Arc::new(move |caller: &str| {
            let reason = format!("{service} (ROS 2) from {caller}");
            if line.abort(&reason) {
                Ok(format!("aborting: {reason}"))
            } else {
                Err("no mission is running".into())
            }
        }));
    }
    let folder = RunFolder::create_tapped(out, record, ros2.as_ref().map(Ros2Link::tap))?;
    // The devices are wrapped on the run clock's zero.
    let (replay, devices) = match source {
        None => (
            Err("no replay record: the run's files were not given".to_owned()),
            started.devices,
        ),
        Some(source) => {
            match ReplayRecorder::start(folder.dir(), folder.start(), source, seed, started.devices)
            {
                Ok((r, d)) => (Ok(r), d),
                Err((e, d)) => {
                    tracing::error!("the replay record: {e}");
                    (Err(e.to_string()), d)
                }
            }
        }
    };
    let (obstacles, world) = (carrier.sim.obstacles.clone(), started.sim.world());
    let mut appearing = None;
    let ran = run_in_folder(devices, carrier, mission, &folder, seed, aborts, |status| {
        appearing = devices::spawn_obstacles(obstacles, world, status.clone());
        started_with(status, abort_line);
    })
    .await?;
    if let Some(task) = appearing {
        task.abort();
    }
    let mut summary = ran.summary(seed);
    if let Some(o) = summary.as_object_mut() {
        let replay = match replay {
            Ok(r) => r.finish(),
            Err(e) => serde_json::json!({ "file": null, "error": e }),
        };
        o.insert("replay".into(), replay);
    }
    folder.finish(summary)?;
    started.simulators.shutdown().await;
    #[cfg(feature = "ros2")]
    if let Some(link) = ros2 {
        link.finish().await;
    }
    Ok(ran.outcome)
}

/// A mission run to its end in a run folder.
pub(crate) struct Ran {
    /// The supervisor's context: its recorder holds the run's events.
    pub ctx: Ctx,
    pub outcome: Outcome,
    /// The supervisor loop's own time.
    pub supervisor: PollTime,
}

impl Ran {
    /// The run's `summary.json`, with the supervisor loop's time.
    pub(crate) fn summary(&self, seed: u64) -> serde_json::Value {
        let mut summary = run_folder::summary(
            &self.ctx.mission.name,
            &self.ctx.carrier.name,
            seed,
            &self.outcome,
            self.ctx.recorder.events(),
            self.ctx.recorder.write_error(),
        );
        if let Some(o) = summary.as_object_mut() {
            o.insert("supervisor".into(), serde_json::json!(self.supervisor));
        }
        summary
    }
}

/// Runs the supervisor over `devices` into `folder` to its end, its gates
/// confirming themselves, as `run` and `replay` do: `started_with` gets
/// its status once it exists; the run's closing note is recorded.
///
/// # Errors
/// The folder's event log cannot be made.
pub(crate) async fn run_in_folder(
    devices: mavlaunch_hal::device::Devices,
    carrier: Carrier,
    mission: Mission,
    folder: &RunFolder,
    seed: u64,
    aborts: mpsc::UnboundedReceiver<String>,
    started_with: impl FnOnce(watch::Receiver<Status>),
) -> Result<Ran, RunFolderError> {
    let recorder = folder.recorder()?;
    let (_control_tx, control_rx) = mpsc::unbounded_channel();
    let (ctx, status) = Ctx::new(
        devices,
        Arc::new(carrier),
        Arc::new(mission),
        recorder,
        control_rx,
        seed,
    );
    let mut ctx = ctx
        .confirming_itself()
        .with_products(folder.sink())
        .with_tape(folder.tape());
    started_with(status);
    // The supervisor loop's own time: its polls, not the computations it
    // hands to blocking threads nor the tasks and threads it feeds.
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
    Ok(Ran {
        ctx,
        outcome,
        supervisor,
    })
}

/// `<namespace>/abort`.
fn ros2_abort_name(carrier: &Carrier) -> String {
    format!("{}/abort", carrier.ros2.namespace.trim_end_matches('/'))
}
