//! `mavlaunch bench missions MISSION --seeds A..B`: whole missions on the
//! simulated carrier, one per seed, each on a paused tokio clock (the
//! simulators' time passes as fast as the computations allow), several at
//! once on threads of their own, so fifty missions take minutes. The
//! simulated base's arrival error can be set from the command line. It
//! prints a table per seed and a summary: completed, aborted and why, the
//! repositions, PlanLaunch's computation time (median and worst, CPU and
//! wall) and the launch's distance from L0.
//!
//! PlanLaunch's time is what its computations took (their threads' CPU
//! time and wall time), not the paused clock's, on which a computation
//! takes none.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context as _;
use clap::Args;
use serde_json::json;

use super::bench::percentile;
use super::out::outln;
use mavlaunch::local_run::run_local_with;
use mavlaunch::run_folder::Record;
use mavlaunch::site::Site;
use mavlaunch::supervisor::{Outcome, StateId};

use super::out::errln;

#[derive(Debug, Args)]
pub struct MissionsBenchArgs {
    /// The mission file (TOML or YAML); its scene is the simulated world.
    pub mission: PathBuf,
    /// The seeds, `A..B` (both included) or one seed.
    #[arg(long, value_parser = parse_seeds, default_value = "1..10")]
    pub seeds: (u64, u64),
    /// The carrier file; the built-in paper carrier when absent.
    #[arg(long)]
    pub carrier: Option<PathBuf>,
    /// How far from its goal the simulated base stops, in [0, 0.5] m
    /// (replaces the carrier's `[sim] base.arrival_error_m`).
    #[arg(long)]
    pub arrival_error_m: Option<f64>,
    /// How far off its heading the simulated base stops, in [0, 30]
    /// degrees (replaces `arrival_yaw_error_deg`).
    #[arg(long)]
    pub arrival_yaw_error_deg: Option<f64>,
    /// Missions run at once [default: the machine's cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Keep each mission's run folder as `DIR/seed-N` (otherwise they go
    /// to a temporary folder, removed at the end).
    #[arg(long, value_name = "DIR")]
    pub keep: Option<PathBuf>,
    /// Print the per-seed results and the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn parse_seeds(s: &str) -> Result<(u64, u64), String> {
    let (a, b) = match s.split_once("..") {
        Some((a, b)) => (a, b),
        None => (s, s),
    };
    let parse = |t: &str| {
        t.trim()
            .parse::<u64>()
            .map_err(|_| format!("{t:?} is not a seed (a whole number)"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if a > b {
        return Err(format!("{a}..{b}: the first seed is above the last"));
    }
    if b - a >= 10_000 {
        return Err(format!("{a}..{b}: at most 10 000 seeds"));
    }
    Ok((a, b))
}

/// One mission's result.
#[derive(Debug, Clone)]
struct SeedResult {
    seed: u64,
    completed: bool,
    /// The abort's cause and message, when it aborted.
    aborted: Option<(String, String)>,
    repositions: usize,
    /// PlanLaunch's computations, summed over its entries.
    plan_cpu_s: f64,
    plan_wall_s: f64,
    /// How far the chosen launch lies from L0.
    launch_from_l0_m: Option<f64>,
    /// How far from its goal the base stopped first.
    wall_s: f64,
    /// ExecuteLaunch's computations (the second opinion, the last look).
    execute_cpu_s: f64,
    /// What each last look led to (`carried_on`, `replanned`, `aborted`).
    last_looks: Vec<&'static str>,
}

fn result_of(seed: u64, outcome: &Outcome, world_l0: [f64; 3], wall_s: f64) -> SeedResult {
    let (plan_cpu_s, plan_wall_s) = outcome
        .compute
        .iter()
        .filter(|(s, _)| *s == StateId::PlanLaunch)
        .fold((0.0, 0.0), |(c, w), (_, cost)| {
            (c + cost.cpu_s, w + cost.wall_s)
        });
    SeedResult {
        seed,
        completed: outcome.state == StateId::Done,
        aborted: outcome
            .fault
            .as_ref()
            .map(|f| (format!("{:?}", f.cause), f.to_string())),
        repositions: outcome.repositions.len(),
        plan_cpu_s,
        plan_wall_s,
        launch_from_l0_m: outcome.launch_xyz_m.map(|p| {
            let d: f64 = (0..3).map(|i| (p[i] - world_l0[i]).powi(2)).sum();
            d.sqrt()
        }),
        wall_s,
        execute_cpu_s: outcome
            .compute
            .iter()
            .filter(|(s, _)| *s == StateId::ExecuteLaunch)
            .map(|(_, cost)| cost.cpu_s)
            .sum(),
        last_looks: outcome.last_looks.iter().map(|l| l.action).collect(),
    }
}

pub fn run(args: &MissionsBenchArgs) -> anyhow::Result<ExitCode> {
    let (mut carrier, mission, scene) =
        match super::run::load_run_inputs(&args.mission, args.carrier.as_deref()) {
            Ok(inputs) => inputs,
            Err(code) => return Ok(code),
        };
    if let Some(e) = args.arrival_error_m {
        if !(0.0..=0.5).contains(&e) {
            errln!("--arrival-error-m: {e} is outside [0, 0.5]");
            return Ok(ExitCode::from(2));
        }
        carrier.sim.base.arrival_error_m = e;
    }
    if let Some(d) = args.arrival_yaw_error_deg {
        if !(0.0..=30.0).contains(&d) {
            errln!("--arrival-yaw-error-deg: {d} is outside [0, 30]");
            return Ok(ExitCode::from(2));
        }
        carrier.sim.base.arrival_yaw_error_rad = d.to_radians();
    }
    let world_l0 = {
        let site = Site::nominal(
            std::sync::Arc::new(carrier.clone()),
            std::sync::Arc::new(mission.clone()),
        );
        let t = site.world_from_l0().translation.vector;
        [t.x, t.y, t.z]
    };
    let temp;
    let root: &Path = match &args.keep {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            dir
        }
        None => {
            temp = tempfile::tempdir().context("a temporary folder for the runs")?;
            temp.path()
        }
    };
    let seeds: Vec<u64> = (args.seeds.0..=args.seeds.1).collect();
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, seeds.len().max(1));
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::with_capacity(seeds.len()));
    let started = std::time::Instant::now();
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let work = || -> anyhow::Result<()> {
            loop {
                let Some(&seed) = seeds.get(next.fetch_add(1, Ordering::Relaxed)) else {
                    return Ok(());
                };
                let runtime = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .start_paused(true)
                    .build()
                    .context("starting a paused runtime")?;
                let out = root.join(format!("seed-{seed}"));
                let t = std::time::Instant::now();
                let outcome = runtime
                    .block_on(run_local_with(
                        carrier.clone(),
                        mission.clone(),
                        scene.clone(),
                        &out,
                        seed,
                        Record::Off,
                        None,
                        |_, _| {},
                    ))
                    .with_context(|| format!("seed {seed}"))?;
                let r = result_of(seed, &outcome, world_l0, t.elapsed().as_secs_f64());
                if let Ok(mut all) = results.lock() {
                    all.push(r);
                }
            }
        };
        let handles: Vec<_> = (1..jobs).map(|_| scope.spawn(work)).collect();
        work()?;
        for h in handles {
            h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))?;
        }
        Ok(())
    })?;
    let wall_s = started.elapsed().as_secs_f64();
    let mut results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a mission thread panicked"))?;
    results.sort_by_key(|r| r.seed);
    report(args, &carrier, &results, jobs, wall_s)?;
    Ok(ExitCode::SUCCESS)
}

