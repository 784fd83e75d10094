//! Viewpoints for mapping the launch region (the paper's Figure 5).
//!
//! For each (azimuth, elevation) of the mission's grid, the camera sits on
//! the line through `L0` in that direction, at the point of the line
//! closest to the resting camera position `C0`, its optical axis aimed at
//! `L0`. If no collision-free plan reaches it, the point moves along the
//! line by one voxel at a time, alternately away from and towards `L0`,
//! until a plan exists or the line leaves the arm's reach (or comes closer
//! to `L0` than the camera's minimum range).

use std::sync::atomic::AtomicBool;

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::Joints;

use super::{PlanError, PlannerParams, PlanningError, plan_to_tool_pose};
use crate::collision::CollisionChecker;

/// What the viewpoint search needs to know besides the checker.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewpointRequest {
    /// The nominal launch pose's position, world frame.
    pub l0_in_world: Point3<f64>,
    /// Heading of the carrier (azimuth 0 looks at L0 from the carrier's side).
    pub base_yaw_rad: f64,
    pub azimuths_rad: Vec<f64>,
    pub elevations_rad: Vec<f64>,
    /// The resting camera pose `C0`, world frame.
    pub world_from_rest_camera: Pose,
    /// The arm's resting configuration (where planning starts).
    pub rest_joints: Joints,
    /// The hand-eye transform: the camera in the tool (gripper) frame.
    pub tool_from_camera: Pose,
    /// Step along the line (one voxel).
    pub step_m: f64,
    /// The camera's minimum range.
    pub min_range_m: f64,
    /// Beyond this distance from the arm base the line leaves the workspace.
    pub reach_m: f64,
}

/// One reachable view.
#[derive(Debug, Clone, PartialEq)]
pub struct Viewpoint {
    pub azimuth_rad: f64,
    pub elevation_rad: f64,
    pub world_from_camera: Pose,
    /// Distance from the camera to L0.
    pub range_m: f64,
    pub joints: Joints,
}

/// The views found, in visiting order, and the directions without one.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewpointPlan {
    pub views: Vec<Viewpoint>,
    pub unreachable: Vec<(f64, f64)>,
}

