//! Configuration and motion checks for the planner.

use nalgebra::Point3;

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::{ArmKinematics, Joints};

use super::env::Environment;
use super::geometry::{BaseBox, Body, Part, self_collision_pairs};
use super::lanes::{Centers, Kernel};

mod bounds;
#[cfg(test)]
mod reference;

use bounds::{
    axis_offsets, bounding_sphere, center_levers, hull, lever_arms, point_box_distance_sq,
};

/// Most spheres a robot model may have (they live on the stack per check).
pub const MAX_SPHERES: usize = 160;

/// Why a configuration is not free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Collision {
    /// Joint `joint` (0-based) outside its limits.
    Limits { joint: usize },
    /// A part touches an obstacle voxel (occupied, or unknown where that
    /// counts) or leaves the planning region.
    Environment { part: Part },
    /// A part touches the carrier's body.
    Carrier { part: Part },
    /// Two parts of the robot touch.
    SelfCollision { a: Part, b: Part },
}

#[derive(Debug, thiserror::Error)]
pub enum CheckerError {
    #[error("the robot model has {0} spheres; at most {MAX_SPHERES} are supported")]
    TooManySpheres(usize),
}

#[derive(Debug, Clone, Copy)]
struct FlatSphere {
    frame: usize,
    body: usize,
    center: Point3<f64>,
    radius_m: f64,
}

/// Checks configurations of one robot (arm, tool state) against one
/// environment. Immutable and `Sync`: planners may share it.
#[derive(Debug, Clone)]
pub struct CollisionChecker {
    kin: ArmKinematics,
    world_from_arm: Pose,
    world_from_base: Pose,
    bodies: Vec<Body>,
    parts: Vec<Part>,
    spheres: Vec<FlatSphere>,
    /// Sphere index ranges per body, and body pairs to test.
    body_ranges: Vec<(usize, usize)>,
    /// Per body: a sphere (in its frame) containing all its spheres.
    body_bounds: Vec<(Point3<f64>, f64)>,
    pairs: Vec<(usize, usize)>,
    carrier: Vec<BaseBox>,
    /// A sphere (world frame) containing every carrier box.
    carrier_hull: (Point3<f64>, f64),
    env: Environment,
    lever_arms_m: [f64; 6],
    /// Per sphere, per joint: a bound on the distance from the joint's axis
    /// to the sphere's centre, whatever the configuration.
    sphere_levers_m: Vec<[f64; 6]>,
    /// Per sphere: its radius (m), in lanes for the batch code.
    radius_m: [f64; MAX_SPHERES],
    /// Per body pair: where its sphere pairs start in `pair_levers`
    /// (row-major, the first body's spheres by the second's).
    pair_base: Vec<usize>,
    /// Per sphere pair of every body pair: its growth's levers.
    pair_levers: Vec<PairLever>,
    /// The build of the batch code this CPU runs (same answers for all).
    kernel: Kernel,
}

impl CollisionChecker {
    /// `bodies` from [`super::robot_bodies`]; `world_from_base` is the
    /// carrier's pose, `base_from_arm` the arm's mounting.
    pub fn new(
        kin: ArmKinematics,
        world_from_base: Pose,
        base_from_arm: Pose,
        bodies: &[Body],
        carrier: Vec<BaseBox>,
        env: Environment,
    ) -> Result<Self, CheckerError> {
        let mut spheres = Vec::new();
        let mut body_ranges = Vec::new();
        for (b, body) in bodies.iter().enumerate() {
            let start = spheres.len();
            spheres.extend(body.spheres.iter().map(|s| FlatSphere {
                frame: body.frame.min(6),
                body: b,
                center: s.center,
                radius_m: s.radius_m,
            }));
            body_ranges.push((start, spheres.len()));
        }
        if spheres.len() > MAX_SPHERES || bodies.len() > MAX_SPHERES {
            return Err(CheckerError::TooManySpheres(spheres.len()));
        }
        let lever_arms_m = lever_arms(&kin, &spheres);
        let body_bounds = body_ranges
            .iter()
            .map(|&(lo, hi)| bounding_sphere(&spheres[lo..hi]))
            .collect();
        let carrier_hull = hull(&world_from_base, &carrier);
        let sphere_levers_m: Vec<[f64; 6]> =
            spheres.iter().map(|s| center_levers(&kin, s)).collect();
        let axis_offsets_m: Vec<[f64; 6]> = spheres.iter().map(|s| axis_offsets(&kin, s)).collect();
        let pairs = self_collision_pairs(bodies);
        let mut pair_base = Vec::with_capacity(pairs.len());
        let mut pair_levers = Vec::new();
        for &(a, b) in &pairs {
            pair_base.push(pair_levers.len());
            let ((a0, a1), (b0, b1)) = (body_ranges[a], body_ranges[b]);
            for i in a0..a1 {
                for j in b0..b1 {
                    pair_levers.push(PairLever::new(
                        &spheres,
                        &sphere_levers_m,
                        &axis_offsets_m,
                        i,
                        j,
                    ));
                }
            }
        }
        let mut radius_m = [0.0; MAX_SPHERES];
        for (r, s) in radius_m.iter_mut().zip(&spheres) {
            *r = s.radius_m;
        }
        Ok(Self {
            kin,
            world_from_arm: world_from_base * base_from_arm,
            world_from_base,
            bodies: bodies.to_vec(),
            parts: bodies.iter().map(|b| b.part).collect(),
            spheres,
            body_ranges,
            body_bounds,
            pairs,
            carrier,
            carrier_hull,
            env,
            lever_arms_m,
            sphere_levers_m,
            radius_m,
            pair_base,
            pair_levers,
            kernel: Kernel::detect(),
        })
    }

