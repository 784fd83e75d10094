//! What the supervisor sends out as a run goes, for whoever records or
//! bridges it: [`Sample`]s down a bounded channel ([`Tape`], `try_send`:
//! a full queue drops and counts, never waits), and a second reader's copy
//! ([`Tap`], the ROS 2 bridge's). The supervisor only sends; the
//! recording (`run.mcap`, the live view) and the ROS 2 bridge read, so the
//! arrow runs from them to here, not back.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, SyncSender, TrySendError};

use mavlaunch_hal::Pose;
use mavlaunch_hal::device::MavTelemetry;
use nalgebra::Point3;
use tokio::time::Instant;

use crate::config::Carrier;
use crate::map::{Aabb, OccupancyMap};
use crate::supervisor::events::Event;
use crate::supervisor::products::LaunchProducts;

/// One thing to record, with the run clock's time when it happened.
#[derive(Debug)]
pub enum Sample {
    /// The carrier the run is on: frames, kinematics, the bodies. Comes
    /// first; samples before it that need it are skipped.
    Setup {
        carrier: Arc<Carrier>,
        /// The mission's name.
        mission: String,
    },
    /// One record of `events.jsonl`.
    Event(Event),
    /// The base's pose in the world.
    Base { t_s: f64, world_from_base: Pose },
    /// The arm's joints (read, or along a motion as the arm reports it).
    Joints { t_s: f64, joints_rad: [f64; 6] },
    /// A captured depth frame, in the camera's frame.
    Scan {
        t_s: f64,
        points_in_camera: Vec<Point3<f32>>,
    },
    /// The map after an integration, with the launch region.
    Map {
        t_s: f64,
        map: Arc<OccupancyMap>,
        region: Aabb,
    },
    /// The launch search's products (the run folder's writer passes them
    /// on once it has written them).
    Launch {
        t_s: f64,
        launch: Box<LaunchProducts>,
    },
    /// The MAV's telemetry.
    Telemetry { t_s: f64, telemetry: MavTelemetry },
    /// Bytes of the MAV's H.264 stream as they arrived.
    Video { t_s: f64, bytes: Vec<u8> },
    /// For the tap only: the current step's progress in [0, 1].
    Progress { t_s: f64, fraction: f64 },
    /// For the tap only: the launch planned, the MAV's pose at the
    /// release in the world (what [`Sample::Launch`] becomes on the tap).
    LaunchPose { t_s: f64, world_from_mav: Pose },
    /// Everything sent before is to be in the file; then close it.
    Finish,
}

impl Sample {
    /// What the tap gets of this sample: the state of the run (events,
    /// joints, the base, the map, the launch's pose, progress), not its
    /// bulk (scans, video, telemetry); cheap (the map is shared).
    fn for_tap(&self) -> Option<Sample> {
        Some(match self {
            Sample::Setup { carrier, mission } => Sample::Setup {
                carrier: carrier.clone(),
                mission: mission.clone(),
            },
            Sample::Event(e) => Sample::Event(e.clone()),
            Sample::Base {
                t_s,
                world_from_base,
            } => Sample::Base {
                t_s: *t_s,
                world_from_base: *world_from_base,
            },
            Sample::Joints { t_s, joints_rad } => Sample::Joints {
                t_s: *t_s,
                joints_rad: *joints_rad,
            },
            Sample::Map { t_s, map, region } => Sample::Map {
                t_s: *t_s,
                map: map.clone(),
                region: *region,
            },
            Sample::Launch { t_s, launch } => Sample::LaunchPose {
                t_s: *t_s,
                world_from_mav: launch.plan.as_ref()?.candidate.world_from_mav,
            },
            Sample::Progress { t_s, fraction } => Sample::Progress {
                t_s: *t_s,
                fraction: *fraction,
            },
            Sample::LaunchPose {
                t_s,
                world_from_mav,
            } => Sample::LaunchPose {
                t_s: *t_s,
                world_from_mav: *world_from_mav,
            },
            Sample::Scan { .. }
            | Sample::Telemetry { .. }
            | Sample::Video { .. }
            | Sample::Finish => return None,
        })
    }

    /// Whether the recording writes it (the tap-only samples it does not).
    fn for_recording(&self) -> bool {
        !matches!(self, Sample::Progress { .. } | Sample::LaunchPose { .. })
    }
}

/// A second reader of the same samples (the ROS 2 bridge), with a bounded
/// queue of its own: it outlives runs (each run's tape is given it), and
/// a full queue drops and counts, as the recording's does.
#[derive(Debug, Clone)]
pub struct Tap {
    tx: SyncSender<Sample>,
    dropped: Arc<AtomicU64>,
}

impl Tap {
    /// A tap of `capacity` samples and the receiver its reader takes them
    /// from.
    pub fn channel(capacity: usize) -> (Tap, mpsc::Receiver<Sample>) {
        let (tx, rx) = mpsc::sync_channel(capacity);
        (
            Tap {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
            },
            rx,
        )
    }

    /// Samples dropped for a full queue so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Waits until the reader has taken everything queued before, and
    /// [`Sample::Finish`] (not for the supervisor's loop: it blocks).
    pub fn flush(&self) -> bool {
        self.tx.send(Sample::Finish).is_ok()
    }

