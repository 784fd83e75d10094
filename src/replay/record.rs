//! The replay record's entries and its file: `replay.mlr` in the run
//! folder.
//!
//! Layout: the 8-byte magic `MLREPLAY`, a little-endian `u32` version,
//! then one LZ4 frame (its content checksum on; records written before
//! issue 26 also have block checksums, which the reader checks when a
//! frame has them) holding entries,
//! each `[u32 length][u32 CRC-32 of the payload][payload]`, the payload
//! `[u32 CBOR length][CBOR of an `Entry`][binary blob]` (CBOR, so that
//! every `f64` comes back bit for bit). The blob carries the bulk: a depth frame's points (f32 little-endian, the
//! bytes of every point's x, then y, then z, each plane byte-shuffled so
//! LZ4 finds the runs) and the video's bytes. The first entry is the
//! header, the last `End`; a file without `End` was cut short.
//!
//! Times are nanoseconds on the run clock (tokio time since the run
//! folder was made, the clock `events.jsonl` uses), signed: a device's
//! stamp may predate the run.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use mavlaunch_hal::device::{
    ArmState, GraspOutcome, GripStatus, GripperFault, Intrinsics, JointTrajectory, MavTelemetry,
    SafetyStatus, VideoStats,
};
use mavlaunch_hal::{Device, ErrorKind, Pose};
use nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The file in the run folder.
pub const REPLAY_FILE: &str = "replay.mlr";
const MAGIC: &[u8; 8] = b"MLREPLAY";
pub const VERSION: u32 = 1;
/// One entry at most (a 1280 × 720 frame is 11 MB).
pub const MAX_ENTRY_BYTES: u32 = 64 << 20;
/// Recording stops past this many uncompressed bytes; the record then
/// says it was cut and cannot be replayed.
pub const MAX_RECORD_BYTES: u64 = 2 << 30;
/// The most of a record file replay reads.
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// A mission or carrier file as the run read it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SourceFile {
    /// Its name as given (the extension picks the format).
    pub name: String,
    pub text: String,
}

/// What the run was, and what the devices answered without being asked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub version: u32,
    pub mission: SourceFile,
    /// `None`: the built-in carrier.
    pub carrier: Option<SourceFile>,
    pub seed: u64,
    pub camera: CameraInfo,
    /// The arm's named configurations the supervisor may ask for.
    pub named_rad: Vec<(String, Option<[f64; 6]>)>,
    /// The MAV's telemetry when the run began.
    pub telemetry: Option<Telemetry>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub range_m: (f64, f64),
    pub frames_dropped: u64,
}

impl CameraInfo {
    pub fn new(i: Intrinsics, range_m: (f64, f64), frames_dropped: u64) -> Self {
        Self {
            width_px: i.width_px,
            height_px: i.height_px,
            fx_px: i.fx_px,
            fy_px: i.fy_px,
            cx_px: i.cx_px,
            cy_px: i.cy_px,
            range_m,
            frames_dropped,
        }
    }

    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width_px: self.width_px,
            height_px: self.height_px,
            fx_px: self.fx_px,
            fy_px: self.fy_px,
            cx_px: self.cx_px,
            cy_px: self.cy_px,
        }
    }
}

/// One record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "entry", rename_all = "snake_case")]
pub enum Entry {
    Header(Header),
    /// A device call, written when it ended (or was dropped).
    Call(CallRecord),
    /// The MAV's telemetry changed.
    Telemetry {
        t_ns: i64,
        telemetry: Option<Telemetry>,
    },
    /// Video bytes reached the sink (in the blob).
    Video {
        t_ns: i64,
    },
    /// The last entry: how many came before, and whether recording stopped
    /// at its size cap.
    End {
        entries: u64,
        cut: bool,
    },
}

/// One call, from its start to its reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CallRecord {
    pub device: Device,
    pub t_start_ns: i64,
    pub t_end_ns: i64,
    pub call: Call,
    pub reply: Reply,
    /// The progress the device reported meanwhile: (time, fraction).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub progress: Vec<(i64, f64)>,
}

