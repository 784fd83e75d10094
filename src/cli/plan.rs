//! `mavlaunch plan`: Algorithm 1 at a mission's site in a map (an OctoMap
//! `.bt`) or a scene, then the classification of the whole launch region.
//!
//! Writes `plan.json` (the chosen pose, the arm's trajectory, the takeoff
//! prediction, the counts and timings), `launch-region.png` (top and side
//! views) and `launch-region.json` (every candidate, for 3-D viewers) to
//! `--out`, and prints a summary. Exit status 0 when a launch is found, 3
//! when no candidate is feasible, 2 on bad input.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, anyhow};
use clap::{ArgGroup, Args};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::json;

use mavlaunch::config::{self, Carrier, ConfigErrors, Mission};
use mavlaunch::launch::report::{CLASSES, counts_json, launch_json, region_summary, xyz};
use mavlaunch::launch::{
    Classified, LaunchError, LaunchPlan, LaunchSetup, LaunchSetupError, PlanReport,
    RejectionCounts, class_name, classify_region, classify_rest, search, wrapped_deg,
};
use mavlaunch::map::{DEFAULT_MAX_VOXELS, OccupancyMap, read_bt};
use mavlaunch::site::{MapCoverage, Site};

use super::out::BAD_INPUT;

/// Exit status when no candidate passes every check.
const NO_FEASIBLE_LAUNCH: u8 = 3;

#[derive(Debug, Args)]
#[command(group(ArgGroup::new("world").required(true).args(["map", "scene"])))]
pub struct PlanArgs {
    /// Mission file (TOML or YAML).
    #[arg(value_name = "MISSION")]
    mission: PathBuf,
    /// Carrier file; the built-in carrier when absent.
    #[arg(long, value_name = "FILE")]
    carrier: Option<PathBuf>,
    /// The launch region's occupancy map (OctoMap binary tree).
    #[arg(long, value_name = "MAP.bt")]
    map: Option<PathBuf>,
    /// A scene file, rasterised into the map at the mission's voxel size.
    #[arg(long, value_name = "SCENE")]
    scene: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
    /// Classify the region with check 4 too (a path to every valid pose).
    #[arg(long)]
    paths: bool,
    /// Skip the PNG figure (the region is still classified and written as
    /// JSON).
    #[arg(long)]
    no_figure: bool,
}

/// The largest `.bt` map read, in bytes (512 MiB).
pub const MAX_BT_BYTES: u64 = 512 << 20;

/// The validated inputs.
struct Inputs {
    mission: Mission,
    carrier: Carrier,
    map: OccupancyMap,
}

/// Reads every input, collecting every problem of every file.
fn load(args: &PlanArgs) -> Result<Inputs, Vec<String>> {
    let mut problems = Vec::new();
    let mut located = |e: ConfigErrors| problems.extend(e.iter().map(ToString::to_string));
    let mission = config::load_mission(&args.mission)
        .map_err(&mut located)
        .ok();
    let carrier = match &args.carrier {
        Some(p) => config::load_carrier(p).map_err(&mut located).ok(),
        None => Some(Carrier::builtin()),
    };
    let scene = match &args.scene {
        Some(p) => config::load_scene(p).map_err(&mut located).ok(),
        None => None,
    };
    let map = match (&args.map, &scene, &mission) {
        (Some(p), _, _) => match mavlaunch::input::read_regular(p, MAX_BT_BYTES) {
            Ok(bytes) => read_bt(&bytes, DEFAULT_MAX_VOXELS)
                .map_err(|e| problems.push(format!("{}: {e}", p.display())))
                .ok(),
            Err(e) => {
                problems.push(format!("{}: {e}", p.display()));
                None
            }
        },
        (None, Some(scene), Some(mission)) => {
            match OccupancyMap::from_scene(scene, mission.launch.voxel_m) {
                Ok(map) => Some(map),
                Err(e) => {
                    problems.push(format!("{}: {e}", args.scene_name()));
                    None
                }
            }
        }
        _ => None,
    };
    match (mission, carrier, map) {
        (Some(mission), Some(carrier), Some(map)) if problems.is_empty() => Ok(Inputs {
            mission,
            carrier,
            map,
        }),
        _ => Err(problems),
    }
}

