//! The recording thread: samples in, Foxglove messages out through the
//! SDK's context, whose MCAP sink writes `run.mcap`.
//!
//! - this file: the thread's loop, the per-topic log times and counts,
//!   the events and the video;
//! - [`channels`]: the channels and their schemas;
//! - [`robot`]: the carrier, the arm and the MAV (bodies, `/tf`,
//!   telemetry);
//! - [`products`]: the maps and the launch;
//! - [`logger`]: encoding into one buffer, logging, and where the
//!   thread's CPU goes, when asked.

mod channels;
pub(crate) mod logger;
mod products;
mod robot;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::sync::Arc;
use std::sync::mpsc::Receiver;
use std::time::Duration;

use foxglove::messages::{CompressedVideo, Log, log::Level};
use foxglove::{Context, McapWriteOptions};
use serde_json::json;

use super::messages::{self as m, FRAME_CAMERA, FRAME_MAV};
use super::video::AccessUnits;
use super::{Sample, WriterReport};
use crate::supervisor::custody::Custody;
use crate::supervisor::events::{Event, EventKind};
use channels::Channels;
use logger::Logger;
use robot::Scene;

/// How long the thread waits after it has emptied its queue, so that
/// samples are taken in batches, when the run is also viewed live (the
/// live view lags by at most this).
pub(crate) const LIVE_BATCH_PAUSE: Duration = Duration::from_millis(20);

/// The same when only the file is written: nothing reads it before the
/// end, and [`super::Recording::finish`] wakes the thread at once. Each
/// batch costs the thread CPU beyond its samples (the wake-up, and caches
/// gone cold since the last): at 20 ms that was a quarter of what it used.
/// The queue holds a few hundred samples in this time, far below its
/// [`super::QUEUE_CAPACITY`]; what is in it when the process dies is lost
/// as the MCAP chunk not yet written is (up to 1 MiB) anyway.
pub(crate) const FILE_BATCH_PAUSE: Duration = Duration::from_secs(1);

/// The arm's joints reach `/tf` at most this often: its state comes at 250
/// Hz (500 Hz from a UR controller), and each `/tf` message carries every
/// frame of the arm (four fifths of the recording's messages were
/// these). 100 Hz keeps the arm smooth in a 3-D view; a joint sample not
/// written is written when anything else comes, so the arm's last pose
/// before a pause is never lost.
const JOINTS_TF_PERIOD_NS: u64 = 10_000_000;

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
    out: Logger,
}

/// The MCAP file's options: chunks of 1 MiB, not compressed. LZ4 took
/// about a tenth of the thread's CPU (its content checksum included) to
/// make the file 38 % smaller (8.5 MB to 5.2 MB on the lab mission): most
/// of it is the depth clouds' float32 coordinates, which LZ4 barely
/// shrinks. Readers take either.
fn write_options() -> McapWriteOptions {
    McapWriteOptions::new().compression(None)
}

/// Runs the recording thread until [`Sample::Finish`] (or every tape is
/// gone), then closes the file.
pub fn run(
    file: File,
    rx: Receiver<Sample>,
    dropped: Arc<std::sync::atomic::AtomicU64>,
    live: Option<Arc<Context>>,
) -> WriterReport {
    let pause = if live.is_some() {
        LIVE_BATCH_PAUSE
    } else {
        FILE_BATCH_PAUSE
    };
    let ctx = live.unwrap_or_else(Context::new);
    let mcap = match ctx
        .mcap_writer_with_options(write_options())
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
                error: Some(e.to_string()),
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
        out: Logger::new(logger::profile_wanted()),
    };
    let begun = w.out.start();
    let mut end_ns = 0;
    'run: while let Ok(first) = rx.recv() {
        let mut next = Some(first);
        while let Some(sample) = next {
            if let Sample::Finish = sample {
                break 'run;
            }
            let kind = kind_of(&sample);
            let started = w.out.start();
            w.handle(sample, &mut end_ns);
            w.out.handled(kind, Logger::since(started));
            next = rx.try_recv().ok();
        }
        // Taken in batches: while this thread sleeps, a sender queues
        // without waking it (no futex wake on the supervisor's threads,
        // no park and unpark here per sample).
        std::thread::park_timeout(pause);
    }
    let started = w.out.start();
    w.flush_joints();
    if let Some(unit) = w.video.finish() {
        let t = w.video_ns;
        w.video_unit(t, unit);
    }
    w.out.handled("finish", Logger::since(started));
    let summary = json!({
        "dropped": dropped.load(std::sync::atomic::Ordering::Relaxed),
        "skipped": w.report.skipped,
    });
    w.raw("/recording", end_ns, &summary);
    let mut report = std::mem::take(&mut w.report);
    // A message that could not be encoded is a sample not recorded.
    report.skipped += w.out.failed;
    let started = w.out.start();
    if let Err(e) = mcap.close() {
        tracing::error!("closing the recording: {e}");
        report.error.get_or_insert(e.to_string());
    }
    w.out.closed(Logger::since(started));
    w.out.set_between(Logger::since(begun));
    report.profile = w.out.summary();
    report.thread_cpu_s = crate::cpu_time::thread_cpu_s();
    report.process_cpu_s = cpu_s("/proc/self/stat");
    report
}

/// A sample's kind, as the profile counts it.
fn kind_of(sample: &Sample) -> &'static str {
    match sample {
        Sample::Setup { .. } => "setup",
        Sample::Event(_) => "event",
        Sample::Base { .. } => "base",
        Sample::Joints { .. } => "joints",
        Sample::Scan { .. } => "scan",
        Sample::Map { .. } => "map",
        Sample::Launch { .. } => "launch",
        Sample::Telemetry { .. } => "telemetry",
        Sample::Video { .. } => "video",
        Sample::Progress { .. } | Sample::LaunchPose { .. } | Sample::Finish => "other",
    }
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

    fn raw(&mut self, topic: &'static str, t_ns: u64, value: &impl serde::Serialize) {
        let t = self.at(topic, t_ns);
        let channel = match topic {
            "/mav/state" => &self.ch.mav_state,
            "/mav/dip" => &self.ch.mav_dip,
            "/state" => &self.ch.state,
            _ => &self.ch.recording,
        };
        self.out.log_json(topic, channel, value, t);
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
                self.out.log("/scan", &self.ch.scan, &cloud, t);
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
        self.out.log(
            "/events",
            &self.ch.events,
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

    fn video_unit(&mut self, t_ns: u64, unit: Vec<u8>) {
        let t = self.at("/scout/video", t_ns);
        self.out.log(
            "/scout/video",
            &self.ch.video,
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
