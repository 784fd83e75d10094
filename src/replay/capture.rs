//! Recording what the devices answer: each device trait wrapped by a
//! type that forwards every call to the real backend and writes the call,
//! its arguments, its reply, its progress and its times into the replay
//! record; the MAV's telemetry and video as they arrive.
//!
//! The supervisor's thread only queues (an unbounded channel: the record
//! is bounded by the mission's calls and its size cap, and must be
//! lossless); a thread of its own at the lowest priority shuffles,
//! compresses and writes.

use std::future::Future;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use async_trait::async_trait;
use mavlaunch_hal::device::{
    Arm, ArmState, DepthCamera, DepthFrame, Devices, GraspOutcome, GripStatus, Gripper,
    GripperFault, Intrinsics, JointTrajectory, Mav, MavTelemetry, MobileBase, Progress, RcCommand,
    StopLine, VideoSink, VideoStats,
};
use mavlaunch_hal::{Device, Pose, Result};
use nalgebra::{Point3, Vector3};
use serde_json::{Value, json};
use tokio::sync::watch;

use super::calls::{Answer, arm_calls, base_calls, gripper_calls, mav_calls};
use super::record::{
    Call, CallRecord, CameraInfo, Clock, Entry, ErrorRecord, Header, MAX_RECORD_BYTES, PoseRecord,
    REPLAY_FILE, Reply, SourceFile, Telemetry, TrajectoryDigest, VERSION, encoder,
    points_to_blob_into, write_entry, write_preamble,
};

/// How long the writer's thread waits after it has emptied its queue, so
/// that entries are taken in batches. The record has no live reader: the
/// pause only bounds what waits in the queue (a few hundred small entries
/// and at most a frame or two), and [`ReplayRecorder::finish`] wakes the
/// thread at once. Each batch costs the thread CPU beyond its entries
/// (the wake-up, caches gone cold): at 20 ms that was half of what it used.
const BATCH_PAUSE: Duration = Duration::from_secs(1);

/// The arm's named configurations the record keeps (the supervisor asks
/// for these only).
pub const NAMED: [&str; 1] = ["rest"];

/// What a run was started from, for the record's header.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSource {
    pub mission: SourceFile,
    /// `None`: the built-in carrier.
    pub carrier: Option<SourceFile>,
}

impl RunSource {
    /// The mission file (and the carrier file, if any) as they are now.
    ///
    /// # Errors
    /// A file cannot be read (it names the file).
    pub fn read(mission: &Path, carrier: Option<&Path>) -> std::result::Result<Self, SourceError> {
        let read = |p: &Path| {
            crate::input::read_regular_text(p, 1 << 20)
                .map(|text| SourceFile {
                    name: p.display().to_string(),
                    text,
                })
                .map_err(|source| SourceError {
                    path: p.to_owned(),
                    source,
                })
        };
        Ok(Self {
            mission: read(mission)?,
            carrier: carrier.map(read).transpose()?,
        })
    }
}

/// A run's mission or carrier file that could not be read for its record.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct SourceError {
    pub path: PathBuf,
    #[source]
    pub source: crate::input::ReadError,
}

enum Blob {
    None,
    Bytes(Vec<u8>),
    Points(Vec<Point3<f32>>),
}

enum Msg {
    Entry(Box<Entry>, Blob),
    Finish,
}

/// One record's channel and its run clock.
#[derive(Clone)]
struct Line {
    tx: mpsc::Sender<Msg>,
    clock: Clock,
}

/// Where the wrappers write: the record attached now, if any (none between
/// a daemon's runs: the calls are forwarded and kept nowhere). A cheap
/// clone per device; every clone sees the same record.
#[derive(Clone, Default)]
pub struct RecordTx {
    slot: Arc<Mutex<Option<Line>>>,
}

