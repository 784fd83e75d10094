//! The replay backends: each device trait served from the record. A call
//! is answered with the next recorded call of its device when it is the
//! same call with the same arguments, at the recorded time of its reply
//! (its progress reports at theirs), on the tokio clock; anything else is
//! answered `Rejected` with "replay diverged: …", the first such answer
//! kept for the report. The MAV's telemetry and video are published at
//! their recorded times by a task of their own.

use std::collections::VecDeque;
use std::io::Write as _;
use std::sync::{Arc, Mutex};

use async_trait::async_trait;
use mavlaunch_hal::device::{
    Arm, ArmState, DepthCamera, DepthFrame, Devices, GraspOutcome, GripStatus, Gripper,
    GripperFault, Intrinsics, JointTrajectory, Mav, MavTelemetry, MobileBase, Progress, RcCommand,
    VideoSink, VideoStats,
};
use mavlaunch_hal::{Device, Error, PointCloud, Pose, Result};
use nalgebra::Vector3;
use tokio::sync::watch;

use super::calls::{Answer, Unfit, arm_calls, base_calls, gripper_calls, mav_calls};
use super::record::{
    Call, CallRecord, Clock, Entry, Header, PoseRecord, ReadEntry, Reply, TrajectoryDigest,
    points_from_blob,
};

/// How replay keeps time: the tokio clock follows the record; with a
/// speed, the wall clock is held back to the record's pace as well.
#[derive(Debug, Clone, Copy)]
pub struct Pace {
    pub clock: Clock,
    /// Recorded seconds per wall second; `None`: as fast as possible.
    pub speed: Option<f64>,
    pub wall_zero: std::time::Instant,
}

impl Pace {
    /// Waits until `t_ns` on the run clock (a past time: at once).
    ///
    /// With a speed, the thread then sleeps until the wall clock catches
    /// up: replay runs on a runtime of its own whose clock is paused, so
    /// the block holds back that runtime's timers and nothing else.
    pub async fn until(&self, t_ns: i64) {
        tokio::time::sleep_until(self.clock.at(t_ns)).await;
        if let Some(speed) = self.speed {
            let due = std::time::Duration::from_secs_f64(t_ns.max(0) as f64 * 1e-9 / speed);
            let target = self.wall_zero + due;
            let now = std::time::Instant::now();
            if target > now {
                std::thread::sleep(target - now);
            }
        }
    }
}

/// What every replay device shares: the pace, the first divergence, the
/// count of replies served.
#[derive(Debug)]
pub struct Shared {
    pub pace: Pace,
    divergence: Mutex<Option<String>>,
    served: Mutex<u64>,
}

impl Shared {
    pub fn new(pace: Pace) -> Arc<Self> {
        Arc::new(Self {
            pace,
            divergence: Mutex::new(None),
            served: Mutex::new(0),
        })
    }

    /// The first divergence, if any.
    pub fn divergence(&self) -> Option<String> {
        self.divergence.lock().map_or(None, |d| d.clone())
    }

    /// Recorded replies served.
    pub fn served(&self) -> u64 {
        self.served.lock().map_or(0, |n| *n)
    }

    fn diverged(&self, device: Device, what: String) -> Error {
        let message = format!("replay diverged: {what}");
        tracing::error!("{device}: {message}");
        if let Ok(mut d) = self.divergence.lock() {
            d.get_or_insert_with(|| format!("{device}: {message}"));
        }
        Error::rejected(device, message)
    }
}

/// One device's recorded calls, in order.
struct Script {
    device: Device,
    calls: VecDeque<(CallRecord, Vec<u8>)>,
    shared: Arc<Shared>,
}

impl Script {
    fn diverged(&self, what: String) -> Error {
        self.shared.diverged(self.device, what)
    }