    /// The same checker running the baseline build of the batch code (for
    /// tests and benchmarks: the answers are the same).
    pub fn with_scalar_kernel(mut self) -> Self {
        self.kernel = Kernel::scalar();
        self
    }

    /// Whether the wide (AVX2) build of the batch code runs.
    pub fn wide_kernel(&self) -> bool {
        self.kernel.is_wide()
    }

    pub fn kinematics(&self) -> &ArmKinematics {
        &self.kin
    }

    pub fn environment(&self) -> &Environment {
        &self.env
    }

    pub fn world_from_arm(&self) -> &Pose {
        &self.world_from_arm
    }

    /// Largest distance (m) any point of the robot moves per radian of each
    /// joint, whatever the configuration.
    pub fn lever_arms_m(&self) -> [f64; 6] {
        self.lever_arms_m
    }

    /// The carrier's pose in the world.
    pub fn world_from_base(&self) -> &Pose {
        &self.world_from_base
    }

    /// The carrier's own body, in its base frame.
    pub fn carrier_boxes(&self) -> &[BaseBox] {
        &self.carrier
    }

    /// The robot's bodies (frame and spheres in that frame), in order.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// Pairs of bodies (indices into [`Self::bodies`]) that must not touch.
    pub fn self_collision_pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    /// Every sphere of the robot at `q`, in the world frame, with its part.
    pub fn world_spheres(&self, q: &Joints) -> Vec<(Part, Point3<f64>, f64)> {
        let frames = self.kin.link_frames(q);
        self.spheres
            .iter()
            .map(|s| {
                let c = self.world_from_arm * (frames[s.frame] * s.center);
                (self.parts[s.body], c, s.radius_m)
            })
            .collect()
    }

    /// The first reason `q` is not free, or `None` when it is free.
    pub fn check(&self, q: &Joints) -> Option<Collision> {
        match self.check_grown(q, None) {
            Verdict::Collides(c) => Some(c),
            Verdict::Free | Verdict::Near => None,
        }
    }