/// A trajectory by its shape and digest (the samples themselves are the
/// planner's, which replay recomputes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryDigest {
    pub samples: usize,
    pub dt_s: f64,
    pub first_rad: [f64; 6],
    pub last_rad: [f64; 6],
    /// CRC-32 of every sample's bits.
    pub crc32: u32,
}

impl TrajectoryDigest {
    pub fn of(t: &JointTrajectory) -> Self {
        let mut h = crc32fast::Hasher::new();
        h.update(&t.dt_s.to_bits().to_le_bytes());
        for q in &t.positions_rad {
            for v in q {
                h.update(&v.to_bits().to_le_bytes());
            }
        }
        Self {
            samples: t.positions_rad.len(),
            dt_s: t.dt_s,
            first_rad: t.first(),
            last_rad: t.last(),
            crc32: h.finalize(),
        }
    }
}

/// A pose as translation and unit quaternion (w, i, j, k).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    pub xyz_m: [f64; 3],
    pub wijk: [f64; 4],
}

impl PoseRecord {
    pub fn of(p: &Pose) -> Self {
        let t = p.translation.vector;
        let q = p.rotation.quaternion();
        Self {
            xyz_m: [t.x, t.y, t.z],
            wijk: [q.w, q.i, q.j, q.k],
        }
    }

    pub fn pose(&self) -> Pose {
        let [w, i, j, k] = self.wijk;
        Pose::from_parts(
            Translation3::new(self.xyz_m[0], self.xyz_m[1], self.xyz_m[2]),
            UnitQuaternion::new_unchecked(Quaternion::new(w, i, j, k)),
        )
    }
}

/// What the supervisor asked, with its arguments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "call", rename_all = "snake_case")]
pub enum Call {
    Navigate {
        goal: PoseRecord,
    },
    Stop,
    Pose,
    IsMoving,
    State,
    Execute {
        trajectory: TrajectoryDigest,
    },
    ClearProtectiveStop,
    MoveToNamed {
        name: String,
    },
    Activate,
    Open,
    Close {
        force_n: f64,
        speed_m_s: f64,
    },
    PositionM,
    Fault,
    GripStatus,
    Capture,
    Connect,
    BatteryPct,
    Takeoff,
    Land,
    Emergency,
    MoveBy {
        offset_m: [f64; 3],
        speed_m_s: f64,
    },
    Rotate {
        yaw_rad: f64,
    },
    Hover,
    Rc {
        roll: i8,
        pitch: i8,
        throttle: i8,
        yaw: i8,
    },
    KeepAlive,
    VideoOn,
    VideoOff,
}

/// A device error as it was: kind, message and the causes' texts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorRecord {
    pub kind: String,
    pub message: String,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub causes: Vec<String>,
}

fn kind_name(k: ErrorKind) -> &'static str {
    match k {
        ErrorKind::Timeout => "timeout",
        ErrorKind::Disconnected => "disconnected",
        ErrorKind::Rejected => "rejected",
        ErrorKind::Fault => "fault",
        ErrorKind::Cancelled => "cancelled",
    }
}

fn kind_named(s: &str) -> Option<ErrorKind> {
    Some(match s {
        "timeout" => ErrorKind::Timeout,
        "disconnected" => ErrorKind::Disconnected,
        "rejected" => ErrorKind::Rejected,
        "fault" => ErrorKind::Fault,
        "cancelled" => ErrorKind::Cancelled,
        _ => return None,
    })
}

/// A cause kept as its text, its own cause behind it.
#[derive(Debug)]
struct CauseText {
    text: String,
    source: Option<Box<CauseText>>,
}

impl std::fmt::Display for CauseText {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

impl std::error::Error for CauseText {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.source
            .as_deref()
            .map(|s| s as &(dyn std::error::Error + 'static))
    }
}

impl ErrorRecord {
    pub fn of(e: &mavlaunch_hal::Error) -> Self {
        let mut causes = Vec::new();
        let mut source = std::error::Error::source(e);
        while let Some(s) = source {
            causes.push(s.to_string());
            source = s.source();
        }
        Self {
            kind: kind_name(e.kind()).to_owned(),
            message: e.message().to_owned(),
            causes,
        }
    }

