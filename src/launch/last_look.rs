//! The last look before the release: one fresh depth frame of the takeoff
//! volume, taken on the way along ξref, and the path still ahead and the
//! volume checked against it.
//!
//! At the launch pose itself the wrist camera cannot see the takeoff
//! volume: the held MAV fills the view inside the camera's minimum range.
//! So the look is taken from a configuration *on ξref*, before its end:
//! its waypoints and points along its straight joint-space segments (each
//! segment is timed from rest to rest, so stopping on one changes nothing
//! of the path's geometry). The one chosen sees the most of the takeoff
//! volume (field of view, range, and the held MAV's own shadow); ties go
//! to the later one. The arm stops there, the frame is captured, the
//! robot's own body and the MAV are cut out of it. The way ahead is
//! blocked when a point of it lies in the takeoff volume or in the
//! robot's spheres along the rest of ξref (see [`judge`]); the second
//! opinion ([`verify_launch`]) in the map with the frame in it is
//! recorded beside.

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::Joints;
use nalgebra::{Point3, Vector3};

use super::search::LaunchPlan;
use super::setup::LaunchSetup;
use super::verify::{Verdict, verify_launch};
use crate::collision::UnknownRule;
use crate::map::{MapError, OccupancyMap, VoxelState};
use crate::planning::{L515_FOV_RAD, Plan, time_parameterize};

/// Points tried along each segment of ξref, besides its waypoints.
const POINTS_PER_SEGMENT: usize = 4;
/// Points this close to the robot's spheres or the held MAV (beyond their
/// surfaces) are the robot seeing itself.
const SELF_MARGIN_M: f64 = 0.03;

/// Where on ξref the last look is taken, and how much of the takeoff
/// volume it sees.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LookPoint {
    /// Left out of the records: `segment` and `fraction` say where it is.
    #[serde(skip)]
    pub joints: Joints,
    /// The segment of ξref it lies on (from waypoint `segment` to the
    /// next) and how far along it, 0 at the waypoint.
    pub segment: usize,
    pub fraction: f64,
    /// Sample points of the takeoff volume (one per voxel) in view, and
    /// how many there are.
    pub seen: usize,
    pub of: usize,
}

impl LookPoint {
    /// The share of the takeoff volume in view, 0 to 1.
    pub fn coverage(&self) -> f64 {
        if self.of == 0 {
            0.0
        } else {
            self.seen as f64 / self.of as f64
        }
    }
}

/// What the last look found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LookVerdict {
    /// Points of the frame kept, after the robot and the MAV were cut out.
    pub points: usize,
    pub points_of_self: usize,
    /// Points of the frame in the takeoff volume or the arm's way ahead.
    pub intruding: usize,
    /// Voxels the frame hits where the map held no surface (nor next to
    /// one): something new, made occupied. All of them, and those inside
    /// the takeoff volume's box.
    pub new_hits: usize,
    pub hits_in_volume: usize,
    /// No point of the frame lies in the takeoff volume or the robot's
    /// way ahead; else the first, described.
    pub free: bool,
    pub first_hit: Option<String>,
    /// The second opinion on the rest of ξref and the takeoff volume in
    /// the map with the frame integrated, for the record: at voxel
    /// resolution a surface seen better (a plank's underside a few
    /// centimetres above the MAV's way) can fill a voxel the path
    /// grazes, so it does not decide.
    pub in_voxels: Verdict,
}

/// The world frame's pose of the camera at `q`.
pub fn world_from_camera(setup: &LaunchSetup, gripper_from_camera: &Pose, q: &Joints) -> Pose {
    let checker = &setup.attached;
    checker.world_from_arm() * checker.kinematics().base_from_tool(q) * gripper_from_camera
}

/// The held MAV's pose at `q`.
fn world_from_mav(setup: &LaunchSetup, q: &Joints) -> Pose {
    let checker = &setup.attached;
    checker.world_from_arm() * checker.kinematics().base_from_tool(q) * setup.gripper_from_mav
}

