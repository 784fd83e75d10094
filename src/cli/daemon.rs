//! `mavlaunch daemon`: the carrier's executive as a service. At start it
//! loads the carrier file, recovers the journal of the last run, connects
//! the devices and only then listens on the operator socket and says it is
//! ready. It runs one mission at a time, each started over the socket, and
//! holds between missions. SIGTERM runs the abort ladder, then it exits.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use clap::Args;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;

use mavlaunch::config::{self, Carrier};
use mavlaunch::daemon::notify::Notifier;
use mavlaunch::daemon::{self, AccessPolicy, Core, Options, Phase, Shared};
use mavlaunch::devices;

use super::out::{BAD_INPUT, bad_config, errln};

#[derive(Debug, Args)]
pub struct DaemonArgs {
    /// The carrier file; the built-in paper carrier when absent.
    #[arg(long)]
    pub carrier: Option<PathBuf>,
    /// The operator socket.
    #[arg(long, default_value = "/run/mavlaunch/control.sock")]
    pub socket: PathBuf,
    /// The abort socket: one `abort` line per connection, no slots, so no
    /// other client can keep an operator from aborting. Default: `abort.sock`
    /// beside `--socket`.
    #[arg(long)]
    pub abort_socket: Option<PathBuf>,
    /// Where each run's journal and files go (`runs/<run>/`).
    #[arg(long, default_value = "/var/lib/mavlaunch")]
    pub state_dir: PathBuf,
    /// The simulated carrier's world (a scene file); an open floor when
    /// absent.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Seeds the simulators and the planner.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Streams each mission live over the Foxglove WebSocket protocol on
    /// this address (`127.0.0.1:8765`): loopback unless the carrier's
    /// `[daemon] live_hosts` allows another; read-only. Off by default.
    #[arg(long, value_name = "ADDR")]
    pub live: Option<std::net::SocketAddr>,
}

/// The open floor a simulated carrier drives on without a scene.
fn open_floor() -> mavlaunch_hal::Scene {
    mavlaunch_hal::Scene {
        name: "open floor".into(),
        bounds_min_m: nalgebra::Point3::new(-20.0, -20.0, -0.5),
        bounds_max_m: nalgebra::Point3::new(20.0, 20.0, 5.0),
        floor_z_m: Some(0.0),
        boxes: Vec::new(),
    }
}

/// The allocator's arenas for the daemon's threads: one per core, so
/// what a mission freed is what the next one reuses (RELIABILITY.md, "A
/// long run").
pub(super) fn limit_arenas() {
    let cores = std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get);
    let arenas = u32::try_from(cores).unwrap_or(u32::MAX).max(2);
    if !mavlaunch::resources::limit_allocator_arenas(arenas) {
        tracing::warn!("the allocator refused to limit its arenas to {arenas}");
    }
}

