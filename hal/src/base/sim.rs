//! The simulated mobile base.

use std::f64::consts::{PI, TAU};
use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use tokio::time::Instant;

use crate::device::{MobileBase, Progress};
use crate::{Device, Error, Pose, Result};

use crate::sim::lock;
use crate::sim::world::Shared;

/// How often the simulated base updates its pose: 20 Hz.
pub const BASE_STEP: Duration = Duration::from_millis(50);

/// The heights above the ground (m) at which the footprint is checked.
/// Directions drawn for an arrival error before the base stops on its goal.
const ARRIVAL_DRAWS: usize = 16;

pub const FOOTPRINT_HEIGHTS_M: [f64; 4] = [0.05, 0.15, 0.25, 0.4];

/// The simulated mobile base.
///
/// Models: a holonomic base that drives to the goal along a straight line
/// at `speed_m_s` while turning to the goal's yaw at `yaw_rate_rad_s`
/// (both finish together), updating the world pose every [`BASE_STEP`];
/// rejection of goals outside the scene's bounds or whose footprint (a
/// circle of `footprint_radius_m`, sampled at its centre and 16 points of
/// its rim at [`FOOTPRINT_HEIGHTS_M`] above the base's ground) is inside
/// an obstacle; stops that take effect at once.
///
/// A real base never stops exactly on its goal: with an arrival error
/// configured it stops that far from the goal (a seeded direction per
/// drive) and that far off its heading, and reports where it stopped.
///
/// Leaves out: path planning (the straight line is not checked against
/// the scene), acceleration, a pose estimate that differs from the true
/// pose, bumpers and motor faults (inject them as faults).
#[derive(Debug)]
pub struct SimBase {
    pub(crate) shared: Arc<Shared>,
    /// Drives started, each drawing its own arrival error.
    pub(crate) drives: u64,
}

struct DriveGuard<'a> {
    shared: &'a Shared,
    armed: bool,
}

impl Drop for DriveGuard<'_> {
    fn drop(&mut self) {
        if self.armed {
            lock(&self.shared.world).base_moving = false;
            self.shared
                .log
                .record(Device::Base, "stop", "(dropped navigate)");
        }
    }
}

fn yaw_of(pose: &Pose) -> f64 {
    pose.rotation.euler_angles().2
}

/// `a - b` wrapped into (-π, π].
fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    if d > PI { d - TAU } else { d }
}

impl SimBase {
    /// Reads the base's true pose in the world and whether it moves,
    /// without a device call (for a protocol simulator standing on it).
    pub fn pose_reader(&self) -> impl Fn() -> (Pose, bool) + Send + Sync + 'static {
        let shared = self.shared.clone();
        move || {
            let w = lock(&shared.world);
            (w.world_from_base, w.base_moving)
        }
    }

    /// Whether a base standing at (x, y) on ground height `ground_z` has
    /// its footprint inside something solid (the floor itself excepted).
    /// Whether the footprint at (x, y) touches the scene: its centre and two
    /// rings of points (the rim and half way in) at a few heights.
    fn footprint_blocked(&self, x: f64, y: f64, ground_z: f64) -> bool {
        let scene = self.shared.scene();
        let r = self.shared.config.base.footprint_radius_m;
        let rim = [r, 0.5 * r].into_iter().flat_map(|r| {
            (0..16).map(move |k| {
                let a = TAU * k as f64 / 16.0;
                (x + r * a.cos(), y + r * a.sin())
            })
        });
        std::iter::once((x, y)).chain(rim).any(|(px, py)| {
            FOOTPRINT_HEIGHTS_M.iter().any(|h| {
                let p = Point3::new(px, py, ground_z + h);
                scene.is_solid(&p)
            })
        })
    }
}

