use super::field::edt_1d;
use super::*;

/// A known 1 m cube of 5 cm voxels around the origin, each voxel
/// occupied or free as `occupied` says (asked z, then y, then x
/// outermost first, lowest first); unknown outside.
pub(in crate::collision) fn room(mut occupied: impl FnMut() -> bool) -> OccupancyMap {
    let mut m = OccupancyMap::new(0.05).unwrap();
    for iz in -10..10 {
        for iy in -10..10 {
            for ix in -10..10 {
                let p = Point3::new(
                    (f64::from(ix) + 0.5) * 0.05,
                    (f64::from(iy) + 0.5) * 0.05,
                    (f64::from(iz) + 0.5) * 0.05,
                );
                let k = m.key_of(&p).unwrap();
                m.set_state(k, occupied());
            }
        }
    }
    m
}

fn map_with_wall() -> OccupancyMap {
    // A known free cube of 1 m around the origin, with a wall at x in
    // [0.5, 0.55).
    let mut m = room(|| false);
    for iz in -10..10 {
        for iy in -10..10 {
            let p = Point3::new(
                0.525,
                (f64::from(iy) + 0.5) * 0.05,
                (f64::from(iz) + 0.5) * 0.05,
            );
            let k = m.key_of(&p).unwrap();
            m.set_state(k, true);
        }
    }
    m
}

#[test]
fn edt_matches_brute_force() {
    let f = [1e20, 0.0, 1e20, 1e20, 1e20, 0.0, 1e20];
    let mut out = Vec::new();
    edt_1d(&f, &mut out);
    assert_eq!(out, vec![1.0, 0.0, 1.0, 4.0, 1.0, 0.0, 1.0]);
}

#[test]
fn spheres_against_a_wall_and_unknown_space() {
    let m = map_with_wall();
    let region = Aabb::new(Point3::new(-0.5, -0.5, -0.5), Point3::new(0.6, 0.5, 0.5));
    let env = Environment::from_map(&m, &region, UnknownPolicy::Obstacle).unwrap();
    assert!(!env.sphere_collides(&Point3::new(0.0, 0.0, 0.0), 0.1));
    assert!(!env.sphere_collides(&Point3::new(0.39, 0.0, 0.0), 0.1));
    assert!(env.sphere_collides(&Point3::new(0.41, 0.0, 0.0), 0.1));
    // The wall's face is at x = 0.50: touching counts.
    assert!(env.sphere_collides(&Point3::new(0.40, 0.0, 0.0), 0.1));
    // Beyond the wall lies unknown space (x >= 0.55): an obstacle.
    let region2 = Aabb::new(Point3::new(-0.5, -0.5, -0.5), Point3::new(0.8, 0.5, 0.5));
    let env2 = Environment::from_map(&m, &region2, UnknownPolicy::Obstacle).unwrap();
    assert!(env2.obstacle_cubes().count() > 400);
    let lenient = Environment::from_map(&m, &region2, UnknownPolicy::Free).unwrap();
    assert!(!lenient.sphere_collides(&Point3::new(0.68, 0.0, 0.0), 0.05));
    assert!(env2.sphere_collides(&Point3::new(0.68, 0.0, 0.0), 0.05));
    // Leaving the grid is a collision.
    assert!(env.sphere_collides(&Point3::new(0.0, 0.0, 0.47), 0.05));
    assert!(env.sphere_collides(&Point3::new(f64::NAN, 0.0, 0.0), 0.05));
    // Boxes: the wall's face at x = 0.50 only touches a box ending there.
    let touching = Aabb::new(Point3::new(0.3, -0.1, -0.1), Point3::new(0.5, 0.1, 0.1));
    assert!(!env.box_collides(&touching));
    let into = Aabb::new(Point3::new(0.3, -0.1, -0.1), Point3::new(0.501, 0.1, 0.1));
    assert!(env.box_collides(&into));
    let outside = Aabb::new(Point3::new(0.3, -0.1, -0.1), Point3::new(0.4, 0.1, 0.6));
    assert!(env.box_collides(&outside));
}

#[test]
fn distance_field_is_conservative() {
    let m = map_with_wall();
    let region = Aabb::new(Point3::new(-0.5, -0.5, -0.5), Point3::new(0.6, 0.5, 0.5));
    let env = Environment::from_map(&m, &region, UnknownPolicy::Free).unwrap();
    let cubes: Vec<_> = env.obstacle_cubes().collect();
    let v = env.voxel_m();
    for x in 0..env.dims[0] {
        for y in (0..env.dims[1]).step_by(3) {
            for z in (0..env.dims[2]).step_by(3) {
                let q = env.cell_center(x, y, z);
                let brute = cubes
                    .iter()
                    .map(|c| (c - q).norm())
                    .fold(f64::INFINITY, f64::min);
                let d = f64::from(env.distance[env.index(x, y, z)]);
                assert!(
                    (d - brute).abs() < 1e-4 * v.max(1.0) + 1e-5,
                    "{d} vs {brute}"
                );
            }
        }
    }
}