impl RecordTx {
    fn line(&self) -> Option<Line> {
        self.slot
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    fn set(&self, line: Option<Line>) -> Option<Line> {
        std::mem::replace(
            &mut *self
                .slot
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
            line,
        )
    }

    /// Queues what `entry` makes of the attached record's clock; nothing
    /// is made when no record is attached.
    fn send_with(&self, entry: impl FnOnce(&Clock) -> (Entry, Blob)) {
        if let Some(line) = self.line() {
            let (entry, blob) = entry(&line.clock);
            // A writer that has stopped (its file failed) loses only itself.
            let _ = line.tx.send(Msg::Entry(Box::new(entry), blob));
        }
    }

    fn begin(&self, device: Device, call: Call) -> CallGuard {
        CallGuard {
            open: self.line().map(|line| {
                let record = CallRecord {
                    device,
                    t_start_ns: line.clock.now_ns(),
                    t_end_ns: 0,
                    call,
                    reply: Reply::Dropped,
                    progress: Vec::new(),
                };
                (line, record)
            }),
        }
    }
}

/// A call under way: written with its reply by `end`, or as dropped when
/// the caller drops the future first, into the record attached when it
/// began (none: it is kept nowhere).
struct CallGuard {
    open: Option<(Line, CallRecord)>,
}

impl CallGuard {
    fn progress(&mut self, fraction: f64) {
        if let Some((line, r)) = &mut self.open {
            r.progress.push((line.clock.now_ns(), fraction));
        }
    }

    /// Records the call with what `reply` makes of its answer on the
    /// record's clock (not made when no record is attached).
    fn end(mut self, reply: impl FnOnce(&Clock) -> (Reply, Blob)) {
        if let Some((line, mut r)) = self.open.take() {
            r.t_end_ns = line.clock.now_ns();
            let (reply, blob) = reply(&line.clock);
            r.reply = reply;
            let _ = line.tx.send(Msg::Entry(Box::new(Entry::Call(r)), blob));
        }
    }
}

impl Drop for CallGuard {
    fn drop(&mut self) {
        if let Some((line, mut r)) = self.open.take() {
            r.t_end_ns = line.clock.now_ns();
            let _ = line
                .tx
                .send(Msg::Entry(Box::new(Entry::Call(r)), Blob::None));
        }
    }
}

/// A motion's progress on its way: the caller's, to which the device's
/// reports are passed on, and the one the device is given.
struct Relay<'a> {
    watch: Option<(&'a Progress, watch::Receiver<f64>)>,
    inner: Progress,
}

impl<'a> Relay<'a> {
    /// `outer`: the caller's progress, for a motion; `None`: a call that
    /// reports none.
    fn new(outer: Option<&'a Progress>) -> Self {
        match outer {
            Some(outer) => {
                let (inner, rx) = Progress::channel();
                Self {
                    watch: Some((outer, rx)),
                    inner,
                }
            }
            None => Self {
                watch: None,
                inner: Progress::none(),
            },
        }
    }
}

/// Runs `fut` as one recorded call; a motion's progress (`watch`) is
/// passed on to the caller and recorded as each report comes.
async fn taped<T: Answer>(
    tx: &RecordTx,
    device: Device,
    call: Call,
    watch: Option<(&Progress, watch::Receiver<f64>)>,
    fut: impl Future<Output = Result<T>>,
) -> Result<T> {
    let mut guard = tx.begin(device, call);
    let r = match watch {
        None => fut.await,
        Some((outer, mut rx)) => {
            tokio::pin!(fut);
            let r = loop {
                tokio::select! {
                    biased;
                    Ok(()) = rx.changed() => {
                        let f = *rx.borrow_and_update();
                        outer.report(f);
                        guard.progress(f);
                    }
                    r = &mut fut => break r,
                }
            };
            if rx.has_changed().unwrap_or(false) {
                let f = *rx.borrow_and_update();
                outer.report(f);
                guard.progress(f);
            }
            r
        }
    };
    guard.end(|clock| {
        let reply = match &r {
            Ok(v) => v.reply(clock),
            Err(e) => Reply::Error(ErrorRecord::of(e)),
        };
        (reply, Blob::None)
    });
    r
}

/// The capturing wrapper of one device trait, from its call table: each
/// call forwarded to `inner` and recorded with its answer.
macro_rules! taped_impl {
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
                    let call = $call;
                    let relay = Relay::new(None $(.or(Some($progress)))?);
                    // A motion's device reports to the relay.
                    $(let $progress = &relay.inner;)?
                    let fut = self.inner.$name($($arg,)* $($progress)?);
                    taped(&self.tx, $device, call, relay.watch, fut).await
                }
            )*
            $($extra)*
        }
    };
}

struct TapedBase {
    inner: Box<dyn MobileBase>,
    tx: RecordTx,
}

base_calls!(taped_impl! { TapedBase {} });

