//! `mavlaunch replay RUN_DIR`: the run's decisions re-run from its replay
//! record on a paused clock, with no devices, and checked against its
//! events and launch pose. Exit 0 reproduced, 1 a difference (the first
//! one printed), 2 bad input (a missing, damaged or cut-short record).

use super::out::outln;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use serde_json::Value;

use mavlaunch::replay::{self, ReplayOptions, Replayed, SourceFile};
use mavlaunch::run_folder::Record;

use super::out::{BAD_INPUT, errln};

const DIFFERS: u8 = 1;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The run folder (it holds `replay.mlr`, `events.jsonl`, `summary.json`).
    pub run_dir: PathBuf,
    /// Streams the replay over the Foxglove WebSocket protocol on this
    /// address, as `run --live` does (loopback unless the recorded
    /// carrier's `[daemon] live_hosts` allows another); paced at
    /// `--speed`, 1 unless given.
    #[arg(long, value_name = "ADDR")]
    pub live: Option<std::net::SocketAddr>,
    /// Recorded seconds per wall second (2: twice as fast as the run).
    /// Without it (and without --live) replay runs as fast as the
    /// decisions can be recomputed.
    #[arg(long, value_name = "X")]
    pub speed: Option<f64>,
    /// Changes a mission key before replaying, `key.path=value` in TOML
    /// (`--set launch.yaw_candidates_deg=[0.0]`); repeatable. The replay
    /// then reports where the changed mission's decisions part from the run's.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Replays with this mission file instead of the recorded one.
    #[arg(long, value_name = "FILE")]
    pub mission: Option<PathBuf>,
    /// Keeps the replay's own run folder here (its events, map, plan and,
    /// with --live, run.mcap); a temporary folder otherwise.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn run(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    if let Some(s) = args.speed
        && !(s.is_finite() && s > 0.0)
    {
        errln!("--speed {s}: must be a positive number");
        return Ok(ExitCode::from(BAD_INPUT));
    }
    let loaded = match replay::load(&args.run_dir) {
        Ok(l) => l,
        Err(e) => {
            errln!("{e}");
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    let mission = match &args.mission {
        None => None,
        Some(p) => match mavlaunch::input::read_regular_text(p, 1 << 20) {
            Ok(text) => Some(SourceFile {
                name: p.display().to_string(),
                text,
            }),
            Err(e) => {
                errln!("{}: {e}", p.display());
                return Ok(ExitCode::from(BAD_INPUT));
            }
        },
    };
    let mut options = ReplayOptions {
        mission,
        sets: args.sets.clone(),
        speed: args.speed,
        record: Record::Off,
    };
    // Bad configuration is said before anything starts.
    let daemon_settings = match replay::configuration(&loaded.header, &options) {
        Ok((carrier, _)) => carrier.daemon,
        Err(e) => {
            errln!("{e}");
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    // The live server runs on a runtime of its own, on real time; the
    // replay on a paused one.
    let live_runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the live view's runtime")?;
    let live = match args.live {
        None => None,
        Some(addr) => match super::run::start_live(&live_runtime, addr, &daemon_settings) {
            Some(live) => Some(live),
            None => return Ok(ExitCode::from(BAD_INPUT)),
        },
    };
    if let Some(live) = &live {
        options.record = Record::Live(live.context());
        options.speed.get_or_insert(1.0);
    } else if args.out.is_some() {
        options.record = Record::File;
    }
    let temp;
    let out = match &args.out {
        Some(out) => out.clone(),
        None => {
            temp = tempfile::Builder::new()
                .prefix("mavlaunch-replay-")
                .tempdir()
                .context("making the replay's temporary folder")?;
            temp.path().to_owned()
        }
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .context("starting the replay's runtime")?;
    let started = std::time::Instant::now();
    let run_dir = loaded.dir.clone();
    let replayed = match runtime.block_on(replay::replay(loaded, &out, options)) {
        Ok(r) => r,
        Err(e) => {
            errln!("{e}");
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    drop(runtime);
    drop(live);
    live_runtime.shutdown_timeout(std::time::Duration::from_secs(1));
    let wall_s = started.elapsed().as_secs_f64();
    let code = match print(&replayed, &run_dir, wall_s) {
        Ok(code) => code,
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            if replayed.reproduced() {
                0
            } else {
                DIFFERS
            }
        }
        Err(e) => return Err(e.into()),
    };
    Ok(ExitCode::from(code))
}

fn launch_text(l: Option<replay::Launch>) -> String {
    match l {
        None => "none".into(),
        Some(l) => format!(
            "({:.3}, {:.3}, {:.3}) m, yaw {:.1}°",
            l.xyz_m[0], l.xyz_m[1], l.xyz_m[2], l.yaw_deg
        ),
    }
}

fn event_text(v: Option<&Value>) -> String {
    match v {
        None => "(no event: the record ends here)".into(),
        Some(v) => serde_json::to_string(v).unwrap_or_default(),
    }
}

fn print(r: &Replayed, run_dir: &std::path::Path, wall_s: f64) -> std::io::Result<u8> {
    if r.reproduced() {
        outln!(
            "replay of {}: reproduced: {} events matched, {} device replies served, launch {} matched, in {wall_s:.1} s",
            run_dir.display(),
            r.events_expected,
            r.replies_served,
            launch_text(r.launch_got)
        )?;
        return Ok(0);
    }
    outln!("replay of {}: differs from the run", run_dir.display())?;
    if let Some(d) = &r.first_difference {
        outln!(
            "first difference at event {} (of {} recorded, {} replayed):",
            d.index,
            r.events_expected,
            r.events_got
        )?;
        outln!("  expected: {}", event_text(d.expected.as_ref()))?;
        outln!("  got:      {}", event_text(d.got.as_ref()))?;
    }
    if r.launch_expected != r.launch_got {
        outln!(
            "launch: expected {}, got {}",
            launch_text(r.launch_expected),
            launch_text(r.launch_got)
        )?;
    }
    if let Some(d) = &r.divergence {
        outln!("first device call not in the record: {d}")?;
    }
    Ok(DIFFERS)
}
