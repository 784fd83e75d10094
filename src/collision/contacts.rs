//! Every contact of a configuration, not just the first: what a motion
//! that starts in contact may keep touching until it leaves it (see
//! `crate::planning::plan_from_contact`).

use mavlaunch_hal::models::kinematics::Joints;

use super::checker::{Collision, CollisionChecker};
use super::geometry::Part;

impl CollisionChecker {
    /// Every reason `q` is not free, each once, in the order
    /// [`CollisionChecker::check`] tests them; empty when `q` is free.
    pub fn collisions(&self, q: &Joints) -> Vec<Collision> {
        let mut out = Vec::new();
        fn push(out: &mut Vec<Collision>, c: Collision) {
            if !out.contains(&c) {
                out.push(c);
            }
        }
        let limits = &self.kinematics().limits;
        for (j, v) in q.iter().enumerate() {
            if !(v.is_finite() && *v >= limits.min_rad[j] && *v <= limits.max_rad[j]) {
                push(&mut out, Collision::Limits { joint: j });
            }
        }
        if !out.is_empty() {
            return out;
        }
        let spheres = self.world_spheres(q);
        let wfb = self.world_from_base();
        for (part, c, r) in &spheres {
            if self.environment().sphere_collides(c, *r) {
                push(&mut out, Collision::Environment { part: *part });
            }
            if matches!(part, Part::Link(0) | Part::Link(1)) {
                continue;
            }
            let in_base = wfb.inverse_transform_point(c);
            let touches = self.carrier_boxes().iter().any(|b| {
                let d2: f64 = (0..3)
                    .map(|i| {
                        let d = (in_base[i] - b.center_in_base[i]).abs() - b.half_extents_m[i];
                        d.max(0.0).powi(2)
                    })
                    .sum();
                d2 <= r * r
            });
            if touches {
                push(&mut out, Collision::Carrier { part: *part });
            }
        }
        let mut offsets = vec![0];
        for b in self.bodies() {
            offsets.push(offsets.last().copied().unwrap_or(0) + b.spheres.len());
        }
        for &(a, b) in self.self_collision_pairs() {
            let touch = spheres[offsets[a]..offsets[a + 1]]
                .iter()
                .any(|(_, ca, ra)| {
                    spheres[offsets[b]..offsets[b + 1]]
                        .iter()
                        .any(|(_, cb, rb)| (ca - cb).norm_squared() <= (ra + rb) * (ra + rb))
                });
            if touch {
                push(
                    &mut out,
                    Collision::SelfCollision {
                        a: self.bodies()[a].part,
                        b: self.bodies()[b].part,
                    },
                );
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{self, Carrier};
    use crate::map::OccupancyMap;
    use crate::site::{DockPlate, MapCoverage, Site, Tool};
    use std::sync::Arc;

    /// The contacts agree with the first-reason check: empty exactly when
    /// the configuration is free, and the first one is `check`'s.
    #[test]
    fn contacts_agree_with_the_check() {
        let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
        let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
        let map = OccupancyMap::from_scene(&scene, mission.launch.voxel_m).unwrap();
        let site = Site::nominal(Arc::new(Carrier::builtin()), Arc::new(mission));
        let c = site
            .checker_in(
                &map,
                MapCoverage::Whole,
                Tool::OpenEmpty,
                DockPlate::Included,
            )
            .unwrap();
        let mut seen_many = false;
        for i in 0..400 {
            let t = f64::from(i) * 0.37;
            let q = [
                t.sin() * 3.0,
                -1.5 + t.cos(),
                (t * 1.3).sin() * 2.5,
                t.cos() * 3.0,
                (t * 0.7).sin() * 3.0,
                t,
            ];
            let all = c.collisions(&q);
            assert_eq!(all.is_empty(), c.check(&q).is_none(), "{q:?}: {all:?}");
            if let Some(first) = c.check(&q) {
                assert!(all.contains(&first), "{q:?}: {first:?} not in {all:?}");
            }
            seen_many |= all.len() > 1;
        }
        assert!(seen_many, "some configuration has more than one contact");
    }
}
