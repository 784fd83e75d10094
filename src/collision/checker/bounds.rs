//! Bounds the checker precomputes from the robot model: enclosing spheres
//! for culling, and each joint's lever arm for a motion's growth.

use nalgebra::{Point3, Vector3};

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::ArmKinematics;

use super::FlatSphere;
use crate::collision::geometry::BaseBox;

/// A sphere containing every given sphere (centred on their mean).
pub(super) fn bounding_sphere(spheres: &[FlatSphere]) -> (Point3<f64>, f64) {
    if spheres.is_empty() {
        return (Point3::origin(), 0.0);
    }
    let n = spheres.len() as f64;
    let center = Point3::from(
        spheres
            .iter()
            .map(|s| s.center.coords)
            .sum::<Vector3<f64>>()
            / n,
    );
    let radius = spheres
        .iter()
        .map(|s| (s.center - center).norm() + s.radius_m)
        .fold(0.0, f64::max);
    (center, radius)
}

/// A world-frame sphere around all boxes (empty: a point far away).
pub(super) fn hull(world_from_base: &Pose, boxes: &[BaseBox]) -> (Point3<f64>, f64) {
    if boxes.is_empty() {
        return (Point3::new(f64::MAX / 4.0, 0.0, 0.0), 0.0);
    }
    let n = boxes.len() as f64;
    let center_in_base = Point3::from(
        boxes
            .iter()
            .map(|b| b.center_in_base.coords)
            .sum::<Vector3<f64>>()
            / n,
    );
    let radius = boxes
        .iter()
        .map(|b| (b.center_in_base - center_in_base).norm() + b.half_extents_m.norm())
        .fold(0.0, f64::max);
    (world_from_base * center_in_base, radius)
}

pub(super) fn point_box_distance_sq(p: &Point3<f64>, b: &BaseBox) -> f64 {
    let d: Vector3<f64> = (p - b.center_in_base).abs() - b.half_extents_m;
    d.map(|x| x.max(0.0)).norm_squared()
}

/// For each joint, a bound on the distance from its axis to the sphere's
/// centre (zero for joints that do not move it): the chain of DH lengths
/// from the joint's frame to the sphere's, plus the centre's offset in its
/// frame.
pub(super) fn center_levers(kin: &ArmKinematics, s: &FlatSphere) -> [f64; 6] {
    let link = |k: usize| kin.dh.a_m[k].abs() + kin.dh.d_m[k].abs();
    std::array::from_fn(|joint| {
        if joint + 1 == s.frame {
            // The joint that turns the sphere's own frame: its axis is a
            // fixed line in that frame, `Rx(-α)·((0, 0, z) - (a, 0, d))`.
            let (d, a, alpha) = (
                kin.dh.d_m[joint],
                kin.dh.a_m[joint],
                kin.dh.alpha_rad[joint],
            );
            let (sa, ca) = mavlaunch_hal::types::math::sin_cos(alpha);
            let un_twist =
                |v: Vector3<f64>| Vector3::new(v.x, ca * v.y + sa * v.z, -sa * v.y + ca * v.z);
            let on_axis = un_twist(Vector3::new(-a, 0.0, -d));
            let along = un_twist(Vector3::z());
            (s.center.coords - on_axis).cross(&along).norm()
        } else if s.frame > joint {
            (joint..s.frame).map(link).sum::<f64>() + s.center.coords.norm()
        } else {
            0.0
        }
    })
}

/// For each joint that does not move the sphere (at or above its frame), a
/// bound on the distance from the joint's axis to the sphere's centre:
/// joint j's axis is frame j's z axis; the sphere's own frame's axis is
/// exact (the centre's distance from it), a later one passes through frame
/// j's origin, within the DH lengths from the sphere's frame.
pub(super) fn axis_offsets(kin: &ArmKinematics, s: &FlatSphere) -> [f64; 6] {
    let link = |k: usize| kin.dh.a_m[k].abs() + kin.dh.d_m[k].abs();
    let c = s.center.coords;
    std::array::from_fn(|joint| match joint.cmp(&s.frame) {
        std::cmp::Ordering::Less => f64::INFINITY,
        std::cmp::Ordering::Equal => c.x.hypot(c.y),
        std::cmp::Ordering::Greater => (s.frame..joint).map(link).sum::<f64>() + c.norm(),
    })
}

/// For each joint, a bound on the distance from its axis to any point of a
/// sphere it moves: joint i's axis passes through DH frame i-1's origin,
/// and frame j's origin lies within sum(|a_k| + |d_k|, k = i..j) of it.
pub(super) fn lever_arms(kin: &ArmKinematics, spheres: &[FlatSphere]) -> [f64; 6] {
    let link = |k: usize| kin.dh.a_m[k].abs() + kin.dh.d_m[k].abs();
    std::array::from_fn(|joint| {
        // joint is 0-based: it moves frames joint+1 ..= 6.
        spheres
            .iter()
            .filter(|s| s.frame > joint)
            .map(|s| {
                let chain: f64 = (joint..s.frame).map(link).sum();
                chain + s.center.coords.norm() + s.radius_m
            })
            .fold(0.0, f64::max)
    })
}