/// Whether the segment from `a` to `b` crosses the MAV's body (a box of
/// `size_m` at `world_from_mav`), by the slab test in the MAV's frame.
fn crosses_mav(
    world_from_mav: &Pose,
    size_m: &Vector3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
) -> bool {
    let mav_from_world = world_from_mav.inverse();
    let (p, q) = (mav_from_world * a, mav_from_world * b);
    let d = q - p;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for k in 0..3 {
        let h = size_m[k] / 2.0;
        if d[k].abs() < 1e-12 {
            if p[k].abs() > h {
                return false;
            }
            continue;
        }
        let (t0, t1) = ((-h - p[k]) / d[k], (h - p[k]) / d[k]);
        let (t0, t1) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
        lo = lo.max(t0);
        hi = hi.min(t1);
        if lo > hi {
            return false;
        }
    }
    true
}

/// One point per voxel of the takeoff volume's outer box (its centres).
fn volume_samples(setup: &LaunchSetup, plan: &LaunchPlan) -> Vec<Point3<f64>> {
    let c = &plan.candidate;
    let outer = setup.volume.outer_box(&c.world_from_mav, c.yaw_rad);
    let step = setup.voxel_m.max(1e-3);
    let n = |k: usize| (((outer.max[k] - outer.min[k]) / step).ceil() as usize).max(1);
    let (nx, ny, nz) = (n(0), n(1), n(2));
    let mut out = Vec::with_capacity(nx * ny * nz);
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                let at = |axis: usize, idx: usize, count: usize| {
                    let span = outer.max[axis] - outer.min[axis];
                    outer.min[axis] + span * (idx as f64 + 0.5) / count as f64
                };
                out.push(Point3::new(at(0, i, nx), at(1, j, ny), at(2, k, nz)));
            }
        }
    }
    out
}

/// How many of `samples` the camera at `q` sees: inside the L515's field
/// of view, between `min_range_m` and `max_range_m` along its axis, and
/// not behind the held MAV.
fn seen_from(
    setup: &LaunchSetup,
    gripper_from_camera: &Pose,
    q: &Joints,
    samples: &[Point3<f64>],
    min_range_m: f64,
    max_range_m: f64,
) -> usize {
    let cam = world_from_camera(setup, gripper_from_camera, q);
    let camera_from_world = cam.inverse();
    let origin = cam * Point3::origin();
    let mav = world_from_mav(setup, q);
    let (hx, hy) = ((0.5 * L515_FOV_RAD.0).tan(), (0.5 * L515_FOV_RAD.1).tan());
    samples
        .iter()
        .filter(|p| {
            let v = camera_from_world * *p;
            v.z >= min_range_m
                && v.z <= max_range_m
                && v.x.abs() <= v.z * hx
                && v.y.abs() <= v.z * hy
                && !crosses_mav(&mav, &setup.volume.size_m, &origin, p)
        })
        .count()
}

/// Chooses where on `plan`'s ξref the last look is taken: the point that
/// sees the most of the takeoff volume, the later one on a tie. The end
/// of ξref itself is not a choice (the arm would have to back off); the
/// start is.
pub fn choose_look(
    setup: &LaunchSetup,
    plan: &LaunchPlan,
    gripper_from_camera: &Pose,
    min_range_m: f64,
    max_range_m: f64,
) -> LookPoint {
    let samples = volume_samples(setup, plan);
    let waypoints = &plan.plan.waypoints;
    let mut best: Option<LookPoint> = None;
    for segment in 0..waypoints.len().saturating_sub(1) {
        let (a, b) = (waypoints[segment], waypoints[segment + 1]);
        for i in 0..POINTS_PER_SEGMENT {
            let fraction = i as f64 / POINTS_PER_SEGMENT as f64;
            let joints: Joints = std::array::from_fn(|j| a[j] + (b[j] - a[j]) * fraction);
            let seen = seen_from(
                setup,
                gripper_from_camera,
                &joints,
                &samples,
                min_range_m,
                max_range_m,
            );
            if best.as_ref().is_none_or(|b| seen >= b.seen) {
                best = Some(LookPoint {
                    joints,
                    segment,
                    fraction,
                    seen,
                    of: samples.len(),
                });
            }
        }
    }
    best.unwrap_or_else(|| LookPoint {
        joints: waypoints.first().copied().unwrap_or(setup.start),
        segment: 0,
        fraction: 0.0,
        seen: 0,
        of: samples.len(),
    })
}

