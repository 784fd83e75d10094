//! `mavlaunch bench soak`: missions one after another in one daemon, on a
//! paused clock (the daemon's library loop over the simulated carrier, its
//! socket driven as an operator would: start, confirm each gate, release
//! the hold the landing leaves), and after each mission what this process
//! holds: resident memory, descriptors, threads, and the bytes under the
//! state directory. With `--real-time` the daemon is this binary's
//! `mavlaunch daemon` as a child, on real time and its multi-threaded
//! runtime, as the service runs it, and the figures are the child's. One
//! JSON line per mission, then a summary line; exit 1 when, from the
//! fifth mission on, the later half's resident memory is more than 10 %
//! above the earlier half's both in its median and in its lowest reading, or
//! descriptors changed after the first (on real time by more than one: a
//! status client's connection may be open as a figure is read), or
//! threads by more than one (a planner's blocking thread may be there).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use clap::Args;
use serde_json::{Value, json};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;

use mavlaunch::config::{self, Carrier};
use mavlaunch::daemon::Phase;
use mavlaunch::daemon::protocol::{ConfirmWhat, Request};
use mavlaunch::devices::CarrierDevices;
use mavlaunch::harness;
use mavlaunch::supervisor::Custody;

use super::out::bad_config;

/// The first mission compared: resident memory rises over the first
/// four as the allocator's arenas and the binary's pages fill, then levels
/// off.
const FLAT_FROM: usize = 5;
/// How much the later missions' resident memory (median and lowest) may
/// exceed the earlier ones', in percent.
const FLAT_WITHIN_PCT: f64 = 10.0;
/// How far the thread count may move after the first mission.
const THREAD_SPREAD: u64 = 1;

#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Missions to run.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=1000))]
    missions: u32,
    /// The mission file.
    #[arg(long, default_value = "missions/lab-mockup.toml")]
    mission: PathBuf,
    /// The simulated carrier's world.
    #[arg(long, default_value = "missions/scenes/lab-mockup.toml")]
    scene: PathBuf,
    /// The carrier file; the built-in carrier when absent.
    #[arg(long)]
    carrier: Option<PathBuf>,
    /// Overrides the carrier's `[daemon] keep_runs` (runs kept on disk).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    keep_runs: Option<u64>,
    /// The simulated MAV's battery at start, percent: each flight takes
    /// about 1.5 %, and the mission refuses to start below 50 %, so 30
    /// missions need a full one (no one swaps it between them here).
    #[arg(long, default_value_t = 100.0)]
    battery_pct: f64,
    /// Seeds the simulators and the planner.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Drive `mavlaunch daemon` as a child process on real time instead
    /// (a mission takes about 40 s on the simulated carrier).
    #[arg(long)]
    real_time: bool,
    /// With `--real-time`: the `mavlaunch` binary whose daemon runs (this
    /// one when absent), to compare builds.
    #[arg(long, requires = "real_time")]
    daemon_bin: Option<PathBuf>,
}

/// A `/proc/<pid>/status` field in kB (or a count).
fn proc_status(pid: &str, key: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix(key))
                .and_then(|v| v.split_whitespace().next().map(str::to_owned))
        })
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

async fn ask(socket: &Path, request: &Request) -> anyhow::Result<Value> {
    let mut stream = UnixStream::connect(socket).await?;
    stream.write_all(request.to_line().as_bytes()).await?;
    let mut line = String::new();
    BufReader::new(stream).read_line(&mut line).await?;
    Ok(serde_json::from_str(&line)?)
}

