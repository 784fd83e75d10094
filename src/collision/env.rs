//! The environment as the planner sees it: a dense grid of obstacle voxels
//! over the planning region, taken from the occupancy map, with a distance
//! field for quick "far from everything" answers.
//!
//! Obstacles are the occupied voxels and, inside the region where unknown
//! space counts (by default the whole planning region), the unknown ones.
//! A sphere collides with the environment when it touches an obstacle
//! voxel's cube (distance <= radius), exactly; the distance field only lets
//! spheres far from every obstacle skip the exact test.

use nalgebra::{Point3, Vector3};

use crate::map::{Aabb, OccupancyMap, VoxelState};

/// Where unknown voxels count as obstacles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UnknownPolicy {
    /// Everywhere in the planning region (the default: unseen is unsafe).
    Obstacle,
    /// Only inside this box (e.g. the launch region); free elsewhere.
    ObstacleInside(Aabb),
    /// Nowhere: only occupied voxels are obstacles.
    Free,
}

/// Where unknown voxels are obstacles, with the carrier's own fixed body
/// carved out: an unknown voxel whose centre lies in one of `own_body`'s
/// balls is the robot itself (no camera view sees it, and nothing unseen
/// can stand there), never an obstacle.
#[derive(Debug, Clone, PartialEq)]
pub struct UnknownRule {
    pub policy: UnknownPolicy,
    /// Balls (centre, radius) in the world.
    pub own_body: Vec<(Point3<f64>, f64)>,
}

impl UnknownRule {
    /// The policy alone, nothing carved out.
    pub fn plain(policy: UnknownPolicy) -> Self {
        Self {
            policy,
            own_body: Vec::new(),
        }
    }

    /// Whether an unknown voxel centred at `c` is an obstacle.
    pub fn blocks(&self, c: &Point3<f64>) -> bool {
        let by_policy = match self.policy {
            UnknownPolicy::Obstacle => true,
            UnknownPolicy::ObstacleInside(b) => {
                (0..3).all(|i| c[i] >= b.min[i] && c[i] <= b.max[i])
            }
            UnknownPolicy::Free => false,
        };
        by_policy
            && !self
                .own_body
                .iter()
                .any(|(p, r)| (c - p).norm_squared() <= r * r)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("planning region is empty or not finite: {0:?}")]
    Region(Aabb),
    #[error("planning region spans {cells} voxels, more than the limit of {limit}")]
    TooLarge { cells: u64, limit: u64 },
}

const MAX_CELLS: u64 = 1 << 26;

/// Obstacle voxels over a box of the world, at the map's resolution and on
/// its key lattice.
#[derive(Debug, Clone)]
pub struct Environment {
    /// World coordinate of the grid's lower corner (a voxel boundary).
    origin: Point3<f64>,
    voxel_m: f64,
    dims: [usize; 3],
    obstacle: Vec<u64>,
    /// Distance from each cell centre to the nearest obstacle cell centre,
    /// in metres (capped).
    distance: Vec<f32>,
}

impl Environment {
    /// Builds the grid over `region` (world frame) from the map.
    pub fn from_map(
        map: &OccupancyMap,
        region: &Aabb,
        unknown: UnknownPolicy,
    ) -> Result<Self, EnvError> {
        Self::from_map_with(map, region, &UnknownRule::plain(unknown))
    }

