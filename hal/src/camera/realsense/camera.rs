//! `BagCamera`: a recording played back as the depth camera.

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use async_trait::async_trait;
use tokio::time::{Duration, Instant};

use crate::device::{DepthCamera, DepthFrame, Intrinsics};
use crate::{Device, Error, Result};

use super::depth::Deprojection;
use super::recording::{BagError, Recording, dropped_between};

/// How a recording is played.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Pace {
    /// Each frame when asked for, at once.
    #[default]
    AsFastAsAsked,
    /// No frame before its recorded time after the first frame's (the
    /// first capture starts the clock); frames are never skipped.
    Recorded,
}

/// A librealsense recording served as the depth camera: its depth frames
/// in playback order, one per capture, turned into points by the same
/// [`Deprojection`] as the live camera, with the recorded intrinsics and
/// depth scale. The frame's `sequence` is its recorded frame number;
/// gaps count as dropped frames. After the last frame a capture is
/// `Disconnected` (the recording has ended).
///
/// Reading a frame is synchronous file I/O of one chunk (well under a
/// millisecond from the page cache), done on the calling task.
pub struct BagCamera {
    recording: Recording<BufReader<File>>,
    deprojection: Deprojection,
    range_m: (f64, f64),
    pace: Pace,
    next: usize,
    /// When the first frame was served, and its timestamp.
    clock: Option<(Instant, f64)>,
    last_number: Option<u64>,
    dropped: u64,
    z16: Vec<u16>,
}

impl std::fmt::Debug for BagCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagCamera")
            .field("file", &self.recording.file())
            .field("frames", &self.recording.frames.len())
            .field("next", &self.next)
            .finish()
    }
}

impl BagCamera {
    /// Opens `path`, keeping depths within `range_m`.
    ///
    /// # Errors
    /// The recording cannot be read ([`BagError`], naming the file and
    /// the byte offset), or its intrinsics cannot be deprojected.
    pub fn open(path: impl AsRef<Path>, range_m: (f64, f64), pace: Pace) -> Result<Self, BagError> {
        let recording = Recording::open(path)?;
        let deprojection =
            Deprojection::new(&recording.stream.intrinsics, range_m).map_err(|message| {
                BagError {
                    file: recording.file().to_owned(),
                    offset: None,
                    message: format!("the depth stream: {message}"),
                }
            })?;
        Ok(Self {
            recording,
            deprojection,
            range_m,
            pace,
            next: 0,
            clock: None,
            last_number: None,
            dropped: 0,
            z16: Vec::new(),
        })
    }

    /// The recording behind it.
    pub fn recording(&self) -> &Recording {
        &self.recording
    }

    /// Frames not served yet.
    pub fn remaining(&self) -> usize {
        self.recording.frames.len() - self.next
    }
}

#[async_trait]
impl DepthCamera for BagCamera {
    async fn capture(&mut self) -> Result<DepthFrame> {
        let total = self.recording.frames.len();
        if self.next >= total {
            return Err(Error::disconnected(
                Device::Camera,
                format!(
                    "capture: the recording {} has ended after its {total} frames",
                    self.recording.file()
                ),
            ));
        }
        let index = self.next;
        let timestamp_ms = self.recording.frames[index].timestamp_ms;
        if self.pace == Pace::Recorded {
            match self.clock {
                None => self.clock = Some((Instant::now(), timestamp_ms)),
                Some((start, first_ms)) => {
                    let after = Duration::try_from_secs_f64((timestamp_ms - first_ms) / 1e3)
                        .unwrap_or(Duration::ZERO);
                    tokio::time::sleep_until(start + after).await;
                }
            }
        }
        let frame = self
            .recording
            .read_depth(index, &mut self.z16)
            .map_err(|e| Error::fault(Device::Camera, format!("capture: {e}")))?;
        self.next += 1;
        if let Some(last) = self.last_number {
            self.dropped += dropped_between([last, frame.number]);
        }
        self.last_number = Some(frame.number);
        Ok(DepthFrame {
            points_in_camera: self.deprojection.points(&self.z16, frame.depth_scale_m),
            stamp: Instant::now(),
            sequence: frame.number,
        })
    }

    fn intrinsics(&self) -> Intrinsics {
        self.recording.stream.intrinsics.pinhole()
    }

    fn range_m(&self) -> (f64, f64) {
        self.range_m
    }

    fn frames_dropped(&self) -> u64 {
        self.dropped
    }
}