    /// The error again, from `device`; `None` for an unknown kind.
    pub fn error(&self, device: Device) -> Option<mavlaunch_hal::Error> {
        let kind = kind_named(&self.kind)?;
        let e = mavlaunch_hal::Error::new(device, kind, self.message.clone());
        let cause = self.causes.iter().rev().fold(None, |inner, text| {
            Some(Box::new(CauseText {
                text: text.clone(),
                source: inner,
            }))
        });
        Some(match cause {
            Some(c) => e.with_cause(c),
            None => e,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Safety {
    Normal,
    ProtectiveStop,
    EmergencyStop,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArmStateRecord {
    pub positions_rad: [f64; 6],
    pub velocities_rad_s: [f64; 6],
    pub safety: Safety,
    pub moving: bool,
    pub stamp_ns: i64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    pub height_m: f64,
    pub tof_m: f64,
    pub battery_pct: u8,
    pub velocity_m_s: [f64; 3],
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    pub motor_time_s: f64,
    pub motors_running: bool,
    pub stamp_ns: i64,
}

/// What the device answered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reply", rename_all = "snake_case")]
pub enum Reply {
    /// The caller dropped the future before it ended.
    Dropped,
    Error(ErrorRecord),
    Unit,
    Pose(PoseRecord),
    Bool {
        value: bool,
    },
    ArmState(ArmStateRecord),
    Grasped {
        width_m: f64,
    },
    Missed,
    Meters {
        value: f64,
    },
    Fault {
        fault: Option<(u8, String)>,
    },
    Grip {
        status: String,
        width_m: f64,
    },
    /// A depth frame; its points are the entry's blob.
    Frame {
        stamp_ns: i64,
        sequence: u64,
        points: usize,
        frames_dropped: u64,
    },
    Battery {
        pct: u8,
    },
    Video {
        bytes: u64,
        frames: u64,
        datagrams: u64,
    },
}

/// A clock on which times are kept: nanoseconds since `zero`, signed.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    pub zero: tokio::time::Instant,
}

impl Clock {
    pub fn ns(&self, t: tokio::time::Instant) -> i64 {
        if t >= self.zero {
            i64::try_from(t.duration_since(self.zero).as_nanos()).unwrap_or(i64::MAX)
        } else {
            -i64::try_from(self.zero.duration_since(t).as_nanos()).unwrap_or(i64::MAX)
        }
    }

    pub fn now_ns(&self) -> i64 {
        self.ns(tokio::time::Instant::now())
    }

    pub fn at(&self, ns: i64) -> tokio::time::Instant {
        let d = std::time::Duration::from_nanos(ns.unsigned_abs());
        if ns >= 0 {
            self.zero + d
        } else {
            self.zero.checked_sub(d).unwrap_or(self.zero)
        }
    }
}

impl ArmStateRecord {
    pub fn of(s: &ArmState, clock: &Clock) -> Self {
        Self {
            positions_rad: s.positions_rad,
            velocities_rad_s: s.velocities_rad_s,
            safety: match s.safety {
                SafetyStatus::Normal => Safety::Normal,
                SafetyStatus::ProtectiveStop => Safety::ProtectiveStop,
                SafetyStatus::EmergencyStop => Safety::EmergencyStop,
            },
            moving: s.moving,
            stamp_ns: clock.ns(s.stamp),
        }
    }

    pub fn state(&self, clock: &Clock) -> ArmState {
        ArmState {
            positions_rad: self.positions_rad,
            velocities_rad_s: self.velocities_rad_s,
            safety: match self.safety {
                Safety::Normal => SafetyStatus::Normal,
                Safety::ProtectiveStop => SafetyStatus::ProtectiveStop,
                Safety::EmergencyStop => SafetyStatus::EmergencyStop,
            },
            moving: self.moving,
            stamp: clock.at(self.stamp_ns),
        }
    }
}

impl Telemetry {
    pub fn of(t: &MavTelemetry, clock: &Clock) -> Self {
        Self {
            height_m: t.height_m,
            tof_m: t.tof_m,
            battery_pct: t.battery_pct,
            velocity_m_s: [t.velocity_m_s.x, t.velocity_m_s.y, t.velocity_m_s.z],
            roll_rad: t.roll_rad,
            pitch_rad: t.pitch_rad,
            yaw_rad: t.yaw_rad,
            motor_time_s: t.motor_time_s,
            motors_running: t.motors_running,
            stamp_ns: clock.ns(t.stamp),
        }
    }

    pub fn telemetry(&self, clock: &Clock) -> MavTelemetry {
        let [x, y, z] = self.velocity_m_s;
        MavTelemetry {
            height_m: self.height_m,
            tof_m: self.tof_m,
            battery_pct: self.battery_pct,
            velocity_m_s: Vector3::new(x, y, z),
            roll_rad: self.roll_rad,
            pitch_rad: self.pitch_rad,
            yaw_rad: self.yaw_rad,
            motor_time_s: self.motor_time_s,
            motors_running: self.motors_running,
            stamp: clock.at(self.stamp_ns),
        }
    }
}

impl Reply {
    pub fn grasp(g: GraspOutcome) -> Self {
        match g {
            GraspOutcome::Grasped { width_m } => Reply::Grasped { width_m },
            GraspOutcome::Missed => Reply::Missed,
        }
    }

    pub fn fault(f: &Option<GripperFault>) -> Self {
        Reply::Fault {
            fault: f.as_ref().map(|f| (f.code, f.description.clone())),
        }
    }

    pub fn grip(s: GripStatus) -> Self {
        let (status, width_m) = match s {
            GripStatus::Moving { width_m } => ("moving", width_m),
            GripStatus::Holding { width_m } => ("holding", width_m),
            GripStatus::Empty { width_m } => ("empty", width_m),
        };
        Reply::Grip {
            status: status.to_owned(),
            width_m,
        }
    }

    pub fn video(s: VideoStats) -> Self {
        Reply::Video {
            bytes: s.bytes,
            frames: s.frames,
            datagrams: s.datagrams,
        }
    }
}

/// Points as the blob holds them: byte planes of x, y and z.
pub fn points_to_blob(points: &[Point3<f32>]) -> Vec<u8> {
    let mut out = Vec::new();
    points_to_blob_into(points, &mut out);
    out
}

/// [`points_to_blob`] into `out`, replacing what it held (its allocation
/// is kept for the next frame).
pub fn points_to_blob_into(points: &[Point3<f32>], out: &mut Vec<u8>) {
    let n = points.len();
    out.clear();
    out.resize(n * 12, 0);
    if n == 0 {
        return;
    }
    // Plane by plane (axis, then byte): each plane is written in order,
    // with no index to check, so the loop runs at memory speed.
    for (plane_index, plane) in out.chunks_exact_mut(n).enumerate() {
        let (axis, byte) = (plane_index / 4, plane_index % 4);
        for (dst, p) in plane.iter_mut().zip(points) {
            *dst = p.coords[axis].to_le_bytes()[byte];
        }
    }
}

/// [`points_to_blob`] undone; `None` when the blob is not `n` points.
pub fn points_from_blob(blob: &[u8], n: usize) -> Option<Vec<Point3<f32>>> {
    if n.checked_mul(12)? != blob.len() {
        return None;
    }
    let at = |axis: usize, i: usize| {
        f32::from_le_bytes(std::array::from_fn(|b| blob[(axis * 4 + b) * n + i]))
    };
    Some(
        (0..n)
            .map(|i| Point3::new(at(0, i), at(1, i), at(2, i)))
            .collect(),
    )
}

/// Why a record cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: crate::input::ReadError,
    },
    #[error("{}: not a replay record (no MLREPLAY magic)", path.display())]
    Magic { path: PathBuf },
    #[error("{}: replay record version {found}; this build reads {VERSION}", path.display())]
    Version { path: PathBuf, found: u32 },
    #[error("{}: entry {index}: {what}", path.display())]
    Damaged {
        path: PathBuf,
        index: u64,
        what: String,
    },
    #[error(
        "{}: the record ends after {entries} entries without its end: the run was cut off or the file truncated",
        path.display()
    )]
    Truncated { path: PathBuf, entries: u64 },
    #[error(
        "{}: recording stopped at its {} MiB cap: the run cannot be replayed past it",
        path.display(), MAX_RECORD_BYTES >> 20
    )]
    Cut { path: PathBuf },
}