fn report(
    args: &MissionsBenchArgs,
    carrier: &mavlaunch::config::Carrier,
    results: &[SeedResult],
    jobs: usize,
    wall_s: f64,
) -> anyhow::Result<()> {
    let n = results.len();
    let completed = results.iter().filter(|r| r.completed).count();
    let mut causes: std::collections::BTreeMap<String, usize> = Default::default();
    for r in results {
        if let Some((cause, _)) = &r.aborted {
            *causes.entry(cause.clone()).or_default() += 1;
        }
    }
    let sorted = |f: fn(&SeedResult) -> Option<f64>| {
        let mut v: Vec<f64> = results.iter().filter_map(f).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let cpu = sorted(|r| Some(r.plan_cpu_s));
    let wall = sorted(|r| Some(r.plan_wall_s));
    let dist = sorted(|r| r.launch_from_l0_m);
    let exec = sorted(|r| Some(r.execute_cpu_s));
    // Missions whose last look found the way blocked at least once.
    let blocked = results
        .iter()
        .filter(|r| {
            r.last_looks
                .iter()
                .any(|a| matches!(*a, "replanned" | "aborted"))
        })
        .count();
    let repositioned = results.iter().filter(|r| r.repositions > 0).count();
    let worst_seed = |f: fn(&SeedResult) -> f64| {
        results
            .iter()
            .max_by(|a, b| f(a).total_cmp(&f(b)))
            .map(|r| r.seed)
    };
    let base = &carrier.sim.base;
    if args.json {
        let per_seed: Vec<_> = results
            .iter()
            .map(|r| {
                json!({
                    "seed": r.seed,
                    "completed": r.completed,
                    "abort_cause": r.aborted.as_ref().map(|a| &a.0),
                    "abort": r.aborted.as_ref().map(|a| &a.1),
                    "repositions": r.repositions,
                    "plan_launch_cpu_s": r.plan_cpu_s,
                    "plan_launch_wall_s": r.plan_wall_s,
                    "launch_from_l0_m": r.launch_from_l0_m,
                    "mission_wall_s": r.wall_s,
                    "execute_launch_cpu_s": r.execute_cpu_s,
                    "last_look": r.last_looks,
                })
            })
            .collect();
        let doc = json!({
            "mission": args.mission.display().to_string(),
            "arrival_error_m": base.arrival_error_m,
            "arrival_yaw_error_deg": base.arrival_yaw_error_rad.to_degrees(),
            "seeds": [args.seeds.0, args.seeds.1],
            "jobs": jobs,
            "wall_s": wall_s,
            "completed": completed,
            "missions": n,
            "aborted_by_cause": causes,
            "repositioned": repositioned,
            "plan_launch_cpu_s": { "median": percentile(&cpu, 0.5), "worst": cpu.last(), "worst_seed": worst_seed(|r| r.plan_cpu_s) },
            "plan_launch_wall_s": { "median": percentile(&wall, 0.5), "worst": wall.last(), "worst_seed": worst_seed(|r| r.plan_wall_s) },
            "launch_from_l0_m": { "median": percentile(&dist, 0.5), "worst": dist.last() },
            "execute_launch_cpu_s": { "median": percentile(&exec, 0.5), "worst": exec.last() },
            "last_look_blocked": blocked,
            "per_seed": per_seed,
        });
        outln!("{doc}")?;
        return Ok(());
    }
    outln!(
        "mission {} · arrival error {:.3} m, {:.1}° · seeds {}..{} · {jobs} at once",
        args.mission.display(),
        base.arrival_error_m,
        base.arrival_yaw_error_rad.to_degrees(),
        args.seeds.0,
        args.seeds.1
    )?;
    outln!(
        "{:>6}  {:<10} {:>11} {:>10} {:>10} {:>9}  abort",
        "seed",
        "outcome",
        "repositions",
        "plan cpu",
        "plan wall",
        "from L0"
    )?;
    for r in results {
        outln!(
            "{:>6}  {:<10} {:>11} {:>7.1} ms {:>7.1} ms {:>9}  {}",
            r.seed,
            if r.completed { "completed" } else { "aborted" },
            r.repositions,
            r.plan_cpu_s * 1e3,
            r.plan_wall_s * 1e3,
            r.launch_from_l0_m
                .map_or_else(|| "—".to_owned(), |d| format!("{d:.3} m")),
            r.aborted.as_ref().map_or("", |a| a.1.as_str())
        )?;
    }
    outln!(
        "completed {completed} of {n} ({:.0} %); repositioned {repositioned}; aborted: {}",
        100.0 * completed as f64 / n.max(1) as f64,
        if causes.is_empty() {
            "none".to_owned()
        } else {
            causes
                .iter()
                .map(|(c, k)| format!("{k} {c}"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    )?;
    outln!(
        "PlanLaunch: cpu median {:.1} ms, worst {:.1} ms (seed {}); wall median {:.1} ms, worst {:.1} ms (seed {})",
        percentile(&cpu, 0.5) * 1e3,
        cpu.last().copied().unwrap_or(f64::NAN) * 1e3,
        worst_seed(|r| r.plan_cpu_s).unwrap_or_default(),
        percentile(&wall, 0.5) * 1e3,
        wall.last().copied().unwrap_or(f64::NAN) * 1e3,
        worst_seed(|r| r.plan_wall_s).unwrap_or_default(),
    )?;
    outln!(
        "ExecuteLaunch (second opinion, last look): cpu median {:.1} ms, worst {:.1} ms; last look found the way blocked in {blocked}",
        percentile(&exec, 0.5) * 1e3,
        exec.last().copied().unwrap_or(f64::NAN) * 1e3,
    )?;
    outln!(
        "launch from L0: median {:.3} m, worst {:.3} m; {n} missions in {wall_s:.1} s",
        percentile(&dist, 0.5),
        dist.last().copied().unwrap_or(f64::NAN)
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_parse_as_a_range_or_one() {
        assert_eq!(parse_seeds("1..50"), Ok((1, 50)));
        assert_eq!(parse_seeds("7"), Ok((7, 7)));
        assert!(parse_seeds("5..1").is_err());
        assert!(parse_seeds("a..3").is_err());
        assert!(parse_seeds("0..20000").is_err());
    }
}