struct TapedArm {
    inner: Box<dyn Arm>,
    tx: RecordTx,
}

arm_calls!(taped_impl! { TapedArm {
    fn stop_line(&self) -> Option<std::sync::Arc<dyn StopLine>> {
        self.inner.stop_line()
    }

    fn named_configuration(&self, name: &str) -> Option<[f64; 6]> {
        self.inner.named_configuration(name)
    }
} });

struct TapedGripper {
    inner: Box<dyn Gripper>,
    tx: RecordTx,
}

gripper_calls!(taped_impl! { TapedGripper {} });

struct TapedCamera {
    inner: Box<dyn DepthCamera>,
    tx: RecordTx,
}

/// The camera's one call is not in a table: its frame's points go into
/// the entry's blob, and the count of frames dropped with its reply.
#[async_trait]
impl DepthCamera for TapedCamera {
    async fn capture(&mut self) -> Result<DepthFrame> {
        let guard = self.tx.begin(Device::Camera, Call::Capture);
        let r = self.inner.capture().await;
        let frames_dropped = self.inner.frames_dropped();
        guard.end(|clock| match &r {
            Ok(f) => (
                Reply::Frame {
                    stamp_ns: clock.ns(f.stamp),
                    sequence: f.sequence,
                    points: f.points_in_camera.len(),
                    frames_dropped,
                },
                // The copy is a memcpy here; the shuffle and the
                // compression happen on the writer's thread.
                Blob::Points(f.points_in_camera.points.clone()),
            ),
            Err(e) => (Reply::Error(ErrorRecord::of(e)), Blob::None),
        });
        r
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

struct TapedMav {
    inner: Box<dyn Mav>,
    tx: RecordTx,
}

/// The video sink the driver writes into: each piece recorded as it
/// arrives, then passed on.
struct TapedSink {
    inner: VideoSink,
    tx: RecordTx,
}

impl std::io::Write for TapedSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        if n > 0 {
            self.tx.send_with(|clock| {
                (
                    Entry::Video {
                        t_ns: clock.now_ns(),
                    },
                    Blob::Bytes(buf[..n].to_vec()),
                )
            });
        }
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

mav_calls!(taped_impl! { TapedMav {
    fn telemetry(&self) -> watch::Receiver<Option<MavTelemetry>> {
        self.inner.telemetry()
    }

    async fn video_on(&mut self, sink: VideoSink) -> Result<()> {
        let sink: VideoSink = Box::new(TapedSink {
            inner: sink,
            tx: self.tx.clone(),
        });
        let fut = self.inner.video_on(sink);
        taped(&self.tx, Device::Mav, Call::VideoOn, None, fut).await
    }

    async fn video_off(&mut self) -> Result<VideoStats> {
        let fut = self.inner.video_off();
        taped(&self.tx, Device::Mav, Call::VideoOff, None, fut).await
    }
} });

/// What the writer did, for the run's summary.
#[derive(Debug, Clone, Default)]
struct WriterReport {
    /// CPU time the writer's thread used (Linux), seconds.
    thread_cpu_s: Option<f64>,
    entries: u64,
    bytes: u64,
    cut: bool,
    error: Option<String>,
    /// Where the thread's CPU went, when the environment asked
    /// (`MAVLAUNCH_RECORDING_PROFILE=1`, as for the recording).
    profile: Option<Value>,
}

/// Devices wrapped for replay records, and where a record attaches to
/// them ([`ReplayRecorder::attach`]): one record at a time, for as long as
/// the wrapped devices live (a daemon wraps its devices once and records
/// each run).
#[derive(Clone)]
pub struct Capture(RecordTx);

/// `devices`, each wrapped so that its calls go into the replay record
/// attached to the returned [`Capture`] (none yet: forwarded only).
pub fn capture(devices: Devices) -> (Devices, Capture) {
    let tx = RecordTx::default();
    let Devices {
        base,
        arm,
        gripper,
        camera,
        mav,
    } = devices;
    let wrapped = Devices {
        base: Box::new(TapedBase {
            inner: base,
            tx: tx.clone(),
        }),
        arm: Box::new(TapedArm {
            inner: arm,
            tx: tx.clone(),
        }),
        gripper: Box::new(TapedGripper {
            inner: gripper,
            tx: tx.clone(),
        }),
        camera: Box::new(TapedCamera {
            inner: camera,
            tx: tx.clone(),
        }),
        mav: Box::new(TapedMav {
            inner: mav,
            tx: tx.clone(),
        }),
    };
    (wrapped, Capture(tx))
}

/// The replay record of one run: its writer thread, the channel that
/// feeds it, and the task that follows the MAV's telemetry.
pub struct ReplayRecorder {
    capture: RecordTx,
    line: Line,
    path: PathBuf,
    thread: Option<std::thread::JoinHandle<WriterReport>>,
    follow: tokio::task::JoinHandle<()>,
}

impl std::fmt::Debug for ReplayRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReplayRecorder")
            .field("path", &self.path)
            .finish()
    }
}

