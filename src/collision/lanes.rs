//! The spheres of one configuration in structure-of-arrays form, and the
//! distance field's quick accept over them four at a time.
//!
//! One source, two builds: [`Kernel::Scalar`] compiles it for the baseline
//! x86-64 (or any other target), the AVX2 build compiles the very same
//! code with AVX2 enabled so the compiler may put four spheres in one
//! register. Both run only IEEE additions, subtractions, multiplications,
//! divisions and comparisons, in the same order, and Rust never fuses a
//! multiply and an add, so the two give the same bits and the same
//! decisions on every CPU (`tests::kernels_agree_…`).

use super::checker::MAX_SPHERES;
use super::env::Environment;

/// Which build of the batch code runs. Picked once per checker from the
/// CPU's features; the answers do not depend on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernel(Build);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Build {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Kernel {
    /// The widest build this CPU runs.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            return Self(Build::Avx2);
        }
        Self(Build::Scalar)
    }

    /// The baseline build, whatever the CPU.
    pub fn scalar() -> Self {
        Self(Build::Scalar)
    }

    /// Whether this is the wide (AVX2) build.
    pub fn is_wide(self) -> bool {
        self != Self::scalar()
    }

    /// For spheres `0..n` (centres in `centers`, radii in `radius_m`):
    /// `accept[k]` is whether the distance field alone shows sphere k inside
    /// the grid and clear of every obstacle — exactly when
    /// [`Environment::sphere_collides`] would return `false` at its quick
    /// accept, without its exact test. A sphere not accepted may still be
    /// free: the caller asks `sphere_collides`.
    pub fn accepts(
        self,
        env: &Environment,
        centers: &Centers,
        radius_m: &[f64; MAX_SPHERES],
        n: usize,
        accept: &mut [bool; MAX_SPHERES],
    ) {
        match self.0 {
            Build::Scalar => accepts_scalar(env, centers, radius_m, n, accept),
            #[cfg(target_arch = "x86_64")]
            Build::Avx2 => {
                #[allow(unsafe_code)]
                // SAFETY: `Build::Avx2` is only made by `detect`, after the
                // CPU reported AVX2.
                unsafe {
                    accepts_avx2(env, centers, radius_m, n, accept);
                }
            }
        }
    }
}

/// Sphere centres (world frame, m), one array per axis.
#[derive(Debug, Clone)]
pub struct Centers {
    pub x_m: [f64; MAX_SPHERES],
    pub y_m: [f64; MAX_SPHERES],
    pub z_m: [f64; MAX_SPHERES],
}

impl Default for Centers {
    fn default() -> Self {
        Self {
            x_m: [0.0; MAX_SPHERES],
            y_m: [0.0; MAX_SPHERES],
            z_m: [0.0; MAX_SPHERES],
        }
    }
}

const LANES: usize = 4;
// The lane loop walks whole groups of four.
const _: () = assert!(MAX_SPHERES.is_multiple_of(LANES));

fn accepts_scalar(
    env: &Environment,
    centers: &Centers,
    radius_m: &[f64; MAX_SPHERES],
    n: usize,
    accept: &mut [bool; MAX_SPHERES],
) {
    accepts_body(env, centers, radius_m, n, accept);
}