pub fn run(args: &DaemonArgs) -> anyhow::Result<ExitCode> {
    limit_arenas();
    let carrier = match &args.carrier {
        Some(p) => match config::load_carrier(p) {
            Ok(c) => c,
            Err(errors) => return Ok(bad_config(&errors)),
        },
        None => Carrier::builtin(),
    };
    // The carrier file as it was read, for each run's replay record.
    let carrier_source = match &args.carrier {
        Some(p) => match mavlaunch::input::read_regular_text(p, 1 << 20) {
            Ok(text) => Some(mavlaunch::replay::SourceFile {
                name: p.display().to_string(),
                text,
            }),
            Err(e) => {
                errln!("{}: {e}", p.display());
                return Ok(ExitCode::from(BAD_INPUT));
            }
        },
        None => None,
    };
    let scene = match &args.scene {
        Some(p) => match config::load_scene(p) {
            Ok(s) => s,
            Err(errors) => return Ok(bad_config(&errors)),
        },
        None => open_floor(),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    runtime.block_on(serve(args, carrier, carrier_source, scene))?;
    runtime.shutdown_timeout(Duration::from_secs(1));
    Ok(ExitCode::SUCCESS)
}

async fn serve(
    args: &DaemonArgs,
    carrier: Carrier,
    carrier_source: Option<mavlaunch::replay::SourceFile>,
    scene: mavlaunch_hal::Scene,
) -> anyhow::Result<()> {
    let notifier = match Notifier::from_env() {
        Ok(n) => n,
        Err(e) => {
            tracing::warn!("notify: {e}; running without the service manager's notifications");
            None
        }
    };
    let status = |text: &str| {
        if let Some(n) = &notifier
            && let Err(e) = n.status(text)
        {
            tracing::warn!("notify: {e}");
        }
    };
    status("recovering the journal");
    mavlaunch::state_fs::create_dir_all(&args.state_dir)
        .with_context(|| format!("creating {}", args.state_dir.display()))?;
    let initial = daemon::recover_last_run(&args.state_dir).context("recovering the journal")?;
    if let Some(Phase::Holding {
        reason, custody, ..
    }) = &initial
    {
        tracing::warn!(
            "holding: {reason}; the MAV was last {}",
            custody.map_or("unknown".into(), |c| c.to_string())
        );
    }

    // A simulated obstacle is tied to one mission's states: `run` and
    // `bench missions` make them appear; the daemon does not yet.
    if !carrier.sim.obstacles.is_empty() {
        anyhow::bail!(
            "the carrier file has {} simulated obstacles (`[[sim.faults]] effect = \"obstacle\"`): \
             `mavlaunch run` and `bench missions` make them appear, the daemon does not yet",
            carrier.sim.obstacles.len()
        );
    }

    // Before the devices: a refused address is bad input, and nothing has
    // moved yet.
    let live = match args.live {
        Some(addr) => {
            let options = mavlaunch::recording::LiveOptions::from_carrier(&carrier.daemon)
                .context("a token for the live view")?;
            let token_file = live_token_file(&args.socket);
            write_live_token(&token_file, &options.token)?;
            let live = mavlaunch::recording::Live::start(addr, options).await?;
            tracing::info!(
                "live view: ws://{}:{} (Foxglove WebSocket, read-only; at most {} viewers; users other than the service's and the carrier's operate and observe users pass the token in {})",
                addr.ip(),
                live.port(),
                carrier.daemon.live_max_clients,
                token_file.display()
            );
            Some(live)
        }
        None => None,
    };

    // On the ROS 2 graph before the devices, as `run` is.
    let ros2 = if carrier.ros2.enabled {
        Some(mavlaunch::ros2::Ros2Link::start(&carrier.ros2, false)?)
    } else {
        None
    };

    status("connecting the devices");
    let started = devices::start(&carrier, scene, mavlaunch_hal::Pose::identity(), args.seed)
        .await
        .context("starting the carrier's devices")?;
    let devices::CarrierDevices {
        mut devices,
        sim,
        simulators,
    } = started;
    devices
        .mav
        .connect()
        .await
        .context("connecting to the MAV")?;

    let listener = daemon::bind(&args.socket).await?;
    let abort_path = args
        .abort_socket
        .clone()
        .unwrap_or_else(|| daemon::abort_socket_beside(&args.socket));
    let abort_listener = daemon::bind(&abort_path).await?;
    // Never idle with the arm away from rest: a carrier found so at start
    // holds until it is brought home.
    let initial = match initial {
        Some(phase) => phase,
        None => arm_at_start(&mut devices).await,
    };
    let shared = Shared::new(initial, &args.state_dir).context("the state directory")?;
    if let Some(why) = daemon::recovery::disk_full_at_last_end(&args.state_dir) {
        shared.disk_full(&why);
    }
    // On the simulated carrier a released hold stands for the person who
    // took the MAV out of the hand (if it was there) and put it on its dock.
    let world = sim.world();
    if let Ok(mut f) = shared.on_release_hold.lock() {
        *f = Some(Box::new(move || world.hand_back_to_dock()));
    }
    let access = AccessPolicy {
        carrier: carrier.daemon.clone(),
        own_uid: nix_free_uid(),
        own_gid: nix_free_gid(),
    };
    if let Some(link) = &ros2 {
        let service = format!("{}/abort", carrier.ros2.namespace.trim_end_matches('/'));
        link.set_abort(daemon::requests::ros2_abort_target(shared.clone(), service));
    }
    let mut core = Core::new(Arc::new(carrier), devices, shared, args.seed);
    core.carrier_source = carrier_source;
    core.live = live.as_ref().map(mavlaunch::recording::Live::context);
    core.tap = ros2.as_ref().map(mavlaunch::ros2::Ros2Link::tap);
    // SIGTERM and SIGINT become stop requests: the first aborts a running
    // mission through its ladder, further ones change nothing.
    let (stop_tx, stops) = mpsc::unbounded_channel();
    let mut sigterm = signal(SignalKind::terminate()).context("waiting for SIGTERM")?;
    let mut sigint = signal(SignalKind::interrupt()).context("waiting for SIGINT")?;
    let signals = tokio::spawn(async move {
        loop {
            let name = tokio::select! {
                _ = sigterm.recv() => "SIGTERM",
                _ = sigint.recv() => "SIGINT",
            };
            if stop_tx.send(name.to_owned()).is_err() {
                return;
            }
        }
    });
    tracing::info!("ready: listening on {}", args.socket.display());
    tracing::info!("aborts: listening on {}", abort_path.display());
    let options = Options {
        access,
        notifier,
        abort_listener: Some(abort_listener),
    };
    daemon::run(listener, core, options, stops).await;
    drop(ros2);
    signals.abort();
    simulators.shutdown().await;
    let mut left = vec![args.socket.clone(), abort_path];
    if args.live.is_some() {
        left.push(live_token_file(&args.socket));
    }
    for path in left {
        remove_left_file(&path);
    }
    Ok(())
}

/// Removes a file the daemon leaves at exit (its sockets, the token); one
/// already gone is fine, any other failure is logged: the next start
/// replaces it.
fn remove_left_file(path: &std::path::Path) {
    match std::fs::remove_file(path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => tracing::warn!("removing {}: {e}", path.display()),
    }
}

/// The live view's token, beside the control socket (`live.token`).
fn live_token_file(socket: &std::path::Path) -> PathBuf {
    socket.with_file_name("live.token")
}

/// Writes the live view's token for the service's group (0640, in the
/// socket's 0750 directory): operators read it, nobody else.
fn write_live_token(path: &std::path::Path, token: &str) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        mavlaunch::state_fs::create_dir_all(dir)
            .with_context(|| format!("creating {}", dir.display()))?;
    }
    // A token left by an earlier run goes first; the atomic write below
    // replaces it anyway, and says why when it cannot.
    let _ = std::fs::remove_file(path);
    mavlaunch::state_fs::write_atomically(path, |f| {
        use std::io::Write as _;
        writeln!(f, "{token}")
    })
    .with_context(|| format!("writing the live view's token to {}", path.display()))
}

