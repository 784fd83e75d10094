//! The recording thread: samples in, Foxglove messages out through the
//! SDK's context, whose MCAP sink writes `run.mcap`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::sync::Arc;
use std::sync::mpsc::Receiver;

use foxglove::messages::{
    CompressedVideo, FrameTransforms, Log, PointCloud, PoseInFrame, SceneUpdate, log::Level,
};
use foxglove::{Channel, Context, McapCompression, McapWriteOptions, PartialMetadata, RawChannel};
use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::ArmKinematics;
use nalgebra::Point3;
use serde_json::json;

use super::messages::{
    self as m, FRAME_ARM_BASE, FRAME_BASE, FRAME_CAMERA, FRAME_FLANGE, FRAME_GRIPPER, FRAME_MAV,
    FRAME_WORLD, LINK_FRAMES,
};
use super::video::AccessUnits;
use super::{Sample, WriterReport};
use crate::collision::{RobotGeometry, robot_bodies};
use crate::config::Carrier;
use crate::launch::{CHOSEN, class_color};
use crate::map::{Aabb, OccupancyMap, VoxelState};
use crate::supervisor::custody::Custody;
use crate::supervisor::events::{Event, EventKind};
use crate::supervisor::products::LaunchProducts;

/// How long the thread sleeps after it has emptied its queue, so that
/// samples are taken in batches (the live view lags by at most this).
pub(crate) const BATCH_PAUSE: std::time::Duration = std::time::Duration::from_millis(20);

/// Points of the tool path drawn at most.
const PATH_POINTS: usize = 400;

/// The arm's joints reach `/tf` at most this often: its state comes at 250
/// Hz (500 Hz from a UR controller), and each `/tf` message carries every
/// frame of the arm (four fifths of the recording's messages were
/// these). 100 Hz keeps the arm smooth in a 3-D view; a joint sample not
/// written is written when anything else comes, so the arm's last pose
/// before a pause is never lost.
const JOINTS_TF_PERIOD_NS: u64 = 10_000_000;

/// The channels, made in [`super::TOPICS`]' order.
struct Channels {
    tf: Channel<FrameTransforms>,
    scene_carrier: Channel<SceneUpdate>,
    scene_arm: Channel<SceneUpdate>,
    occupied: Channel<SceneUpdate>,
    unknown: Channel<SceneUpdate>,
    scan: Channel<PointCloud>,
    candidates: Channel<SceneUpdate>,
    choice: Channel<PoseInFrame>,
    takeoff_volume: Channel<SceneUpdate>,
    trajectory: Channel<SceneUpdate>,
    mav_pose: Channel<PoseInFrame>,
    mav_state: Arc<RawChannel>,
    mav_dip: Arc<RawChannel>,
    video: Channel<CompressedVideo>,
    events: Channel<Log>,
    state: Arc<RawChannel>,
    recording: Arc<RawChannel>,
}

fn json_channel(ctx: &Arc<Context>, topic: &str, name: &str) -> Result<Arc<RawChannel>, String> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(foxglove::Schema::new(
            name,
            "jsonschema",
            br#"{"type":"object"}"#.as_slice(),
        ))
        .build_raw()
        .map_err(|e| format!("the channel {topic}: {e}"))
}

impl Channels {
    fn new(ctx: &Arc<Context>) -> Result<Self, String> {
        Ok(Self {
            tf: ctx.channel_builder("/tf").build(),
            scene_carrier: ctx.channel_builder("/scene/carrier").build(),
            scene_arm: ctx.channel_builder("/scene/arm").build(),
            occupied: ctx.channel_builder("/map/occupied").build(),
            unknown: ctx.channel_builder("/map/unknown_in_region").build(),
            scan: ctx.channel_builder("/scan").build(),
            candidates: ctx.channel_builder("/launch/candidates").build(),
            choice: ctx.channel_builder("/launch/choice").build(),
            takeoff_volume: ctx.channel_builder("/launch/takeoff_volume").build(),
            trajectory: ctx.channel_builder("/launch/trajectory").build(),
            mav_pose: ctx.channel_builder("/mav/telemetry").build(),
            mav_state: json_channel(ctx, "/mav/state", "mavlaunch.MavState")?,
            mav_dip: json_channel(ctx, "/mav/dip", "mavlaunch.Dip")?,
            video: ctx.channel_builder("/scout/video").build(),
            events: ctx.channel_builder("/events").build(),
            state: json_channel(ctx, "/state", "mavlaunch.State")?,
            recording: json_channel(ctx, "/recording", "mavlaunch.Recording")?,
        })
    }
}