impl PlanArgs {
    fn scene_name(&self) -> String {
        self.scene
            .as_deref()
            .map_or_else(String::new, |p| p.display().to_string())
    }
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

pub fn run(args: &PlanArgs) -> anyhow::Result<ExitCode> {
    let inputs = match load(args) {
        Ok(inputs) => inputs,
        Err(problems) => {
            // Nothing is left to tell if stderr itself fails.
            let mut stderr = std::io::stderr().lock();
            for p in problems {
                let _ = writeln!(stderr, "{p}");
            }
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    let Inputs {
        mission,
        carrier,
        map,
    } = inputs;

    let t = Instant::now();
    let site = Site::nominal(
        std::sync::Arc::new(carrier.clone()),
        std::sync::Arc::new(mission.clone()),
    );
    let setup = match LaunchSetup::new(&site, &map, MapCoverage::Whole, None) {
        Ok(s) => s,
        Err(e @ LaunchSetupError::StartInCollision { .. }) => {
            let _ = writeln!(std::io::stderr(), "mavlaunch: error: {e}");
            return Ok(ExitCode::from(BAD_INPUT));
        }
        Err(e) => return Err(anyhow!(e).context("setting up the launch search")),
    };
    let setup_ms = ms(t);
    let problem = setup.problem();

    // Algorithm 1 alone, timed; then the same search again explaining:
    // its verdicts on what it examined (check 4 included), checks 1–3 on
    // the rest of the region (the same answer: the search is
    // deterministic).
    let t = Instant::now();
    let found = search(&problem, false, None).found;
    let search_ms = ms(t);
    let bar = progress_bar();
    let t = Instant::now();
    let searched = search(&problem, true, None);
    debug_assert_eq!(searched.found, found);
    let (launch, rejected, examined) = match found {
        Ok(plan) => {
            let (r, e) = (plan.rejected, plan.examined);
            (Some(plan), r, e)
        }
        Err(LaunchError::NoFeasibleLaunch { examined, rejected }) => (None, rejected, examined),
        Err(e @ LaunchError::Cancelled { .. }) => return Err(anyhow!(e)),
    };
    let mut classified = searched.classified;
    classify_rest(&problem, &mut classified);
    if args.paths {
        // Check 4 on the rest of the region too; the search's own verdicts
        // stand for what it examined.
        let region = classify_region(&problem, true, None, &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })
        .map_err(|e| anyhow!(e))?;
        for (mine, theirs) in classified.iter_mut().zip(region).skip(examined) {
            mine.class = theirs.class;
        }
    }
    bar.finish_and_clear();
    let classify_ms = ms(t);

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let timings = json!({
        "setup_ms": setup_ms,
        "search_ms": search_ms,
        "classification_ms": classify_ms,
    });
    let title = format!(
        "Launch region of mission “{}” (carrier “{}”)",
        mission.name, carrier.name
    );
    let report = PlanReport {
        title: &title,
        setup: &setup,
        map: &map,
        launch: launch.as_ref(),
        rejected: &rejected,
        examined,
        classified: &classified,
        path_checked: &searched.path_checked,
        paths: args.paths,
    };
    let extra = json!({
        "mission": mission.name,
        "carrier": carrier.name,
        "timings": timings,
    });
    let written = report.write(&args.out, extra, !args.no_figure)?;
    let region = region_summary(&classified, args.paths);

    let mut lines = Vec::new();
    if args.json {
        let summary = json!({
            "found": launch.is_some(),
            "launch": launch.as_ref().map(launch_json),
            "rejected": counts_json(&rejected),
            "examined": examined,
            "region": region,
            "timings": timings,
            "files": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        });
        lines.push(summary.to_string());
    } else {
        summary_lines(
            &mut lines,
            &mission,
            &carrier,
            &setup,
            launch.as_ref(),
            &rejected,
            examined,
        );
        lines.push(format!(
            "region:      {} candidates{}: {}",
            classified.len(),
            if args.paths { " (with paths)" } else { "" },
            region_counts_line(&classified)
        ));
        lines.push(format!(
            "timing:      setup {setup_ms:.1} ms, search {search_ms:.1} ms, classification {classify_ms:.1} ms"
        ));
        for p in &written {
            lines.push(format!("wrote        {}", p.display()));
        }
    }
    let mut text = lines.join("\n");
    text.push('\n');
    let mut stdout = super::out::stdout();
    stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
        .context("writing the summary")?;
    Ok(if launch.is_some() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(NO_FEASIBLE_LAUNCH)
    })
}

/// A progress bar on stderr when it is a terminal, hidden otherwise.
fn progress_bar() -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
    let style =
        ProgressStyle::with_template("classifying the region [{wide_bar}] {pos}/{len} ({elapsed})")
            .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style.progress_chars("=> "));
    bar
}

