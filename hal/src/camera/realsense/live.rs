//! The live RealSense L515 through librealsense 2.54 (realsense-rust 1.2):
//! a pipeline with one z16 depth stream at the carrier file's mode, its
//! intrinsics from the stream profile and its depth scale from the depth
//! sensor (never assumed), the frames turned into points by the same
//! [`Deprojection`] as recordings.
//!
//! librealsense's calls block, so each runs on a blocking thread with the
//! pipeline moved there and back. A frame that does not come within the
//! timeout is a `Timeout` while the camera is still attached; a camera
//! that is gone (or whose pipeline fails) is `Disconnected`, the pipeline
//! is dropped, and the next capture reconnects to the same serial number,
//! so a re-plugged camera is picked up without a restart.

use std::collections::HashSet;
use std::ffi::CString;
use std::time::Duration;

use async_trait::async_trait;
use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{DepthFrame as RsDepthFrame, FrameEx, PixelKind};
use realsense_rust::kind::{
    Rs2CameraInfo, Rs2DistortionModel, Rs2Format, Rs2Option, Rs2ProductLine, Rs2StreamKind,
};
use realsense_rust::pipeline::{ActivePipeline, FrameWaitError, InactivePipeline};
use tokio::time::Instant;

use crate::device::{DepthCamera, DepthFrame, Intrinsics};
use crate::{Device, Error, Result};

use super::depth::{Deprojection, DepthIntrinsics, Distortion};
use super::recording::dropped_between;

/// What the carrier file asks of the live camera.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// The camera's serial number; the first one found when absent.
    pub serial: Option<String>,
    pub width_px: u32,
    pub height_px: u32,
    pub frame_rate_hz: u32,
    pub frame_timeout: Duration,
    pub range_m: (f64, f64),
}

/// The stream as the device describes it.
#[derive(Debug, Clone)]
struct Stream {
    intrinsics: DepthIntrinsics,
    depth_scale_m: f32,
    deprojection: Deprojection,
}

/// A started pipeline and its context, moved to blocking threads.
struct Link {
    context: Context,
    pipeline: ActivePipeline,
    serial: String,
}

/// The live L515.
pub struct LiveCamera {
    config: LiveConfig,
    link: Option<Link>,
    stream: Stream,
    /// The serial number of the camera connected first: reconnects go to it.
    serial: String,
    last_number: Option<u64>,
    dropped: u64,
}

fn camera_error(kind: fn(Device, String) -> Error, message: String) -> Error {
    kind(Device::Camera, message)
}

fn disconnected(message: String) -> Error {
    camera_error(Error::disconnected, message)
}

fn distortion(model: Rs2DistortionModel) -> Distortion {
    match model {
        Rs2DistortionModel::None => Distortion::None,
        Rs2DistortionModel::BrownConrady => Distortion::BrownConrady,
        Rs2DistortionModel::BrownConradyModified => Distortion::ModifiedBrownConrady,
        Rs2DistortionModel::BrownConradyInverse => Distortion::InverseBrownConrady,
        Rs2DistortionModel::FThetaFisheye => Distortion::FTheta,
        Rs2DistortionModel::KannalaBrandt => Distortion::KannalaBrandt4,
    }
}

/// Starts the depth stream (blocking).
fn start(config: &LiveConfig, serial: Option<&str>) -> Result<(Link, Stream)> {
    let context =
        Context::new().map_err(|e| disconnected(format!("connect: librealsense context: {e}")))?;
    let pipeline = InactivePipeline::try_from(&context)
        .map_err(|e| disconnected(format!("connect: pipeline: {e}")))?;
    let mut rs_config = Config::new();
    if let Some(serial) = serial {
        let c = CString::new(serial).map_err(|_| {
            camera_error(
                Error::rejected,
                format!("connect: serial {serial:?} has a NUL"),
            )
        })?;
        rs_config
            .enable_device_from_serial(&c)
            .map_err(|e| disconnected(format!("connect: camera {serial}: {e}")))?;
    }
    rs_config
        .enable_stream(
            Rs2StreamKind::Depth,
            Some(0),
            config.width_px as usize,
            config.height_px as usize,
            Rs2Format::Z16,
            config.frame_rate_hz as usize,
        )
        .map_err(|e| camera_error(Error::rejected, format!("connect: depth stream: {e}")))?;
    if !pipeline.can_resolve(&rs_config) {
        let which = serial.unwrap_or("any camera");
        return Err(disconnected(format!(
            "connect: no camera ({which}) offers z16 depth at {} × {} and {} Hz",
            config.width_px, config.height_px, config.frame_rate_hz
        )));
    }
    let active = pipeline
        .start(Some(rs_config))
        .map_err(|e| disconnected(format!("connect: start the depth stream: {e}")))?;
    let profile = active.profile();
    let depth = profile
        .streams()
        .iter()
        .find(|s| s.kind() == Rs2StreamKind::Depth)
        .ok_or_else(|| {
            camera_error(
                Error::fault,
                "connect: the pipeline has no depth stream".into(),
            )
        })?;
    let i = depth
        .intrinsics()
        .map_err(|e| camera_error(Error::fault, format!("connect: intrinsics: {e}")))?;
    let d = i.distortion();
    let intrinsics = DepthIntrinsics {
        width_px: i.width() as u32,
        height_px: i.height() as u32,
        fx_px: i.fx(),
        fy_px: i.fy(),
        ppx_px: i.ppx(),
        ppy_px: i.ppy(),
        model: distortion(d.model),
        coeffs: d.coeffs,
    };
    let device = profile.device();
    let depth_scale_m = device
        .sensors()
        .iter()
        .find_map(|s| s.get_option(Rs2Option::DepthUnits))
        .ok_or_else(|| {
            camera_error(
                Error::fault,
                "connect: no sensor reports its depth units".into(),
            )
        })?;
    if !(depth_scale_m.is_finite() && depth_scale_m > 0.0) {
        return Err(camera_error(
            Error::fault,
            format!("connect: the depth sensor reports depth units of {depth_scale_m} m"),
        ));
    }
    let deprojection = Deprojection::new(&intrinsics, config.range_m)
        .map_err(|e| camera_error(Error::fault, format!("connect: {e}")))?;
    let serial = device
        .info(Rs2CameraInfo::SerialNumber)
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok((
        Link {
            context,
            pipeline: active,
            serial,
        },
        Stream {
            intrinsics,
            depth_scale_m,
            deprojection,
        },
    ))
}