/// The camera pose at `position` looking at `target`: optical frame with z
/// along the line of sight, x to the right and y down, as the L515 reports.
pub fn look_at(position: &Point3<f64>, target: &Point3<f64>) -> Option<Pose> {
    let z = (target - position).try_normalize(1e-9)?;
    let up = if z.cross(&Vector3::z()).norm() < 1e-6 {
        Vector3::x()
    } else {
        Vector3::z()
    };
    let x = z.cross(&up).normalize();
    let y = z.cross(&x);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Some(Pose::from_parts(
        Translation3::from(position.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// The unit direction from L0 towards the camera for one grid cell.
fn direction(base_yaw: f64, azimuth: f64, elevation: f64) -> Vector3<f64> {
    let (se, ce) = mavlaunch_hal::types::math::sin_cos(elevation);
    let heading = base_yaw + azimuth;
    let (sh, ch) = mavlaunch_hal::types::math::sin_cos(heading);
    // Azimuth 0, elevation 0: from L0 back towards the carrier.
    Vector3::new(-ce * ch, -ce * sh, se)
}

/// Distances along the line to try, nearest to `first` first, alternating
/// away from and towards L0.
fn candidates(first: f64, step: f64, min: f64, max: f64) -> Vec<f64> {
    let mut out = Vec::new();
    if first >= min && first <= max {
        out.push(first);
    }
    let mut k = 1.0;
    loop {
        let (away, towards) = (first + k * step, first - k * step);
        let (a_ok, t_ok) = (away <= max, towards >= min);
        if !a_ok && !t_ok {
            return out;
        }
        if a_ok && away >= min {
            out.push(away);
        }
        if t_ok && towards <= max {
            out.push(towards);
        }
        k += 1.0;
    }
}

/// Finds a reachable view per direction and orders them to keep travel short.
pub fn plan_viewpoints(
    checker: &CollisionChecker,
    request: &ViewpointRequest,
    params: &PlannerParams,
    cancel: Option<&AtomicBool>,
) -> Result<ViewpointPlan, PlanningError> {
    let arm_origin = checker.world_from_arm() * Point3::origin();
    let c0 = request.world_from_rest_camera * Point3::origin();
    let camera_from_tool = request.tool_from_camera.inverse();
    let mut views = Vec::new();
    let mut unreachable = Vec::new();
    for &el in &request.elevations_rad {
        for &az in &request.azimuths_rad {
            let d = direction(request.base_yaw_rad, az, el);
            // Closest point of the line to C0, and how far the line stays
            // within reach: |L0 + s d - arm| <= reach.
            let first = (c0 - request.l0_in_world).dot(&d);
            let rel = request.l0_in_world - arm_origin;
            let b = rel.dot(&d);
            let disc = b * b - (rel.norm_squared() - request.reach_m * request.reach_m);
            let s_max = if disc >= 0.0 { -b + disc.sqrt() } else { -1.0 };
            let tries = candidates(first, request.step_m, request.min_range_m, s_max);
            let mut found = None;
            for s in tries {
                let position = request.l0_in_world + d * s;
                let Some(world_from_camera) = look_at(&position, &request.l0_in_world) else {
                    continue;
                };
                let world_from_tool = world_from_camera * camera_from_tool;
                match plan_to_tool_pose(
                    checker,
                    &request.rest_joints,
                    &world_from_tool,
                    params,
                    cancel,
                ) {
                    Ok(plan) => {
                        let joints = plan
                            .waypoints
                            .last()
                            .copied()
                            .unwrap_or(request.rest_joints);
                        found = Some(Viewpoint {
                            azimuth_rad: az,
                            elevation_rad: el,
                            world_from_camera,
                            range_m: s,
                            joints,
                        });
                        break;
                    }
                    Err(PlanningError::Plan(PlanError::Cancelled { iterations })) => {
                        return Err(PlanError::Cancelled { iterations }.into());
                    }
                    Err(_) => continue,
                }
            }
            match found {
                Some(v) => views.push(v),
                None => unreachable.push((az, el)),
            }
        }
    }
    Ok(ViewpointPlan {
        views: order_by_travel(&request.rest_joints, views),
        unreachable,
    })
}

/// The L515's depth field of view: 70° across, 55° up and down.
pub const L515_FOV_RAD: (f64, f64) = (
    70.0 * std::f64::consts::PI / 180.0,
    55.0 * std::f64::consts::PI / 180.0,
);

/// Rays cast across the field of view per axis by [`unknown_in_view`].
const GAIN_RAYS: (usize, usize) = (40, 30);

/// How many unknown voxels inside `region` a depth frame taken at
/// `world_from_camera` would observe at least: rays across the field of
/// view (optical frame: z ahead, x right, y down), each walked in half
/// voxels from `min_range_m` up to `max_range_m` through free space and
/// unknown space outside `region`; it stops at an occupied voxel, and at
/// the first unknown voxel of `region` it meets, which it counts (a
/// surface there, or free space the ray goes on through: observed either
/// way).
/// Distinct voxels are counted once. A next-best-view gain, for choosing
/// which views a map still needs.
pub fn unknown_in_view(
    map: &crate::map::OccupancyMap,
    world_from_camera: &Pose,
    region: &crate::map::Aabb,
    min_range_m: f64,
    max_range_m: f64,
) -> usize {
    use crate::map::VoxelState;
    let step = 0.5 * map.resolution_m();
    let origin = world_from_camera * Point3::origin();
    let (hx, hy) = ((0.5 * L515_FOV_RAD.0).tan(), (0.5 * L515_FOV_RAD.1).tan());
    let mut seen = std::collections::HashSet::new();
    for i in 0..GAIN_RAYS.0 {
        for j in 0..GAIN_RAYS.1 {
            let u = (i as f64 + 0.5) / GAIN_RAYS.0 as f64 * 2.0 - 1.0;
            let v = (j as f64 + 0.5) / GAIN_RAYS.1 as f64 * 2.0 - 1.0;
            let dir = world_from_camera.rotation * Vector3::new(u * hx, v * hy, 1.0).normalize();
            let mut t = min_range_m;
            while t <= max_range_m {
                let p = origin + dir * t;
                let Some(key) = map.key_of(&p) else { break };
                match map.state(key) {
                    VoxelState::Free => {}
                    VoxelState::Occupied => break,
                    VoxelState::Unknown => {
                        if (0..3).all(|k| p[k] >= region.min[k] && p[k] <= region.max[k]) {
                            seen.insert(key);
                            break;
                        }
                    }
                }
                t += step;
            }
        }
    }
    seen.len()
}

/// Nearest-neighbour tour in joint space from the rest configuration.
fn order_by_travel(rest: &Joints, mut views: Vec<Viewpoint>) -> Vec<Viewpoint> {
    let mut out = Vec::with_capacity(views.len());
    let mut at = *rest;
    while !views.is_empty() {
        let d = |v: &Viewpoint| -> f64 { (0..6).map(|j| (v.joints[j] - at[j]).abs()).sum() };
        let mut best = 0;
        for i in 1..views.len() {
            if d(&views[i]) < d(&views[best]) {
                best = i;
            }
        }
        let v = views.swap_remove(best);
        at = v.joints;
        out.push(v);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_aims_the_optical_axis() {
        let p = Point3::new(0.0, 0.0, 1.0);
        let t = Point3::new(1.0, 0.0, 1.0);
        let pose = look_at(&p, &t).unwrap();
        let z = pose.rotation * Vector3::z();
        assert!((z - Vector3::x()).norm() < 1e-12);
        let y = pose.rotation * Vector3::y();
        assert!((y + Vector3::z()).norm() < 1e-12, "y points down");
        assert!(look_at(&p, &p).is_none());
        // Straight down still gives a proper rotation.
        let down = look_at(&p, &Point3::new(0.0, 0.0, 0.0)).unwrap();
        assert!(((down.rotation * Vector3::z()) + Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn candidates_alternate_and_respect_bounds() {
        let c = candidates(0.5, 0.05, 0.25, 0.62);
        let expect = [0.5, 0.55, 0.45, 0.6, 0.4, 0.35, 0.3, 0.25];
        assert_eq!(c.len(), expect.len(), "{c:?}");
        for (a, b) in c.iter().zip(expect) {
            assert!((a - b).abs() < 1e-9, "{c:?}");
        }
        // The closest point lies too near L0: start at the minimum range side.
        let c = candidates(0.1, 0.05, 0.25, 1.0);
        assert!(c.iter().all(|s| *s >= 0.25 - 1e-12));
        assert!((c[0] - 0.25).abs() < 1e-9);
    }

    #[test]
    fn directions_follow_the_grid() {
        let d = direction(0.0, 0.0, 0.0);
        assert!((d - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        let up = direction(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!((up - Vector3::z()).norm() < 1e-12);
    }
}