    /// Serves `call`: the recorded call's reply (and blob) at its time,
    /// its progress reported on the way; never returns for a call the
    /// run's caller dropped (the caller drops it again).
    async fn serve(&mut self, call: Call, progress: Option<&Progress>) -> Result<(Reply, Vec<u8>)> {
        // The grip watch polls while a motion runs and loses its race when
        // the motion ends: how many polls came before the end is a matter
        // of timers due at one instant. Polls that found the grip holding
        // (they decided nothing) may be one more or one fewer in replay:
        // a recorded one the replay skipped is passed over, and a poll
        // past the recorded ones waits (the motion's end drops it).
        if call == Call::GripStatus && self.calls.front().is_none_or(|(r, _)| r.call != call) {
            std::future::pending::<()>().await;
        }
        while call != Call::GripStatus
            && self
                .calls
                .front()
                .is_some_and(|(r, _)| r.call == Call::GripStatus && holding(&r.reply))
        {
            self.calls.pop_front();
        }
        let (record, blob) = match self.calls.front() {
            Some((r, _)) if r.call == call => match self.calls.pop_front() {
                Some(next) => next,
                None => return Err(self.diverged("the record ran out".into())),
            },
            Some((r, _)) => {
                let what = format!(
                    "asked {}, the run asked {} (at t = {:.3} s)",
                    describe(&call),
                    describe(&r.call),
                    r.t_start_ns as f64 * 1e-9
                );
                return Err(self.diverged(what));
            }
            None => {
                let what = format!(
                    "asked {} after the run's last call to the {}",
                    describe(&call),
                    self.device
                );
                return Err(self.diverged(what));
            }
        };
        if let Ok(mut n) = self.shared.served.lock() {
            *n += 1;
        }
        let pace = self.shared.pace;
        if record.reply == Reply::Dropped {
            std::future::pending::<()>().await;
        }
        // Once replay has diverged the record's times no longer fit: what
        // still matches (the abort's stops) is answered at once.
        let on_time = self.shared.divergence().is_none();
        if let Some(progress) = progress {
            for &(t, f) in &record.progress {
                if on_time {
                    pace.until(t).await;
                }
                progress.report(f);
            }
        }
        if on_time {
            pace.until(record.t_end_ns).await;
        }
        match record.reply {
            Reply::Error(e) => Err(e.error(self.device).unwrap_or_else(|| {
                self.diverged(format!("the record holds an error of kind {:?}", e.kind))
            })),
            reply => Ok((reply, blob)),
        }
    }

    fn wrong(&self, call: &Call, reply: &Reply) -> Error {
        self.diverged(format!(
            "the record answers {} with {reply:?}",
            describe(call)
        ))
    }

    /// Serves `call` with its recorded answer.
    async fn answer<T: Answer>(&mut self, call: Call, progress: Option<&Progress>) -> Result<T> {
        let clock = self.shared.pace.clock;
        let (reply, _) = self.serve(call.clone(), progress).await?;
        T::answer(reply, &clock).map_err(|unfit| match unfit {
            Unfit::Kind(r) => self.wrong(&call, &r),
            Unfit::Value(what) => self.diverged(what),
        })
    }
}

/// Whether a recorded grip status found the grip holding (or the poll
/// was dropped: it found nothing).
fn holding(reply: &Reply) -> bool {
    match reply {
        Reply::Grip { status, .. } => status == "holding",
        Reply::Dropped => true,
        _ => false,
    }
}

/// A call as a person reads it.
fn describe(call: &Call) -> String {
    match call {
        Call::Execute { trajectory: t } => format!(
            "execute a trajectory of {} samples at {} s ending at {:?} rad (CRC {:08x})",
            t.samples, t.dt_s, t.last_rad, t.crc32
        ),
        other => serde_json::to_string(other).unwrap_or_else(|_| format!("{other:?}")),
    }
}

/// The replay backend of one device trait, from its call table: each
/// call answered from the record.
macro_rules! served_impl {
    ({ $ty:ident { $($extra:tt)* } } $tr:ident, $device:expr;
     $(fn $name:ident($($arg:ident: $arg_ty:ty),*) $(with $progress:ident)?
         -> $answer:ty = $call:expr;)*) => {
        #[async_trait]
        impl $tr for $ty {
            $(
                async fn $name(
                    &mut self,
                    $($arg: $arg_ty,)*
                    $($progress: &Progress)?
                ) -> Result<$answer> {
                    self.script.answer($call, None $(.or(Some($progress)))?).await
                }
            )*
            $($extra)*
        }
    };
}

struct ReplayBase {
    script: Script,
}

base_calls!(served_impl! { ReplayBase {} });

struct ReplayArm {
    script: Script,
    named: Vec<(String, Option<[f64; 6]>)>,
}

arm_calls!(served_impl! { ReplayArm {
    fn named_configuration(&self, name: &str) -> Option<[f64; 6]> {
        match self.named.iter().find(|(n, _)| n == name) {
            Some((_, q)) => *q,
            None => {
                let _ = self.script.diverged(format!(
                    "the arm's named configuration {name:?}, which the record does not hold"
                ));
                None
            }
        }
    }
} });

struct ReplayGripper {
    script: Script,
}

gripper_calls!(served_impl! { ReplayGripper {} });

struct ReplayCamera {
    script: Script,
    intrinsics: Intrinsics,
    range_m: (f64, f64),
    frames_dropped: u64,
}