/// Idle, or a hold when the arm is away from rest (or cannot say where it
/// is) as the daemon starts.
async fn arm_at_start(devices: &mut mavlaunch_hal::device::Devices) -> Phase {
    let rest = devices
        .arm
        .named_configuration("rest")
        .unwrap_or(mavlaunch::launch::REST_JOINTS);
    let reason = match tokio::time::timeout(Duration::from_secs(5), devices.arm.state()).await {
        Ok(Ok(state)) if mavlaunch::supervisor::states::at_joints(&state.positions_rad, &rest) => {
            return Phase::Idle;
        }
        Ok(Ok(state)) => mavlaunch::supervisor::retract::stays_without_a_map(&state.positions_rad),
        Ok(Err(e)) => format!("the arm's state cannot be read at start ({e}): check the arm, then `confirm --hold`"),
        Err(_) => "the arm did not say where it is within 5 s of the start: check the arm, then `confirm --hold`".to_owned(),
    };
    tracing::warn!("holding: {reason}");
    Phase::Holding {
        reason,
        custody: Some(mavlaunch::supervisor::Custody::Docked),
        run_dir: None,
        damaged: None,
    }
}

fn nix_free_uid() -> u32 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").map_or(u32::MAX, |m| m.uid())
}

fn nix_free_gid() -> u32 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").map_or(u32::MAX, |m| m.gid())
}