    /// Checks `q` with every sphere `k` grown by `growth.sphere_m[k]` (when
    /// given): `Free` when the grown spheres are free, `Collides` when the
    /// spheres themselves collide, `Near` when only the grown ones do.
    ///
    /// Which of the three is an order-free fact, so the work is ordered
    /// cheapest first: the distance field's quick accept over every sphere
    /// at once ([`Kernel::accepts`]), the real spheres' exact tests, the
    /// carrier, the self-collision pairs, and only then, when nothing has
    /// shown the configuration near yet, the grown spheres' exact tests
    /// (large spheres, many cells). Without growth, the first collision
    /// reported is the one the sequential check finds: environment in
    /// sphere order, then carrier, then pairs.
    fn check_grown(&self, q: &Joints, growth: Option<&Growth>) -> Verdict {
        let limits = &self.kin.limits;
        for (j, v) in q.iter().enumerate() {
            if !(v.is_finite() && *v >= limits.min_rad[j] && *v <= limits.max_rad[j]) {
                return Verdict::Collides(Collision::Limits { joint: j });
            }
        }
        let n = self.spheres.len();
        let frames = self.kin.link_frames(q);
        // Rotation matrices: a point transform is then 9 multiply-adds.
        let world_frames = frames.map(|f| {
            let w = self.world_from_arm * f;
            (
                w.rotation.to_rotation_matrix().into_inner(),
                w.translation.vector,
            )
        });
        let mut centers = Centers::default();
        for (k, s) in self.spheres.iter().enumerate() {
            let (r, t) = &world_frames[s.frame];
            let c = r * s.center.coords + t;
            centers.x_m[k] = c.x;
            centers.y_m[k] = c.y;
            centers.z_m[k] = c.z;
        }
        let center = |k: usize| Point3::new(centers.x_m[k], centers.y_m[k], centers.z_m[k]);
        let grow = |k: usize| growth.map_or(0.0, |g| g.sphere_m[k]);
        let tested = growth.map_or(&self.radius_m, |g| &g.radius_m);
        let mut accept = [false; MAX_SPHERES];
        self.kernel
            .accepts(&self.env, &centers, tested, n, &mut accept);
        // Spheres whose grown test is still open (their real one is free).
        let mut open = [0u8; MAX_SPHERES];
        let mut opened = 0usize;
        for k in (0..n).filter(|&k| !accept[k]) {
            let c = center(k);
            if self.env.sphere_collides(&c, self.spheres[k].radius_m) {
                return Verdict::Collides(Collision::Environment {
                    part: self.parts[self.spheres[k].body],
                });
            }
            if growth.is_some() {
                // k < MAX_SPHERES <= 256.
                open[opened] = k as u8;
                opened += 1;
            }
        }
        let mut near = false;
        let (hull_center, hull_radius) = self.carrier_hull;
        for (k, s) in self.spheres.iter().enumerate() {
            // The arm's base housing and first link stand on the carrier.
            if matches!(self.parts[s.body], Part::Link(0) | Part::Link(1)) {
                continue;
            }
            let c = center(k);
            // One bounding sphere around the whole carrier body first (the
            // grown sphere's reach covers the real one's).
            let reach = hull_radius + tested[k];
            if (c - hull_center).norm_squared() > reach * reach {
                continue;
            }
            let in_base = self.world_from_base.inverse_transform_point(&c);
            let touches = |r: f64| {
                self.carrier
                    .iter()
                    .any(|b| point_box_distance_sq(&in_base, b) <= r * r)
            };
            let real_reach = hull_radius + s.radius_m;
            if (c - hull_center).norm_squared() <= real_reach * real_reach && touches(s.radius_m) {
                return Verdict::Collides(Collision::Carrier {
                    part: self.parts[s.body],
                });
            }
            near |= growth.is_some() && !near && touches(tested[k]);
        }
        // Each body's bounding sphere, world frame, grown by its fastest
        // sphere's growth: pairs whose bounds are apart cannot touch.
        let mut bounds = [(Point3::origin(), 0.0); MAX_SPHERES];
        for (b, (c, radius)) in self.body_bounds.iter().enumerate() {
            let (lo, hi) = self.body_ranges[b];
            let frame = self.spheres.get(lo).map_or(0, |s| s.frame);
            let (r, t) = &world_frames[frame];
            let most = (lo..hi).map(grow).fold(0.0, f64::max);
            bounds[b] = (Point3::from(r * c.coords + t), *radius + most);
        }
        for (p, &(a, b)) in self.pairs.iter().enumerate() {
            let reach = bounds[a].1 + bounds[b].1;
            if (bounds[a].0 - bounds[b].0).norm_squared() > reach * reach {
                continue;
            }
            let (ra, rb) = (self.body_ranges[a], self.body_ranges[b]);
            let width = rb.1 - rb.0;
            for i in ra.0..ra.1 {
                let ci = center(i);
                // Sphere i against b's bounding sphere first. That bound
                // holds b's spheres grown by their largest growth, and no
                // pair's growth exceeds its faster sphere's, so a sphere
                // culled here neither touches nor nears any sphere of b.
                let cull = bounds[b].1 + self.spheres[i].radius_m + grow(i) + CULL_MARGIN_M;
                if (ci - bounds[b].0).norm_squared() > cull * cull {
                    continue;
                }
                let row = self.pair_base[p] + (i - ra.0) * width;
                for j in rb.0..rb.1 {
                    let d2 = (ci - center(j)).norm_squared();
                    let r = self.spheres[i].radius_m + self.spheres[j].radius_m;
                    if d2 <= r * r {
                        return Verdict::Collides(Collision::SelfCollision {
                            a: self.parts[a],
                            b: self.parts[b],
                        });
                    }
                    if let Some(g) = growth
                        && !near
                    {
                        // No pair grows by more than its faster sphere.
                        let most = r + grow(i).max(grow(j));
                        if d2 <= most * most {
                            let grown = r + self.pair_levers[row + j - rb.0].growth(g);
                            near |= d2 <= grown * grown;
                        }
                    }
                }
            }
        }
        if !near {
            near = open[..opened].iter().any(|&k| {
                let k = usize::from(k);
                self.env.sphere_collides(&center(k), tested[k])
            });
        }
        if near { Verdict::Near } else { Verdict::Free }
    }

