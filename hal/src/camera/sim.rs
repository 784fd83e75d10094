//! The simulated RealSense L515-class depth camera.

use std::sync::Arc;

use async_trait::async_trait;
use nalgebra::{Point3, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use tokio::time::Instant;

use crate::device::{DepthCamera, DepthFrame, Intrinsics};
use crate::{Device, Error, PointCloud, Pose, Result, Scene};

use crate::sim::config::{FaultEffect, SimCameraConfig};
use crate::sim::lock;
use crate::sim::world::{Shared, secs};

/// The simulated depth camera.
///
/// Models: a pinhole camera (`Intrinsics::from_fov`) on the wrist,
/// ray-casting the scene from `world_from_camera` at the moment the
/// capture starts; one point per pixel in the optical frame (x right,
/// y down, z forward) at the pixel's ray scaled to its depth along z;
/// depths outside `min_range_m..=max_range_m` are NaN; Gaussian depth
/// noise of `depth_noise_m` and a `dropout` probability of NaN per pixel,
/// drawn from a generator seeded with the carrier's seed and the frame's
/// sequence number (the same seed and sequence give the same frame); each
/// capture takes `frame_period_s`, stamped when it starts; a dropped
/// frame still uses up its sequence number.
///
/// Leaves out: the carrier itself and the MAV (they are not rendered),
/// lens distortion, multipath and reflectivity, motion blur (the pose is
/// taken once per frame), exposure and streaming latency.
#[derive(Debug)]
pub struct SimCamera {
    pub(crate) shared: Arc<Shared>,
    pub(crate) sequence: u64,
    pub(crate) dropped: u64,
}

impl SimCamera {
    fn camera_config(&self) -> &SimCameraConfig {
        &self.shared.config.camera
    }
}

/// A uniform sample in (0, 1].
fn uniform(rng: &mut ChaCha8Rng) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64)
}

/// Renders one frame of `scene` seen from `world_from_camera`.
pub(crate) fn render(
    scene: &Scene,
    world_from_camera: &Pose,
    config: &SimCameraConfig,
    intrinsics: &Intrinsics,
    seed: u64,
    sequence: u64,
) -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(sequence);
    let origin = world_from_camera * Point3::origin();
    let rotation = world_from_camera.rotation;
    let (w, h) = (intrinsics.width_px, intrinsics.height_px);
    let mut points = Vec::with_capacity(w as usize * h as usize);
    // Box–Muller gives normals in pairs; keep the spare.
    let mut spare: Option<f64> = None;
    let mut normal = |rng: &mut ChaCha8Rng| -> f64 {
        if let Some(z) = spare.take() {
            return z;
        }
        let (u1, u2) = (uniform(rng), uniform(rng));
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        spare = Some(r * s);
        r * c
    };
    let nan = Point3::new(f32::NAN, f32::NAN, f32::NAN);
    for v in 0..h {
        for u in 0..w {
            let ray = Vector3::new(
                (u as f64 - intrinsics.cx_px) / intrinsics.fx_px,
                (v as f64 - intrinsics.cy_px) / intrinsics.fy_px,
                1.0,
            );
            let norm = ray.norm();
            let noise = normal(&mut rng) * config.depth_noise_m;
            let dropped = uniform(&mut rng) <= config.dropout;
            let direction = rotation * (ray / norm);
            // `ray_cast` returns the distance along the unit direction;
            // the depth is its projection on the optical axis.
            let depth = scene
                .ray_cast(&origin, &direction)
                .map(|t| t / norm + noise);
            let point = match depth {
                Some(z) if !dropped && z >= config.min_range_m && z <= config.max_range_m => {
                    let p = ray * z;
                    Point3::new(p.x as f32, p.y as f32, p.z as f32)
                }
                _ => nan,
            };
            points.push(point);
        }
    }
    PointCloud::new(points)
}

#[async_trait]
impl DepthCamera for SimCamera {
    async fn capture(&mut self) -> Result<DepthFrame> {
        let effect = self
            .shared
            .enter(Device::Camera, "capture", Some(String::new()))
            .await?;
        self.sequence += 1;
        let sequence = self.sequence;
        let period = secs(self.camera_config().frame_period_s);
        if effect == Some(FaultEffect::DropFrame) {
            self.dropped += 1;
            tokio::time::sleep(period).await;
            return Err(Error::timeout(
                Device::Camera,
                format!("capture: frame {sequence} did not arrive (simulated drop)"),
            ));
        }
        let stamp = Instant::now();
        let world_from_camera = {
            let w = lock(&self.shared.world);
            self.shared.world_from_camera(&w)
        };
        let points = render(
            &self.shared.scene(),
            &world_from_camera,
            self.camera_config(),
            &self.intrinsics(),
            self.shared.config.seed,
            sequence,
        );
        tokio::time::sleep_until(stamp + period).await;
        Ok(DepthFrame {
            points_in_camera: points,
            stamp,
            sequence,
        })
    }

    fn intrinsics(&self) -> Intrinsics {
        let c = self.camera_config();
        Intrinsics::from_fov(c.width_px, c.height_px, c.hfov_rad, c.vfov_rad)
    }

    fn range_m(&self) -> (f64, f64) {
        let c = self.camera_config();
        (c.min_range_m, c.max_range_m)
    }

    fn frames_dropped(&self) -> u64 {
        self.dropped
    }
}