impl ReplayRecorder {
    /// [`capture`] and [`ReplayRecorder::attach`] in one, for a run that
    /// has its devices to itself. Returns the devices wrapped (also when
    /// the record could not start: then they record nothing).
    ///
    /// # Errors
    /// The file cannot be created or its writer started.
    pub fn start(
        dir: &Path,
        zero: tokio::time::Instant,
        source: RunSource,
        seed: u64,
        devices: Devices,
    ) -> std::result::Result<(Self, Devices), (std::io::Error, Devices)> {
        let (devices, capture) = capture(devices);
        match Self::attach(&capture, dir, zero, source, seed, &devices) {
            Ok(r) => Ok((r, devices)),
            Err(e) => Err((e, devices)),
        }
    }

    /// Creates `dir/replay.mlr`, writes the header (from `source`, `seed`
    /// and what `devices`, the wrapped ones, say without being asked),
    /// starts the writer and attaches it to `capture`: from now until
    /// [`ReplayRecorder::finish`], every call is recorded. `zero` is the
    /// run clock's zero.
    ///
    /// # Errors
    /// Another record is attached, or the file cannot be created or its
    /// writer started.
    pub fn attach(
        capture: &Capture,
        dir: &Path,
        zero: tokio::time::Instant,
        source: RunSource,
        seed: u64,
        devices: &Devices,
    ) -> std::io::Result<Self> {
        if capture.0.line().is_some() {
            return Err(std::io::Error::other(
                "another run's replay record is still attached to the devices",
            ));
        }
        let path = dir.join(REPLAY_FILE);
        let clock = Clock { zero };
        let file = crate::state_fs::create_file(&path)?;
        let header = Header {
            version: VERSION,
            mission: source.mission,
            carrier: source.carrier,
            seed,
            camera: CameraInfo::new(
                devices.camera.intrinsics(),
                devices.camera.range_m(),
                devices.camera.frames_dropped(),
            ),
            named_rad: NAMED
                .iter()
                .map(|n| ((*n).to_owned(), devices.arm.named_configuration(n)))
                .collect(),
            telemetry: devices
                .mav
                .telemetry()
                .borrow()
                .as_ref()
                .map(|t| Telemetry::of(t, &clock)),
        };
        let (sender, rx) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("replay-record".into())
            .spawn(move || {
                crate::supervisor::runtime::lower_current_thread_priority();
                write_all(file, &header, rx)
            })?;
        let line = Line { tx: sender, clock };
        capture.0.set(Some(line.clone()));
        let mut telemetry = devices.mav.telemetry();
        let follow_line = line.clone();
        let follow = tokio::spawn(async move {
            while telemetry.changed().await.is_ok() {
                let clock = &follow_line.clock;
                let t = telemetry
                    .borrow_and_update()
                    .as_ref()
                    .map(|t| Telemetry::of(t, clock));
                let entry = Entry::Telemetry {
                    t_ns: clock.now_ns(),
                    telemetry: t,
                };
                if follow_line
                    .tx
                    .send(Msg::Entry(Box::new(entry), Blob::None))
                    .is_err()
                {
                    return;
                }
            }
        });
        Ok(Self {
            capture: capture.0.clone(),
            line,
            path,
            thread: Some(thread),
            follow,
        })
    }

    /// Detaches from the devices, writes the end once everything queued is
    /// written, closes the file, and says what it holds (for the run's
    /// summary).
    pub fn finish(mut self) -> Value {
        let report = self.close();
        let bytes_file = std::fs::metadata(&self.path).map(|m| m.len()).ok();
        json!({
            "file": REPLAY_FILE,
            "entries": report.entries,
            "bytes_uncompressed": report.bytes,
            "bytes_file": bytes_file,
            "cut": report.cut,
            "error": report.error,
            "thread_cpu_s": report.thread_cpu_s,
            "profile": report.profile,
        })
    }

