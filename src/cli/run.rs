//! `mavlaunch run MISSION`: a whole mission in one process, on the
//! simulated carrier by default, leaving a run folder.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context as _;
use clap::Args;
use serde_json::json;

use mavlaunch::config::{self, Carrier, Mission};
use mavlaunch::simulated;
use mavlaunch::supervisor::context::Ctx;
use mavlaunch::supervisor::events::{EventKind, Recorder};
use mavlaunch::supervisor::{Outcome, run_mission};

/// Exit status for bad input (files, arguments).
const BAD_INPUT: u8 = 2;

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
}

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let mut problems = Vec::new();
    let mission = config::load_mission(&args.mission)
        .map_err(|e| problems.extend(e.iter().map(ToString::to_string)))
        .ok();
    let carrier = match &args.carrier {
        Some(p) => config::load_carrier(p)
            .map_err(|e| problems.extend(e.iter().map(ToString::to_string)))
            .ok(),
        None => Some(Carrier::builtin()),
    };
    let (Some(mission), Some(carrier)) = (mission, carrier) else {
        for p in problems {
            eprintln!("{p}");
        }
        return Ok(ExitCode::from(BAD_INPUT));
    };
    let mission_name = args.mission.display().to_string();
    let Some(scene_rel) = mission.site.scene.clone() else {
        eprintln!(
            "{mission_name}: site.scene: the simulated carrier needs a scene: add `scene = \"scenes/….toml\"` to [site]"
        );
        return Ok(ExitCode::from(BAD_INPUT));
    };
    if mission.pick_up.grasp_force_n > carrier.gripper.max_force_n {
        eprintln!(
            "{mission_name}: pick_up.grasp_force_n: {} N is more than the carrier's gripper.max_force_n of {} N",
            mission.pick_up.grasp_force_n, carrier.gripper.max_force_n
        );
        return Ok(ExitCode::from(BAD_INPUT));
    }
    let scene_path = args
        .mission
        .parent()
        .unwrap_or(Path::new("."))
        .join(&scene_rel);
    let scene = match config::load_scene(&scene_path) {
        Ok(s) => s,
        Err(errors) => {
            for e in errors.iter() {
                eprintln!("{e}");
            }
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_run_dir(&mission));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let outcome = runtime.block_on(mission_in_sim(
        carrier,
        mission,
        scene,
        out.clone(),
        args.seed,
    ))?;
    runtime.shutdown_timeout(std::time::Duration::from_secs(1));
    print_outcome(&outcome, &out);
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
    PathBuf::from("runs").join(format!("{}-{safe}", utc_stamp(secs)))
}

/// `YYYYMMDDTHHMMSSZ` for seconds since the epoch.
fn utc_stamp(secs: u64) -> String {
    let days = secs / 86_400;
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

async fn mission_in_sim(
    carrier: Carrier,
    mission: Mission,
    scene: mavlaunch_hal::Scene,
    out: PathBuf,
    seed: u64,
) -> anyhow::Result<Outcome> {
    let sim = simulated::start(&carrier, scene, mavlaunch_hal::Pose::identity(), seed)
        .await
        .context("starting the simulated carrier")?;
    let recorder = Recorder::to_file(&out.join("events.jsonl"))
        .with_context(|| format!("creating {}", out.join("events.jsonl").display()))?;
    let (_control_tx, control_rx) = tokio::sync::mpsc::unbounded_channel();
    let (abort_tx, abort_rx) = tokio::sync::mpsc::unbounded_channel();
    let (mut ctx, status) = Ctx::new(
        sim.devices,
        Arc::new(carrier),
        Arc::new(mission),
        recorder,
        control_rx,
        true,
        Some(out.clone()),
        seed,
    );
    // Ctrl-C aborts the mission through the abort ladder.
    let ctrl_c = tokio::spawn(async move {
        if tokio::signal::ctrl_c().await.is_ok() {
            let _ = abort_tx.send("interrupted (Ctrl-C)".to_owned());
        }
    });
    let display = tokio::spawn(show_progress(status));
    let outcome = run_mission(&mut ctx, abort_rx).await;
    ctrl_c.abort();
    display.abort();
    ctx.record(EventKind::Note {
        message: "run ended".into(),
        data: json!({ "exit_code": outcome.exit_code }),
    });
    write_summary(&ctx, &outcome, &out)?;
    sim.tello.shutdown().await;
    Ok(outcome)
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

fn write_summary(ctx: &Ctx, outcome: &Outcome, out: &Path) -> anyhow::Result<()> {
    let custody: Vec<_> = ctx
        .recorder
        .events()
        .iter()
        .filter_map(|e| match &e.what {
            EventKind::Custody { from, to } => {
                Some(json!({ "t_s": e.t_s, "state": e.state, "from": from, "to": to }))
            }
            _ => None,
        })
        .collect();
    let outcome_name = match outcome.exit_code {
        0 => "completed",
        3 => "aborted safely",
        _ => "aborted on a fault",
    };
    let doc = json!({
        "format": "mavlaunch-run/1",
        "mission": ctx.mission.name,
        "carrier": ctx.carrier.name,
        "seed": ctx.seed,
        "outcome": outcome_name,
        "final_state": outcome.state,
        "final_custody": outcome.custody,
        "exit_code": outcome.exit_code,
        "fault": outcome.fault.as_ref().map(|f| json!({ "cause": f.cause, "state_path": f.state_path, "action": f.action, "attempt": f.attempt, "chain": f.chain })),
        "abort": outcome.abort,
        "durations_s": outcome.durations_s.iter().map(|(s, d)| json!({ "state": s, "seconds": d })).collect::<Vec<_>>(),
        "custody_history": custody,
        "launch": { "xyz_m": outcome.launch_xyz_m, "yaw_deg": outcome.launch_yaw_rad.map(f64::to_degrees) },
        "dip_m": { "predicted": outcome.predicted_dip_m, "observed": outcome.hover.map(|h| h.observed_dip_m) },
        "hover": outcome.hover,
        "video": { "frames": outcome.video_frames, "bytes": outcome.video_bytes },
        "event_record_error": ctx.recorder.write_error(),
    });
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("writing {}", path.display()))
}

fn print_outcome(outcome: &Outcome, out: &Path) {
    for (state, secs) in &outcome.durations_s {
        println!("{:>14}  {secs:8.2} s", state.name());
    }
    match &outcome.fault {
        None => println!("mission completed; MAV {}", outcome.custody),
        Some(f) => println!("mission aborted: {f}; MAV {}", outcome.custody),
    }
    println!("run folder: {}", out.display());
}