    /// [`Environment::from_map`] with the robot's own body carved out of
    /// the unknown space ([`UnknownRule`]).
    pub fn from_map_with(
        map: &OccupancyMap,
        region: &Aabb,
        unknown: &UnknownRule,
    ) -> Result<Self, EnvError> {
        let v = map.resolution_m();
        let valid = (0..3).all(|i| {
            region.min[i].is_finite() && region.max[i].is_finite() && region.min[i] < region.max[i]
        });
        if !valid {
            return Err(EnvError::Region(*region));
        }
        let lo = region.min.map(|c| (c / v).floor());
        let hi = region.max.map(|c| (c / v).ceil());
        let dims_f = hi - lo;
        let cells = dims_f.x * dims_f.y * dims_f.z;
        if cells > MAX_CELLS as f64 {
            return Err(EnvError::TooLarge {
                cells: cells as u64,
                limit: MAX_CELLS,
            });
        }
        let dims = [dims_f.x as usize, dims_f.y as usize, dims_f.z as usize];
        let origin = Point3::from(lo.coords * v);
        let mut env = Self {
            origin,
            voxel_m: v,
            dims,
            obstacle: vec![0; (dims[0] * dims[1] * dims[2]).div_ceil(64)],
            distance: Vec::new(),
        };
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let c = env.cell_center(x, y, z);
                    let blocked = match map.state_at(&c) {
                        VoxelState::Occupied => true,
                        VoxelState::Free => false,
                        VoxelState::Unknown => unknown.blocks(&c),
                    };
                    if blocked {
                        let i = env.index(x, y, z);
                        env.obstacle[i >> 6] |= 1 << (i & 63);
                    }
                }
            }
        }
        env.distance = env.distance_transform();
        Ok(env)
    }

    /// World coordinate of the grid's lower corner.
    pub fn origin(&self) -> Point3<f64> {
        self.origin
    }

    pub fn voxel_m(&self) -> f64 {
        self.voxel_m
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The world box the grid covers.
    pub fn bounds(&self) -> Aabb {
        let size = Vector3::new(
            self.dims[0] as f64,
            self.dims[1] as f64,
            self.dims[2] as f64,
        ) * self.voxel_m;
        Aabb::new(self.origin, self.origin + size)
    }

    fn index(&self, x: usize, y: usize, z: usize) -> usize {
        (z * self.dims[1] + y) * self.dims[0] + x
    }

    /// The centre of grid cell (x, y, z), world frame.
    pub fn cell_center(&self, x: usize, y: usize, z: usize) -> Point3<f64> {
        self.origin + Vector3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * self.voxel_m
    }

    pub fn is_obstacle_cell(&self, x: usize, y: usize, z: usize) -> bool {
        let i = self.index(x, y, z);
        (self.obstacle[i >> 6] >> (i & 63)) & 1 == 1
    }

    /// Every obstacle voxel as (centre, half edge), for exporters and tests.
    pub fn obstacle_cubes(&self) -> impl Iterator<Item = Point3<f64>> + '_ {
        (0..self.dims[2]).flat_map(move |z| {
            (0..self.dims[1]).flat_map(move |y| {
                (0..self.dims[0])
                    .filter(move |&x| self.is_obstacle_cell(x, y, z))
                    .map(move |x| self.cell_center(x, y, z))
            })
        })
    }

    /// Whether a sphere (world frame) touches an obstacle voxel or leaves
    /// the grid. Exact against the voxel cubes.
    #[inline]
    pub fn sphere_collides(&self, center: &Point3<f64>, radius_m: f64) -> bool {
        // Outside (or reaching outside) the grid counts as a collision: the
        // planning region must contain everything the robot may sweep.
        let Some(at) = self.locate(center, radius_m) else {
            return true;
        };
        if self.clear_at(&at, radius_m) {
            return false;
        }
        self.exact(&at, radius_m)
    }

    /// Whether the distance field alone shows the sphere inside the grid
    /// and clear of every obstacle (the quick accept of
    /// [`Self::sphere_collides`]).
    #[cfg(test)]
    pub(super) fn quick_accept(&self, center: &Point3<f64>, radius_m: f64) -> bool {
        self.locate(center, radius_m)
            .is_some_and(|at| self.clear_at(&at, radius_m))
    }

    /// The sphere's centre in cells, or `None` when the sphere reaches
    /// outside the grid (or its centre is not finite).
    #[inline(always)]
    fn locate(&self, center: &Point3<f64>, radius_m: f64) -> Option<Located> {
        let v = self.voxel_m;
        let rel = center - self.origin;
        let (fx, fy, fz) = (rel.x / v, rel.y / v, rel.z / v);
        let [nx, ny, nz] = self.dims;
        let r_cells = radius_m / v;
        if fx - r_cells < 0.0
            || fy - r_cells < 0.0
            || fz - r_cells < 0.0
            || fx + r_cells >= nx as f64
            || fy + r_cells >= ny as f64
            || fz + r_cells >= nz as f64
            || !(fx.is_finite() && fy.is_finite() && fz.is_finite())
        {
            return None;
        }
        Some(Located {
            rel,
            cells: [fx, fy, fz],
            r_cells,
        })
    }

    /// Quick accept: the cell centre q is within sqrt(3)/2 voxel of the
    /// sphere's centre, and every obstacle cube lies at least
    /// d(q) - sqrt(3)/2 voxel from q (d rounded down when stored).
    #[inline(always)]
    fn clear_at(&self, at: &Located, radius_m: f64) -> bool {
        let [fx, fy, fz] = at.cells;
        let (cx, cy, cz) = (fx as usize, fy as usize, fz as usize);
        let d = f64::from(self.distance[self.index(cx, cy, cz)]);
        d - 3f64.sqrt() * self.voxel_m > radius_m
    }

    /// The exact test of a located sphere against the obstacle cubes.
    fn exact(&self, at: &Located, radius_m: f64) -> bool {
        let v = self.voxel_m;
        let [nx, ny, nz] = self.dims;
        let Located {
            rel,
            cells: [fx, fy, fz],
            r_cells,
        } = *at;
        let cx = fx as usize;
        // Exact: every cell the sphere's bounding box reaches.
        let x0 = (fx - r_cells).floor() as usize;
        let y0 = (fy - r_cells).floor() as usize;
        let z0 = (fz - r_cells).floor() as usize;
        let x1 = ((fx + r_cells).floor() as usize).min(nx - 1);
        let y1 = ((fy + r_cells).floor() as usize).min(ny - 1);
        let z1 = ((fz + r_cells).floor() as usize).min(nz - 1);
        let r2 = radius_m * radius_m;
        for z in z0..=z1 {
            let dz = axis_gap(rel.z, z, v);
            for y in y0..=y1 {
                let dy = axis_gap(rel.y, y, v);
                let dyz = dy * dy + dz * dz;
                if dyz > r2 {
                    continue;
                }
                let row = RowScan {
                    row: self.index(0, y, z),
                    x0,
                    x1,
                    cx,
                    rel_x: rel.x,
                    dyz,
                    r2,
                };
                if self.row_touches(&row) {
                    return true;
                }
            }
        }
        false
    }

    /// Whether an obstacle cell of one row (x0..=x1) passes the exact test
    /// `dx² + dyz <= r²`. The same test as cell by cell, visiting only the
    /// obstacle cells (64 cells per word of the bitset) and only the nearest
    /// ones: beyond the centre's cell the gap `dx` grows with x, and below
    /// it the gap grows as x falls (the rounded cell bounds are monotone in
    /// x), so once a cell on one side fails, every farther one does.
    fn row_touches(&self, s: &RowScan) -> bool {
        let v = self.voxel_m;
        let touches = |x: usize| {
            let dx = axis_gap(s.rel_x, x, v);
            dx * dx + s.dyz <= s.r2
        };
        let mut from = s.cx.max(s.x0);
        while let Some(x) = self.next_obstacle(s.row, from, s.x1) {
            if touches(x) {
                return true;
            }
            if x > s.cx {
                break;
            }
            from = x + 1;
        }
        // Below the centre's cell only the nearest obstacle can touch.
        if s.cx > s.x0
            && let Some(x) = self.prev_obstacle(s.row, s.x0, (s.cx - 1).min(s.x1))
        {
            return touches(x);
        }
        false
    }

    /// The lowest obstacle cell x in `from..=to` of the row starting at bit
    /// `row`.
    fn next_obstacle(&self, row: usize, from: usize, to: usize) -> Option<usize> {
        if from > to {
            return None;
        }
        let (mut bit, last) = (row + from, row + to);
        loop {
            let w = bit >> 6;
            let word = self.obstacle.get(w)? & (!0u64 << (bit & 63));
            if word != 0 {
                let hit = (w << 6) + word.trailing_zeros() as usize;
                return (hit <= last).then(|| hit - row);
            }
            bit = (w + 1) << 6;
            if bit > last {
                return None;
            }
        }
    }

    /// The highest obstacle cell x in `from..=to` of the row starting at bit
    /// `row`.
    fn prev_obstacle(&self, row: usize, from: usize, to: usize) -> Option<usize> {
        if from > to {
            return None;
        }
        let (first, mut bit) = (row + from, row + to);
        loop {
            let w = bit >> 6;
            let word = self.obstacle.get(w)? & (!0u64 >> (63 - (bit & 63)));
            if word != 0 {
                let hit = (w << 6) + 63 - word.leading_zeros() as usize;
                return (hit >= first).then(|| hit - row);
            }
            if (w << 6) <= first {
                return None;
            }
            bit = (w << 6) - 1;
        }
    }
}