/// The AVX2 build: four spheres per register. Every operation that
/// decides is the scalar build's IEEE operation on the same operands
/// (`vsubpd`, `vdivpd`, `vaddpd`, ordered `vcmppd`); the cell index is the
/// truncation of the same quotient, taken only for lanes inside the grid,
/// where it lies in `0..dims`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn accepts_avx2(
    env: &Environment,
    centers: &Centers,
    radius_m: &[f64; MAX_SPHERES],
    n: usize,
    accept: &mut [bool; MAX_SPHERES],
) {
    use std::arch::x86_64::{
        _CMP_GE_OQ, _CMP_LT_OQ, _mm_add_epi32, _mm_extract_epi32, _mm_mullo_epi32, _mm_set1_epi32,
        _mm256_add_pd, _mm256_and_pd, _mm256_cmp_pd, _mm256_cvttpd_epi32, _mm256_div_pd,
        _mm256_movemask_pd, _mm256_set_pd, _mm256_set1_pd, _mm256_setzero_pd, _mm256_sub_pd,
    };
    let field = env.field();
    let (origin, v, [nx, ny, nz], distance) = field.parts();
    // The grid has at most 2^26 cells, so its dimensions and every index
    // inside it fit an i32.
    let (Ok(nx_i), Ok(ny_i)) = (i32::try_from(nx), i32::try_from(ny)) else {
        accepts_body(env, centers, radius_m, n, accept);
        return;
    };
    let voxel = _mm256_set1_pd(v);
    let (ox, oy, oz) = (
        _mm256_set1_pd(origin.x),
        _mm256_set1_pd(origin.y),
        _mm256_set1_pd(origin.z),
    );
    let zero = _mm256_setzero_pd();
    let (nxf, nyf, nzf) = (
        _mm256_set1_pd(nx as f64),
        _mm256_set1_pd(ny as f64),
        _mm256_set1_pd(nz as f64),
    );
    let (nx_v, ny_v) = (_mm_set1_epi32(nx_i), _mm_set1_epi32(ny_i));
    let reach = 3f64.sqrt() * v;
    let groups = n.min(MAX_SPHERES).div_ceil(LANES);
    for g in 0..groups {
        let at = g * LANES;
        let lanes = |a: &[f64; MAX_SPHERES]| [a[at], a[at + 1], a[at + 2], a[at + 3]];
        let ([x0, x1, x2, x3], [y0, y1, y2, y3], [z0, z1, z2, z3], [r0, r1, r2, r3]) = (
            lanes(&centers.x_m),
            lanes(&centers.y_m),
            lanes(&centers.z_m),
            lanes(radius_m),
        );
        let fx = _mm256_div_pd(_mm256_sub_pd(_mm256_set_pd(x3, x2, x1, x0), ox), voxel);
        let fy = _mm256_div_pd(_mm256_sub_pd(_mm256_set_pd(y3, y2, y1, y0), oy), voxel);
        let fz = _mm256_div_pd(_mm256_sub_pd(_mm256_set_pd(z3, z2, z1, z0), oz), voxel);
        let r_cells = _mm256_div_pd(_mm256_set_pd(r3, r2, r1, r0), voxel);
        let low = _mm256_and_pd(
            _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(_mm256_sub_pd(fx, r_cells), zero),
                _mm256_cmp_pd::<_CMP_GE_OQ>(_mm256_sub_pd(fy, r_cells), zero),
            ),
            _mm256_cmp_pd::<_CMP_GE_OQ>(_mm256_sub_pd(fz, r_cells), zero),
        );
        let high = _mm256_and_pd(
            _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_add_pd(fx, r_cells), nxf),
                _mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_add_pd(fy, r_cells), nyf),
            ),
            _mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_add_pd(fz, r_cells), nzf),
        );
        let inside = _mm256_movemask_pd(_mm256_and_pd(low, high));
        let index = _mm_add_epi32(
            _mm_mullo_epi32(
                _mm_add_epi32(
                    _mm_mullo_epi32(_mm256_cvttpd_epi32(fz), ny_v),
                    _mm256_cvttpd_epi32(fy),
                ),
                nx_v,
            ),
            _mm256_cvttpd_epi32(fx),
        );
        let index = [
            _mm_extract_epi32::<0>(index),
            _mm_extract_epi32::<1>(index),
            _mm_extract_epi32::<2>(index),
            _mm_extract_epi32::<3>(index),
        ];
        for (l, cell) in index.into_iter().enumerate() {
            accept[at + l] = (inside >> l) & 1 == 1
                && usize::try_from(cell)
                    .ok()
                    .and_then(|c| distance.get(c))
                    .is_some_and(|&d| f64::from(d) - reach > radius_m[at + l]);
        }
    }
}

