//! `mavlaunch bag-peer` (hidden): the Rust side of the check against
//! librealsense itself (`benches/peers/realsense/`).
//!
//! - `export MISSION --out DIR`: runs the mission on the simulated carrier
//!   (its seed, its viewpoints) and writes every frame the simulated camera
//!   delivered for the mission's map (Reconstruct's, not the last look's)
//!   as z16 at the L515's depth unit (`frame-NNNN.z16`, raw
//!   little-endian), the stream's intrinsics and each frame's number,
//!   timestamp and `world_from_camera` (`frames.json`, and `poses.txt` for
//!   `map --camera-poses`), and the map the mission built from them
//!   (`map.bt`, with the rest of the run folder).
//! - `dump FILE.bag --out DIR`: what our reader reads from a recording
//!   (`recording.json`: device info, stream, intrinsics, depth scale,
//!   frame numbers and timestamps; each frame's pixels and points).
//! - `compare A.bt B.bt`: the share of voxels known in either map that
//!   both classify alike.
//! - `voxels MAP.bt`: the occupied voxels' centres and the resolution, as
//!   JSON (the recording's check, `benches/peers/foxglove/`, compares the
//!   recorded map with them).

use super::out::outln;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

use anyhow::{Context, bail};
use async_trait::async_trait;
use clap::{Args, Subcommand};
use serde_json::json;

use mavlaunch::config::{self, CameraBackend, Carrier};
use mavlaunch::devices;
use mavlaunch::map::{DEFAULT_MAX_VOXELS, VoxelState, read_bt};
use mavlaunch::run_folder::{self, RunFolder};
use mavlaunch::supervisor::StateId;
use mavlaunch::supervisor::context::{Ctx, Status};
use mavlaunch::supervisor::run_mission;
use mavlaunch_hal::camera::realsense::{Deprojection, Recording};
use mavlaunch_hal::device::{DepthCamera, DepthFrame, Intrinsics};
use mavlaunch_hal::sim::SimWorld;

/// The L515's depth unit: a z16 count is a quarter millimetre.
pub const L515_DEPTH_UNIT_M: f32 = 0.00025;