/// One entry read back, with its blob.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadEntry {
    pub entry: Entry,
    pub blob: Vec<u8>,
}

/// Writes one entry.
pub fn write_entry(out: &mut impl Write, entry: &Entry, blob: &[u8]) -> std::io::Result<u64> {
    let mut cbor = Vec::new();
    ciborium::into_writer(entry, &mut cbor).map_err(std::io::Error::other)?;
    let cbor_len = u32::try_from(cbor.len()).map_err(std::io::Error::other)?;
    let len = 4 + cbor.len() + blob.len();
    let len32 = u32::try_from(len)
        .ok()
        .filter(|&l| l <= MAX_ENTRY_BYTES)
        .ok_or_else(|| std::io::Error::other(format!("an entry of {len} bytes")))?;
    let mut crc = crc32fast::Hasher::new();
    crc.update(&cbor_len.to_le_bytes());
    crc.update(&cbor);
    crc.update(blob);
    out.write_all(&len32.to_le_bytes())?;
    out.write_all(&crc.finalize().to_le_bytes())?;
    out.write_all(&cbor_len.to_le_bytes())?;
    out.write_all(&cbor)?;
    out.write_all(blob)?;
    Ok(8 + len as u64)
}

/// The file's start: magic and version.
pub fn write_preamble(out: &mut impl Write) -> std::io::Result<()> {
    out.write_all(MAGIC)?;
    out.write_all(&VERSION.to_le_bytes())
}

