//! Test and simulation worlds: boxes (centre, size, yaw about the vertical)
//! and optionally a floor, in the world frame. The simulated carrier's
//! camera and base use them, and a map can be rasterised straight from one.

use nalgebra::{Point3, Vector3};

/// Two shapes that overlap by at most this much (metres) only touch. It
/// stands for the rounding of decimal coordinates: a face written on a
/// voxel boundary (`2.8` at 5 cm) lies within a few 1e-16 m of it as a
/// double, far below this, and any real overlap (a micrometre, or a
/// nanometre) far above it. Coordinates are bounded by 1 km, where a
/// double's spacing is 1.1e-13 m.
pub const TOUCH_TOLERANCE_M: f64 = 1e-10;

/// A box standing upright, turned by `yaw_rad` about the world's z axis.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneBox {
    pub name: String,
    pub center_m: Point3<f64>,
    /// Edge lengths along the box's own x, y, z.
    pub size_m: Vector3<f64>,
    pub yaw_rad: f64,
}

impl SceneBox {
    /// A point of the world in the box's own frame (centred, unrotated).
    fn local(&self, p: &Point3<f64>) -> Vector3<f64> {
        let d = p - self.center_m;
        let (s, c) = self.yaw_rad.sin_cos();
        Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
    }

    /// Whether the point lies inside the box or on its surface.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        let l = self.local(p);
        let h = self.size_m / 2.0;
        l.x.abs() <= h.x && l.y.abs() <= h.y && l.z.abs() <= h.z
    }

    /// Whether the box and an axis-aligned cube (centre, half edge) share
    /// volume. Shapes that overlap by no more than [`TOUCH_TOLERANCE_M`]
    /// along some separating axis only touch, and touching does not count:
    /// a face that lies on a voxel boundary (up to the rounding of its
    /// decimal coordinates) never claims the voxel beyond it. Separating-axis
    /// test: z, the cube's x and y, and the box's x and y.
    pub fn overlaps_cube(&self, center: &Point3<f64>, half_m: f64) -> bool {
        // Overlap along an axis: the projections' half extents minus the
        // distance between their centres, which must exceed the tolerance.
        let deep = |distance: f64, extents: f64| extents - distance > TOUCH_TOLERANCE_M;
        let h = self.size_m / 2.0;
        if !deep((center.z - self.center_m.z).abs(), h.z + half_m) {
            return false;
        }
        let (s, c) = self.yaw_rad.sin_cos();
        let d = center - self.center_m;
        // Box extent projected on world x and y.
        let ex = h.x * c.abs() + h.y * s.abs();
        let ey = h.x * s.abs() + h.y * c.abs();
        if !deep(d.x.abs(), ex + half_m) || !deep(d.y.abs(), ey + half_m) {
            return false;
        }
        // Cube extent projected on the box's axes.
        let cube_on_box = half_m * (c.abs() + s.abs());
        let l = self.local(center);
        deep(l.x.abs(), h.x + cube_on_box) && deep(l.y.abs(), h.y + cube_on_box)
    }

    /// Distance along the ray to where it enters the box, if it does at
    /// `t >= 0` (the slab method in the box's frame).
    pub fn ray_entry(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> Option<f64> {
        let o = self.local(origin);
        let (s, c) = self.yaw_rad.sin_cos();
        let d = Vector3::new(
            c * direction.x + s * direction.y,
            -s * direction.x + c * direction.y,
            direction.z,
        );
        let h = self.size_m / 2.0;
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for i in 0..3 {
            if d[i].abs() < 1e-300 {
                if o[i].abs() > h[i] {
                    return None;
                }
                continue;
            }
            let (a, b) = ((-h[i] - o[i]) / d[i], (h[i] - o[i]) / d[i]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
            if t0 > t1 {
                return None;
            }
        }
        Some(t0)
    }
}

/// A world made of boxes, known within `bounds` (outside is unknown).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub name: String,
    pub bounds_min_m: Point3<f64>,
    pub bounds_max_m: Point3<f64>,
    /// A floor: everything within the bounds below this height is solid.
    pub floor_z_m: Option<f64>,
    pub boxes: Vec<SceneBox>,
}

impl Scene {
    /// Whether a point is inside something solid (a box or the floor).
    pub fn is_solid(&self, p: &Point3<f64>) -> bool {
        self.floor_z_m.is_some_and(|z| p.z <= z) || self.boxes.iter().any(|b| b.contains(p))
    }