/// ξref's waypoints split at `look`: up to it, and from it to the end.
pub fn split_at(waypoints: &[Joints], look: &LookPoint) -> (Vec<Joints>, Vec<Joints>) {
    let cut = (look.segment + 1).min(waypoints.len());
    let mut before: Vec<Joints> = waypoints[..cut].to_vec();
    let mut after = vec![look.joints];
    after.extend_from_slice(&waypoints[cut..]);
    if look.fraction > 0.0 || before.is_empty() {
        before.push(look.joints);
    } else {
        // The look is at waypoint `segment` itself, already the last one
        // before the cut.
    }
    (before, after)
}

/// `plan` with its path replaced by `waypoints` (timed from rest to rest
/// at the setup's limits).
pub fn with_path(
    setup: &LaunchSetup,
    plan: &LaunchPlan,
    waypoints: Vec<Joints>,
) -> Result<LaunchPlan, crate::planning::TimingError> {
    let trajectory = time_parameterize(
        &waypoints,
        &setup.planner.max_velocity_rad_s,
        &setup.planner.max_acceleration_rad_s2,
        1.0 / plan.plan.trajectory.dt_s.max(1e-6),
    )?;
    Ok(LaunchPlan {
        plan: Plan {
            raw_waypoints: waypoints.len(),
            waypoints,
            trajectory,
        },
        ..plan.clone()
    })
}

/// Cuts the robot (its spheres at `q`, the carrier's boxes and the dock)
/// and the held MAV out of `points_in_world`; returns what is left and
/// how many were cut.
pub fn cut_out_self(
    setup: &LaunchSetup,
    q: &Joints,
    points_in_world: Vec<Point3<f32>>,
) -> (Vec<Point3<f32>>, usize) {
    let spheres: Vec<(Point3<f64>, f64)> = setup
        .attached
        .world_spheres(q)
        .into_iter()
        .map(|(_, c, r)| (c, r + SELF_MARGIN_M))
        .collect();
    let mav_from_world = world_from_mav(setup, q).inverse();
    let half = setup.volume.size_m / 2.0 + Vector3::repeat(SELF_MARGIN_M);
    // The carrier's own boxes (its body, the dock), in its base frame.
    let base_from_world = setup.attached.world_from_base().inverse();
    let carrier = setup.attached.carrier_boxes();
    let in_carrier = |p: &Point3<f64>| {
        let b = base_from_world * p;
        carrier.iter().any(|x| {
            (0..3)
                .all(|k| (b[k] - x.center_in_base[k]).abs() <= x.half_extents_m[k] + SELF_MARGIN_M)
        })
    };
    let before = points_in_world.len();
    let kept: Vec<Point3<f32>> = points_in_world
        .into_iter()
        .filter(|p| {
            let p = p.cast::<f64>();
            let in_mav = {
                let m = mav_from_world * p;
                (0..3).all(|k| m[k].abs() <= half[k])
            };
            !in_mav
                && !in_carrier(&p)
                && spheres.iter().all(|(c, r)| (p - c).norm_squared() > r * r)
        })
        .collect();
    let cut = before - kept.len();
    (kept, cut)
}

/// The cell edge of the hash the swept spheres are sorted into, metres.
const HASH_CELL_M: f64 = 0.05;
/// How deep inside the robot's spheres or the takeoff volume a point must
/// lie to be in the way: five times an L515's depth noise at a metre
/// (2 mm). The planner keeps the spheres off occupied voxels with no
/// clearance, so a surface the path passes by can lie within a few
/// millimetres of a sphere, and its noisy points just inside it; a hand
/// or a box that enters is centimetres deep.
const IN_THE_WAY_DEPTH_M: f64 = 0.01;

