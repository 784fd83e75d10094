//! librealsense's recordings (`.bag`, its ROS bag layout, file format 3
//! and later): the device info, the depth stream's info, intrinsics and
//! depth scale, and its frames with their numbers and timestamps, read
//! the way librealsense's playback reads them.
//!
//! Topics (`/device_0/...`): `info` (the device's `KeyValue`s),
//! `sensor_S/info` (the sensor's), `sensor_S/Depth_I/info` (`StreamInfo`:
//! fps and encoding), `sensor_S/Depth_I/info/camera_info` (`CameraInfo`:
//! size, `K`, distortion), `sensor_S/option/Depth_Units/value`
//! (`Float32`: metres per z16 unit), `sensor_S/Depth_I/image/data`
//! (`Image`: `header.seq` is the frame number, `header.stamp` the
//! frame's timestamp). Frames play in the order of their message times.

use std::collections::BTreeMap;
use std::fmt;
use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::Path;

use super::bag::{self, Bag, FormatError, MessageRef, ReadError, RosTime, Visit};
use super::depth::{DepthIntrinsics, Distortion, z16_from_le_bytes};
use super::ros;

/// Widest and tallest depth image read.
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;
/// The oldest librealsense file format read (options as `Float32`).
pub const MIN_FILE_VERSION: u32 = 3;

/// A recording that cannot be read: the file, where, and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct BagError {
    pub file: String,
    /// Byte offset of the record at fault; none for an I/O error without one.
    pub offset: Option<u64>,
    pub message: String,
}

impl fmt::Display for BagError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.offset {
            Some(o) => write!(f, "{}: byte {o}: {}", self.file, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

/// The depth stream of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthStream {
    pub sensor_index: u32,
    pub stream_index: u32,
    /// The sensor's `Name` info, if recorded.
    pub sensor_name: Option<String>,
    pub fps: u32,
    /// The stream's encoding (`mono16`: librealsense's z16).
    pub encoding: String,
    pub intrinsics: DepthIntrinsics,
    /// Metres per z16 unit (the sensor's depth units option).
    pub depth_scale_m: f32,
}

/// One recorded depth frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedFrame {
    /// The device's frame counter (`header.seq`).
    pub number: u64,
    /// The frame's timestamp in milliseconds, as librealsense reports it.
    pub timestamp_ms: f64,
    /// The message's time in the bag.
    pub bag_time: RosTime,
    /// Metres per z16 unit of this frame: its own depth units when the
    /// frame carries them (librealsense's `Image` does), the sensor's
    /// otherwise, as librealsense's playback takes them.
    pub depth_scale_m: f32,
    message: usize,
    data_at: usize,
    data_len: usize,
}

/// An opened recording.
pub struct Recording<R = BufReader<File>> {
    file: String,
    bag: Bag<R>,
    pub file_version: u32,
    /// The device's info (`Name`, `Serial Number`, …), in recorded order.
    pub device_info: Vec<(String, String)>,
    pub stream: DepthStream,
    /// The depth frames in playback order.
    pub frames: Vec<RecordedFrame>,
}

impl Recording {
    /// Opens and checks a recording.
    ///
    /// # Errors
    /// The file cannot be read, is not a ROS bag 2.0, is malformed, or has
    /// no usable depth stream: each names the file and the byte offset.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        // A FIFO would block the open and a device never end: refused.
        let (f, _) = crate::file::open_regular(path).map_err(|e| BagError {
            file: file.clone(),
            offset: None,
            message: format!("cannot open: {e}"),
        })?;
        Recording::from_reader(file, BufReader::new(f))
    }
}

/// A depth image message as the walk saw it.
struct ImageSeen {
    message: usize,
    m: MessageRef,
    image: ros::Image,
}