fn region_counts_line(classified: &[Classified]) -> String {
    CLASSES
        .iter()
        .map(|&class| {
            let n = classified.iter().filter(|c| c.class == class).count();
            format!("{n} {}", class_name(class).replace('_', "-"))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The human summary of the search, a line each.
fn summary_lines(
    lines: &mut Vec<String>,
    mission: &Mission,
    carrier: &Carrier,
    setup: &LaunchSetup,
    launch: Option<&LaunchPlan>,
    rejected: &RejectionCounts,
    examined: usize,
) {
    let l0 = xyz(&setup.world_from_l0);
    lines.push(format!(
        "mission:     {} (carrier {})",
        mission.name, carrier.name
    ));
    lines.push(format!(
        "L0:          ({:.3}, {:.3}, {:.3}) m (world)",
        l0[0], l0[1], l0[2]
    ));
    match launch {
        Some(l) => {
            let c = &l.candidate;
            let p = xyz(&c.world_from_mav);
            let off = c.lattice.map(|i| f64::from(i) * setup.voxel_m);
            lines.push(format!(
                "launch:      ({:.3}, {:.3}, {:.3}) m (world), yaw {:.1} deg; {:.3} m from L0 \
                 (x {:+.2}, y {:+.2}, z {:+.2} m in the lattice)",
                p[0],
                p[1],
                p[2],
                wrapped_deg(c.yaw_rad),
                c.distance_m,
                off[0],
                off[1],
                off[2]
            ));
            lines.push(format!(
                "examined:    {examined} candidates, rejected {rejected}"
            ));
            let t = &l.plan.trajectory;
            lines.push(format!(
                "trajectory:  {} waypoints, {:.2} s, {} samples at {:.0} Hz",
                l.plan.waypoints.len(),
                t.duration_s,
                t.positions_rad.len(),
                setup.planner.rate_hz
            ));
        }
        None => lines.push(format!(
            "no feasible launch among {examined} candidates: {rejected}"
        )),
    }
    let p = &setup.takeoff;
    lines.push(format!(
        "takeoff:     dip {:.3} m, lowest at {:.2} s, settled at {:.2} s",
        p.dip_m, p.lowest_at_s, p.settle_time_s
    ));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_read_in_check_order() {
        let r = RejectionCounts {
            blocked: 1,
            takeoff_unsafe: 2,
            unreachable: 3,
            held_collides: 4,
            path_infeasible: 5,
        };
        assert_eq!(
            r.to_string(),
            "1 blocked, 2 takeoff-unsafe, 3 unreachable, 4 colliding with the MAV held, 5 without a path"
        );
        assert_eq!(counts_json(&r)["unreachable"], 3);
        assert_eq!(counts_json(&r)["held_collides"], 4);
    }
}