/// The points of `points_in_world` inside the takeoff volume's box, or
/// inside a sphere of the robot (the held MAV's included) at any 500 Hz
/// sample of `ahead`'s trajectory, each sphere grown by half its travel to
/// the next sample (a millimetre or two), by at least
/// [`IN_THE_WAY_DEPTH_M`]: something in the way, to what the camera's
/// noise allows, with no voxel between.
fn intrusions(
    setup: &LaunchSetup,
    ahead: &LaunchPlan,
    points_in_world: &[Point3<f32>],
) -> Vec<Point3<f64>> {
    use std::collections::HashMap;
    let c = &ahead.candidate;
    let outer = setup.volume.outer_box(&c.world_from_mav, c.yaw_rad);
    let samples = &ahead.plan.trajectory.positions_rad;
    let spheres: Vec<Vec<(Point3<f64>, f64)>> = samples
        .iter()
        .map(|q| {
            setup
                .attached
                .world_spheres(q)
                .into_iter()
                .map(|(_, c, r)| (c, r))
                .collect()
        })
        .collect();
    let mut swept: Vec<(Point3<f64>, f64)> = Vec::new();
    for (i, now) in spheres.iter().enumerate() {
        let next = spheres.get(i + 1).unwrap_or(now);
        for ((c, r), (n, _)) in now.iter().zip(next) {
            swept.push((*c, r + (n - c).norm() / 2.0 - IN_THE_WAY_DEPTH_M));
        }
    }
    swept.retain(|(_, r)| *r > 0.0);
    let cell = |v: f64| (v / HASH_CELL_M).floor() as i64;
    let mut grid: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (k, (c, r)) in swept.iter().enumerate() {
        let (lo, hi) = (c - Vector3::repeat(*r), c + Vector3::repeat(*r));
        for i in cell(lo.x)..=cell(hi.x) {
            for j in cell(lo.y)..=cell(hi.y) {
                for l in cell(lo.z)..=cell(hi.z) {
                    grid.entry((i, j, l)).or_default().push(k);
                }
            }
        }
    }
    points_in_world
        .iter()
        .map(|p| p.cast::<f64>())
        .filter(|p| {
            (0..3).all(|k| {
                p[k] >= outer.min[k] + IN_THE_WAY_DEPTH_M
                    && p[k] <= outer.max[k] - IN_THE_WAY_DEPTH_M
            }) || grid
                .get(&(cell(p.x), cell(p.y), cell(p.z)))
                .is_some_and(|ks| {
                    ks.iter().any(|k| {
                        let (c, r) = swept[*k];
                        (p - c).norm_squared() <= r * r
                    })
                })
        })
        .collect()
}

/// The takeoff volume's sample points in view of the camera
/// at `world_from_camera` are hidden behind a surface that stands where
/// `map` saw free space: the depth at the point's pixel is nearer than the
/// point (by more than [`IN_THE_WAY_DEPTH_M`]) and what it hit lies in a
/// voxel the map held free. That is the world changed in front of the
/// volume, or around it (a box over the launch hides the volume with
/// faces that touch none of it); a surface the map did not know (unknown
/// space) hides it too but says nothing changed, and is not counted.
/// `points_in_camera` is the frame as captured: one point per pixel, row
/// by row (NaN where there is no depth).
pub fn hidden_by_change(
    setup: &LaunchSetup,
    plan: &LaunchPlan,
    map: &OccupancyMap,
    points_in_camera: &[Point3<f32>],
    intrinsics: &mavlaunch_hal::device::Intrinsics,
    world_from_camera: &Pose,
) -> Vec<Point3<f64>> {
    let (w, h) = (intrinsics.width_px as usize, intrinsics.height_px as usize);
    if points_in_camera.len() != w * h || w == 0 {
        return Vec::new();
    }
    let camera_from_world = world_from_camera.inverse();
    volume_samples(setup, plan)
        .into_iter()
        .filter(|p| {
            let v = camera_from_world * p;
            if v.z <= 0.0 {
                return false;
            }
            let u_px = intrinsics.fx_px * v.x / v.z + intrinsics.cx_px;
            let v_px = intrinsics.fy_px * v.y / v.z + intrinsics.cy_px;
            if !(u_px >= 0.0 && v_px >= 0.0) {
                return false;
            }
            let (u, r) = (u_px.round() as usize, v_px.round() as usize);
            if u >= w || r >= h {
                return false;
            }
            let hit = points_in_camera[r * w + u].cast::<f64>();
            if !hit.coords.iter().all(|c| c.is_finite()) || hit.z >= v.z - IN_THE_WAY_DEPTH_M {
                return false;
            }
            let in_world = world_from_camera * hit;
            map.key_of(&in_world)
                .is_some_and(|key| map.state(key) == VoxelState::Free)
        })
        .collect()
}