#[derive(Default)]
struct Seen {
    version: Option<(u32, u32)>,
    device_info: Vec<(String, String)>,
    sensor_info: BTreeMap<u32, Vec<(String, String)>>,
    /// (sensor, stream) → stream info.
    streams: BTreeMap<(u32, u32), ros::StreamInfo>,
    camera_infos: BTreeMap<(u32, u32), (FormatError, ros::CameraInfo)>,
    /// sensor → (time, depth units), the earliest.
    depth_units: BTreeMap<u32, (RosTime, f32)>,
    images: BTreeMap<(u32, u32), Vec<ImageSeen>>,
}

/// `/device_0/sensor_S/<rest>` → (S, rest).
fn sensor_topic(topic: &str) -> Option<(u32, &str)> {
    let rest = topic.strip_prefix("/device_0/sensor_")?;
    let (index, rest) = rest.split_once('/')?;
    Some((index.parse().ok()?, rest))
}

/// `Depth_I/<rest>` → (I, rest).
fn depth_topic(rest: &str) -> Option<(u32, &str)> {
    let rest = rest.strip_prefix("Depth_")?;
    match rest.split_once('/') {
        Some((index, rest)) => Some((index.parse().ok()?, rest)),
        None => None,
    }
}

fn decoded<T>(v: &Visit<'_>, what: &str, r: ros::Decoded<T>) -> Result<T, FormatError> {
    r.map_err(|e| {
        v.error(
            e.at,
            format!("{what} on {}: {}", v.connection.topic, e.message),
        )
    })
}

fn expect_type(v: &Visit<'_>, datatype: &str) -> Result<(), FormatError> {
    if v.connection.datatype == datatype {
        Ok(())
    } else {
        Err(v.error(
            0,
            format!(
                "{} carries {}, expected {datatype}",
                v.connection.topic, v.connection.datatype
            ),
        ))
    }
}

impl Seen {
    fn visit(&mut self, v: Visit<'_>) -> Result<(), FormatError> {
        let topic = v.connection.topic.as_str();
        if topic == "/file_version" {
            expect_type(&v, "std_msgs/UInt32")?;
            let version = decoded(&v, "the file version", ros::uint32(v.data))?;
            if self.version.is_none() {
                self.version = Some((version, 0));
            }
            return Ok(());
        }
        if topic == "/device_0/info" {
            expect_type(&v, "diagnostic_msgs/KeyValue")?;
            let kv = decoded(&v, "device info", ros::key_value(v.data))?;
            self.device_info.push(kv);
            return Ok(());
        }
        let Some((sensor, rest)) = sensor_topic(topic) else {
            return Ok(());
        };
        if rest == "info" {
            expect_type(&v, "diagnostic_msgs/KeyValue")?;
            let kv = decoded(&v, "sensor info", ros::key_value(v.data))?;
            self.sensor_info.entry(sensor).or_default().push(kv);
            return Ok(());
        }
        if rest == "option/Depth_Units/value" {
            expect_type(&v, "std_msgs/Float32")?;
            let units = decoded(&v, "the depth units", ros::float32(v.data))?;
            let time = v.message.time;
            match self.depth_units.get(&sensor) {
                Some((t, _)) if *t <= time => {}
                _ => {
                    self.depth_units.insert(sensor, (time, units));
                }
            }
            return Ok(());
        }
        let Some((stream, rest)) = depth_topic(rest) else {
            return Ok(());
        };
        let key = (sensor, stream);
        match rest {
            "info" => {
                expect_type(&v, "realsense_msgs/StreamInfo")?;
                let info = decoded(&v, "the stream info", ros::stream_info(v.data))?;
                self.streams.entry(key).or_insert(info);
            }
            "info/camera_info" => {
                expect_type(&v, "sensor_msgs/CameraInfo")?;
                let info = decoded(&v, "the camera info", ros::camera_info(v.data))?;
                self.camera_infos
                    .entry(key)
                    .or_insert((v.error(0, "the camera info"), info));
            }
            "image/data" => {
                expect_type(&v, "sensor_msgs/Image")?;
                let image = decoded(&v, "a depth image", ros::image(v.data))?;
                self.images.entry(key).or_default().push(ImageSeen {
                    message: v.index,
                    m: v.message,
                    image,
                });
            }
            _ => {}
        }
        Ok(())
    }
}