    pub fn config_free(&self, q: &Joints) -> bool {
        self.check(q).is_none()
    }

    /// How much the distance between spheres `i` and `j` may change within
    /// `g.half` of the midpoint. Joints below both spheres' frames move the
    /// two rigidly together, joints above both move neither: only the joints
    /// in between count, each by the lesser of its lever on the upper
    /// sphere and the lower sphere's distance from its axis (a rotation
    /// about an axis through one centre keeps the other's distance).
    #[cfg(test)]
    fn pair_growth(&self, i: usize, j: usize, g: &Growth) -> f64 {
        let axis_offsets_m: Vec<[f64; 6]> = self
            .spheres
            .iter()
            .map(|s| axis_offsets(&self.kin, s))
            .collect();
        PairLever::new(&self.spheres, &self.sphere_levers_m, &axis_offsets_m, i, j).growth(g)
    }

    /// How far (m) each sphere's centre may move per unit of the straight
    /// motion from `a` to `b` (t from 0 to 1): `sum_j |b_j - a_j| * L_jk`,
    /// with `L_jk` the bound on the distance from joint j's axis to sphere
    /// k's centre in every configuration.
    fn travel_rates(&self, a: &Joints, b: &Joints) -> [f64; MAX_SPHERES] {
        let dq: [f64; 6] = std::array::from_fn(|j| (b[j] - a[j]).abs());
        let mut rates = [0.0; MAX_SPHERES];
        for (k, levers) in self.sphere_levers_m.iter().enumerate() {
            rates[k] = (0..6).map(|j| dq[j] * levers[j]).sum();
        }
        rates
    }

    /// Whether the straight joint motion from `a` to `b` is free, `a`
    /// assumed checked already: a guarantee for every configuration on the
    /// segment, not a sampling.
    ///
    /// On an interval `[t0, t1]` of the motion, sphere k's centre stays
    /// within `rate_k * (t1 - t0) / 2` of where it is at the midpoint
    /// ([`Self::travel_rates`]), so the midpoint checked with every sphere
    /// grown by that much certifies the whole interval. Where the grown
    /// spheres collide and the midpoint itself is free, both halves are
    /// certified in turn, with half the growth; a midpoint that collides
    /// blocks the motion. Intervals are visited coarse to fine, so blocked
    /// motions fail early. A motion that passes within
    /// [`MIN_GROWTH_M`] of an obstacle, or that needs more than
    /// [`MAX_MOTION_CHECKS`] configurations, counts as blocked.
    pub fn motion_free(&self, a: &Joints, b: &Joints) -> bool {
        self.motion_free_by(a, b, |q, g| self.check_grown(q, g))
    }