/// A sphere's centre in the grid's cells.
#[derive(Debug, Clone, Copy)]
struct Located {
    /// The centre relative to the grid's origin (m).
    rel: Vector3<f64>,
    /// The centre in cells (fractional).
    cells: [f64; 3],
    /// The radius in cells.
    r_cells: f64,
}

/// One row of cells (fixed y and z) in an exact sphere test.
struct RowScan {
    /// Bit index of the row's cell x = 0.
    row: usize,
    x0: usize,
    x1: usize,
    /// The cell holding the sphere's centre.
    cx: usize,
    /// The centre's x relative to the grid's origin (m).
    rel_x: f64,
    /// The squared gap (m²) along y and z to this row's cells.
    dyz: f64,
    r2: f64,
}

impl Environment {
    /// Whether an axis-aligned box (world frame) shares volume with an
    /// obstacle voxel or reaches outside the grid. Boxes that only touch a
    /// voxel's face do not count; boxes beyond the grid always do.
    pub fn box_collides(&self, aabb: &Aabb) -> bool {
        let v = self.voxel_m;
        let lo = (aabb.min - self.origin) / v;
        let hi = (aabb.max - self.origin) / v;
        let [nx, ny, nz] = self.dims;
        let n = [nx as f64, ny as f64, nz as f64];
        let finite = (0..3).all(|i| lo[i].is_finite() && hi[i].is_finite() && lo[i] <= hi[i]);
        if !finite || (0..3).any(|i| lo[i] < 0.0 || hi[i] > n[i]) {
            return true;
        }
        // Cells whose open interval meets the box: floor(lo) ..= ceil(hi) - 1.
        let first = |x: f64| x.floor() as usize;
        let last = |x: f64, n: usize| ((x.ceil() as usize).max(1) - 1).min(n - 1);
        let (x0, x1) = (first(lo.x), last(hi.x, nx));
        let (y0, y1) = (first(lo.y), last(hi.y, ny));
        let (z0, z1) = (first(lo.z), last(hi.z, nz));
        for z in z0..=z1 {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    if self.is_obstacle_cell(x, y, z) {
                        return true;
                    }
                }
            }
        }
        false
    }
}

/// Distance along one axis from coordinate `c` (relative to the grid) to
/// cell `i`'s interval.
#[inline(always)]
fn axis_gap(c: f64, i: usize, v: f64) -> f64 {
    let lo = i as f64 * v;
    let hi = lo + v;
    if c < lo {
        lo - c
    } else if c > hi {
        c - hi
    } else {
        0.0
    }
}

mod field;
#[cfg(test)]
pub(super) mod tests;