impl<R: Read + Seek> Recording<R> {
    /// Opens a recording from any reader; `file` names it in errors.
    ///
    /// # Errors
    /// As [`Recording::open`].
    pub fn from_reader(file: impl Into<String>, src: R) -> Result<Self, BagError> {
        let file = file.into();
        let at = |offset: u64, message: String| BagError {
            file: file.clone(),
            offset: Some(offset),
            message,
        };
        let mut seen = Seen::default();
        let bag = Bag::open(src, &mut |v| seen.visit(v)).map_err(|e| match e {
            ReadError::Format(e) => at(e.offset, e.message),
            ReadError::Io { offset, source } => at(offset, format!("cannot read: {source}")),
        })?;
        let Some((file_version, _)) = seen.version else {
            return Err(at(
                0,
                "not a librealsense recording: the bag has no /file_version topic".into(),
            ));
        };
        if file_version < MIN_FILE_VERSION {
            return Err(at(
                0,
                format!(
                    "librealsense file format {file_version}; this reader reads {MIN_FILE_VERSION} and later"
                ),
            ));
        }
        let Some((&key, info)) = seen.streams.iter().next() else {
            return Err(at(
                0,
                "no depth stream: the recording has no /device_0/sensor_N/Depth_M/info topic"
                    .into(),
            ));
        };
        let (sensor, stream) = key;
        let topic = format!("/device_0/sensor_{sensor}/Depth_{stream}");
        let Some((camera_at, camera)) = seen.camera_infos.remove(&key) else {
            return Err(at(
                0,
                format!("the depth stream has no intrinsics: no {topic}/info/camera_info topic"),
            ));
        };
        let Some(&(_, depth_scale_m)) = seen.depth_units.get(&sensor) else {
            return Err(at(
                0,
                format!(
                    "no depth scale: no /device_0/sensor_{sensor}/option/Depth_Units/value topic"
                ),
            ));
        };
        let intrinsics = DepthIntrinsics {
            width_px: camera.width,
            height_px: camera.height,
            // librealsense keeps them in single precision.
            fx_px: camera.k[0] as f32,
            fy_px: camera.k[4] as f32,
            ppx_px: camera.k[2] as f32,
            ppy_px: camera.k[5] as f32,
            model: Distortion::from_name(&camera.distortion_model),
            coeffs: std::array::from_fn(|i| camera.d.get(i).copied().unwrap_or(0.0) as f32),
        };
        if camera.width == 0
            || camera.height == 0
            || camera.width > MAX_IMAGE_SIDE_PX
            || camera.height > MAX_IMAGE_SIDE_PX
        {
            return Err(at(
                camera_at.offset,
                format!(
                    "{}: a depth image of {} × {} pixels (each side 1 to {MAX_IMAGE_SIDE_PX})",
                    camera_at.message, camera.width, camera.height
                ),
            ));
        }
        if info.encoding != "mono16" {
            return Err(at(
                0,
                format!(
                    "the depth stream's encoding is {:?}, not z16 (mono16)",
                    info.encoding
                ),
            ));
        }
        let mut frames = Vec::new();
        for seen_image in seen.images.remove(&key).unwrap_or_default() {
            let i = &seen_image.image;
            let chunk = &bag.chunks[seen_image.m.chunk as usize];
            let problem = if i.width != camera.width || i.height != camera.height {
                Some(format!(
                    "a {} × {} frame in a {} × {} stream",
                    i.width, i.height, camera.width, camera.height
                ))
            } else if i.encoding != "mono16" {
                Some(format!("a frame encoded {:?}, not mono16", i.encoding))
            } else if i.is_bigendian != 0 {
                Some("a big-endian z16 frame".to_owned())
            } else if u64::from(i.step) != u64::from(i.width) * 2
                || i.data_len as u64 != u64::from(i.step) * u64::from(i.height)
            {
                Some(format!(
                    "a frame of {} bytes with a step of {} for {} × {} z16 pixels",
                    i.data_len, i.step, i.width, i.height
                ))
            } else {
                None
            };
            if let Some(p) = problem {
                let e = bag::locate_in_chunk(chunk, &seen_image.m, 0, &format!("{topic}: {p}"));
                return Err(at(e.offset, e.message));
            }
            let scale = match i.depth_units {
                Some(u) if u != 0.0 => u,
                _ => depth_scale_m,
            };
            if !(scale.is_finite() && scale > 0.0) {
                let e = bag::locate_in_chunk(
                    chunk,
                    &seen_image.m,
                    0,
                    &format!("{topic}: a depth scale of {scale} m (it must be positive)"),
                );
                return Err(at(e.offset, e.message));
            }
            let stamp = i.header.stamp;
            // ros::Time::toSec, then milliseconds, as librealsense does.
            let seconds = f64::from(stamp.sec) + 1e-9 * f64::from(stamp.nsec);
            frames.push(RecordedFrame {
                number: u64::from(i.header.seq),
                timestamp_ms: seconds * 1000.0,
                bag_time: seen_image.m.time,
                depth_scale_m: scale,
                message: seen_image.message,
                data_at: i.data_at,
                data_len: i.data_len,
            });
        }
        // Playback goes by message time; the sort is stable.
        frames.sort_by_key(|f| f.bag_time);
        let sensor_name = seen
            .sensor_info
            .get(&sensor)
            .and_then(|kv| kv.iter().find(|(k, _)| k == "Name"))
            .map(|(_, v)| v.clone());
        Ok(Recording {
            file,
            bag,
            file_version,
            device_info: seen.device_info,
            stream: DepthStream {
                sensor_index: sensor,
                stream_index: stream,
                sensor_name,
                fps: info.fps,
                encoding: info.encoding.clone(),
                intrinsics,
                depth_scale_m,
            },
            frames,
        })
    }