/// Whether a camera with `serial` is attached.
fn attached(context: &Context, serial: &str) -> bool {
    let mut any = HashSet::new();
    any.insert(Rs2ProductLine::Any);
    context.query_devices(any).iter().any(|d| {
        d.info(Rs2CameraInfo::SerialNumber)
            .is_some_and(|s| s.to_string_lossy() == serial)
    })
}

/// A frame's z16 pixels, number and timestamp.
struct Captured {
    z16: Vec<u16>,
    number: u64,
}

enum Waited {
    Frame(Captured),
    TimedOut,
    Gone(String),
}

/// Waits for the next depth frame (blocking).
fn wait(link: &mut Link, timeout: Duration) -> Waited {
    match link.pipeline.wait(Some(timeout)) {
        Ok(frames) => {
            let Some(depth) = frames.frames_of_type::<RsDepthFrame>().into_iter().next() else {
                return Waited::TimedOut;
            };
            let (w, h) = (depth.width(), depth.height());
            let mut z16 = Vec::with_capacity(w * h);
            for row in 0..h {
                for col in 0..w {
                    z16.push(match depth.get(col, row) {
                        Some(PixelKind::Z16 { depth }) => *depth,
                        _ => 0,
                    });
                }
            }
            Waited::Frame(Captured {
                z16,
                number: depth.frame_number(),
            })
        }
        Err(FrameWaitError::DidTimeoutBeforeFrameArrival) => {
            if attached(&link.context, &link.serial) {
                Waited::TimedOut
            } else {
                Waited::Gone(format!("camera {} is no longer attached", link.serial))
            }
        }
        Err(e) => Waited::Gone(e.to_string()),
    }
}

impl LiveCamera {
    /// Connects to the camera (`config.serial`, or the first one) and
    /// starts its depth stream.
    ///
    /// # Errors
    /// `Disconnected` when no such camera offers the mode, `Rejected` for a
    /// mode librealsense refuses, `Fault` when the device does not describe
    /// its stream.
    pub async fn connect(config: LiveConfig) -> Result<Self> {
        let c = config.clone();
        let (link, stream) = tokio::task::spawn_blocking(move || start(&c, c.serial.as_deref()))
            .await
            .map_err(|e| camera_error(Error::fault, format!("connect: {e}")))??;
        let serial = link.serial.clone();
        tracing::info!(
            serial = %serial,
            fx = stream.intrinsics.fx_px,
            depth_scale_m = stream.depth_scale_m,
            "RealSense depth stream started"
        );
        Ok(Self {
            config,
            link: Some(link),
            stream,
            serial,
            last_number: None,
            dropped: 0,
        })
    }
}

#[async_trait]
impl DepthCamera for LiveCamera {
    async fn capture(&mut self) -> Result<DepthFrame> {
        let mut link = match self.link.take() {
            Some(link) => link,
            None => {
                // Re-plugged? Start again on the same camera.
                let c = self.config.clone();
                let serial = self.serial.clone();
                let (link, stream) = tokio::task::spawn_blocking(move || start(&c, Some(&serial)))
                    .await
                    .map_err(|e| camera_error(Error::fault, format!("reconnect: {e}")))??;
                self.stream = stream;
                self.last_number = None;
                link
            }
        };
        let timeout = self.config.frame_timeout;
        let (link, waited) = tokio::task::spawn_blocking(move || {
            let w = wait(&mut link, timeout);
            (link, w)
        })
        .await
        .map_err(|e| camera_error(Error::fault, format!("capture: {e}")))?;
        match waited {
            Waited::Frame(frame) => {
                self.link = Some(link);
                if let Some(last) = self.last_number {
                    self.dropped += dropped_between([last, frame.number]);
                }
                self.last_number = Some(frame.number);
                Ok(DepthFrame {
                    points_in_camera: self
                        .stream
                        .deprojection
                        .points(&frame.z16, self.stream.depth_scale_m),
                    stamp: Instant::now(),
                    sequence: frame.number,
                })
            }
            Waited::TimedOut => {
                // The gap in frame numbers counts it once a frame comes.
                self.link = Some(link);
                Err(camera_error(
                    Error::timeout,
                    format!("capture: no depth frame within {timeout:?}"),
                ))
            }
            Waited::Gone(why) => {
                drop(link);
                Err(disconnected(format!("capture: {why}")))
            }
        }
    }

    fn intrinsics(&self) -> Intrinsics {
        self.stream.intrinsics.pinhole()
    }

    fn range_m(&self) -> (f64, f64) {
        self.config.range_m
    }

    fn frames_dropped(&self) -> u64 {
        self.dropped
    }
}
