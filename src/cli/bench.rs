//! `mavlaunch bench planning`: plan a seeded set of queries at a mission's
//! site in a scene, report timing and success, and optionally write the
//! same problem for the OMPL + FCL peer.

use super::out::outln;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, anyhow};
use clap::{Args, Subcommand};

use mavlaunch::config::{self, Carrier};
use mavlaunch::launch::REST_JOINTS;
use mavlaunch::planning::{
    PlanError, PlannerParams, PlanningError, RrtParams, path_length, peer_problem, plan, queries,
    site_setup,
};
use mavlaunch::site::Tool;

#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    command: BenchCommand,
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Plan seeded queries in a scene and report timing and success.
    Planning(PlanningArgs),
    /// Read a recording's depth frames and turn them into points, per frame.
    Bag(super::bench_bag::BagBenchArgs),
    /// What the ROS 2 tap adds to the supervisor's work, per sample, with
    /// a run folder's events.
    Tap(super::bench_tap::TapBenchArgs),
    /// Missions one after another in one daemon (paused clock): resident
    /// memory, descriptors, threads and disk after each.
    Soak(super::bench_soak::SoakArgs),
    /// Whole missions on the simulated carrier over many seeds, on paused
    /// time and several at once: completion, aborts, repositions,
    /// PlanLaunch's time and the launch's distance from L0.
    Missions(super::bench_missions::MissionsBenchArgs),
}

#[derive(Debug, Args)]
struct PlanningArgs {
    /// Mission file (its site and launch region place the queries).
    #[arg(long, default_value = "missions/lab-mockup.toml")]
    mission: PathBuf,
    /// Carrier file; the built-in carrier when absent.
    #[arg(long)]
    carrier: Option<PathBuf>,
    /// Scene file, rasterised into the map.
    #[arg(long, default_value = "missions/scenes/lab-mockup.toml")]
    scene: PathBuf,
    /// Number of queries (1 to 100 000: each is planned and kept).
    #[arg(long, default_value_t = 100, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100_000))]
    queries: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// RRT-Connect iteration budget per query [default: the mission's
    /// `planning.planning_iterations`].
    /// (100 to 10 000 000, as the mission file's key.)
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(100..=10_000_000))]
    max_iterations: Option<usize>,
    /// Also write the problem for the peer harness (JSON).
    #[arg(long, value_name = "FILE")]
    export: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Skip the failure diagnoses (each failed query planned again to the
    /// rest configuration with ten times the budget), for sweeps over many
    /// seeds that count solved and invalid trajectories only.
    #[arg(long)]
    no_diagnoses: bool,
}

pub fn run(args: &BenchArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        BenchCommand::Planning(b) => planning(b),
        BenchCommand::Bag(b) => super::bench_bag::run(b),
        BenchCommand::Tap(b) => super::bench_tap::run(b),
        BenchCommand::Soak(b) => super::bench_soak::run(b),
        BenchCommand::Missions(b) => super::bench_missions::run(b),
    }
}

/// The `p` quantile (0 to 1) of `sorted`, the nearest sample; NaN when
/// there is none.
pub(super) fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// CPU time (s) the calling thread has used: on a machine shared with
/// other work, what a query cost regardless of the time it waited for a
/// core.
fn thread_cpu_s() -> f64 {
    mavlaunch::cpu_time::thread_cpu_s().unwrap_or(f64::NAN)
}

