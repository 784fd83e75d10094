//! A daemon in this process, on the simulated carrier: what `bench soak`
//! and the daemon's tests share. [`start_carrier`] starts the simulated
//! carrier's devices and connects the MAV; [`serve`] binds the control
//! socket in a folder, makes the daemon's [`Shared`] state and [`Core`]
//! over those devices, and runs the daemon's library loop as a task, with
//! the access policy of this process's user and group and no notifier or
//! abort socket. Not part of the library's interface.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use crate::config::Carrier;
use crate::daemon::{self, AccessPolicy, Core, DaemonError, Options, Phase, Shared};
use crate::devices::{self, CarrierDevices, StartError};
use mavlaunch_hal::device::Devices;

/// Why the in-process daemon could not start or stop.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    #[error("starting the simulated carrier: {0}")]
    Carrier(#[from] StartError),
    #[error("connecting the MAV: {0}")]
    Connect(#[source] mavlaunch_hal::Error),
    #[error("the state directory {}: {source}", path.display())]
    StateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Bind(#[from] DaemonError),
    #[error("the daemon had stopped before it was asked to")]
    AlreadyStopped,
    #[error("the daemon's task: {0}")]
    Task(#[from] tokio::task::JoinError),
}

/// The simulated carrier's devices for `carrier` in `scene`, with the base
/// at the world's origin and the MAV connected.
pub async fn start_carrier(
    carrier: &Carrier,
    scene: mavlaunch_hal::Scene,
    seed: u64,
) -> Result<CarrierDevices, HarnessError> {
    let mut started = devices::start(carrier, scene, mavlaunch_hal::Pose::identity(), seed).await?;
    started
        .devices
        .mav
        .connect()
        .await
        .map_err(HarnessError::Connect)?;
    Ok(started)
}

/// A daemon running as a task of this process.
pub struct InProcessDaemon {
    /// Its control socket, `control.sock` in the folder given to [`serve`].
    pub socket: PathBuf,
    /// Its state directory, `state` in that folder.
    pub state_dir: PathBuf,
    /// Its shared state.
    pub shared: Arc<Shared>,
    stops: mpsc::UnboundedSender<String>,
    task: JoinHandle<()>,
}

/// Serves `devices` from a daemon in this process, its socket and state
/// directory in `dir`, starting in `phase`; `on_release_hold` runs when an
/// operator releases a hold (the simulated world's hand putting the MAV
/// back, say).
pub async fn serve(
    dir: &Path,
    carrier: Carrier,
    devices: Devices,
    phase: Phase,
    on_release_hold: Option<Box<dyn Fn() + Send>>,
    seed: u64,
) -> Result<InProcessDaemon, HarnessError> {
    let state_dir = dir.join("state");
    crate::state_fs::create_dir_all(&state_dir).map_err(|source| HarnessError::StateDir {
        path: state_dir.clone(),
        source,
    })?;
    let socket = dir.join("control.sock");
    let listener = daemon::bind(&socket).await?;
    let shared = Shared::new(phase, &state_dir).map_err(|source| HarnessError::StateDir {
        path: state_dir.clone(),
        source,
    })?;
    if let Ok(mut hook) = shared.on_release_hold.lock() {
        *hook = on_release_hold;
    }
    let access = AccessPolicy {
        carrier: carrier.daemon.clone(),
        own_uid: rustix::process::getuid().as_raw(),
        own_gid: rustix::process::getgid().as_raw(),
    };
    let core = Core::new(Arc::new(carrier), devices, shared.clone(), seed);
    let (stops, stop_rx) = mpsc::unbounded_channel();
    let task = tokio::spawn(daemon::run(
        listener,
        core,
        Options {
            access,
            notifier: None,
            abort_listener: None,
        },
        stop_rx,
    ));
    Ok(InProcessDaemon {
        socket,
        state_dir,
        shared,
        stops,
        task,
    })
}

impl InProcessDaemon {
    /// Asks the daemon to stop, giving `why`, and waits until it has.
    pub async fn stop(self, why: &str) -> Result<(), HarnessError> {
        let sent = self.stops.send(why.to_owned());
        self.task.await?;
        sent.map_err(|_| HarnessError::AlreadyStopped)
    }
}
