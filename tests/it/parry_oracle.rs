//! parry3d as the judge of collisions in integration tests: robot spheres
//! and boxes against the obstacle voxels of a checker's environment.

use mavlaunch::collision::CollisionChecker;
use mavlaunch::map::Aabb;
use mavlaunch_hal::models::kinematics::Joints;
use nalgebra::Point3;
use parry3d::math::{Pose, Vec3};
use parry3d::query::contact;
use parry3d::shape::{Ball, Cuboid, Shape};

fn at(p: &Point3<f64>) -> Pose {
    Pose::from_translation(Vec3::new(p.x as f32, p.y as f32, p.z as f32))
}

/// Whether `shape` at `pose` penetrates (beyond f32 rounding) any obstacle
/// voxel within `reach_m` of `center`.
fn penetrates_voxels(
    c: &CollisionChecker,
    shape: &dyn Shape,
    pose: &Pose,
    center: &Point3<f64>,
    reach_m: f64,
) -> bool {
    let env = c.environment();
    let v = env.voxel_m();
    let cube = Cuboid::new(Vec3::splat((v / 2.0) as f32));
    let [nx, ny, nz] = env.dims();
    let rel = center - env.origin();
    let span = |x: f64, n: usize| {
        let lo = (((x - reach_m) / v).floor() - 1.0).max(0.0) as usize;
        let hi = ((((x + reach_m) / v).floor() + 1.0).max(0.0) as usize).min(n - 1);
        lo..=hi
    };
    for z in span(rel.z, nz) {
        for y in span(rel.y, ny) {
            for x in span(rel.x, nx) {
                if !env.is_obstacle_cell(x, y, z) {
                    continue;
                }
                let o = env.cell_center(x, y, z);
                if contact(pose, shape, &at(&o), &cube, 0.0)
                    .unwrap()
                    .is_some_and(|k| k.dist < -1e-5)
                {
                    return true;
                }
            }
        }
    }
    false
}

/// Does any sphere of the robot at `q` penetrate an obstacle voxel?
pub fn robot_collides(c: &CollisionChecker, q: &Joints) -> bool {
    c.world_spheres(q)
        .iter()
        .any(|(_, center, r)| penetrates_voxels(c, &Ball::new(*r as f32), &at(center), center, *r))
}

/// Does the box penetrate an obstacle voxel?
pub fn box_collides(c: &CollisionChecker, b: &Aabb) -> bool {
    let center = nalgebra::center(&b.min, &b.max);
    let h = (b.max - b.min) / 2.0;
    let cuboid = Cuboid::new(Vec3::new(h.x as f32, h.y as f32, h.z as f32));
    penetrates_voxels(c, &cuboid, &at(&center), &center, h.norm())
}

/// Does any sphere of the robot at `q` penetrate the box?
pub fn robot_touches_box(c: &CollisionChecker, q: &Joints, b: &Aabb) -> bool {
    let center = nalgebra::center(&b.min, &b.max);
    let h = (b.max - b.min) / 2.0;
    let cuboid = Cuboid::new(Vec3::new(h.x as f32, h.y as f32, h.z as f32));
    c.world_spheres(q).iter().any(|(_, p, r)| {
        contact(&at(p), &Ball::new(*r as f32), &at(&center), &cuboid, 0.0)
            .unwrap()
            .is_some_and(|k| k.dist < -1e-5)
    })
}