    /// [`Self::motion_free`] with the configuration check given.
    fn motion_free_by(
        &self,
        a: &Joints,
        b: &Joints,
        check: impl Fn(&Joints, Option<&Growth>) -> Verdict,
    ) -> bool {
        if !matches!(check(b, None), Verdict::Free | Verdict::Near) {
            return false;
        }
        let rates = self.travel_rates(a, b);
        let top = rates.iter().copied().fold(0.0, f64::max);
        if !top.is_finite() {
            return false;
        }
        if top == 0.0 {
            return true;
        }
        let at = |t: f64| -> Joints { std::array::from_fn(|j| a[j] + (b[j] - a[j]) * t) };
        let mut growth = Growth {
            sphere_m: [0.0; MAX_SPHERES],
            radius_m: [0.0; MAX_SPHERES],
            dq: std::array::from_fn(|j| (b[j] - a[j]).abs()),
            half: 0.5,
        };
        let mut level = vec![(0.0f64, 1.0f64)];
        let mut next = Vec::new();
        let mut checks = 0usize;
        while !level.is_empty() {
            // Rounding of the midpoint's joints and of the FK is far below
            // this floor on the growth.
            for (k, s) in self.spheres.iter().enumerate() {
                let g = rates[k] * growth.half + GROWTH_FLOOR_M;
                growth.sphere_m[k] = g;
                growth.radius_m[k] = s.radius_m + g;
            }
            let split = top * growth.half >= MIN_GROWTH_M;
            for &(t0, t1) in &level {
                checks += 1;
                if checks > MAX_MOTION_CHECKS {
                    return false;
                }
                let tm = 0.5 * (t0 + t1);
                match check(&at(tm), Some(&growth)) {
                    Verdict::Free => {}
                    Verdict::Collides(_) => return false,
                    Verdict::Near if !split => return false,
                    Verdict::Near => {
                        next.push((t0, tm));
                        next.push((tm, t1));
                    }
                }
            }
            std::mem::swap(&mut level, &mut next);
            next.clear();
            growth.half *= 0.5;
        }
        true
    }
}

/// The growth of one level of a motion check.
#[derive(Debug, Clone)]
struct Growth {
    /// Per sphere: how far its centre may be from where it is at the
    /// interval's midpoint.
    sphere_m: [f64; MAX_SPHERES],
    /// Per sphere: its radius plus that growth (m).
    radius_m: [f64; MAX_SPHERES],
    /// Per joint: the motion's whole travel, |b - a|.
    dq: [f64; 6],
    /// Half the interval's length, in units of the whole motion.
    half: f64,
}

/// The levers of one self-collision sphere pair's growth: only the joints
/// between the two spheres' frames change their distance, each by the
/// lesser of its lever on the upper sphere and the lower sphere's distance
/// from its axis (a rotation about an axis through one centre keeps the
/// other's distance).
#[derive(Debug, Clone, Copy)]
struct PairLever {
    /// The joints `from..to` between the two frames.
    from: usize,
    to: usize,
    lever_m: [f64; 6],
}

impl PairLever {
    fn new(
        spheres: &[FlatSphere],
        sphere_levers_m: &[[f64; 6]],
        axis_offsets_m: &[[f64; 6]],
        i: usize,
        j: usize,
    ) -> Self {
        let (lo, hi) = if spheres[i].frame <= spheres[j].frame {
            (i, j)
        } else {
            (j, i)
        };
        Self {
            from: spheres[lo].frame,
            to: spheres[hi].frame,
            lever_m: std::array::from_fn(|joint| {
                sphere_levers_m[hi][joint].min(axis_offsets_m[lo][joint])
            }),
        }
    }

    /// How much the pair's distance may change within `g.half` of the
    /// midpoint.
    #[inline]
    fn growth(&self, g: &Growth) -> f64 {
        let rate: f64 = (self.from..self.to)
            .map(|joint| g.dq[joint] * self.lever_m[joint])
            .sum();
        rate * g.half + GROWTH_FLOOR_M
    }
}

/// What a configuration check with grown spheres found.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Verdict {
    Free,
    /// Only the grown spheres collide.
    Near,
    Collides(Collision),
}

/// A motion check halves its intervals until the fastest sphere's growth
/// falls below this (m); an interval still not certified then counts as
/// blocked, so a motion that passes within about this much of an obstacle,
/// the carrier or another sphere may be refused.
pub const MIN_GROWTH_M: f64 = 1e-6;

/// Most configurations one motion check visits; a motion that needs more
/// (it grazes something along a long stretch) counts as blocked.
pub const MAX_MOTION_CHECKS: usize = 1 << 13;

/// Added to every sphere's growth in a motion check: covers the rounding
/// of interpolated joints and of the forward kinematics (about 1e-15 m).
const GROWTH_FLOOR_M: f64 = 1e-9;

/// Slack (m) of the per-sphere cull of self-collision pairs, far above the
/// rounding of the transformed centres (about 1e-15 m), so that the cull
/// never skips a pair the exact test would count.
const CULL_MARGIN_M: f64 = 1e-6;

#[cfg(test)]
mod tests;
