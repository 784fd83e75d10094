//! `mavlaunch map`: build an occupancy map from an OctoMap scan log, or
//! from a librealsense recording (`--bag`, in `map_bag.rs`).

use super::out::outln;
use std::io::BufWriter;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;

use mavlaunch::map::{
    InsertStats, MAX_LINE_BYTES, OccupancyMap, ScanLogError, ScanLogReadError, ScanLogReader,
    write_bt,
};

use super::out::{BAD_INPUT, errln};

/// Reports bad input on stderr; the exit status for it.
pub fn bad_input(message: impl std::fmt::Display) -> ExitCode {
    errln!("mavlaunch: {message}");
    ExitCode::from(BAD_INPUT)
}

/// The largest scan log read, in bytes (1 GiB; 1.7 M points are 42 MB).
const MAX_LOG_BYTES: u64 = 1 << 30;

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["log", "bag"])))]
pub struct MapArgs {
    /// OctoMap plain-text scan log (`NODE x y z roll pitch yaw`, then points).
    #[arg(long, value_name = "SCANS.log")]
    log: Option<PathBuf>,
    /// A librealsense recording: its depth frames at `--camera-pose` or
    /// `--camera-poses`.
    #[arg(long, value_name = "FILE.bag")]
    bag: Option<PathBuf>,
    /// With `--bag`: `world_from_camera` for every frame, "X Y Z ROLL PITCH
    /// YAW" (metres, radians, as a scan log's NODE; the optical frame).
    #[arg(
        long,
        value_name = "POSE",
        requires = "bag",
        conflicts_with = "camera_poses",
        allow_hyphen_values = true
    )]
    camera_pose: Option<String>,
    /// With `--bag`: a file of `FRAME X Y Z ROLL PITCH YAW` lines, a pose
    /// per frame number.
    #[arg(long, value_name = "FILE", requires = "bag")]
    camera_poses: Option<PathBuf>,
    /// Voxel edge in metres.
    #[arg(long, default_value_t = 0.05, value_name = "METRES")]
    res: f64,
    /// Cut rays at this range (metres); beyond it points clear space only.
    #[arg(long, value_name = "METRES")]
    maxrange: Option<f64>,
    /// Threads that walk each scan's rays (the map is the same for any
    /// number).
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=64))]
    threads: u16,
    /// Output OctoMap binary tree.
    #[arg(long, value_name = "MAP.bt")]
    out: PathBuf,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &MapArgs) -> anyhow::Result<ExitCode> {
    if let Some(r) = args.maxrange
        && !(r.is_finite() && r > 0.0)
    {
        bail!("--maxrange must be a positive number of metres, got {r}");
    }
    if let Some(bag) = &args.bag {
        let poses = match (&args.camera_pose, &args.camera_poses) {
            (Some(p), _) => super::map_bag::fixed_pose(p),
            (None, Some(file)) => super::map_bag::poses_file(file),
            (None, None) => return Ok(bad_input("--bag needs --camera-pose or --camera-poses")),
        };
        let poses = match poses {
            Ok(poses) => poses,
            Err(e) => return Ok(bad_input(format_args!("{e:#}"))),
        };
        return super::map_bag::run(&super::map_bag::BagMapArgs {
            bag,
            poses,
            res: args.res,
            maxrange: args.maxrange,
            out: &args.out,
            json: args.json,
        });
    }
    let Some(log) = &args.log else {
        bail!("give --log or --bag");
    };
    let started = Instant::now();
    let source = match mavlaunch::input::open_regular_capped(log, MAX_LOG_BYTES) {
        Ok(file) => file,
        Err(e) => return Ok(bad_input(format_args!("{}: {e}", log.display()))),
    };
    let mut map = match OccupancyMap::new(args.res) {
        Ok(map) => map,
        Err(e) => return Ok(bad_input(format_args!("--res: {e}"))),
    };
    map.set_insert_threads(usize::from(args.threads));
    // Scan by scan: one scan's points and a chunk of text are held at a
    // time, beside the map.
    let mut reader = ScanLogReader::new(source);
    let mut stats = InsertStats::default();
    let mut parsed = Duration::ZERO;
    let mut insertion = Duration::ZERO;
    loop {
        let t = Instant::now();
        let next = reader.next_scan();
        parsed += t.elapsed();
        let scan = match next {
            Ok(Some(scan)) => scan,
            Ok(None) => break,
            Err(ScanLogReadError::Log(ScanLogError::Line {
                line,
                column,
                message,
            })) => {
                return Ok(bad_input(format_args!(
                    "{}:{line}:{column}: {message}",
                    log.display()
                )));
            }
            Err(ScanLogReadError::NotUtf8 { line }) => {
                return Ok(bad_input(format_args!(
                    "{}:{line}: not UTF-8 text",
                    log.display()
                )));
            }
            Err(ScanLogReadError::LineTooLong { line }) => {
                return Ok(bad_input(format_args!(
                    "{}:{line}: longer than {MAX_LINE_BYTES} bytes",
                    log.display()
                )));
            }
            Err(e) => return Ok(bad_input(format_args!("{}: {e}", log.display()))),
        };
        let t = Instant::now();
        let origin = scan.world_from_sensor.origin();
        let points_in_world = scan.into_points_in_world();
        let s = map.insert_point_cloud(&points_in_world, origin, args.maxrange);
        insertion += t.elapsed();
        stats.add(&s);
    }
    let scans = reader.scans_started();
    let counts = map.counts();

    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let nodes = write_bt(&map, BufWriter::new(file))
        .with_context(|| format!("writing {}", args.out.display()))?;
    let total = started.elapsed();

    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "scans": scans,
                "points": stats.points,
                "skipped_points": stats.skipped_nonfinite + stats.out_of_bounds,
                "skipped_nonfinite": stats.skipped_nonfinite,
                "out_of_bounds": stats.out_of_bounds,
                "cut_at_max_range": stats.cut_at_max_range,
                "occupied_voxels": counts.occupied,
                "free_voxels": counts.free,
                "tree_nodes": nodes,
                "parse_ms": parsed.as_secs_f64() * 1e3,
                "insert_ms": insertion.as_secs_f64() * 1e3,
                "total_ms": total.as_secs_f64() * 1e3,
                "memory_bytes": map.memory_bytes(),
            })
        )?;
    } else {
        outln!("scans:            {scans}")?;
        outln!("points:           {}", stats.points)?;
        outln!(
            "skipped points:   {} ({} NaN/inf, {} outside the key space)",
            stats.skipped_nonfinite + stats.out_of_bounds,
            stats.skipped_nonfinite,
            stats.out_of_bounds
        )?;
        if args.maxrange.is_some() {
            outln!("cut at max range: {}", stats.cut_at_max_range)?;
        }
        outln!("occupied voxels:  {}", counts.occupied)?;
        outln!("free voxels:      {}", counts.free)?;
        outln!("tree nodes:       {nodes}")?;
        outln!("parse time:       {:.1} ms", parsed.as_secs_f64() * 1e3)?;
        outln!("insertion time:   {:.1} ms", insertion.as_secs_f64() * 1e3)?;
        outln!("total time:       {:.1} ms", total.as_secs_f64() * 1e3)?;
        outln!("wrote {}", args.out.display())?;
    }
    Ok(ExitCode::SUCCESS)
}
