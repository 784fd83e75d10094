//! `mavlaunch map --bag`: an occupancy map from a librealsense recording,
//! each depth frame at a camera pose given on the command line (one for
//! every frame, or one per frame number from a file).
//!
//! Two threads: one reads each frame and turns it into points in the
//! world (the recording reader and the shared deprojection), the other
//! inserts them into the map in frame order, so on two cores reading
//! overlaps insertion.

use super::out::outln;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::process::ExitCode;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use nalgebra::Point3;

use mavlaunch::map::{InsertStats, OccupancyMap, OctoPose, write_bt};
use mavlaunch_hal::camera::realsense::{Deprojection, Recording};

/// The L515's depth range: readings outside it are no return.
const RANGE_M: (f64, f64) = (0.25, 9.0);
/// Largest poses file read.
const MAX_POSES_BYTES: u64 = 64 << 20;

/// Where the camera was for each frame.
pub enum CameraPoses {
    /// One pose for every frame.
    Fixed(OctoPose),
    /// A pose per frame number.
    PerFrame(BTreeMap<u64, OctoPose>),
}

/// What `map --bag` was asked.
pub struct BagMapArgs<'a> {
    pub bag: &'a Path,
    pub poses: CameraPoses,
    pub res: f64,
    pub maxrange: Option<f64>,
    pub out: &'a Path,
    pub json: bool,
}

/// Six numbers, metres and radians: `X Y Z ROLL PITCH YAW`.
fn six(text: &str) -> Result<[f32; 6], String> {
    const NAMES: [&str; 6] = ["X", "Y", "Z", "ROLL", "PITCH", "YAW"];
    let v: Vec<f64> = text
        .split_whitespace()
        .map(str::parse::<f64>)
        .collect::<Result<_, _>>()
        .map_err(|e| format!("6 numbers: {e}"))?;
    if v.len() != 6 {
        return Err(format!("6 numbers (X Y Z ROLL PITCH YAW), got {}", v.len()));
    }
    // Finite as the f32 the map uses, too: 1e300 is not a position.
    if let Some((i, x)) = v
        .iter()
        .enumerate()
        .find(|(_, x)| !(x.is_finite() && (**x as f32).is_finite()))
    {
        return Err(format!(
            "6 finite numbers, but {} (number {}) is {x}",
            NAMES[i],
            i + 1
        ));
    }
    Ok(std::array::from_fn(|i| v[i] as f32))
}

fn octo_pose([x, y, z, roll, pitch, yaw]: [f32; 6]) -> OctoPose {
    OctoPose::from_xyz_rpy(x, y, z, roll, pitch, yaw)
}

/// `--camera-pose "X Y Z ROLL PITCH YAW"`.
///
/// # Errors
/// Not six finite numbers.
pub fn fixed_pose(text: &str) -> anyhow::Result<CameraPoses> {
    let v = six(text).map_err(|e| anyhow::anyhow!("--camera-pose: {e}"))?;
    Ok(CameraPoses::Fixed(octo_pose(v)))
}

/// `--camera-poses FILE`: a line `FRAME X Y Z ROLL PITCH YAW` per frame
/// number (`#` starts a comment).
///
/// # Errors
/// The file cannot be read, or a line is malformed (`FILE:LINE: …`) or
/// repeats a frame number.
pub fn poses_file(path: &Path) -> anyhow::Result<CameraPoses> {
    let name = path.display();
    let text = mavlaunch::input::read_regular_text(path, MAX_POSES_BYTES)
        .with_context(|| name.to_string())?;
    let mut poses = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let (number, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        let number: u64 = number
            .parse()
            .map_err(|e| anyhow::anyhow!("{name}:{}: a frame number: {e}", i + 1))?;
        let v = six(rest)
            .map_err(|e| anyhow::anyhow!("{name}:{}: after the frame number, {e}", i + 1))?;
        if poses.insert(number, octo_pose(v)).is_some() {
            bail!("{name}:{}: frame {number} has a pose already", i + 1);
        }
    }
    Ok(CameraPoses::PerFrame(poses))
}

/// A frame's points in the world, and the sensor origin.
struct WorldFrame {
    points: Vec<Point3<f32>>,
    origin: Point3<f32>,
}