    fn close(&mut self) -> WriterReport {
        self.follow.abort();
        self.capture.set(None);
        // The writer ends at Finish; one that has already stopped (its
        // file failed) has its report ready.
        let _ = self.line.tx.send(Msg::Finish);
        // Out of its pause now, not at its end.
        if let Some(thread) = &self.thread {
            thread.thread().unpark();
        }
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(report)) => report,
            Some(Err(_)) => WriterReport {
                error: Some("the replay record's writer panicked".into()),
                ..WriterReport::default()
            },
            None => WriterReport::default(),
        }
    }
}

impl Drop for ReplayRecorder {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.close();
        }
    }
}

/// The writer thread: the preamble, the header, each entry as it comes
/// (until the size cap), the end.
fn write_all(file: std::fs::File, header: &Header, rx: mpsc::Receiver<Msg>) -> WriterReport {
    let mut report = WriterReport::default();
    let mut out = BufWriter::with_capacity(1 << 20, file);
    if let Err(e) = write_preamble(&mut out) {
        report.error = Some(e.to_string());
        return report;
    }
    let mut lz = encoder(out);
    // The profile's counters (thread CPU): shuffling the points, writing
    // the entries (CBOR, CRC, LZ4), closing the frame.
    let profiled = crate::recording::writer::logger::profile_wanted();
    let clock = || {
        profiled
            .then(crate::cpu_time::thread_cpu)
            .flatten()
            .unwrap_or_default()
    };
    let begun = clock();
    let (mut shuffle, mut written) = (Duration::ZERO, Duration::ZERO);
    // A frame's byte planes, in one buffer kept for the next frame (a
    // fresh one each time was mostly page faults).
    let mut planes = Vec::new();
    let mut write = |report: &mut WriterReport, entry: &Entry, blob: &[u8]| {
        if report.error.is_some() {
            return;
        }
        let started = clock();
        let wrote = write_entry(&mut lz, entry, blob);
        written += clock().saturating_sub(started);
        match wrote {
            Ok(n) => {
                report.entries += 1;
                report.bytes += n;
            }
            Err(e) => report.error = Some(e.to_string()),
        }
    };
    write(&mut report, &Entry::Header(header.clone()), &[]);
    let mut queued = rx.recv().ok();
    while let Some(msg) = queued {
        let Msg::Entry(entry, blob) = msg else { break };
        queued = match rx.try_recv() {
            Ok(m) => Some(m),
            // Taken in batches, as the recording's thread does: senders
            // queue without waking this thread while it sleeps.
            Err(mpsc::TryRecvError::Empty) => {
                std::thread::park_timeout(BATCH_PAUSE);
                rx.recv().ok()
            }
            Err(mpsc::TryRecvError::Disconnected) => None,
        };
        if report.cut {
            continue;
        }
        let blob: &[u8] = match &blob {
            Blob::None => &[],
            Blob::Bytes(b) => b,
            Blob::Points(p) => {
                let started = clock();
                points_to_blob_into(p, &mut planes);
                shuffle += clock().saturating_sub(started);
                &planes
            }
        };
        if report.bytes + blob.len() as u64 + 4096 > MAX_RECORD_BYTES {
            report.cut = true;
            continue;
        }
        write(&mut report, &entry, blob);
    }
    let end = Entry::End {
        entries: report.entries,
        cut: report.cut,
    };
    write(&mut report, &end, &[]);
    let started = clock();
    if report.error.is_none() {
        let flushed = lz
            .finish()
            .map_err(|e| e.to_string())
            .and_then(|mut w| w.flush().map_err(|e| e.to_string()));
        if let Err(e) = flushed {
            report.error = Some(e);
        }
    }
    if profiled {
        let finish = clock().saturating_sub(started);
        let total = clock().saturating_sub(begun);
        report.profile = Some(json!({
            "shuffle_s": shuffle.as_secs_f64(),
            "write_entries_s": written.as_secs_f64(),
            "finish_s": finish.as_secs_f64(),
            "between_batches_s": total.saturating_sub(shuffle + written + finish).as_secs_f64(),
        }));
    }
    report.thread_cpu_s = crate::cpu_time::thread_cpu_s();
    report
}