    /// False once the reader is gone.
    fn send(&self, sample: Sample) -> bool {
        match self.tx.try_send(sample) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(TrySendError::Disconnected(_)) => false,
        }
    }
}

/// The cheap handle states and sinks record through; a clone per user.
/// An off tape (tests, benches, a recording that could not start) takes
/// everything and keeps nothing. A tape may feed a [`Tap`] as well.
#[derive(Debug, Clone)]
pub struct Tape {
    tx: Option<SyncSender<Sample>>,
    tap: Option<Tap>,
    start: Instant,
    dropped: Arc<AtomicU64>,
}

impl Tape {
    /// The tape of a recording whose thread reads `tx`, on the run clock
    /// from `start`, counting what a full queue drops in `dropped`.
    pub(crate) fn recording(
        tx: SyncSender<Sample>,
        start: Instant,
        dropped: Arc<AtomicU64>,
    ) -> Self {
        Self {
            tx: Some(tx),
            tap: None,
            start,
            dropped,
        }
    }

    /// Queues the end of the recording, waiting for room if need be (the
    /// mission is over, and it must not be dropped); a recording that has
    /// already ended needs none.
    pub(crate) fn finish(&self) {
        if let Some(tx) = &self.tx {
            // An ended recording's thread has gone: nothing to finish.
            let _ = tx.send(Sample::Finish);
        }
    }

    /// Samples a full queue dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// A tape that keeps nothing.
    pub fn off() -> Self {
        Self {
            tx: None,
            tap: None,
            start: Instant::now(),
            dropped: Arc::new(AtomicU64::new(0)),
        }
    }

    /// The same tape, feeding `tap` too.
    pub fn with_tap(mut self, tap: Option<Tap>) -> Self {
        self.tap = tap;
        self
    }

    /// Whether anything sent is kept (callers skip building samples
    /// otherwise).
    pub fn is_on(&self) -> bool {
        self.tx.is_some() || self.tap.is_some()
    }

    /// Whether it feeds a tap.
    pub fn is_tapped(&self) -> bool {
        self.tap.is_some()
    }

    /// Seconds on the run's clock.
    pub fn t_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Queues `sample`; never blocks. A full queue drops it and counts it.
    /// False once the recording has ended (its thread finished or
    /// failed): what comes after is not recorded.
    /// The tap gets its copy first (cheap: see [`Sample::for_tap`]).
    pub fn send(&self, sample: Sample) -> bool {
        let tapped = match &self.tap {
            Some(tap) => sample.for_tap().is_some_and(|copy| tap.send(copy)),
            None => false,
        };
        let Some(tx) = &self.tx else { return tapped };
        if !sample.for_recording() {
            return true;
        }
        match tx.try_send(sample) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(TrySendError::Disconnected(_)) => tapped,
        }
    }

    /// The current step's progress, for the tap alone.
    pub fn progress(&self, fraction: f64) {
        if self.tap.is_some() {
            let _ = self.send(Sample::Progress {
                t_s: self.t_s(),
                fraction,
            });
        }
    }

    pub fn joints(&self, joints_rad: [f64; 6]) {
        if self.is_on() {
            let _ = self.send(Sample::Joints {
                t_s: self.t_s(),
                joints_rad,
            });
        }
    }

    pub fn base(&self, world_from_base: Pose) {
        if self.is_on() {
            let _ = self.send(Sample::Base {
                t_s: self.t_s(),
                world_from_base,
            });
        }
    }

    pub fn map(&self, map: &Arc<OccupancyMap>, region: Aabb) {
        if self.is_on() {
            let _ = self.send(Sample::Map {
                t_s: self.t_s(),
                map: map.clone(),
                region,
            });
        }
    }

    /// Forwards the MAV's telemetry as it changes, from a task of its own,
    /// until the stream ends or the tape is finished.
    pub fn follow_telemetry(
        &self,
        mut telemetry: tokio::sync::watch::Receiver<Option<MavTelemetry>>,
    ) {
        if !self.is_on() {
            return;
        }
        let tape = self.clone();
        tokio::spawn(async move {
            while telemetry.changed().await.is_ok() {
                let t = *telemetry.borrow_and_update();
                if let Some(telemetry) = t {
                    let sample = Sample::Telemetry {
                        t_s: tape.t_s(),
                        telemetry,
                    };
                    if !tape.send(sample) {
                        break;
                    }
                }
            }
        });
    }

    /// Records the arm along `trajectory` as its progress reports come
    /// (the fraction of the trajectory's duration the arm has reached),
    /// from a task of its own.
    pub fn follow_motion(
        &self,
        trajectory: &mavlaunch_hal::device::JointTrajectory,
        mut progress: tokio::sync::watch::Receiver<f64>,
    ) {
        if !self.is_on() {
            return;
        }
        let (tape, trajectory) = (self.clone(), trajectory.clone());
        tokio::spawn(async move {
            let duration_s = trajectory.duration_s();
            while progress.changed().await.is_ok() {
                let fraction = *progress.borrow_and_update();
                let joints_rad = trajectory.sample(fraction.clamp(0.0, 1.0) * duration_s);
                let sample = Sample::Joints {
                    t_s: tape.t_s(),
                    joints_rad,
                };
                if !tape.send(sample) {
                    break;
                }
            }
        });
    }
}
