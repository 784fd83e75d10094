//! The environment's distance field: for each cell centre the distance to
//! the nearest obstacle cell centre (an exact Euclidean distance
//! transform), and the view of it that the quick accept reads, sphere by
//! sphere or lane by lane.

use nalgebra::Point3;

use super::Environment;

impl Environment {
    /// Exact Euclidean distance transform over cell centres (separable,
    /// Felzenszwalb & Huttenlocher), in metres.
    pub(super) fn distance_transform(&self) -> Vec<f32> {
        let [nx, ny, nz] = self.dims;
        let inf = 1e20f64;
        let mut d: Vec<f64> = (0..nx * ny * nz)
            .map(|i| {
                if (self.obstacle[i >> 6] >> (i & 63)) & 1 == 1 {
                    0.0
                } else {
                    inf
                }
            })
            .collect();
        let mut line = Vec::new();
        let mut out = Vec::new();
        let mut pass = |d: &mut Vec<f64>, n: usize, stride: usize, starts: Vec<usize>| {
            for start in starts {
                line.clear();
                line.extend((0..n).map(|k| d[start + k * stride]));
                edt_1d(&line, &mut out);
                for k in 0..n {
                    d[start + k * stride] = out[k];
                }
            }
        };
        let starts_x: Vec<usize> = (0..ny * nz).map(|r| r * nx).collect();
        pass(&mut d, nx, 1, starts_x);
        let starts_y: Vec<usize> = (0..nz)
            .flat_map(|z| (0..nx).map(move |x| z * nx * ny + x))
            .collect();
        pass(&mut d, ny, nx, starts_y);
        let starts_z: Vec<usize> = (0..nx * ny).collect();
        pass(&mut d, nz, nx * ny, starts_z);
        // Rounded down to f32, so the quick accept never rests on a
        // distance larger than the true one.
        d.iter()
            .map(|&sq| {
                let metres = (sq.sqrt() * self.voxel_m).min(f64::from(f32::MAX));
                let single = metres as f32;
                if f64::from(single) > metres {
                    single.next_down()
                } else {
                    single
                }
            })
            .collect()
    }
}

/// What the quick accept reads: the grid's placement and its distance
/// field.
pub(in crate::collision) struct FieldView<'a> {
    origin: Point3<f64>,
    voxel_m: f64,
    dims: [usize; 3],
    distance: &'a [f32],
}

impl Environment {
    pub(in crate::collision) fn field(&self) -> FieldView<'_> {
        FieldView {
            origin: self.origin,
            voxel_m: self.voxel_m,
            dims: self.dims,
            distance: &self.distance,
        }
    }
}

impl<'a> FieldView<'a> {
    /// The grid's lower corner (world frame), voxel edge (m), dimensions
    /// and distance field.
    #[cfg(target_arch = "x86_64")]
    pub(in crate::collision) fn parts(&self) -> (Point3<f64>, f64, [usize; 3], &'a [f32]) {
        (self.origin, self.voxel_m, self.dims, self.distance)
    }

    /// [`Environment::quick_accept`] of `L` spheres, written lane by lane
    /// without branches so that a wide build can run the lanes together:
    /// the same operations in the same order, so the same answers. The
    /// bounds are tested as `>=`/`<` comparisons that fail on NaN, where the
    /// scalar test rejects NaN separately; an unlocated lane reads nothing.
    #[inline(always)]
    pub(in crate::collision) fn accept_lanes<const L: usize>(
        &self,
        x_m: &[f64; L],
        y_m: &[f64; L],
        z_m: &[f64; L],
        radius_m: &[f64; L],
    ) -> [bool; L] {
        let v = self.voxel_m;
        let [nx, ny, nz] = self.dims;
        let (nxf, nyf, nzf) = (nx as f64, ny as f64, nz as f64);
        let mut inside = [false; L];
        let mut index = [0usize; L];
        for l in 0..L {
            let (fx, fy, fz) = (
                (x_m[l] - self.origin.x) / v,
                (y_m[l] - self.origin.y) / v,
                (z_m[l] - self.origin.z) / v,
            );
            let r_cells = radius_m[l] / v;
            inside[l] = (fx - r_cells >= 0.0)
                & (fy - r_cells >= 0.0)
                & (fz - r_cells >= 0.0)
                & (fx + r_cells < nxf)
                & (fy + r_cells < nyf)
                & (fz + r_cells < nzf);
            let (cx, cy, cz) = (fx as usize, fy as usize, fz as usize);
            index[l] = cz
                .wrapping_mul(ny)
                .wrapping_add(cy)
                .wrapping_mul(nx)
                .wrapping_add(cx);
        }
        let reach = 3f64.sqrt() * v;
        std::array::from_fn(|l| {
            inside[l]
                && self
                    .distance
                    .get(index[l])
                    .is_some_and(|&d| f64::from(d) - reach > radius_m[l])
        })
    }
}

/// 1-D squared distance transform of sampled function `f` (in cells²):
/// `out[q] = min_p (q - p)² + f[p]`, by the lower envelope of parabolas.
pub(super) fn edt_1d(f: &[f64], out: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, 0.0);
    if n == 0 {
        return;
    }
    let mut v = vec![0usize; n];
    let mut z = vec![0f64; n + 1];
    let mut k = 0usize;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    let intersect = |q: usize, p: usize| {
        let (qf, pf) = (q as f64, p as f64);
        ((f[q] + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf))
    };
    for q in 1..n {
        let mut s = intersect(q, v[k]);
        // z[0] is -inf, so k never goes below zero.
        while s <= z[k] {
            k -= 1;
            s = intersect(q, v[k]);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let dq = q as f64 - v[k] as f64;
        *o = dq * dq + f[v[k]];
    }
}
