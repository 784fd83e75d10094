//! Path shortcutting: straight joint-space segments replace detours wherever
//! the checker allows, first greedily between waypoints, then between random
//! points along the path, then greedily again.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

use mavlaunch_hal::models::kinematics::Joints;

use crate::collision::CollisionChecker;

fn dist(a: &Joints, b: &Joints) -> f64 {
    (0..6).map(|j| (a[j] - b[j]).powi(2)).sum::<f64>().sqrt()
}

/// Joint-space length of a path (Euclidean, radians).
pub fn path_length(path: &[Joints]) -> f64 {
    path.windows(2).map(|w| dist(&w[0], &w[1])).sum()
}

/// From each waypoint, jumps to the farthest later waypoint it can reach
/// in a straight line.
fn greedy(checker: &CollisionChecker, path: &[Joints]) -> Vec<Joints> {
    let mut out = vec![path[0]];
    let mut i = 0;
    while i + 1 < path.len() {
        let mut j = path.len() - 1;
        while j > i + 1 && !checker.motion_free(&path[i], &path[j]) {
            j -= 1;
        }
        out.push(path[j]);
        i = j;
    }
    out
}

/// The configuration at arc length `s` along the path, and the index of the
/// segment it lies on.
fn point_at(path: &[Joints], s: f64) -> (usize, Joints) {
    let mut left = s;
    for (k, w) in path.windows(2).enumerate() {
        let l = dist(&w[0], &w[1]);
        if left <= l || k + 2 == path.len() {
            let t = if l > 0.0 {
                (left / l).clamp(0.0, 1.0)
            } else {
                0.0
            };
            return (
                k,
                std::array::from_fn(|j| w[0][j] + (w[1][j] - w[0][j]) * t),
            );
        }
        left -= l;
    }
    (0, path[0])
}

/// Shortens `path` (start and end kept) with `attempts` random shortcuts.
pub fn shortcut(
    checker: &CollisionChecker,
    path: &[Joints],
    attempts: usize,
    seed: u64,
) -> Vec<Joints> {
    if path.len() <= 2 {
        return path.to_vec();
    }
    let mut path = greedy(checker, path);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_5407);
    let mut unit = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    for _ in 0..attempts {
        if path.len() <= 2 {
            break;
        }
        let total = path_length(&path);
        let (mut s0, mut s1) = (unit() * total, unit() * total);
        if s0 > s1 {
            std::mem::swap(&mut s0, &mut s1);
        }
        let (k0, p0) = point_at(&path, s0);
        let (k1, p1) = point_at(&path, s1);
        if k0 == k1 {
            continue;
        }
        if checker.motion_free(&p0, &p1) {
            let mut next = path[..=k0].to_vec();
            next.push(p0);
            next.push(p1);
            next.extend_from_slice(&path[k1 + 1..]);
            // Drop zero-length steps left by shortcuts that start on a waypoint.
            next.dedup_by(|a, b| dist(a, b) < 1e-12);
            path = next;
        }
    }
    greedy(checker, &path)
}