#[async_trait]
impl MobileBase for SimBase {
    async fn navigate(&mut self, world_from_goal: &Pose, progress: &Progress) -> Result<Pose> {
        let goal = world_from_goal.translation.vector;
        let goal_yaw = yaw_of(world_from_goal);
        let detail = format!(
            "({:.2}, {:.2}, {:.0}°)",
            goal.x,
            goal.y,
            goal_yaw.to_degrees()
        );
        self.shared
            .enter(Device::Base, "navigate", Some(detail))
            .await?;
        if !(goal.x.is_finite() && goal.y.is_finite() && goal_yaw.is_finite()) {
            return Err(Error::rejected(
                Device::Base,
                "navigate: the goal is not finite",
            ));
        }
        let start = lock(&self.shared.world).world_from_base;
        let ground_z = start.translation.vector.z;
        let scene = self.shared.scene();
        let in_bounds = |x: f64, y: f64| {
            x >= scene.bounds_min_m.x
                && x <= scene.bounds_max_m.x
                && y >= scene.bounds_min_m.y
                && y <= scene.bounds_max_m.y
        };
        if !in_bounds(goal.x, goal.y) {
            return Err(Error::rejected(
                Device::Base,
                format!(
                    "navigate: ({:.2}, {:.2}) is outside the map",
                    goal.x, goal.y
                ),
            ));
        }
        if self.footprint_blocked(goal.x, goal.y, ground_z) {
            return Err(Error::rejected(
                Device::Base,
                format!(
                    "navigate: the footprint at ({:.2}, {:.2}) is inside an obstacle",
                    goal.x, goal.y
                ),
            ));
        }

        // Where it really stops: the goal moved by the arrival error, in a
        // direction drawn from the seed. A real base never stops inside an
        // obstacle: a direction whose footprint is blocked is drawn again,
        // and where none of a few draws is free the base stops on its goal
        // (whose footprint was checked free).
        self.drives += 1;
        let config = &self.shared.config.base;
        let (goal, goal_yaw) = if config.arrival_error_m > 0.0 || config.arrival_yaw_error_rad > 0.0
        {
            let mut rng = ChaCha8Rng::seed_from_u64(self.shared.config.seed);
            rng.set_stream(self.drives);
            let unit = |rng: &mut ChaCha8Rng| (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
            let e = config.arrival_error_m;
            let stop = (0..ARRIVAL_DRAWS)
                .map(|_| {
                    let direction = unit(&mut rng) * TAU;
                    Vector3::new(
                        goal.x + e * direction.cos(),
                        goal.y + e * direction.sin(),
                        goal.z,
                    )
                })
                .find(|p| in_bounds(p.x, p.y) && !self.footprint_blocked(p.x, p.y, ground_z))
                .unwrap_or(goal);
            let side = if unit(&mut rng) < 0.5 { -1.0 } else { 1.0 };
            (stop, goal_yaw + side * config.arrival_yaw_error_rad)
        } else {
            (goal, goal_yaw)
        };
        let from = start.translation.vector;
        let from_yaw = yaw_of(&start);
        let turn = angle_diff(goal_yaw, from_yaw);
        let distance = ((goal.x - from.x).powi(2) + (goal.y - from.y).powi(2)).sqrt();
        let duration_s = (distance / config.speed_m_s).max(turn.abs() / config.yaw_rate_rad_s);
        let pose_at = |u: f64| -> Pose {
            let u = u.clamp(0.0, 1.0);
            Pose::from_parts(
                Vector3::new(
                    from.x + u * (goal.x - from.x),
                    from.y + u * (goal.y - from.y),
                    ground_z,
                )
                .into(),
                UnitQuaternion::from_euler_angles(0.0, 0.0, from_yaw + u * turn),
            )
        };

        lock(&self.shared.world).base_moving = true;
        let mut guard = DriveGuard {
            shared: &self.shared,
            armed: true,
        };
        progress.report(0.0);
        let t0 = Instant::now();
        let mut step: u32 = 0;
        let reached = loop {
            if duration_s <= 0.0 {
                break pose_at(1.0);
            }
            step += 1;
            tokio::time::sleep_until(t0 + BASE_STEP * step).await;
            let u = (Instant::now() - t0).as_secs_f64() / duration_s;
            let pose = pose_at(u);
            lock(&self.shared.world).world_from_base = pose;
            progress.report(u);
            if u >= 1.0 {
                break pose;
            }
        };
        {
            let mut w = lock(&self.shared.world);
            w.world_from_base = reached;
            w.base_moving = false;
        }
        guard.armed = false;
        progress.report(1.0);
        Ok(reached)
    }

    async fn stop(&mut self) -> Result<()> {
        self.shared
            .enter(Device::Base, "stop", Some(String::new()))
            .await?;
        lock(&self.shared.world).base_moving = false;
        Ok(())
    }

    async fn pose(&mut self) -> Result<Pose> {
        self.shared.enter(Device::Base, "pose", None).await?;
        Ok(lock(&self.shared.world).world_from_base)
    }

    async fn is_moving(&mut self) -> Result<bool> {
        self.shared.enter(Device::Base, "is_moving", None).await?;
        Ok(lock(&self.shared.world).base_moving)
    }
}