/// The LZ4 frame the entries go into.
pub fn encoder<W: Write>(out: W) -> lz4_flex::frame::FrameEncoder<W> {
    let mut info = lz4_flex::frame::FrameInfo::new();
    // No block checksums: every entry carries its own CRC-32 and the frame
    // its content checksum, and the blocks' hashes were a fifth to a third
    // of the frame's cost.
    info.block_checksums = false;
    info.content_checksum = true;
    info.block_size = lz4_flex::frame::BlockSize::Max256KB;
    lz4_flex::frame::FrameEncoder::with_frame_info(info, out)
}

/// Reads the whole record at `path`: its header, then every entry up to
/// `End`. Every error names the file (and the entry where it is damaged).
pub fn read(path: &Path) -> Result<(Header, Vec<ReadEntry>), RecordError> {
    // Whole, so that the frame's end can be checked: the decoder takes a
    // stream that stops at a block's end as finished.
    let bytes =
        crate::input::read_regular(path, MAX_FILE_BYTES).map_err(|source| RecordError::Read {
            path: path.to_owned(),
            source,
        })?;
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        return Err(RecordError::Magic {
            path: path.to_owned(),
        });
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != VERSION {
        return Err(RecordError::Version {
            path: path.to_owned(),
            found: version,
        });
    }
    // An LZ4 frame with a content checksum ends with the end mark (four
    // zero bytes) and the checksum's four.
    let ends_whole = bytes.len() >= 20 && bytes[bytes.len() - 8..bytes.len() - 4] == [0; 4];
    let file = &bytes[12..];
    let mut lz = lz4_flex::frame::FrameDecoder::new(file);
    let damaged = |index: u64, what: String| RecordError::Damaged {
        path: path.to_owned(),
        index,
        what,
    };
    let mut entries = Vec::new();
    let mut header = None;
    let mut total: u64 = 0;
    for index in 0u64.. {
        let mut head = [0u8; 8];
        read_part(&mut lz, &mut head, path, index)?;
        let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
        if !(4..=MAX_ENTRY_BYTES).contains(&len) {
            return Err(damaged(index, format!("a length of {len} bytes")));
        }
        total += u64::from(len);
        if total > MAX_RECORD_BYTES {
            return Err(damaged(index, "the record grows past its cap".into()));
        }
        let mut payload = vec![0u8; len as usize];
        read_part(&mut lz, &mut payload, path, index)?;
        if crc32fast::hash(&payload) != crc {
            return Err(damaged(index, "its checksum does not match".into()));
        }
        let cbor_len =
            u32::from_le_bytes([payload[0], payload[1], payload[2], payload[3]]) as usize;
        let Some(cbor) = payload.get(4..4 + cbor_len) else {
            return Err(damaged(
                index,
                format!("a CBOR part of {cbor_len} bytes in {len}"),
            ));
        };
        let entry: Entry =
            ciborium::from_reader(cbor).map_err(|e| damaged(index, format!("its CBOR: {e}")))?;
        let blob = payload[4 + cbor_len..].to_vec();
        match (&entry, index) {
            (Entry::Header(h), 0) => header = Some(h.clone()),
            (_, 0) => return Err(damaged(0, "the first entry is not the header".into())),
            (Entry::Header(_), _) => return Err(damaged(index, "a second header".into())),
            (Entry::End { cut, entries: n }, _) => {
                if *cut {
                    return Err(RecordError::Cut {
                        path: path.to_owned(),
                    });
                }
                if *n != index {
                    return Err(damaged(
                        index,
                        format!("the end counts {n} entries before it, not {index}"),
                    ));
                }
                let Some(header) = header else {
                    return Err(damaged(0, "no header".into()));
                };
                // The frame's end and its content checksum come after.
                let mut rest = [0u8; 1];
                return match read_full(&mut lz, &mut rest) {
                    Ok(0) if ends_whole => Ok((header, entries)),
                    Ok(0) => Err(RecordError::Truncated {
                        path: path.to_owned(),
                        entries: index + 1,
                    }),
                    Ok(_) => Err(damaged(index + 1, "bytes after the end".into())),
                    Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                        Err(RecordError::Truncated {
                            path: path.to_owned(),
                            entries: index + 1,
                        })
                    }
                    Err(e) => Err(damaged(index + 1, format!("after the end: {e}"))),
                };
            }
            _ => entries.push(ReadEntry { entry, blob }),
        }
    }
    Err(damaged(u64::MAX, "more entries than can be counted".into()))
}

