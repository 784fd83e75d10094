//! One whole mission in this process, as `mavlaunch run` does it: the
//! carrier's devices started (the simulated carrier by default), the
//! supervisor run to its end with its gates confirming themselves, and the
//! run folder written. Tests call it as `run` does.

use std::path::Path;
use std::sync::Arc;

use tokio::sync::watch;

use crate::config::{Carrier, Mission};
use crate::devices::{self, StartError};
use crate::mission_run::{self, Gates, Setup};
use crate::replay::RunSource;
use crate::ros2::Ros2Link;
use crate::run_folder::{Record, RunFolder, RunFolderError};
use crate::supervisor::context::Status;
use crate::supervisor::{AbortLine, Outcome};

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
    let folder = RunFolder::create_tapped(out, record, ros2.as_ref().map(Ros2Link::tap))?;
    let setup = Setup {
        carrier: Arc::new(carrier),
        mission: Arc::new(mission),
        seed,
        gates: Gates::Themselves,
        source,
        capture: None,
        started_by: None,
    };
    let obstacles = setup.carrier.sim.obstacles.clone();
    let abort_name = ros2_abort_name(&setup.carrier);
    let prepared = mission_run::prepare(started.devices, &folder, folder.recorder()?, setup);
    if let Some(link) = &ros2 {
        let line = prepared.abort_line.clone();
        link.set_abort(Arc::new(move |caller: &str| {
            let reason = format!("{abort_name} (ROS 2) from {caller}");
            if line.abort(&reason) {
                Ok(format!("aborting: {reason}"))
            } else {
                Err(crate::ros2::NothingToAbort::no_mission())
            }
        }));
    }
    let appearing =
        devices::spawn_obstacles(obstacles, started.sim.world(), prepared.status.clone());
    started_with(prepared.status.clone(), prepared.abort_line.clone());
    let mut ran = prepared.run().await;
    if let Some(task) = appearing {
        task.abort();
    }
    folder.finish(ran.summary())?;
    started.simulators.shutdown().await;
    #[cfg(feature = "ros2")]
    if let Some(link) = ros2 {
        link.finish().await;
    }
    Ok(ran.outcome)
}

/// `<namespace>/abort`.
fn ros2_abort_name(carrier: &Carrier) -> String {
    format!("{}/abort", carrier.ros2.namespace.trim_end_matches('/'))
}