#[derive(Debug, Args)]
pub struct BagPeerArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, Subcommand)]
enum What {
    /// The simulated camera's frames of a mission, as z16 with poses.
    Export {
        mission: PathBuf,
        /// The carrier (its camera is simulated whatever its backend).
        #[arg(long)]
        carrier: Option<PathBuf>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// What our reader reads from a recording.
    Dump {
        bag: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Voxel agreement of two maps.
    Compare { a: PathBuf, b: PathBuf },
    /// A map's occupied voxels (centres, metres) as JSON.
    Voxels { map: PathBuf },
}

pub fn run(args: &BagPeerArgs) -> anyhow::Result<ExitCode> {
    match &args.what {
        What::Export {
            mission,
            carrier,
            seed,
            out,
        } => export(mission, carrier.as_deref(), *seed, out),
        What::Dump { bag, out } => dump(bag, out),
        What::Compare { a, b } => compare(a, b),
        What::Voxels { map } => voxels(map),
    }
}

/// One exported frame.
struct Exported {
    sequence: u64,
    stamp: tokio::time::Instant,
    z16: Vec<u16>,
    world_from_camera: mavlaunch_hal::Pose,
}

/// The simulated camera, each frame that goes into the mission's map
/// (Reconstruct's; not the last look's, which the map never takes) kept
/// with the camera's pose.
struct Tap {
    inner: Box<dyn DepthCamera>,
    world: SimWorld,
    frames: Arc<Mutex<Vec<Exported>>>,
    /// The supervisor's status, once it exists: which state captures.
    status: Arc<Mutex<Option<tokio::sync::watch::Receiver<Status>>>>,
}

#[async_trait]
impl DepthCamera for Tap {
    async fn capture(&mut self) -> mavlaunch_hal::Result<DepthFrame> {
        let world_from_camera = self.world.world_from_camera();
        let frame = self.inner.capture().await?;
        let mapping = self
            .status
            .lock()
            .ok()
            .and_then(|s| s.as_ref().map(|s| s.borrow().state == StateId::Reconstruct))
            .unwrap_or(false);
        if !mapping {
            return Ok(frame);
        }
        let z16 = frame
            .points_in_camera
            .points
            .iter()
            .map(|p| {
                let units = (p.z / L515_DEPTH_UNIT_M).round();
                if units.is_finite() && units >= 1.0 && units <= f32::from(u16::MAX) {
                    units as u16
                } else {
                    0
                }
            })
            .collect();
        if let Ok(mut frames) = self.frames.lock() {
            frames.push(Exported {
                sequence: frame.sequence,
                stamp: frame.stamp,
                z16,
                world_from_camera,
            });
        }
        Ok(frame)
    }

    fn intrinsics(&self) -> Intrinsics {
        self.inner.intrinsics()
    }

    fn range_m(&self) -> (f64, f64) {
        self.inner.range_m()
    }

    fn frames_dropped(&self) -> u64 {
        self.inner.frames_dropped()
    }
}

fn export(
    mission_path: &Path,
    carrier: Option<&Path>,
    seed: u64,
    out: &Path,
) -> anyhow::Result<ExitCode> {
    let mission = config::load_mission(mission_path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut carrier = match carrier {
        Some(p) => config::load_carrier(p).map_err(|e| anyhow::anyhow!("{e}"))?,
        None => Carrier::builtin(),
    };
    carrier.camera.backend = CameraBackend::Sim;
    let Some(scene) = &mission.site.scene else {
        bail!(
            "{}: site.scene: the simulated carrier needs a scene",
            mission_path.display()
        );
    };
    let scene_path = mission_path.parent().unwrap_or(Path::new(".")).join(scene);
    let scene = config::load_scene(&scene_path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let frames = Arc::new(Mutex::new(Vec::new()));
    let taken = frames.clone();
    let status_slot = Arc::new(Mutex::new(None));
    let (intrinsics, outcome) = runtime.block_on(async move {
        let mut started = devices::start(&carrier, scene, mavlaunch_hal::Pose::identity(), seed)
            .await
            .context("starting the simulated carrier")?;
        let world = started.sim.world();
        let camera = started.devices.camera;
        let intrinsics = camera.intrinsics();
        started.devices.camera = Box::new(Tap {
            inner: camera,
            world,
            frames: taken,
            status: status_slot.clone(),
        });
        let folder = RunFolder::create(out)?;
        let recorder = folder.recorder()?;
        let (_control_tx, control_rx) = tokio::sync::mpsc::unbounded_channel();
        let (_abort_tx, abort_rx) = tokio::sync::mpsc::unbounded_channel();
        let (ctx, status) = Ctx::new(
            started.devices,
            Arc::new(carrier),
            Arc::new(mission),
            recorder,
            control_rx,
            seed,
        );
        if let Ok(mut slot) = status_slot.lock() {
            *slot = Some(status);
        }
        let mut ctx = ctx.confirming_itself().with_products(folder.sink());
        let outcome = run_mission(&mut ctx, abort_rx).await;
        let summary = run_folder::summary(
            &ctx.mission.name,
            &ctx.carrier.name,
            seed,
            &outcome,
            ctx.recorder.events(),
            ctx.recorder.write_error(),
        );
        folder.finish(summary)?;
        started.simulators.shutdown().await;
        anyhow::Ok((intrinsics, outcome))
    })?;
    runtime.shutdown_timeout(std::time::Duration::from_secs(1));
    let frames = frames
        .lock()
        .map_err(|_| anyhow::anyhow!("the frame list was poisoned"))?;
    let Some(first) = frames.first() else {
        bail!("the mission captured no frame ({:?})", outcome.state);
    };
    let t0 = first.stamp;
    let mut list = Vec::new();
    let mut poses = String::from(
        "# FRAME X Y Z ROLL PITCH YAW: world_from_camera (optical frame), metres and radians\n",
    );
    for (i, f) in frames.iter().enumerate() {
        let file = format!("frame-{:04}.z16", i + 1);
        let mut bytes = Vec::with_capacity(f.z16.len() * 2);
        for z in &f.z16 {
            bytes.extend_from_slice(&z.to_le_bytes());
        }
        std::fs::write(out.join(&file), &bytes).with_context(|| format!("writing {file}"))?;
        let t = f.world_from_camera.translation.vector;
        let (roll, pitch, yaw) = f.world_from_camera.rotation.euler_angles();
        let xyzrpy = [t.x, t.y, t.z, roll, pitch, yaw];
        poses.push_str(&format!(
            "{} {}\n",
            f.sequence,
            xyzrpy.map(|v| format!("{v:.9}")).join(" ")
        ));
        list.push(json!({
            "number": f.sequence,
            // From 1 s, at the simulated clock's spacing.
            "timestamp_ms": 1000.0 + (f.stamp - t0).as_secs_f64() * 1e3,
            "file": file,
            "world_from_camera_xyz_rpy": xyzrpy,
        }));
    }
    std::fs::write(out.join("poses.txt"), poses).context("writing poses.txt")?;
    let meta = json!({
        "mission": mission_path.display().to_string(),
        "seed": seed,
        "outcome": format!("{:?}", outcome.state),
        "width": intrinsics.width_px,
        "height": intrinsics.height_px,
        "fx": intrinsics.fx_px,
        "fy": intrinsics.fy_px,
        "ppx": intrinsics.cx_px,
        "ppy": intrinsics.cy_px,
        "depth_unit_m": L515_DEPTH_UNIT_M,
        "fps": 30,
        "frames": list,
    });
    let mut f = std::fs::File::create(out.join("frames.json")).context("creating frames.json")?;
    writeln!(f, "{meta:#}").context("writing frames.json")?;
    outln!(
        "exported {} frames of {} ({:?}) to {}",
        frames.len(),
        mission_path.display(),
        outcome.state,
        out.display()
    )?;
    Ok(ExitCode::SUCCESS)
}

fn dump(bag: &Path, out: &Path) -> anyhow::Result<ExitCode> {
    let mut r = Recording::open(bag)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let s = r.stream.clone();
    let i = s.intrinsics;
    let d = Deprojection::new(&i, (0.0, f64::INFINITY))
        .map_err(|e| anyhow::anyhow!("{}: {e}", bag.display()))?;
    let mut frames = Vec::new();
    let mut z16 = Vec::new();
    for k in 0..r.frames.len() {
        let f = r.read_depth(k, &mut z16)?;
        let base = format!("frame-{:04}", k + 1);
        let mut bytes = Vec::with_capacity(z16.len() * 2);
        for z in &z16 {
            bytes.extend_from_slice(&z.to_le_bytes());
        }
        std::fs::write(out.join(format!("{base}.z16")), &bytes)?;
        let points = d.points(&z16, f.depth_scale_m);
        let mut xyz = Vec::with_capacity(points.len() * 12);
        for p in &points.points {
            for c in [p.x, p.y, p.z] {
                xyz.extend_from_slice(&c.to_le_bytes());
            }
        }
        std::fs::write(out.join(format!("{base}.xyz")), &xyz)?;
        frames.push(json!({
            "number": f.number,
            "timestamp_ms": f.timestamp_ms,
            "depth_scale_m": f.depth_scale_m,
            "z16": format!("{base}.z16"),
            "points": format!("{base}.xyz"),
        }));
    }
    let meta = json!({
        "file_version": r.file_version,
        "device_info": r.device_info.iter().map(|(k, v)| json!([k, v])).collect::<Vec<_>>(),
        "sensor_name": s.sensor_name,
        "fps": s.fps,
        "encoding": s.encoding,
        "intrinsics": {
            "width": i.width_px, "height": i.height_px,
            "fx": i.fx_px, "fy": i.fy_px, "ppx": i.ppx_px, "ppy": i.ppy_px,
            "model": i.model.name(), "coeffs": i.coeffs,
        },
        "depth_scale_m": s.depth_scale_m,
        "dropped_frames": r.dropped_frames(),
        "frames": frames,
    });
    let mut f = std::fs::File::create(out.join("recording.json"))?;
    writeln!(f, "{meta:#}")?;
    outln!(
        "{} frames of {} to {}",
        r.frames.len(),
        bag.display(),
        out.display()
    )?;
    Ok(ExitCode::SUCCESS)
}

fn voxels(path: &Path) -> anyhow::Result<ExitCode> {
    let bytes = mavlaunch::input::read_regular(path, super::plan::MAX_BT_BYTES)
        .with_context(|| format!("reading {}", path.display()))?;
    let map = read_bt(&bytes, DEFAULT_MAX_VOXELS).with_context(|| format!("{}", path.display()))?;
    let mut keys: Vec<_> = map
        .iter_known()
        .map(|(k, _)| k)
        .filter(|k| map.state(*k) == VoxelState::Occupied)
        .collect();
    keys.sort_unstable();
    let occupied: Vec<[f64; 3]> = keys
        .iter()
        .map(|k| {
            let c = map.center_of(*k);
            [c.x, c.y, c.z]
        })
        .collect();
    outln!(
        "{}",
        json!({ "resolution_m": map.resolution_m(), "occupied": occupied })
    )?;
    Ok(ExitCode::SUCCESS)
}

fn compare(a: &Path, b: &Path) -> anyhow::Result<ExitCode> {
    let read = |p: &Path| -> anyhow::Result<_> {
        let bytes = mavlaunch::input::read_regular(p, super::plan::MAX_BT_BYTES)
            .with_context(|| format!("reading {}", p.display()))?;
        read_bt(&bytes, DEFAULT_MAX_VOXELS).with_context(|| format!("{}", p.display()))
    };
    let (ma, mb) = (read(a)?, read(b)?);
    if ma.resolution_m() != mb.resolution_m() {
        bail!(
            "the maps' resolutions differ: {} and {}",
            ma.resolution_m(),
            mb.resolution_m()
        );
    }
    let (mut either, mut agree, mut only_a, mut only_b) = (0u64, 0u64, 0u64, 0u64);
    for (key, _) in ma.iter_known() {
        either += 1;
        let (sa, sb) = (ma.state(key), mb.state(key));
        if sb == VoxelState::Unknown {
            only_a += 1;
        } else if sa == sb {
            agree += 1;
        }
    }
    for (key, _) in mb.iter_known() {
        if ma.state(key) == VoxelState::Unknown {
            either += 1;
            only_b += 1;
        }
    }
    let pct = if either == 0 {
        100.0
    } else {
        agree as f64 * 100.0 / either as f64
    };
    outln!(
        "{}",
        json!({
            "known_in_either": either,
            "agree": agree,
            "known_only_in_a": only_a,
            "known_only_in_b": only_b,
            "agreement_pct": pct,
        })
    )?;
    Ok(ExitCode::SUCCESS)
}