/// Reads until `buf` is full or the stream ends; the bytes read.
/// Entry `index`'s next part, read whole: a record that ends inside it
/// (or before it) is truncated; a decompression error is damage.
fn read_part(
    r: &mut impl Read,
    buf: &mut [u8],
    path: &Path,
    index: u64,
) -> Result<(), RecordError> {
    match read_full(r, buf) {
        Ok(n) if n == buf.len() => Ok(()),
        Ok(_) => Err(RecordError::Truncated {
            path: path.to_owned(),
            entries: index,
        }),
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Err(RecordError::Truncated {
            path: path.to_owned(),
            entries: index,
        }),
        Err(e) => Err(RecordError::Damaged {
            path: path.to_owned(),
            index,
            what: format!("decompressing: {e}"),
        }),
    }
}

fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_survive_the_blob_bit_for_bit() {
        let points = vec![
            Point3::new(1.5f32, -0.25, f32::NAN),
            Point3::new(f32::INFINITY, 3.0e-7, 12.0),
        ];
        let back = points_from_blob(&points_to_blob(&points), 2).unwrap();
        for (a, b) in points.iter().zip(&back) {
            for k in 0..3 {
                assert_eq!(a[k].to_bits(), b[k].to_bits());
            }
        }
        assert!(points_from_blob(&[0; 13], 1).is_none());
    }

    #[test]
    fn the_blob_is_byte_planes_of_x_then_y_then_z() {
        // The layout the records on disk have: plane (axis * 4 + byte)
        // holds that byte of that axis for every point in turn.
        let points = [
            Point3::new(1.5f32, -0.25, 7.0),
            Point3::new(-3.0f32, 2.0e-3, 1.0e9),
            Point3::new(0.0f32, f32::NAN, -0.0),
        ];
        let blob = points_to_blob(&points);
        let n = points.len();
        assert_eq!(blob.len(), n * 12);
        for (i, p) in points.iter().enumerate() {
            for axis in 0..3 {
                for (b, byte) in p[axis].to_le_bytes().into_iter().enumerate() {
                    assert_eq!(
                        blob[(axis * 4 + b) * n + i],
                        byte,
                        "point {i} axis {axis} byte {b}"
                    );
                }
            }
        }
        assert!(points_to_blob(&[]).is_empty());
    }

    #[test]
    fn an_error_comes_back_with_its_kind_message_and_causes() {
        let io = std::io::Error::other("refused");
        let e = mavlaunch_hal::Error::disconnected(Device::Mav, "send `takeoff`").with_cause(io);
        let r = ErrorRecord::of(&e);
        let back = r.error(Device::Mav).unwrap();
        assert_eq!(back.to_string(), e.to_string());
        assert_eq!(back.kind(), ErrorKind::Disconnected);
        assert_eq!(
            crate::supervisor::context::error_chain(&back),
            crate::supervisor::context::error_chain(&e)
        );
    }

    /// A small record: the header, one call, the end.
    fn small_record() -> Vec<u8> {
        let header = Header {
            version: VERSION,
            mission: SourceFile {
                name: "m.toml".into(),
                text: "name = \"m\"".into(),
            },
            carrier: None,
            seed: 3,
            camera: CameraInfo::new(Intrinsics::from_fov(4, 3, 1.0, 0.8), (0.25, 9.0), 0),
            named_rad: vec![("rest".into(), Some([0.5; 6]))],
            telemetry: None,
        };
        let call = Entry::Call(CallRecord {
            device: Device::Camera,
            t_start_ns: 1,
            t_end_ns: 2,
            call: Call::Capture,
            reply: Reply::Frame {
                stamp_ns: -5,
                sequence: 7,
                points: 2,
                frames_dropped: 0,
            },
            progress: vec![],
        });
        let blob = points_to_blob(&[Point3::new(1.0, 2.0, 3.0), Point3::new(f32::NAN, 0.0, 1.0)]);
        let mut out = Vec::new();
        write_preamble(&mut out).unwrap();
        let mut lz = encoder(out);
        write_entry(&mut lz, &Entry::Header(header), &[]).unwrap();
        write_entry(&mut lz, &call, &blob).unwrap();
        write_entry(
            &mut lz,
            &Entry::End {
                entries: 2,
                cut: false,
            },
            &[],
        )
        .unwrap();
        lz.finish().unwrap()
    }

    #[test]
    fn a_record_reads_back_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(REPLAY_FILE);
        std::fs::write(&path, small_record()).unwrap();
        let (header, entries) = read(&path).unwrap();
        assert_eq!(header.seed, 3);
        assert_eq!(entries.len(), 1);
        assert!(matches!(&entries[0].entry, Entry::Call(c) if c.t_start_ns == 1));
        assert_eq!(points_from_blob(&entries[0].blob, 2).unwrap()[0].y, 2.0);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
        /// A flipped byte or a cut anywhere: an error naming the file,
        /// never a panic, never a record read as if whole.
        #[test]
        fn damage_anywhere_is_an_error_naming_the_file(at in 0usize..10_000, flip in 1u8..=255, cut in proptest::bool::ANY) {
            let good = small_record();
            let at = at % good.len();
            let bad = if cut { good[..at].to_vec() } else {
                let mut b = good.clone();
                b[at] ^= flip;
                b
            };
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join(REPLAY_FILE);
            std::fs::write(&path, &bad).unwrap();
            let e = read(&path).unwrap_err();
            proptest::prop_assert!(e.to_string().contains(&path.display().to_string()), "{}", e);
        }
    }

    #[test]
    fn a_pose_survives_its_record() {
        let p = mavlaunch_hal::pose_from_xyz_rpy([1.0, -2.0, 0.5], 0.1, 0.2, 0.3);
        let back = PoseRecord::of(&p).pose();
        assert_eq!(PoseRecord::of(&back), PoseRecord::of(&p));
    }
}
