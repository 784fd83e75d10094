//! `mavlaunch daemon`: the carrier's executive as a service. At start it
//! loads the carrier file, recovers the journal of the last run, connects
//! the devices and only then listens on the operator socket and says it is
//! ready. It runs one mission at a time, each started over the socket, and
//! holds between missions. SIGTERM runs the abort ladder, then it exits.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context as _;
use clap::Args;
use serde_json::{Value, json};
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;

use mavlaunch::config::{self, Carrier};
use mavlaunch::daemon::notify::Notifier;
use mavlaunch::daemon::server::{self, AccessPolicy, Core, Phase, Shared};
use mavlaunch::journal::{self, Durability, Journal, JournalError};
use mavlaunch::simulated;
use mavlaunch::supervisor::Custody;
use mavlaunch::supervisor::events::{Event, EventSink};

const BAD_INPUT: u8 = 2;
/// Each extension of the stop's time limit while the ladder runs.
const STOP_EXTEND_BY: Duration = Duration::from_secs(30);
/// The ladder's stop may be extended this much in all beyond
/// `TimeoutStopSec`.
const STOP_EXTENSION_MAX: Duration = Duration::from_secs(300);

#[derive(Debug, Args)]
pub struct DaemonArgs {
    /// The carrier file; the built-in paper carrier when absent.
    #[arg(long)]
    pub carrier: Option<PathBuf>,
    /// The operator socket.
    #[arg(long, default_value = "/run/mavlaunch/control.sock")]
    pub socket: PathBuf,
    /// Where each run's journal goes (`runs/<run>/journal.mlj`).
    #[arg(long, default_value = "/var/lib/mavlaunch")]
    pub state_dir: PathBuf,
    /// The simulated carrier's world (a scene file); an open floor when
    /// absent.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Seeds the simulators and the planner.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// The journal of the running mission, shared by its record sink and the
/// daemon (operator requests, the run's end).
type SharedJournal = Arc<Mutex<Journal>>;

struct JournalSink(SharedJournal);

impl EventSink for JournalSink {
    fn write(&mut self, event: &Event, durable: bool) -> Result<(), String> {
        let value = serde_json::to_value(event).map_err(|e| e.to_string())?;
        let durability = if durable {
            Durability::Sync
        } else {
            Durability::Buffered
        };
        let mut journal = self
            .0
            .lock()
            .map_err(|_| "the journal's lock is poisoned".to_owned())?;
        journal
            .append(&value, durability)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}

/// Appends `record` durably to the last run's journal (between missions:
/// a released hold must survive a restart); nothing to do before the
/// first run.
fn append_to_latest(state_dir: &Path, record: &Value) -> Result<(), String> {
    let opened = journal::latest_run(state_dir)
        .and_then(|run| run.map(|r| Journal::open_append(&r.journal)).transpose())
        .map_err(|e| e.to_string())?;
    match opened {
        Some((mut j, _)) => j
            .append(record, Durability::Sync)
            .map(|_| ())
            .map_err(|e| e.to_string()),
        None => {
            tracing::debug!("no run to journal {record} in");
            Ok(())
        }
    }
}

/// Appends `record` durably to a run's journal.
fn append(journal: &SharedJournal, record: &Value) -> Result<(), String> {
    journal
        .lock()
        .map_err(|_| "the journal's lock is poisoned".to_owned())?
        .append(record, Durability::Sync)
        .map(|_| ())
        .map_err(|e| e.to_string())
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

/// What the last run's journal says: nothing to hold for, or a hold.
pub fn recover_last_run(state_dir: &Path) -> Result<Option<Phase>, JournalError> {
    let Some(run) = journal::latest_run(state_dir)? else {
        return Ok(None);
    };
    match journal::recover(&run.journal) {
        Ok(report) => {
            if let Some(torn) = &report.verify.torn {
                tracing::warn!(
                    "run {}: the journal's torn tail at byte {} ({}) was cut off{}",
                    run.run_id,
                    torn.offset_bytes,
                    torn.damage,
                    report.aside.as_ref().map_or(String::new(), |p| format!(
                        "; its bytes are kept in {}",
                        p.display()
                    ))
                );
            }
        }
        Err(JournalError::Corrupt {
            offset_bytes,
            damage,
            ..
        }) => {
            return Ok(Some(Phase::Holding {
                reason: format!(
                    "run {}: its journal is corrupt at byte {offset_bytes} ({damage}); it is not used automatically",
                    run.run_id
                ),
                custody: None,
            }));
        }
        Err(e) => return Err(e),
    }
    let records = journal::read_records(&run.journal)?;
    // Operator requests made between runs follow the run's end: they say
    // nothing of how the run ended.
    let last = records.iter().rev().find(|r| r["kind"] != "operator");
    match last.map(|r| (r["kind"].as_str(), r)) {
        // An operator released the last hold.
        Some((Some("hold_released"), _)) => return Ok(None),
        Some((Some("run_end"), end)) => {
            return Ok(end["hold"].as_str().map(|reason| Phase::Holding {
                reason: format!("run {}: {reason}", run.run_id),
                custody: custody_named(end["custody"].as_str()),
            }));
        }
        _ => {}
    }
    let custody = records
        .iter()
        .rev()
        .find(|r| r["kind"] == "custody")
        .map_or(Some(Custody::Docked), |r| match r["to"].as_str() {
            Some("docked") => Some(Custody::Docked),
            Some("gripped") => Some(Custody::Gripped),
            Some("released") => Some(Custody::Released),
            Some("airborne") => Some(Custody::Airborne),
            Some("landed") => Some(Custody::Landed),
            _ => None,
        });
    let last_state = records
        .iter()
        .rev()
        .find_map(|r| r["state"].as_str().map(str::to_owned))
        .unwrap_or_else(|| "?".into());
    Ok(Some(Phase::Holding {
        reason: format!(
            "run {} was cut off in {last_state} (crash, kill or power loss); nothing moves until an operator confirms",
            run.run_id
        ),
        custody,
    }))
}

fn custody_named(name: Option<&str>) -> Option<Custody> {
    Custody::ALL.into_iter().find(|c| Some(c.name()) == name)
}

pub fn run(args: &DaemonArgs) -> anyhow::Result<ExitCode> {
    let carrier = match &args.carrier {
        Some(p) => match config::load_carrier(p) {
            Ok(c) => c,
            Err(errors) => {
                for e in errors.iter() {
                    eprintln!("{e}");
                }
                return Ok(ExitCode::from(BAD_INPUT));
            }
        },
        None => Carrier::builtin(),
    };
    let scene = match &args.scene {
        Some(p) => match config::load_scene(p) {
            Ok(s) => s,
            Err(errors) => {
                for e in errors.iter() {
                    eprintln!("{e}");
                }
                return Ok(ExitCode::from(BAD_INPUT));
            }
        },
        None => open_floor(),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    runtime.block_on(serve(args, carrier, scene))?;
    runtime.shutdown_timeout(Duration::from_secs(1));
    Ok(ExitCode::SUCCESS)
}

async fn serve(
    args: &DaemonArgs,
    carrier: Carrier,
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
    std::fs::create_dir_all(&args.state_dir)
        .with_context(|| format!("creating {}", args.state_dir.display()))?;
    let initial = recover_last_run(&args.state_dir).context("recovering the journal")?;
    if let Some(Phase::Holding { reason, custody }) = &initial {
        tracing::warn!(
            "holding: {reason}; the MAV was last {}",
            custody.map_or("unknown".into(), |c| c.to_string())
        );
    }

    status("connecting the devices");
    let mut sim = simulated::start(&carrier, scene, mavlaunch_hal::Pose::identity(), args.seed)
        .await
        .context("starting the simulated carrier")?;
    sim.devices
        .mav
        .connect()
        .await
        .context("connecting to the MAV")?;

    let listener = server::bind(&args.socket).await?;
    // The running mission's journal, if one runs.
    let current: Arc<Mutex<Option<SharedJournal>>> = Arc::new(Mutex::new(None));
    let journal_operator = {
        let (current, state_dir) = (current.clone(), args.state_dir.clone());
        move |record: &Value| match current.lock().ok().and_then(|s| s.clone()) {
            Some(j) => append(&j, record),
            None => append_to_latest(&state_dir, record),
        }
    };
    let shared = Shared::new(initial.unwrap_or(Phase::Idle), Box::new(journal_operator));
    // On the simulated carrier a released hold stands for the person who
    // put the MAV back on its dock.
    let world = sim.sim.world();
    if let Ok(mut f) = shared.on_release_hold.lock() {
        *f = Some(Box::new(move || {
            if !world.redock() {
                tracing::warn!("the simulated MAV is in the gripper: it stays there");
            }
        }));
    }
    let access = AccessPolicy {
        carrier: carrier.daemon.clone(),
        own_uid: nix_free_uid(),
        own_gid: nix_free_gid(),
    };
    let (start_tx, mut start_rx) = mpsc::channel(4);
    tokio::spawn(server::serve(listener, shared.clone(), access, start_tx));

    let state_dir = args.state_dir.clone();
    let slot = current.clone();
    let mut core = Core {
        carrier: Arc::new(carrier),
        devices: Some(sim.devices),
        shared: shared.clone(),
        seed: args.seed,
        open_run: Box::new(move |mission: &str| {
            let now_s = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            // The run id's sequence number, not its time, orders the runs.
            let (journal, run) =
                Journal::create_next(&state_dir, now_s, mission).map_err(|e| e.to_string())?;
            let run_id = run.run_id;
            let journal = Arc::new(Mutex::new(journal));
            if let Ok(mut s) = slot.lock() {
                *s = Some(journal.clone());
            }
            Ok((run_id, Box::new(JournalSink(journal)) as Box<dyn EventSink>))
        }),
    };
    // The simulated devices' handles stay alive with the daemon.
    let _tello = &mut sim.tello;

    if let Some(n) = &notifier
        && let Err(e) = n.ready()
    {
        tracing::warn!("notify: {e}");
    }
    tracing::info!("ready: listening on {}", args.socket.display());
    status("ready");
    let watchdog = notifier
        .as_ref()
        .and(mavlaunch::daemon::notify::watchdog_interval());
    let mut pulse = tokio::time::interval(watchdog.map_or(Duration::from_secs(1), |w| w / 3));
    let mut sigterm = signal(SignalKind::terminate()).context("waiting for SIGTERM")?;
    let mut sigint = signal(SignalKind::interrupt()).context("waiting for SIGINT")?;
    let mut running: Option<tokio::task::JoinHandle<_>> = None;
    let mut stopping = false;
    let mut stop_extended = Duration::ZERO;
    let mut shown_status = String::new();
    loop {
        tokio::select! {
            Some(request) = start_rx.recv() => {
                let result = core.start(&request.mission, &request.peer).map(|(run, task)| {
                    running = Some(task);
                    status(&format!("running {run}"));
                    run
                });
                if let Err(e) = &result {
                    let refused = json!({
                        "kind": "operator",
                        "request": format!("start {} (refused: {})", request.mission.display(), e.code),
                        "peer": request.peer,
                    });
                    if let Err(e) = (shared.journal_operator)(&refused) {
                        tracing::error!("journaling a refused start: {e}");
                    }
                }
                let _ = request.reply.send(result);
            }
            done = wait_for(&mut running), if running.is_some() => {
                running = None;
                match done {
                    Ok((ctx, outcome)) => {
                        let journal = current.lock().ok().and_then(|mut s| s.take());
                        if let Some(j) = &journal
                            && let Err(e) = append(j, &json!({
                                "kind": "run_end",
                                "state": outcome.state,
                                "custody": outcome.custody,
                                "exit_code": outcome.exit_code,
                                "fault": outcome.fault.as_ref().map(ToString::to_string),
                                "hold": server::hold_after(&outcome),
                            }))
                        {
                            tracing::error!("journaling the run's end: {e}");
                        }
                        core.finish(ctx, &outcome);
                        tracing::info!("mission ended in {} (exit {}), MAV {}", outcome.state, outcome.exit_code, outcome.custody);
                    }
                    Err(e) => {
                        // The mission task panicked: the devices are gone with it.
                        tracing::error!("the mission task failed: {e}");
                        shared.set_phase(Phase::Holding { reason: format!("the mission task failed: {e}"), custody: None });
                    }
                }
                status(match shared.phase() { Phase::Holding { .. } => "holding", _ => "ready" });
                if stopping {
                    break;
                }
            }
            _ = sigterm.recv() => {
                if stop_requested(&shared, running.is_some(), &mut stopping, notifier.as_ref()) {
                    break;
                }
            }
            _ = sigint.recv() => {
                if stop_requested(&shared, running.is_some(), &mut stopping, notifier.as_ref()) {
                    break;
                }
            }
            _ = pulse.tick() => {
                if running.is_none() {
                    shared.heartbeat.beat();
                }
                // STATUS= the current state, for `systemctl status`.
                let now = shared.status_json();
                let text = match (&now["phase"], &now["state_path"], &now["custody"]) {
                    (Value::String(p), Value::String(s), Value::String(c)) if p == "running" => format!("{s} (MAV {c})"),
                    (Value::String(p), _, _) => p.clone(),
                    _ => String::new(),
                };
                if text != shown_status {
                    status(&text);
                    shown_status = text;
                }
                if let (Some(n), Some(w)) = (&notifier, watchdog)
                    && shared.heartbeat.age() < w
                    && let Err(e) = n.watchdog()
                {
                    tracing::warn!("notify: {e}");
                }
                // While the abort ladder runs (its loop beating), ask the
                // service manager for more time than TimeoutStopSec, up to
                // STOP_EXTENSION_MAX in all.
                if stopping
                    && let Some(n) = &notifier
                    && shared.heartbeat.age() < STOP_EXTEND_BY
                    && stop_extended < STOP_EXTENSION_MAX
                {
                    if let Err(e) = n.extend_timeout(STOP_EXTEND_BY) {
                        tracing::warn!("notify: {e}");
                    }
                    stop_extended += pulse.period();
                }
            }
        }
    }
    if let Some(n) = &notifier
        && !stopping
    {
        let _ = n.stopping();
    }
    let _ = std::fs::remove_file(&args.socket);
    tracing::info!("stopped");
    Ok(())
}

/// The running mission's end (never, when none runs).
async fn wait_for<T>(
    task: &mut Option<tokio::task::JoinHandle<T>>,
) -> Result<T, tokio::task::JoinError> {
    match task {
        Some(t) => t.await,
        None => std::future::pending().await,
    }
}

/// A stop signal: abort a running mission through its ladder (a second
/// signal changes nothing: the ladder runs to its end); true when the
/// daemon may exit now. The service manager hears `STOPPING=1` at once.
fn stop_requested(
    shared: &Shared,
    running: bool,
    stopping: &mut bool,
    notifier: Option<&Notifier>,
) -> bool {
    if !running {
        return true;
    }
    if *stopping {
        tracing::warn!("already stopping: the abort ladder runs to its end");
        return false;
    }
    *stopping = true;
    if let Some(n) = notifier
        && let Err(e) = n.stopping()
    {
        tracing::warn!("notify: {e}");
    }
    tracing::warn!("stopping: aborting the mission through the abort ladder");
    if let Some(tx) = shared.abort.lock().ok().and_then(|a| a.clone()) {
        let _ = tx.send("the service is stopping".to_owned());
    }
    false
}

fn nix_free_uid() -> u32 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").map_or(u32::MAX, |m| m.uid())
}

fn nix_free_gid() -> u32 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").map_or(u32::MAX, |m| m.gid())
}