#[async_trait]
impl DepthCamera for ReplayCamera {
    async fn capture(&mut self) -> Result<DepthFrame> {
        let clock = self.script.shared.pace.clock;
        match self.script.serve(Call::Capture, None).await? {
            (
                Reply::Frame {
                    stamp_ns,
                    sequence,
                    points,
                    frames_dropped,
                },
                blob,
            ) => {
                let Some(points) = points_from_blob(&blob, points) else {
                    return Err(self.script.diverged(format!(
                        "a frame of {points} points in {} bytes in the record",
                        blob.len()
                    )));
                };
                self.frames_dropped = frames_dropped;
                Ok(DepthFrame {
                    points_in_camera: PointCloud::new(points),
                    stamp: clock.at(stamp_ns),
                    sequence,
                })
            }
            (r, _) => Err(self.script.wrong(&Call::Capture, &r)),
        }
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn range_m(&self) -> (f64, f64) {
        self.range_m
    }

    fn frames_dropped(&self) -> u64 {
        self.frames_dropped
    }
}

type SharedSink = Arc<Mutex<Option<VideoSink>>>;

struct ReplayMav {
    script: Script,
    telemetry: watch::Receiver<Option<MavTelemetry>>,
    sink: SharedSink,
    publisher: tokio::task::JoinHandle<()>,
}

impl Drop for ReplayMav {
    fn drop(&mut self) {
        self.publisher.abort();
    }
}

/// What the MAV's publisher sends at its time.
enum Timed {
    Telemetry(Option<MavTelemetry>),
    Video(Vec<u8>),
}

mav_calls!(served_impl! { ReplayMav {
    fn telemetry(&self) -> watch::Receiver<Option<MavTelemetry>> {
        self.telemetry.clone()
    }

    async fn video_on(&mut self, sink: VideoSink) -> Result<()> {
        // The sink is the publisher's from the call on: the run's driver
        // had it from then, and bytes may come before the reply.
        if let Ok(mut s) = self.sink.lock() {
            *s = Some(sink);
        }
        self.script.answer(Call::VideoOn, None).await
    }

    async fn video_off(&mut self) -> Result<VideoStats> {
        let r = self.script.answer(Call::VideoOff, None).await;
        let sink = self.sink.lock().ok().and_then(|mut s| s.take());
        if let Some(mut sink) = sink {
            let _ = sink.flush();
        }
        r
    }
} });

/// The replay's devices over the record's entries (from within the
/// runtime that runs the replay: the MAV's publisher is a task).
pub fn devices(header: &Header, entries: Vec<ReadEntry>, shared: &Arc<Shared>) -> Devices {
    let clock = shared.pace.clock;
    let mut queues: [VecDeque<(CallRecord, Vec<u8>)>; 5] = Default::default();
    let mut timed: Vec<(i64, Timed)> = Vec::new();
    for ReadEntry { entry, blob } in entries {
        match entry {
            Entry::Call(c) => {
                let k = match c.device {
                    Device::Base => 0,
                    Device::Arm => 1,
                    Device::Gripper => 2,
                    Device::Camera => 3,
                    Device::Mav => 4,
                };
                queues[k].push_back((c, blob));
            }
            Entry::Telemetry { t_ns, telemetry } => timed.push((
                t_ns,
                Timed::Telemetry(telemetry.map(|t| t.telemetry(&clock))),
            )),
            Entry::Video { t_ns } => timed.push((t_ns, Timed::Video(blob))),
            Entry::Header(_) | Entry::End { .. } => {}
        }
    }
    // Written from several tasks: in time order, ties as written.
    timed.sort_by_key(|(t, _)| *t);
    let [base, arm, gripper, camera, mav] = queues;
    let script = |device, calls| Script {
        device,
        calls,
        shared: shared.clone(),
    };
    let (telemetry_tx, telemetry) = watch::channel(header.telemetry.map(|t| t.telemetry(&clock)));
    let sink: SharedSink = Arc::new(Mutex::new(None));
    let publisher = tokio::spawn(publish(timed, telemetry_tx, sink.clone(), shared.pace));
    Devices {
        base: Box::new(ReplayBase {
            script: script(Device::Base, base),
        }),
        arm: Box::new(ReplayArm {
            script: script(Device::Arm, arm),
            named: header.named_rad.clone(),
        }),
        gripper: Box::new(ReplayGripper {
            script: script(Device::Gripper, gripper),
        }),
        camera: Box::new(ReplayCamera {
            script: script(Device::Camera, camera),
            intrinsics: header.camera.intrinsics(),
            range_m: header.camera.range_m,
            frames_dropped: header.camera.frames_dropped,
        }),
        mav: Box::new(ReplayMav {
            script: script(Device::Mav, mav),
            telemetry,
            sink,
            publisher,
        }),
    }
}

/// The MAV's telemetry and video, each at its recorded time.
async fn publish(
    timed: Vec<(i64, Timed)>,
    telemetry: watch::Sender<Option<MavTelemetry>>,
    sink: SharedSink,
    pace: Pace,
) {
    for (t_ns, what) in timed {
        pace.until(t_ns).await;
        match what {
            Timed::Telemetry(t) => {
                telemetry.send_replace(t);
            }
            Timed::Video(bytes) => {
                if let Ok(mut s) = sink.lock()
                    && let Some(sink) = s.as_mut()
                    && let Err(e) = sink.write_all(&bytes)
                {
                    tracing::warn!("the replayed video's sink: {e}");
                }
            }
        }
    }
    // The stream stays open (its last value holds) until the MAV is dropped.
    std::future::pending::<()>().await;
}