/// What the thread knows of the run so far.
struct Scene {
    carrier: Arc<Carrier>,
    kin: ArmKinematics,
    world_from_base: Pose,
    joints_rad: Option<[f64; 6]>,
    custody: Custody,
    /// The MAV's pose at the release, once released.
    world_from_release: Option<Pose>,
    lowest_m: Option<f64>,
    predicted_dip_m: Option<f64>,
}

/// The writer's state: channels, the scene, per-topic last times (each
/// topic's log times never go back), counts.
struct Writer {
    ch: Channels,
    scene: Option<Scene>,
    last_ns: BTreeMap<&'static str, u64>,
    report: WriterReport,
    video: AccessUnits,
    video_ns: u64,
    /// When the arm's joints last reached `/tf`.
    joints_tf_ns: Option<u64>,
    /// A joint sample held back by [`JOINTS_TF_PERIOD_NS`]: its time.
    joints_pending_ns: Option<u64>,
}

/// Runs the recording thread until [`Sample::Finish`] (or every tape is
/// gone), then closes the file.
pub fn run(
    file: File,
    rx: Receiver<Sample>,
    dropped: Arc<std::sync::atomic::AtomicU64>,
    live: Option<Arc<Context>>,
) -> WriterReport {
    let ctx = live.unwrap_or_else(Context::new);
    let options = McapWriteOptions::new().compression(Some(McapCompression::Lz4));
    let mcap = match ctx
        .mcap_writer_with_options(options)
        .create(BufWriter::new(file))
    {
        Ok(w) => w,
        Err(e) => {
            tracing::error!("the recording: {e}");
            return WriterReport {
                error: Some(e.to_string()),
                ..WriterReport::default()
            };
        }
    };
    let ch = match Channels::new(&ctx) {
        Ok(ch) => ch,
        Err(e) => {
            tracing::error!("the recording: {e}");
            let _ = mcap.close();
            return WriterReport {
                error: Some(e),
                ..WriterReport::default()
            };
        }
    };
    let mut w = Writer {
        ch,
        scene: None,
        last_ns: BTreeMap::new(),
        report: WriterReport::default(),
        video: AccessUnits::new(),
        video_ns: 0,
        joints_tf_ns: None,
        joints_pending_ns: None,
    };
    let mut end_ns = 0;
    'run: while let Ok(first) = rx.recv() {
        let mut next = Some(first);
        while let Some(sample) = next {
            if let Sample::Finish = sample {
                break 'run;
            }
            w.handle(sample, &mut end_ns);
            next = rx.try_recv().ok();
        }
        // Taken in batches: while this thread sleeps, a sender queues
        // without waking it (no futex wake on the supervisor's threads,
        // no park and unpark here per sample).
        std::thread::sleep(BATCH_PAUSE);
    }
    w.flush_joints();
    if let Some(unit) = w.video.finish() {
        let t = w.video_ns;
        w.video_unit(t, unit);
    }
    let summary = json!({
        "dropped": dropped.load(std::sync::atomic::Ordering::Relaxed),
        "skipped": w.report.skipped,
    });
    w.raw("/recording", end_ns, &summary);
    let mut report = w.report;
    if let Err(e) = mcap.close() {
        tracing::error!("closing the recording: {e}");
        report.error.get_or_insert(e.to_string());
    }
    report.thread_cpu_s = crate::cpu_time::thread_cpu_s();
    report.process_cpu_s = cpu_s("/proc/self/stat");
    report
}