/// Builds the map; the reading thread's errors come back through the
/// channel's end.
fn build(a: &BagMapArgs<'_>) -> anyhow::Result<(OccupancyMap, InsertStats, Summary)> {
    let started = Instant::now();
    let mut recording = Recording::open(a.bag)?;
    let deprojection = Deprojection::new(&recording.stream.intrinsics, RANGE_M)
        .map_err(|e| anyhow::anyhow!("{}: the depth stream: {e}", a.bag.display()))?;
    // Every frame needs its pose before any work starts.
    let mut frame_poses = Vec::with_capacity(recording.frames.len());
    for f in &recording.frames {
        let pose = match &a.poses {
            CameraPoses::Fixed(p) => *p,
            CameraPoses::PerFrame(map) => *map.get(&f.number).ok_or_else(|| {
                anyhow::anyhow!(
                    "--camera-poses: no pose for frame {} of {}",
                    f.number,
                    a.bag.display()
                )
            })?,
        };
        frame_poses.push(pose);
    }
    let opened = started.elapsed();
    let mut map = OccupancyMap::new(a.res).context("--res")?;
    let dropped = recording.dropped_frames();
    let frames = recording.frames.len();
    let (tx, rx) = mpsc::sync_channel::<WorldFrame>(2);
    let reader = std::thread::spawn(move || -> anyhow::Result<Duration> {
        let mut z16 = Vec::new();
        let mut points = Vec::new();
        let mut busy = Duration::ZERO;
        for (i, pose) in frame_poses.iter().enumerate() {
            let t = Instant::now();
            let f = recording.read_depth(i, &mut z16)?;
            deprojection.points_into(&z16, f.depth_scale_m, &mut points);
            let world: Vec<Point3<f32>> = points.iter().map(|p| pose.transform(*p)).collect();
            busy += t.elapsed();
            if tx
                .send(WorldFrame {
                    points: world,
                    origin: pose.origin(),
                })
                .is_err()
            {
                break;
            }
        }
        Ok(busy)
    });
    let mut stats = InsertStats::default();
    let mut insertion = Duration::ZERO;
    for frame in rx {
        let t = Instant::now();
        let s = map.insert_point_cloud(&frame.points, frame.origin, a.maxrange);
        insertion += t.elapsed();
        stats.add(&s);
    }
    let reading = reader
        .join()
        .map_err(|_| anyhow::anyhow!("the frame reader panicked"))??;
    Ok((
        map,
        stats,
        Summary {
            frames,
            dropped,
            opened,
            reading,
            insertion,
            built: started.elapsed(),
        },
    ))
}

struct Summary {
    frames: usize,
    dropped: u64,
    opened: Duration,
    reading: Duration,
    insertion: Duration,
    built: Duration,
}

/// Runs `map --bag`.
///
/// # Errors
/// The recording, the poses or the output cannot be used.
pub fn run(a: &BagMapArgs<'_>) -> anyhow::Result<ExitCode> {
    // Everything before the output is input: the recording, the poses.
    let (map, stats, s) = match build(a) {
        Ok(built) => built,
        Err(e) => return Ok(super::map::bad_input(format_args!("{e:#}"))),
    };
    let counts = map.counts();
    let file = File::create(a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let nodes = write_bt(&map, BufWriter::new(file))
        .with_context(|| format!("writing {}", a.out.display()))?;
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let skipped = stats.skipped_nonfinite + stats.out_of_bounds;
    if a.json {
        outln!(
            "{}",
            serde_json::json!({
                "frames": s.frames,
                "dropped_frames": s.dropped,
                "points": stats.points,
                "skipped_points": skipped,
                "skipped_nonfinite": stats.skipped_nonfinite,
                "out_of_bounds": stats.out_of_bounds,
                "cut_at_max_range": stats.cut_at_max_range,
                "occupied_voxels": counts.occupied,
                "free_voxels": counts.free,
                "tree_nodes": nodes,
                "open_ms": ms(s.opened),
                "read_ms": ms(s.reading),
                "insert_ms": ms(s.insertion),
                "map_ms": ms(s.built),
                "memory_bytes": map.memory_bytes(),
            })
        )?;
    } else {
        outln!("frames:           {} ({} dropped)", s.frames, s.dropped)?;
        outln!("points:           {}", stats.points)?;
        outln!(
            "skipped points:   {skipped} ({} NaN/no return, {} outside the key space)",
            stats.skipped_nonfinite,
            stats.out_of_bounds
        )?;
        outln!("occupied voxels:  {}", counts.occupied)?;
        outln!("free voxels:      {}", counts.free)?;
        outln!("tree nodes:       {nodes}")?;
        outln!("open time:        {:.1} ms", ms(s.opened))?;
        outln!("read+points time: {:.1} ms", ms(s.reading))?;
        outln!("insertion time:   {:.1} ms", ms(s.insertion))?;
        outln!("bag to map:       {:.1} ms", ms(s.built))?;
        outln!("wrote {}", a.out.display())?;
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_that_is_not_six_finite_numbers_says_which_and_why() {
        assert_eq!(six("1 2 3 0 0 0").unwrap(), [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]);
        let nan = six("1 2 NaN 0 0 0").unwrap_err();
        assert_eq!(nan, "6 finite numbers, but Z (number 3) is NaN");
        let big = six("1 2 3 0 0 1e300").unwrap_err();
        assert!(big.contains("YAW (number 6)"), "{big}");
        let five = six("1 2 3 0 0").unwrap_err();
        assert_eq!(five, "6 numbers (X Y Z ROLL PITCH YAW), got 5");
    }
}