    /// Whether a point lies within the scene's bounds.
    pub fn in_bounds(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.bounds_min_m[i] && p[i] <= self.bounds_max_m[i])
    }

    /// The nearest surface along a ray (unit `direction`), as a distance.
    pub fn ray_cast(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> Option<f64> {
        let floor = self.floor_z_m.and_then(|z| {
            if origin.z <= z {
                Some(0.0)
            } else if direction.z < 0.0 {
                Some((z - origin.z) / direction.z)
            } else {
                None
            }
        });
        self.boxes
            .iter()
            .filter_map(|b| b.ray_entry(origin, direction))
            .chain(floor)
            .fold(None, |best: Option<f64>, t| {
                Some(best.map_or(t, |b| b.min(t)))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box(yaw: f64) -> SceneBox {
        SceneBox {
            name: "b".into(),
            center_m: Point3::new(1.0, 0.0, 0.5),
            size_m: Vector3::new(0.4, 0.2, 1.0),
            yaw_rad: yaw,
        }
    }

    #[test]
    fn contains_and_overlaps_follow_the_yaw() {
        let b = unit_box(0.0);
        assert!(b.contains(&Point3::new(1.19, 0.09, 0.9)));
        assert!(!b.contains(&Point3::new(1.21, 0.0, 0.5)));
        let turned = unit_box(std::f64::consts::FRAC_PI_2);
        assert!(turned.contains(&Point3::new(1.09, 0.19, 0.5)));
        assert!(!turned.contains(&Point3::new(1.19, 0.0, 0.5)));
        // Cube touching the face only: no overlap; a hair inside: overlap.
        assert!(!b.overlaps_cube(&Point3::new(1.225, 0.0, 0.5), 0.025));
        assert!(b.overlaps_cube(&Point3::new(1.2249, 0.0, 0.5), 0.025));
        // A cube near the corner of a 45-degree box: outside by SAT on the box axes.
        let diag = unit_box(std::f64::consts::FRAC_PI_4);
        assert!(!diag.overlaps_cube(&Point3::new(1.24, 0.24, 0.5), 0.025));
        assert!(diag.overlaps_cube(&Point3::new(1.0, 0.0, 0.5), 0.025));
    }

    #[test]
    fn a_face_on_a_voxel_boundary_only_touches_the_voxel_beyond() {
        let half = 0.025;
        let b = |x: f64, size_x: f64| SceneBox {
            name: "b".into(),
            center_m: Point3::new(x, 0.0, 0.5),
            size_m: Vector3::new(size_x, 0.2, 0.2),
            yaw_rad: 0.0,
        };
        // Faces at 2.65 and 2.95: |2.625 - 2.8| is 0.17499999999999982 in
        // doubles, below 0.175, yet the voxel [2.60, 2.65) only touches.
        assert!((2.625f64 - 2.8).abs() < 0.175);
        assert!(!b(2.8, 0.3).overlaps_cube(&Point3::new(2.625, 0.0, 0.5), half));
        assert!(!b(2.8, 0.3).overlaps_cube(&Point3::new(2.975, 0.0, 0.5), half));
        assert!(b(2.8, 0.3).overlaps_cube(&Point3::new(2.675, 0.0, 0.5), half));
        // The lab's platform, [2.55, 3.05] along x.
        let platform = b(2.8, 0.5);
        assert!(!platform.overlaps_cube(&Point3::new(2.525, 0.0, 0.5), half));
        assert!(platform.overlaps_cube(&Point3::new(2.575, 0.0, 0.5), half));
        assert!(!platform.overlaps_cube(&Point3::new(3.075, 0.0, 0.5), half));
        // A nanometre past the boundary is an overlap; within the tolerance
        // it is not.
        assert!(b(2.8 + 1e-9, 0.3).overlaps_cube(&Point3::new(2.975, 0.0, 0.5), half));
        assert!(
            !b(2.8 + TOUCH_TOLERANCE_M / 4.0, 0.3)
                .overlaps_cube(&Point3::new(2.975, 0.0, 0.5), half)
        );
    }

    #[test]
    fn rays_hit_the_nearest_surface() {
        let scene = Scene {
            name: "s".into(),
            bounds_min_m: Point3::new(-1.0, -1.0, -0.1),
            bounds_max_m: Point3::new(3.0, 1.0, 2.0),
            floor_z_m: Some(0.0),
            boxes: vec![unit_box(0.0)],
        };
        let o = Point3::new(0.0, 0.0, 0.5);
        let t = scene.ray_cast(&o, &Vector3::x()).unwrap();
        assert!((t - 0.8).abs() < 1e-12);
        let down = Vector3::new(0.0, 0.0, -1.0);
        assert!((scene.ray_cast(&o, &down).unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(scene.ray_cast(&o, &Vector3::new(0.0, 0.0, 1.0)), None);
        assert!(scene.is_solid(&Point3::new(1.0, 0.0, 0.2)));
        assert!(scene.is_solid(&Point3::new(0.0, 0.0, -0.05)));
        assert!(!scene.is_solid(&Point3::new(0.0, 0.0, 0.05)));
    }
}
