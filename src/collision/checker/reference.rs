//! The configuration check as it was before the batch code, kept as the
//! oracle the fast path must agree with (`tests::the_fast_check_…`).

use nalgebra::Point3;

use mavlaunch_hal::models::kinematics::Joints;

use super::{CollisionChecker, Growth, MAX_SPHERES, Verdict, point_box_distance_sq};
use crate::collision::{Collision, Part};

impl CollisionChecker {
    /// The check as it was (the oracle): checks `q` with every sphere `k`
    /// grown by `grow_m[k]` (when given):
    /// `Free` when the grown spheres are free, `Collides` when the spheres
    /// themselves collide, `Near` when only the grown ones do.
    pub(super) fn reference_check_grown(&self, q: &Joints, growth: Option<&Growth>) -> Verdict {
        let limits = &self.kin.limits;
        for (j, v) in q.iter().enumerate() {
            if !(v.is_finite() && *v >= limits.min_rad[j] && *v <= limits.max_rad[j]) {
                return Verdict::Collides(Collision::Limits { joint: j });
            }
        }
        let grow = |i: usize| growth.map_or(0.0, |g| g.sphere_m[i]);
        let mut near = false;
        let frames = self.kin.link_frames(q);
        // Rotation matrices: a point transform is then 9 multiply-adds.
        let world_frames = frames.map(|f| {
            let w = self.world_from_arm * f;
            (
                w.rotation.to_rotation_matrix().into_inner(),
                w.translation.vector,
            )
        });
        let mut centers = [Point3::origin(); MAX_SPHERES];
        for (i, s) in self.spheres.iter().enumerate() {
            let (r, t) = &world_frames[s.frame];
            let c = Point3::from(r * s.center.coords + t);
            let g = grow(i);
            // Grown first while nothing is near yet; once something is
            // (or the sphere does not move), only a real collision matters.
            if near || g == 0.0 || self.env.sphere_collides(&c, s.radius_m + g) {
                if self.env.sphere_collides(&c, s.radius_m) {
                    return Verdict::Collides(Collision::Environment {
                        part: self.parts[s.body],
                    });
                }
                near |= g > 0.0;
            }
            centers[i] = c;
        }
        for (i, s) in self.spheres.iter().enumerate() {
            // The arm's base housing and first link stand on the carrier.
            if matches!(self.parts[s.body], Part::Link(0) | Part::Link(1)) {
                continue;
            }
            let radius = s.radius_m + if near { 0.0 } else { grow(i) };
            // One bounding sphere around the whole carrier body first.
            let (hull_center, hull_radius) = self.carrier_hull;
            let reach = hull_radius + radius;
            if (centers[i] - hull_center).norm_squared() > reach * reach {
                continue;
            }
            let in_base = self.world_from_base.inverse_transform_point(&centers[i]);
            let touches = |r: f64| {
                self.carrier
                    .iter()
                    .any(|b| point_box_distance_sq(&in_base, b) <= r * r)
            };
            if touches(radius) {
                if radius == s.radius_m || touches(s.radius_m) {
                    return Verdict::Collides(Collision::Carrier {
                        part: self.parts[s.body],
                    });
                }
                near = true;
            }
        }
        // Each body's bounding sphere, world frame: pairs whose bounds are
        // apart cannot touch.
        let mut bounds = [(Point3::origin(), 0.0); MAX_SPHERES];
        for (b, (center, radius)) in self.body_bounds.iter().enumerate() {
            let (lo, hi) = self.body_ranges[b];
            let frame = self.spheres.get(lo).map_or(0, |s| s.frame);
            let (r, t) = &world_frames[frame];
            let most = (lo..hi).map(grow).fold(0.0, f64::max);
            bounds[b] = (Point3::from(r * center.coords + t), *radius + most);
        }
        for &(a, b) in &self.pairs {
            let reach = bounds[a].1 + bounds[b].1;
            if (bounds[a].0 - bounds[b].0).norm_squared() > reach * reach {
                continue;
            }
            let (ra, rb) = (self.body_ranges[a], self.body_ranges[b]);
            for i in ra.0..ra.1 {
                for j in rb.0..rb.1 {
                    let d2 = (centers[i] - centers[j]).norm_squared();
                    let r = self.spheres[i].radius_m + self.spheres[j].radius_m;
                    if d2 <= r * r {
                        return Verdict::Collides(Collision::SelfCollision {
                            a: self.parts[a],
                            b: self.parts[b],
                        });
                    }
                    if let Some(g) = growth {
                        let grown = r + self.pair_growth(i, j, g);
                        near |= d2 <= grown * grown;
                    }
                }
            }
        }
        if near { Verdict::Near } else { Verdict::Free }
    }
}