#[inline(always)]
fn accepts_body(
    env: &Environment,
    centers: &Centers,
    radius_m: &[f64; MAX_SPHERES],
    n: usize,
    accept: &mut [bool; MAX_SPHERES],
) {
    let groups = n.min(MAX_SPHERES).div_ceil(LANES);
    let field = env.field();
    for g in 0..groups {
        let at = g * LANES;
        let lane = |a: &[f64; MAX_SPHERES]| -> [f64; LANES] { std::array::from_fn(|l| a[at + l]) };
        let out = field.accept_lanes(
            &lane(&centers.x_m),
            &lane(&centers.y_m),
            &lane(&centers.z_m),
            &lane(radius_m),
        );
        accept[at..at + LANES].copy_from_slice(&out);
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Point3;
    use rand_chacha::ChaCha8Rng;
    use rand_core::{Rng, SeedableRng};

    use super::*;
    use crate::collision::UnknownPolicy;
    use crate::collision::env::tests::room;
    use crate::map::Aabb;

    /// A 1 m room with scattered occupied voxels; unknown outside counts.
    fn env() -> Environment {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let m = room(|| rng.next_u64() % 40 == 0);
        let region = Aabb::new(Point3::new(-0.5, -0.5, -0.5), Point3::new(0.5, 0.5, 0.5));
        Environment::from_map(&m, &region, UnknownPolicy::Obstacle).unwrap()
    }

    /// Both builds, and the scalar sphere test, agree on every sphere:
    /// inside and reaching outside the grid, on cell boundaries, huge,
    /// zero and tiny radii, NaN and infinite centres. (Radii are never NaN
    /// or negative: the sequential test itself would index outside the
    /// grid for such a sphere centred outside it.)
    #[test]
    fn kernels_agree_with_each_other_and_with_the_sphere_test() {
        let env = env();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let (wide, scalar) = (Kernel::detect(), Kernel::scalar());
        let mut accepted = 0usize;
        for round in 0..4000 {
            let mut c = Centers::default();
            let mut r = [0.0; MAX_SPHERES];
            let n = 1 + round % MAX_SPHERES;
            #[allow(clippy::needless_range_loop)] // four arrays filled per index
            for k in 0..n {
                let coord = |u: f64| match round % 7 {
                    // On a cell boundary.
                    0 => ((u - 0.5) * 24.0).round() * 0.05,
                    _ => (u - 0.5) * 1.2,
                };
                c.x_m[k] = coord(unit());
                c.y_m[k] = coord(unit());
                c.z_m[k] = coord(unit());
                r[k] = match k % 11 {
                    0 => 0.0,
                    1 => 1e-300,
                    2 => 0.05,
                    3 => 2.0,
                    _ => unit() * 0.2,
                };
                if round % 13 == 0 && k % 5 == 0 {
                    c.y_m[k] = if k % 2 == 0 { f64::NAN } else { f64::INFINITY };
                }
            }
            let (mut a, mut b) = ([false; MAX_SPHERES], [false; MAX_SPHERES]);
            wide.accepts(&env, &c, &r, n, &mut a);
            scalar.accepts(&env, &c, &r, n, &mut b);
            assert_eq!(a[..n], b[..n], "round {round}");
            for k in 0..n {
                let p = Point3::new(c.x_m[k], c.y_m[k], c.z_m[k]);
                if a[k] {
                    accepted += 1;
                    assert!(!env.sphere_collides(&p, r[k]), "round {round}, sphere {k}");
                }
                assert_eq!(
                    a[k],
                    env.quick_accept(&p, r[k]),
                    "round {round}, sphere {k}"
                );
            }
        }
        // The test means something only if both answers occur.
        assert!(accepted > 10_000, "{accepted}");
    }
}