/// Judges the look's frame (`points_in_world`, already cut free of the
/// robot, seen from `origin`; the arm at `q`):
/// - the way ahead is blocked when a point of the frame lies in the
///   takeoff volume's box or in the robot's spheres along the rest of ξref
///   (`ahead`): the camera's millimetres decide, not voxels;
/// - the map returned, for planning again and for the abort ladder, holds
///   the frame, and what it hit away from every surface the map held (and
///   outside the robot's bodies at `q`, which stand there) occupied at
///   once, however often that space was seen free: something new.
///
/// A hit next to a surface the map already holds is that surface seen
/// again: a surface on a voxel boundary falls on either side of it with
/// the depth noise, which is why a voxel is never what decides here.
///
/// # Errors
/// The fresh frame's own map cannot be made (a bad resolution).
#[allow(clippy::too_many_arguments)]
pub fn judge(
    setup: &LaunchSetup,
    map: &OccupancyMap,
    unknown: &UnknownRule,
    ahead: &LaunchPlan,
    q: &Joints,
    points_in_world: &[Point3<f32>],
    points_of_self: usize,
    origin: Point3<f32>,
    max_range_m: f64,
) -> Result<(OccupancyMap, LookVerdict), MapError> {
    let mut fresh = OccupancyMap::new(map.resolution_m())?;
    fresh.insert_point_cloud(points_in_world, origin, Some(max_range_m));
    let mut updated = map.clone();
    updated.insert_point_cloud(points_in_world, origin, Some(max_range_m));
    let intruding = intrusions(setup, ahead, points_in_world);
    let outer = {
        let c = &ahead.candidate;
        setup.volume.outer_box(&c.world_from_mav, c.yaw_rad)
    };
    let in_voxels = verify_launch(setup, &updated, unknown, ahead);
    let first_hit = intruding.first().map(|first| {
        let (mut lo, mut hi) = (*first, *first);
        for p in &intruding {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let inside = intruding
            .iter()
            .filter(|p| (0..3).all(|k| p[k] >= outer.min[k] && p[k] <= outer.max[k]))
            .count();
        format!(
            "{} points of the frame in the arm's way or the takeoff volume ({inside} in the volume), between ({:.3}, {:.3}, {:.3}) and ({:.3}, {:.3}, {:.3}) m",
            intruding.len(),
            lo.x,
            lo.y,
            lo.z,
            hi.x,
            hi.y,
            hi.z
        )
    });
    let res = map.resolution_m();
    let body: Vec<(Point3<f64>, f64)> = setup
        .attached
        .world_spheres(q)
        .into_iter()
        .map(|(_, c, r)| (c, r + 0.5 * 3f64.sqrt() * res))
        .collect();
    let new_surface = |key: crate::map::VoxelKey| {
        let c = map.center_of(key);
        let beside_known = (-1..=1).any(|i: i32| {
            (-1..=1).any(|j: i32| {
                (-1..=1).any(|k: i32| {
                    let p = c + Vector3::new(f64::from(i), f64::from(j), f64::from(k)) * res;
                    map.key_of(&p)
                        .is_some_and(|n| map.state(n) == VoxelState::Occupied)
                })
            })
        });
        let in_body = body.iter().any(|(b, r)| (c - b).norm_squared() <= r * r);
        !beside_known && !in_body
    };
    let mut hits: Vec<_> = fresh
        .iter_known()
        .map(|(key, _)| key)
        .filter(|key| fresh.state(*key) == VoxelState::Occupied && new_surface(*key))
        .collect();
    hits.extend(intruding.iter().filter_map(|p| updated.key_of(p)));
    hits.sort_unstable();
    hits.dedup();
    for key in &hits {
        updated.set_state(*key, true);
    }
    let hits_in_volume = hits
        .iter()
        .filter(|key| {
            let p = updated.center_of(**key);
            (0..3).all(|k| p[k] >= outer.min[k] && p[k] <= outer.max[k])
        })
        .count();
    Ok((
        updated,
        LookVerdict {
            points: points_in_world.len(),
            points_of_self,
            intruding: intruding.len(),
            new_hits: hits.len(),
            hits_in_volume,
            free: first_hit.is_none(),
            first_hit,
            in_voxels,
        },
    ))
}

#[cfg(test)]
mod tests;