fn planning(args: &PlanningArgs) -> anyhow::Result<ExitCode> {
    let carrier = match &args.carrier {
        Some(p) => config::load_carrier(p).map_err(|e| anyhow!("{e}"))?,
        None => Carrier::builtin(),
    };
    let mission = config::load_mission(&args.mission).map_err(|e| anyhow!("{e}"))?;
    let max_iterations = args
        .max_iterations
        .unwrap_or(mission.planning.planning_iterations);
    let scene = config::load_scene(&args.scene).map_err(|e| anyhow!("{e}"))?;
    let setup = site_setup(&carrier, &mission, &scene, Tool::ClosedWithMav)
        .context("setting up the site")?;
    let qs = queries(&setup, args.queries, args.seed);
    if let Some(path) = &args.export {
        let problem = peer_problem(&setup, &qs, 5.0);
        std::fs::write(path, serde_json::to_vec(&problem)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let checker = &setup.checker;
    // Configuration check time over the queries' start configurations.
    let starts: Vec<_> = qs.iter().map(|q| q.start).collect();
    let reps = 10_000usize.div_ceil(starts.len().max(1));
    let t = Instant::now();
    let mut free = 0usize;
    for _ in 0..reps {
        for s in &starts {
            free += usize::from(std::hint::black_box(checker.config_free(s)));
        }
    }
    let check_us = t.elapsed().as_secs_f64() * 1e6 / (reps * starts.len()).max(1) as f64;
    std::hint::black_box(free);

    let mut times_ms = Vec::new();
    let mut cpu_times_ms = Vec::new();
    let mut per_query = Vec::new();
    let mut failures = Vec::new();
    let mut invalid = 0usize;
    let mut lengths = Vec::new();
    // Every query's outcome and waypoints, to the bit: the same seed must
    // give the same digest on every machine.
    let mut digest = crc32fast::Hasher::new();
    for (i, q) in qs.iter().enumerate() {
        let params = PlannerParams {
            rrt: RrtParams {
                seed: args.seed.wrapping_add(i as u64),
                max_iterations,
                ..RrtParams::default()
            },
            max_velocity_rad_s: carrier.arm.max_velocity_rad_s,
            max_acceleration_rad_s2: carrier.arm.max_acceleration_rad_s2,
            ..PlannerParams::default()
        };
        let (t, cpu) = (Instant::now(), thread_cpu_s());
        let result = plan(checker, &q.start, &q.goals, &params, None);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let cpu_ms = (thread_cpu_s() - cpu) * 1e3;
        match result {
            Ok(p) => {
                digest.update(&[1]);
                for w in &p.waypoints {
                    for v in w {
                        digest.update(&v.to_bits().to_le_bytes());
                    }
                }
                times_ms.push(ms);
                cpu_times_ms.push(cpu_ms);
                per_query.push(
                    serde_json::json!({"id": i, "solved": true, "total_ms": ms, "cpu_ms": cpu_ms}),
                );
                lengths.push(path_length(&p.waypoints));
                let ok =
                    p.trajectory
                        .positions_rad
                        .iter()
                        .all(|s| checker.config_free(s))
                        && p.trajectory.velocities_rad_s.iter().all(|v| {
                            (0..6).all(|j| v[j].abs() <= params.max_velocity_rad_s[j] + 1e-9)
                        });
                if !ok {
                    invalid += 1;
                }
            }
            Err(e) => {
                digest.update(&[0]);
                per_query.push(serde_json::json!({"id": i, "solved": false, "total_ms": ms}));
                failures.push((i, e));
            }
        }
    }
    // For each failure: does the start, and does any goal, connect to the
    // rest configuration with a ten times larger budget? A goal that cannot
    // while the start can lies in a pocket of free space no path reaches.
    let rest = REST_JOINTS;
    let diagnose = |from: &[f64; 6]| -> bool {
        let params = PlannerParams {
            rrt: RrtParams {
                max_iterations: max_iterations.saturating_mul(10),
                ..RrtParams::default()
            },
            ..PlannerParams::default()
        };
        checker.config_free(&rest) && plan(checker, from, &[rest], &params, None).is_ok()
    };
    let mut diagnoses = Vec::new();
    for (i, _) in failures.iter().filter(|_| !args.no_diagnoses) {
        let q = &qs[*i];
        let start_ok = diagnose(&q.start);
        let goal_ok = q.goals.iter().any(&diagnose);
        diagnoses.push(serde_json::json!({"query": i, "start_reaches_rest": start_ok, "a_goal_reaches_rest": goal_ok}));
    }
    let mut sorted = times_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let median = percentile(&sorted, 0.5);
    let p95 = percentile(&sorted, 0.95);
    let mean = sorted.iter().sum::<f64>() / sorted.len().max(1) as f64;
    cpu_times_ms.sort_by(f64::total_cmp);
    let median_cpu = percentile(&cpu_times_ms, 0.5);
    let failure_kinds: Vec<String> = failures
        .iter()
        .map(|(i, e)| format!("query {i}: {e}"))
        .collect();
    let report = serde_json::json!({
        "queries": qs.len(),
        "solved": times_ms.len(),
        "invalid_trajectories": invalid,
        "plans_crc32": format!("{:08x}", digest.finalize()),
        "median_ms": median,
        "median_cpu_ms": median_cpu,
        "wide_kernel": checker.wide_kernel(),
        "p95_ms": p95,
        "mean_ms": mean,
        "max_ms": sorted.last().copied().unwrap_or(f64::NAN),
        "config_check_us": check_us,
        "mean_path_length_rad": lengths.iter().sum::<f64>() / lengths.len().max(1) as f64,
        "failures": failure_kinds,
        "failure_diagnoses": diagnoses,
        "per_query": per_query,
        "obstacle_voxels": checker.environment().obstacle_cubes().count(),
    });
    if args.json {
        outln!("{report}")?;
    } else {
        outln!("queries:            {}", qs.len())?;
        outln!(
            "solved:             {} ({} invalid trajectories)",
            times_ms.len(),
            invalid
        )?;
        outln!("plan + shortcut:    median {median:.3} ms, p95 {p95:.3} ms, mean {mean:.3} ms")?;
        outln!(
            "  thread CPU time:  median {median_cpu:.3} ms (batch kernel: {})",
            if checker.wide_kernel() {
                "AVX2"
            } else {
                "scalar"
            }
        )?;
        outln!("config check:       {check_us:.2} us")?;
        outln!(
            "plans digest:       {}",
            report["plans_crc32"].as_str().unwrap_or("")
        )?;
        for (i, f) in failure_kinds.iter().enumerate() {
            match diagnoses.get(i) {
                Some(d) => outln!(
                    "failed:             {f} (start reaches rest: {}, a goal reaches rest: {})",
                    d["start_reaches_rest"],
                    d["a_goal_reaches_rest"]
                )?,
                None => outln!("failed:             {f}")?,
            }
        }
        if let Some(p) = &args.export {
            outln!("wrote {}", p.display())?;
        }
    }
    // A query left without a path within the budget is a result, not an
    // error; an invalid trajectory or any other failure is.
    let sound = invalid == 0
        && failures
            .iter()
            .all(|(_, e)| matches!(e, PlanningError::Plan(PlanError::BudgetExhausted { .. })));
    Ok(if sound {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