/// User and system CPU time of a `/proc` task, seconds (Linux; `None`
/// elsewhere). `/proc` counts in USER_HZ, which is 100 on Linux.
pub(crate) fn cpu_s(path: &str) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    // The command name may hold spaces: count fields after its `)`.
    let rest = text.get(text.rfind(')')? + 2..)?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // Fields 14 and 15 of stat(5), utime and stime: 11 and 12 after `)`.
    let ticks = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(ticks as f64 / 100.0)
}

impl Writer {
    /// The log time for `topic`: never before its last.
    fn at(&mut self, topic: &'static str, t_ns: u64) -> u64 {
        let last = self.last_ns.entry(topic).or_insert(0);
        *last = (*last).max(t_ns);
        *self.report.messages.entry(topic.to_owned()).or_insert(0) += 1;
        *last
    }

    fn raw(&mut self, topic: &'static str, t_ns: u64, value: &serde_json::Value) {
        let t = self.at(topic, t_ns);
        let channel = match topic {
            "/mav/state" => &self.ch.mav_state,
            "/mav/dip" => &self.ch.mav_dip,
            "/state" => &self.ch.state,
            _ => &self.ch.recording,
        };
        let bytes = serde_json::to_vec(value).unwrap_or_default();
        channel.log_with_meta(&bytes, PartialMetadata::with_log_time(t));
    }

    /// Writes the joint sample held back, if any.
    fn flush_joints(&mut self) {
        if let Some(t_ns) = self.joints_pending_ns.take() {
            self.joints_tf_ns = Some(t_ns);
            self.tf(t_ns);
        }
    }

    fn handle(&mut self, sample: Sample, end_ns: &mut u64) {
        let t_of = |t_s: f64| m::nanos(t_s);
        if !matches!(sample, Sample::Joints { .. }) {
            self.flush_joints();
        }
        match sample {
            Sample::Setup { carrier, .. } => self.setup(carrier),
            Sample::Event(event) => {
                *end_ns = (*end_ns).max(t_of(event.t_s));
                self.event(&event);
            }
            Sample::Base {
                t_s,
                world_from_base,
            } => {
                if let Some(s) = &mut self.scene {
                    s.world_from_base = world_from_base;
                }
                self.tf(t_of(t_s));
            }
            Sample::Joints { t_s, joints_rad } => {
                if let Some(s) = &mut self.scene {
                    s.joints_rad = Some(joints_rad);
                }
                let t = t_of(t_s);
                if self
                    .joints_tf_ns
                    .is_some_and(|last| t < last.saturating_add(JOINTS_TF_PERIOD_NS))
                {
                    self.joints_pending_ns = Some(t);
                } else {
                    self.joints_pending_ns = None;
                    self.joints_tf_ns = Some(t);
                    self.tf(t);
                }
            }
            Sample::Scan {
                t_s,
                points_in_camera,
            } => {
                let t = self.at("/scan", t_of(t_s));
                let cloud = m::cloud(t, FRAME_CAMERA, &points_in_camera);
                self.ch.scan.log_with_time(&cloud, t);
            }
            Sample::Map { t_s, map, region } => self.map(t_of(t_s), &map, &region),
            Sample::Launch { t_s, launch } => self.launch(t_of(t_s), &launch),
            Sample::Telemetry { t_s, telemetry } => self.telemetry(t_of(t_s), &telemetry),
            Sample::Video { t_s, bytes } => {
                let t = t_of(t_s);
                for unit in self.video.feed(&bytes) {
                    let at = self.video_ns.max(t);
                    self.video_unit(at, unit);
                }
                self.video_ns = t;
            }
            // The tap's alone: never sent here.
            Sample::Progress { .. } | Sample::LaunchPose { .. } | Sample::Finish => {}
        }
    }

