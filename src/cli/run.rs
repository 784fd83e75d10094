//! `mavlaunch run MISSION`: a whole mission in one process, on the
//! simulated carrier by default, leaving a run folder.

use super::out::outln;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;

use mavlaunch::config::{self, Carrier, Mission};
use mavlaunch::local_run::run_local_with;
use mavlaunch::recording::Live;
use mavlaunch::replay::RunSource;
use mavlaunch::run_folder::Record;
use mavlaunch::supervisor::Outcome;

use super::out::{BAD_INPUT, bad_config, errln};

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The mission file (TOML or YAML).
    pub mission: PathBuf,
    /// The carrier file; the built-in paper carrier when absent.
    #[arg(long)]
    pub carrier: Option<PathBuf>,
    /// The run folder; `runs/<timestamp>-<mission>` when absent.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seeds the simulators and the planner: the same seed, the same run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Streams the run live over the Foxglove WebSocket protocol on this
    /// address (`127.0.0.1:8765`): loopback unless the carrier's `[daemon]
    /// live_hosts` allows another; read-only.
    #[arg(long, value_name = "ADDR")]
    pub live: Option<std::net::SocketAddr>,
    /// Leaves out the recordings (`run.mcap` and the replay record
    /// `replay.mlr`), to measure what they cost.
    #[arg(long, conflicts_with = "live")]
    pub no_recording: bool,
}

/// A mission with its carrier and the scene the simulated carrier runs in,
/// each file checked; `Err` once every problem was printed.
pub(super) fn load_run_inputs(
    mission_path: &Path,
    carrier_path: Option<&Path>,
) -> Result<(Carrier, Mission, mavlaunch_hal::Scene), ExitCode> {
    let bad = |errors: config::ConfigErrors| bad_config(&errors);
    let carrier = match carrier_path {
        Some(p) => config::load_carrier(p).map_err(bad)?,
        None => Carrier::builtin(),
    };
    let mission = config::load_mission_for(mission_path, &carrier).map_err(bad)?;
    let Some(scene_rel) = mission.site.scene.clone() else {
        errln!(
            "{}: site.scene: the simulated carrier needs a scene: add `scene = \"scenes/….toml\"` to [site]",
            mission_path.display()
        );
        return Err(ExitCode::from(BAD_INPUT));
    };
    let scene_path = mission_path
        .parent()
        .unwrap_or(Path::new("."))
        .join(&scene_rel);
    let scene = config::load_scene(&scene_path).map_err(bad)?;
    Ok((carrier, mission, scene))
}

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let (carrier, mission, scene) = match load_run_inputs(&args.mission, args.carrier.as_deref()) {
        Ok(inputs) => inputs,
        Err(code) => return Ok(code),
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_run_dir(&mission));

    // The files as they were read, for the replay record.
    let source = match RunSource::read(&args.mission, args.carrier.as_deref()) {
        Ok(_) if args.no_recording => None,
        Ok(s) => Some(s),
        Err(e) => {
            errln!("{e}");
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let seed = args.seed;
    let live = match args.live {
        Some(addr) => match start_live(&runtime, addr, &carrier.daemon) {
            Some(live) => Some(live),
            None => return Ok(ExitCode::from(BAD_INPUT)),
        },
        None => None,
    };
    let record = match (&live, args.no_recording) {
        (_, true) => Record::Off,
        (Some(live), false) => Record::Live(live.context()),
        (None, false) => Record::File,
    };
    let outcome = runtime.block_on(async {
        // Ctrl-C aborts the mission down its abort line, as an operator's
        // abort does.
        let (mut display, mut ctrl_c) = (None, None);
        let outcome = run_local_with(
            carrier,
            mission,
            scene,
            &out,
            seed,
            record,
            source,
            |status, line| {
                display = Some(tokio::spawn(show_progress(status)));
                ctrl_c = Some(tokio::spawn(async move {
                    if tokio::signal::ctrl_c().await.is_ok() {
                        line.abort("interrupted (Ctrl-C)");
                    }
                }));
            },
        )
        .await;
        for task in [ctrl_c, display].into_iter().flatten() {
            task.abort();
        }
        outcome
    })?;
    drop(live);
    runtime.shutdown_timeout(std::time::Duration::from_secs(1));
    // The run's outcome is the exit status, even when no one reads stdout.
    if let Err(e) = print_outcome(&outcome, &out)
        && e.kind() != std::io::ErrorKind::BrokenPipe
    {
        return Err(e.into());
    }
    Ok(ExitCode::from(outcome.exit_code))
}

fn default_run_dir(mission: &Mission) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let safe: String = mission
        .name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    PathBuf::from("runs").join(format!("{}-{safe}", mavlaunch::journal::utc_stamp(secs)))
}

/// The states as they pass, with their durations, and a bar for the
/// current step's progress, on a terminal.
async fn show_progress(
    mut status: tokio::sync::watch::Receiver<mavlaunch::supervisor::context::Status>,
) {
    if !std::io::stderr().is_terminal() {
        return;
    }
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(1000),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>14} {msg:40} [{wide_bar}] {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut current = status.borrow().state;
    let mut since = std::time::Instant::now();
    while status.changed().await.is_ok() {
        let s = status.borrow_and_update().clone();
        if s.state != current {
            bar.println(format!(
                "{:>14}  {:7.2} s",
                current.name(),
                since.elapsed().as_secs_f64()
            ));
            current = s.state;
            since = std::time::Instant::now();
            bar.reset_elapsed();
        }
        bar.set_prefix(s.state.name());
        bar.set_message(
            s.holding
                .clone()
                .unwrap_or_else(|| format!("{} (MAV {})", s.step, s.custody)),
        );
        bar.set_position((s.progress.unwrap_or(0.0) * 1000.0) as u64);
    }
    bar.finish_and_clear();
}

fn print_outcome(outcome: &Outcome, out: &Path) -> std::io::Result<()> {
    for (state, secs) in &outcome.durations_s {
        outln!("{:>14}  {secs:8.2} s", state.name())?;
    }
    match &outcome.fault {
        None => outln!("mission completed; MAV {}", outcome.custody)?,
        Some(f) => outln!("mission aborted: {f}; MAV {}", outcome.custody)?,
    }
    if let Some(hold) = &outcome.hold {
        outln!("the carrier must wait for a person: {hold}")?;
    }
    outln!("run folder: {}", out.display())
}

/// Starts the live view (Foxglove WebSocket, read-only) at `addr` on
/// `runtime`, under the carrier's `[daemon]` rules, and says where it is
/// (with the token other users pass); `None` (the reason printed) if the
/// address is not allowed or cannot be bound.
pub(super) fn start_live(
    runtime: &tokio::runtime::Runtime,
    addr: std::net::SocketAddr,
    daemon: &mavlaunch::config::DaemonSettings,
) -> Option<Live> {
    let options = match mavlaunch::recording::LiveOptions::from_carrier(daemon) {
        Ok(o) => o,
        Err(e) => {
            errln!("--live {addr}: a token for the live view: {e}");
            return None;
        }
    };
    let token = options.token.clone();
    match runtime.block_on(Live::start(addr, options)) {
        Ok(live) => {
            errln!(
                "live view: ws://{}:{} (Foxglove WebSocket, read-only; other users add ?token={token})",
                addr.ip(),
                live.port()
            );
            Some(live)
        }
        Err(e) => {
            errln!("{e}");
            None
        }
    }
}