pub fn run(args: &SoakArgs) -> anyhow::Result<ExitCode> {
    let mut carrier = match &args.carrier {
        Some(p) => match config::load_carrier(p) {
            Ok(c) => c,
            Err(errors) => return Ok(bad_config(&errors)),
        },
        None => Carrier::builtin(),
    };
    if let Some(keep) = args.keep_runs {
        carrier.daemon.keep_runs = usize::try_from(keep).unwrap_or(usize::MAX);
    }
    anyhow::ensure!(
        (0.0..=100.0).contains(&args.battery_pct),
        "--battery-pct {} is not a percentage",
        args.battery_pct
    );
    carrier.sim.tello.battery_pct = args.battery_pct;
    let scene = match config::load_scene(&args.scene) {
        Ok(s) => s,
        Err(errors) => return Ok(bad_config(&errors)),
    };
    let mission =
        std::fs::canonicalize(&args.mission).with_context(|| args.mission.display().to_string())?;
    let rows = if args.real_time {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .context("starting the runtime")?;
        runtime.block_on(soak_child(args, &mission))?
    } else {
        // The allocator as the daemon sets it.
        super::daemon::limit_arenas();
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .start_paused(true)
            .build()
            .context("starting the runtime")?;
        runtime.block_on(soak(args, carrier, scene, &mission))?
    };
    // Resident memory read once after a mission swings by a quarter
    // between missions that did the same (what the last mission left
    // allocated when it ended: 22 to 37 MB on the paused clock), so one
    // reading against another says nothing. A leak lifts every later
    // mission, the lowest readings too, while what a mission left
    // allocated only moves a reading between two levels (22 to 25 MB or
    // 31 to 37 MB here, by chance): a median of six such readings flips
    // with the draw (+32 % once, with nothing growing), and so does the
    // lowest (+15 % once). A leak lifts both: memory counts as growing
    // when the later half's median and its lowest reading are both more
    // than 10 % above the earlier half's, from the fifth mission (the
    // first four warm up).
    let rss: Vec<u64> = rows.iter().filter_map(|r| r["rss_kib"].as_u64()).collect();
    let median = |v: &[u64]| -> f64 {
        let mut v = v.to_vec();
        v.sort_unstable();
        match v.len() {
            0 => 0.0,
            n if n % 2 == 1 => v[n / 2] as f64,
            n => (v[n / 2 - 1] + v[n / 2]) as f64 / 2.0,
        }
    };
    let from = FLAT_FROM - 1;
    let half = from + rss.len().saturating_sub(from) / 2;
    let lowest = |v: &[u64]| v.iter().copied().min().map_or(0.0, |k| k as f64);
    let ((earlier, later), (floor_earlier, floor_later)) = if rss.len() >= from + 2 {
        (
            (median(&rss[from..half]), median(&rss[half..])),
            (lowest(&rss[from..half]), lowest(&rss[half..])),
        )
    } else {
        ((0.0, 0.0), (0.0, 0.0))
    };
    let pct = |earlier: f64, later: f64| {
        if earlier > 0.0 {
            (later - earlier) * 100.0 / earlier
        } else {
            0.0
        }
    };
    let (median_pct, floor_pct) = (pct(earlier, later), pct(floor_earlier, floor_later));
    let growth_pct = median_pct.min(floor_pct);
    let after_first = |key: &str| -> (u64, u64) {
        let values: Vec<u64> = rows
            .iter()
            .skip(1)
            .filter_map(|r| r[key].as_u64())
            .collect();
        (
            values.iter().copied().min().unwrap_or(0),
            values.iter().copied().max().unwrap_or(0),
        )
    };
    let (fds, threads) = (after_first("fds"), after_first("threads"));
    // On real time a status client's connection may be open as a figure
    // is read. Threads: a planner's blocking thread may still be there
    // (tokio keeps an idle one for 10 s), and how many a mission needed at
    // once depends on timing; a leak grows by one or more every mission.
    let fd_spread = u64::from(args.real_time);
    let flat = growth_pct <= FLAT_WITHIN_PCT
        && fds.1 - fds.0 <= fd_spread
        && threads.1 - threads.0 <= THREAD_SPREAD;
    println!(
        "{}",
        json!({
            "summary": {
                "missions": rows.len(),
                "rss_kib_median_earlier": { "missions": [FLAT_FROM, half], "kib": earlier },
                "rss_kib_median_later": { "missions": [half + 1, rss.len()], "kib": later },
                "rss_kib_lowest_earlier": floor_earlier,
                "rss_kib_lowest_later": floor_later,
                "rss_median_growth_pct": (median_pct * 10.0).round() / 10.0,
                "rss_floor_growth_pct": (floor_pct * 10.0).round() / 10.0,
                "fds_after_first": [fds.0, fds.1],
                "threads_after_first": [threads.0, threads.1],
                "flat": flat,
            }
        })
    );
    Ok(if flat {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

async fn soak(
    args: &SoakArgs,
    carrier: Carrier,
    scene: mavlaunch_hal::Scene,
    mission: &Path,
) -> anyhow::Result<Vec<Value>> {
    let dir = tempfile::tempdir().context("a directory for the soak")?;
    let CarrierDevices {
        devices,
        sim,
        simulators,
    } = harness::start_carrier(&carrier, scene, args.seed).await?;
    let world = sim.world();
    let daemon = harness::serve(
        dir.path(),
        carrier,
        devices,
        Phase::Idle,
        Some(Box::new(move || world.hand_back_to_dock())),
        args.seed,
    )
    .await?;
    let rows = drive(args, &daemon.socket, mission, &daemon.state_dir, "self").await;
    let stopped = daemon.stop("the soak is done").await;
    simulators.shutdown().await;
    let rows = rows?;
    stopped?;
    Ok(rows)
}

/// The missions over `socket`, measured in process `pid` (`self` or a
/// number) after each.
async fn drive(
    args: &SoakArgs,
    socket: &Path,
    mission: &Path,
    state_dir: &Path,
    pid: &str,
) -> anyhow::Result<Vec<Value>> {
    let mission = mission.display().to_string();
    let mut rows = Vec::new();
    for n in 1..=args.missions {
        let started = ask(
            socket,
            &Request::Start {
                mission: mission.clone(),
            },
        )
        .await?;
        anyhow::ensure!(started["ok"] == true, "mission {n}: {started}");
        let run_dir = PathBuf::from(started["run_dir"].as_str().unwrap_or_default());
        let end = loop {
            let s = ask(socket, &Request::Status).await?;
            let holding = s["holding"].as_str().unwrap_or("");
            match s["phase"].as_str() {
                Some("running") if holding.starts_with("waiting for the operator") => {
                    let c = Request::Confirm {
                        what: Some(ConfirmWhat::Gate),
                        custody: None,
                    };
                    ask(socket, &c).await?;
                }
                Some("running") => {}
                _ => break s,
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        if end["phase"] == "holding" {
            let release = Request::Confirm {
                what: Some(ConfirmWhat::Hold),
                custody: Some(Custody::Docked),
            };
            let r = ask(socket, &release).await?;
            anyhow::ensure!(r["ok"] == true, "mission {n}: releasing the hold: {r}");
        }
        let outcome = std::fs::read(run_dir.join("summary.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
            .map_or(Value::Null, |s| s["outcome"].clone());
        if pid == "self" {
            // The run's own threads (its writers, the recording's) may
            // free what they held after the daemon's trim at the mission's
            // end: what is measured is what is live, not what the
            // allocator has yet to give back.
            mavlaunch::resources::return_free_memory();
        }
        let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count());
        let row = json!({
            "mission": n,
            "outcome": outcome,
            "rss_kib": proc_status(pid, "VmRSS:"),
            // The heap and stacks, apart from the binary's pages read in
            // as more of its code runs (RssFile, which levels off).
            "rss_anon_kib": proc_status(pid, "RssAnon:"),
            "rss_file_kib": proc_status(pid, "RssFile:"),
            "hwm_kib": proc_status(pid, "VmHWM:"),
            "fds": fds,
            "threads": proc_status(pid, "Threads:"),
            "state_bytes": mavlaunch::daemon::retention::bytes_under(state_dir),
            "runs_kept": mavlaunch::daemon::retention::runs_on_disk(state_dir).map_or(0, |r| r.len()),
        });
        // The next mission's peak is its own: the kernel's high-water
        // mark starts again from what is resident now.
        if let Err(e) = std::fs::write(format!("/proc/{pid}/clear_refs"), "5") {
            tracing::warn!("resetting the peak of process {pid}: {e}");
        }
        println!("{row}");
        rows.push(row);
    }
    Ok(rows)
}

/// `mavlaunch daemon` as a child, driven on real time.
async fn soak_child(args: &SoakArgs, mission: &Path) -> anyhow::Result<Vec<Value>> {
    let dir = tempfile::tempdir().context("a directory for the soak")?;
    let state_dir = dir.path().join("state");
    let socket = dir.path().join("control.sock");
    let bin = match &args.daemon_bin {
        Some(b) => b.clone(),
        None => std::env::current_exe()?,
    };
    let mut cmd = std::process::Command::new(bin);
    cmd.arg("daemon")
        .arg("--scene")
        .arg(&args.scene)
        .arg("--socket")
        .arg(&socket)
        .arg("--state-dir")
        .arg(&state_dir)
        .arg("--seed")
        .arg(args.seed.to_string())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    // The child reads its overrides from a carrier file of its own.
    let carrier_file = dir.path().join("carrier.toml");
    match &args.carrier {
        Some(c) => {
            anyhow::ensure!(
                args.keep_runs.is_none(),
                "--real-time with --carrier: set keep_runs and the battery in that file"
            );
            cmd.arg("--carrier").arg(c);
        }
        None => {
            let mut text = format!(
                "[sim]\ntello = {{ battery_pct = {:.1} }}\n",
                args.battery_pct
            );
            if let Some(keep) = args.keep_runs {
                text.push_str(&format!("\n[daemon]\nkeep_runs = {keep}\n"));
            }
            std::fs::write(&carrier_file, text)?;
            cmd.arg("--carrier").arg(&carrier_file);
        }
    }
    let mut child = cmd.spawn().context("starting mavlaunch daemon")?;
    let pid = child.id().to_string();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while UnixStream::connect(&socket).await.is_err() {
        anyhow::ensure!(
            tokio::time::Instant::now() < deadline,
            "the daemon never listened"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let rows = drive(args, &socket, mission, &state_dir, &pid).await;
    let _ = child.kill();
    let _ = child.wait();
    rows
}