    fn setup(&mut self, carrier: Arc<Carrier>) {
        let kin = carrier.arm_kinematics();
        let geometry = RobotGeometry::from_carrier(&carrier);
        let t = self.at("/scene/carrier", 0);
        let mut body = m::entity(t, FRAME_BASE, "carrier");
        let grey = m::color(150, 150, 150, 0.6);
        body.cubes = geometry
            .carrier_boxes
            .iter()
            .map(|b| {
                let h = b.half_extents_m * 2.0;
                m::cube(&b.center_in_base, [h.x, h.y, h.z], grey)
            })
            .collect();
        let mut mav = m::entity(t, FRAME_MAV, "mav");
        let s = carrier.mav.size_m;
        mav.cubes = vec![m::cube(
            &Point3::origin(),
            [s.x, s.y, s.z],
            m::color(230, 60, 40, 0.9),
        )];
        self.ch.scene_carrier.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities: vec![body, mav],
            },
            t,
        );
        let flange_from_camera =
            carrier.gripper.flange_from_gripper * carrier.camera.gripper_from_camera;
        let open = crate::collision::ToolSetup {
            gripper: crate::collision::GripperState::Open,
            mav: None,
        };
        let bodies = robot_bodies(&geometry, &flange_from_camera, &open);
        let t = self.at("/scene/arm", 0);
        self.ch.scene_arm.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities: m::body_entities(t, &bodies),
            },
            t,
        );
        self.scene = Some(Scene {
            carrier,
            kin,
            world_from_base: Pose::identity(),
            joints_rad: None,
            custody: Custody::Docked,
            world_from_release: None,
            lowest_m: None,
            predicted_dip_m: None,
        });
        self.tf(0);
    }

    /// The MAV in the world as its custody places it: on the dock, in the
    /// gripper, or (released) at the release pose lifted by its height.
    fn world_from_mav(s: &Scene, height_m: Option<f64>) -> Option<Pose> {
        match (s.custody, s.world_from_release) {
            (Custody::Docked, _) => Some(s.world_from_base * s.carrier.mav.base_from_dock),
            (Custody::Released | Custody::Airborne | Custody::Landed, Some(release)) => {
                let up = nalgebra::Translation3::new(0.0, 0.0, height_m.unwrap_or(0.0));
                Some(up * release)
            }
            _ => {
                let q = s.joints_rad?;
                Some(
                    s.world_from_base
                        * s.carrier.arm.base_from_arm
                        * s.kin.base_from_tool(&q)
                        * s.carrier.mav.gripper_from_mav,
                )
            }
        }
    }

    fn tf(&mut self, t_ns: u64) {
        let Some(s) = &self.scene else {
            self.report.skipped += 1;
            return;
        };
        let mut transforms = vec![
            m::transform(t_ns, FRAME_WORLD, FRAME_BASE, &s.world_from_base),
            m::transform(
                t_ns,
                FRAME_BASE,
                FRAME_ARM_BASE,
                &s.carrier.arm.base_from_arm,
            ),
        ];
        if let Some(q) = s.joints_rad {
            let frames = s.kin.link_frames(&q);
            let mut parent = FRAME_ARM_BASE;
            for (i, child) in LINK_FRAMES.iter().enumerate() {
                let parent_from_child = frames[i].inverse() * frames[i + 1];
                transforms.push(m::transform(t_ns, parent, child, &parent_from_child));
                parent = child;
            }
            transforms.push(m::transform(t_ns, parent, FRAME_FLANGE, &Pose::identity()));
            transforms.push(m::transform(
                t_ns,
                FRAME_FLANGE,
                FRAME_GRIPPER,
                &s.carrier.gripper.flange_from_gripper,
            ));
            transforms.push(m::transform(
                t_ns,
                FRAME_GRIPPER,
                FRAME_CAMERA,
                &s.carrier.camera.gripper_from_camera,
            ));
        }
        let released = s.world_from_release.is_some()
            && matches!(
                s.custody,
                Custody::Released | Custody::Airborne | Custody::Landed
            );
        // Once released, the MAV's pose comes with its telemetry.
        if !released && let Some(mav) = Self::world_from_mav(s, None) {
            transforms.push(m::transform(t_ns, FRAME_WORLD, FRAME_MAV, &mav));
        }
        let t = self.at("/tf", t_ns);
        self.ch.tf.log_with_time(&FrameTransforms { transforms }, t);
    }

    fn event(&mut self, event: &Event) {
        let t_ns = m::nanos(event.t_s);
        let level = match &event.what {
            EventKind::Fault { .. } => Level::Error,
            EventKind::Abort { .. } => Level::Warning,
            EventKind::Command { result, .. } if result.starts_with("error") => Level::Warning,
            EventKind::Command { .. } | EventKind::Step { .. } => Level::Debug,
            _ => Level::Info,
        };
        let t = self.at("/events", t_ns);
        let message = serde_json::to_string(&event.what).unwrap_or_default();
        self.ch.events.log_with_time(
            &Log {
                timestamp: Some(m::timestamp(t)),
                level: level as i32,
                message,
                name: event.state.clone(),
                file: String::new(),
                line: 0,
            },
            t,
        );
        let state = match &event.what {
            EventKind::Transition {
                from,
                to,
                reason,
                duration_s,
            } => Some(json!({
                "kind": "transition",
                "from": from.name(),
                "to": to.name(),
                "reason": reason,
                "duration_s": duration_s,
            })),
            EventKind::Custody { from, to } => {
                if let Some(s) = &mut self.scene {
                    if *to == Custody::Released && s.world_from_release.is_none() {
                        s.world_from_release = Self::world_from_mav(s, None);
                    }
                    s.custody = *to;
                }
                Some(json!({ "kind": "custody", "from": from, "to": to }))
            }
            _ => None,
        };
        if let Some(mut v) = state {
            if let Some(o) = v.as_object_mut() {
                o.insert("t_s".into(), json!(event.t_s));
                o.insert("state_path".into(), json!(event.state));
                let custody = self.scene.as_ref().map(|s| s.custody.name());
                o.insert("custody".into(), json!(custody));
            }
            self.raw("/state", t_ns, &v);
        }
        if let EventKind::Custody { .. } = &event.what {
            // The MAV's pose as custody now places it.
            self.tf(t_ns);
        }
    }

    fn map(&mut self, t_ns: u64, map: &OccupancyMap, region: &Aabb) {
        let v = map.resolution_m();
        let occupied: Vec<_> = {
            let mut keys: Vec<_> = map
                .iter_known()
                .filter(|(k, _)| map.state(*k) == VoxelState::Occupied)
                .map(|(k, _)| k)
                .collect();
            // Blocks are hashed: order the cubes so the file is the same.
            keys.sort_unstable();
            keys.iter()
                .map(|k| m::cube(&map.center_of(*k), [v; 3], m::color(95, 95, 95, 1.0)))
                .collect()
        };
        let t = self.at("/map/occupied", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "occupied");
        e.cubes = occupied;
        self.ch.occupied.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
        let mut unknown = map.voxels_in_box(region, VoxelState::Unknown);
        unknown.sort_unstable();
        let t = self.at("/map/unknown_in_region", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "unknown_in_region");
        e.cubes = unknown
            .iter()
            .map(|k| m::cube(&map.center_of(*k), [v; 3], m::color(245, 200, 40, 0.25)))
            .collect();
        self.ch.unknown.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
    }

    fn launch(&mut self, t_ns: u64, l: &LaunchProducts) {
        let v = l.setup.voxel_m;
        let t = self.at("/launch/candidates", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "candidates");
        e.cubes = l
            .classified
            .iter()
            .map(|c| {
                let rgb = class_color(c.class);
                let p = Point3::from(c.candidate.world_from_mav.translation.vector);
                m::cube(&p, [v * 0.5; 3], m::color(rgb.0, rgb.1, rgb.2, 0.8))
            })
            .collect();
        if let Some(plan) = &l.plan {
            let p = Point3::from(plan.candidate.world_from_mav.translation.vector);
            e.cubes.push(m::cube(
                &p,
                [v * 0.8; 3],
                m::color(CHOSEN.0, CHOSEN.1, CHOSEN.2, 1.0),
            ));
        }
        self.ch.candidates.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
        if let Some(s) = &mut self.scene {
            s.predicted_dip_m = Some(l.setup.takeoff.dip_m);
        }
        let Some(plan) = &l.plan else { return };
        let world_from_mav = plan.candidate.world_from_mav;
        let t = self.at("/launch/choice", t_ns);
        self.ch.choice.log_with_time(
            &PoseInFrame {
                timestamp: Some(m::timestamp(t)),
                frame_id: FRAME_WORLD.into(),
                pose: Some(m::pose(&world_from_mav)),
            },
            t,
        );
        let yaw_rad = mavlaunch_hal::types::math::yaw_of(&world_from_mav.rotation);
        let t = self.at("/launch/takeoff_volume", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "takeoff_volume");
        e.cubes = vec![
            m::aabb_cube(
                &l.setup.volume.outer_box(&world_from_mav, yaw_rad),
                m::color(245, 145, 20, 0.25),
            ),
            m::aabb_cube(
                &l.setup.volume.body_box(&world_from_mav, yaw_rad),
                m::color(230, 60, 40, 0.5),
            ),
        ];
        self.ch.takeoff_volume.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
        let world_from_arm = *l.setup.attached.world_from_arm();
        let kin = l.setup.attached.kinematics();
        let positions = &plan.plan.trajectory.positions_rad;
        let step = positions.len().div_ceil(PATH_POINTS).max(1);
        let mut points: Vec<Point3<f64>> = positions
            .iter()
            .step_by(step)
            .chain(positions.last())
            .map(|q| (world_from_arm * kin.base_from_tool(q)) * Point3::origin())
            .collect();
        points.dedup();
        let t = self.at("/launch/trajectory", t_ns);
        let mut e = m::entity(t, FRAME_WORLD, "tool_path");
        e.lines = vec![m::polyline(&points, m::color(0, 170, 70, 1.0), 0.006)];
        self.ch.trajectory.log_with_time(
            &SceneUpdate {
                deletions: vec![],
                entities: vec![e],
            },
            t,
        );
    }

    fn telemetry(&mut self, t_ns: u64, tm: &mavlaunch_hal::device::MavTelemetry) {
        let Some(s) = &mut self.scene else {
            self.report.skipped += 1;
            return;
        };
        let released = matches!(
            s.custody,
            Custody::Released | Custody::Airborne | Custody::Landed
        );
        if released {
            s.lowest_m = Some(s.lowest_m.map_or(tm.height_m, |l| l.min(tm.height_m)));
        }
        let pose = Self::world_from_mav(s, Some(tm.height_m));
        let dip = released.then(|| {
            json!({
                "predicted_dip_m": s.predicted_dip_m,
                "lowest_height_m": s.lowest_m,
                "height_m": tm.height_m,
            })
        });
        let state = json!({
            "height_m": tm.height_m,
            "tof_m": tm.tof_m,
            "battery_pct": tm.battery_pct,
            "velocity_m_s": [tm.velocity_m_s.x, tm.velocity_m_s.y, tm.velocity_m_s.z],
            "roll_rad": tm.roll_rad,
            "pitch_rad": tm.pitch_rad,
            "yaw_rad": tm.yaw_rad,
            "motors_running": tm.motors_running,
        });
        self.raw("/mav/state", t_ns, &state);
        if let Some(dip) = dip {
            self.raw("/mav/dip", t_ns, &dip);
        }
        if let Some(pose) = pose {
            let t = self.at("/mav/telemetry", t_ns);
            self.ch.mav_pose.log_with_time(
                &PoseInFrame {
                    timestamp: Some(m::timestamp(t)),
                    frame_id: FRAME_WORLD.into(),
                    pose: Some(m::pose(&pose)),
                },
                t,
            );
            if released {
                let t = self.at("/tf", t_ns);
                let transforms = vec![m::transform(t, FRAME_WORLD, FRAME_MAV, &pose)];
                self.ch.tf.log_with_time(&FrameTransforms { transforms }, t);
            }
        }
    }

    fn video_unit(&mut self, t_ns: u64, unit: Vec<u8>) {
        let t = self.at("/scout/video", t_ns);
        self.ch.video.log_with_time(
            &CompressedVideo {
                timestamp: Some(m::timestamp(t)),
                frame_id: FRAME_MAV.into(),
                data: foxglove::bytes::Bytes::from(unit),
                format: "h264".into(),
            },
            t,
        );
    }
}