    /// The file's name, for messages.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The device info value of `key` (`Serial Number`, `Name`, …).
    pub fn device(&self, key: &str) -> Option<&str> {
        self.device_info
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// Frames missing between recorded frame numbers (gaps count as
    /// dropped frames).
    pub fn dropped_frames(&self) -> u64 {
        dropped_between(self.frames.iter().map(|f| f.number))
    }

    /// Reads frame `index` (playback order) into `z16` (row-major).
    ///
    /// # Errors
    /// No such frame, or the file cannot be read again as it was.
    pub fn read_depth(
        &mut self,
        index: usize,
        z16: &mut Vec<u16>,
    ) -> Result<RecordedFrame, BagError> {
        let Some(frame) = self.frames.get(index).copied() else {
            return Err(BagError {
                file: self.file.clone(),
                offset: None,
                message: format!("no frame {index}: the recording has {}", self.frames.len()),
            });
        };
        let file = &self.file;
        let data = self.bag.message_data(frame.message).map_err(|e| match e {
            ReadError::Format(e) => BagError {
                file: file.clone(),
                offset: Some(e.offset),
                message: e.message,
            },
            ReadError::Io { offset, source } => BagError {
                file: file.clone(),
                offset: Some(offset),
                message: format!("cannot read: {source}"),
            },
        })?;
        let pixels = data
            .get(frame.data_at..frame.data_at + frame.data_len)
            .unwrap_or(&[]);
        z16_from_le_bytes(pixels, z16);
        Ok(frame)
    }
}

/// The numbers missing from an increasing run of frame numbers; a number
/// that does not increase (a counter reset) is not counted.
pub fn dropped_between(numbers: impl IntoIterator<Item = u64>) -> u64 {
    let mut dropped = 0u64;
    let mut last: Option<u64> = None;
    for n in numbers {
        if let Some(l) = last
            && n > l
        {
            dropped += n - l - 1;
        }
        last = Some(n);
    }
    dropped
}
