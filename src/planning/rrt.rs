//! RRT-Connect (Kuffner & LaValle) in joint space: two trees, one from the
//! start and one from every goal, each step extends one tree towards a
//! random sample and then tries to connect the other tree to the new node.
//!
//! The tree extended is the smaller one (balanced growth), not the two in
//! turn: a goal deep in a narrow pocket grows a small tree, and strict
//! turns spend half the samples growing the start tree in open space
//! while the pocket's tree stays a few nodes. A tree can also be trapped
//! (every extension blocked); after [`STARVED_AFTER`] blocked extensions
//! in a row the other tree gets one turn, so that it can come to the
//! trapped one.

use std::sync::atomic::{AtomicBool, Ordering};

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

use mavlaunch_hal::kinematics::Joints;

use crate::collision::{Collision, CollisionChecker};

/// Knobs of one planning query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RrtParams {
    /// Largest joint-space step of one extension (max-abs norm), radians.
    pub range_rad: f64,
    /// Iterations (samples) before giving up.
    pub max_iterations: usize,
    /// Seed of the sampler: the same seed gives the same path.
    pub seed: u64,
}

impl Default for RrtParams {
    fn default() -> Self {
        Self {
            range_rad: 0.6,
            max_iterations: 20_000,
            seed: 1,
        }
    }
}

/// Why planning failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("the start configuration is not free: {0:?}")]
    StartInCollision(Collision),
    #[error("the goal pose has no inverse-kinematics solution within the joint limits")]
    GoalUnreachable,
    #[error("all {goals} goal configurations are in collision (first: {first:?})")]
    AllGoalsInCollision { goals: usize, first: Collision },
    #[error(
        "no path within {iterations} iterations ({start_nodes} start-tree and {goal_nodes} goal-tree nodes)"
    )]
    BudgetExhausted {
        iterations: usize,
        start_nodes: usize,
        goal_nodes: usize,
    },
    #[error("planning cancelled after {iterations} iterations")]
    Cancelled { iterations: usize },
}

/// Blocked extensions in a row after which the larger tree gets a turn.
pub const STARVED_AFTER: usize = 16;

struct Tree {
    nodes: Vec<Joints>,
    parents: Vec<usize>,
}

const ROOT: usize = usize::MAX;

impl Tree {
    fn new() -> Self {
        Self {
            nodes: Vec::new(),
            parents: Vec::new(),
        }
    }

    fn add(&mut self, q: Joints, parent: usize) -> usize {
        self.nodes.push(q);
        self.parents.push(parent);
        self.nodes.len() - 1
    }

    fn nearest(&self, q: &Joints) -> usize {
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for (i, n) in self.nodes.iter().enumerate() {
            let d: f64 = (0..6).map(|j| (n[j] - q[j]) * (n[j] - q[j])).sum();
            if d < best_d {
                best_d = d;
                best = i;
            }
        }
        best
    }

    /// The path from the root to node `i`.
    fn path_to(&self, mut i: usize) -> Vec<Joints> {
        let mut out = vec![self.nodes[i]];
        while self.parents[i] != ROOT {
            i = self.parents[i];
            out.push(self.nodes[i]);
        }
        out.reverse();
        out
    }
}

/// The largest joint difference (rad): the planner's step norm.
pub(crate) fn max_abs(a: &Joints, b: &Joints) -> f64 {
    (0..6).map(|j| (a[j] - b[j]).abs()).fold(0.0, f64::max)
}

/// `from` moved towards `to` by at most `range` (max-abs norm).
fn steer(from: &Joints, to: &Joints, range: f64) -> Joints {
    let d = max_abs(from, to);
    if d <= range {
        return *to;
    }
    let t = range / d;
    std::array::from_fn(|j| from[j] + (to[j] - from[j]) * t)
}

#[derive(PartialEq)]
enum Extend {
    Reached(usize),
    Advanced(usize),
    Trapped,
}

fn extend(tree: &mut Tree, checker: &CollisionChecker, q: &Joints, range: f64) -> Extend {
    let near = tree.nearest(q);
    let from = tree.nodes[near];
    let new = steer(&from, q, range);
    if !checker.motion_free(&from, &new) {
        return Extend::Trapped;
    }
    let i = tree.add(new, near);
    if new == *q {
        Extend::Reached(i)
    } else {
        Extend::Advanced(i)
    }
}

fn connect(tree: &mut Tree, checker: &CollisionChecker, q: &Joints, range: f64) -> Extend {
    loop {
        match extend(tree, checker, q, range) {
            Extend::Advanced(_) => continue,
            other => return other,
        }
    }
}

/// Plans from `start` to any of `goals`. Returns the raw waypoint path,
/// start first, ending on one of the goals.
pub fn rrt_connect(
    checker: &CollisionChecker,
    start: &Joints,
    goals: &[Joints],
    params: &RrtParams,
    cancel: Option<&AtomicBool>,
) -> Result<Vec<Joints>, PlanError> {
    if let Some(c) = checker.check(start) {
        return Err(PlanError::StartInCollision(c));
    }
    if goals.is_empty() {
        return Err(PlanError::GoalUnreachable);
    }
    let mut first_goal_collision = None;
    let mut goal_tree = Tree::new();
    for g in goals {
        match checker.check(g) {
            None => {
                goal_tree.add(*g, ROOT);
            }
            Some(c) => {
                first_goal_collision.get_or_insert(c);
            }
        }
    }
    if goal_tree.nodes.is_empty() {
        return Err(PlanError::AllGoalsInCollision {
            goals: goals.len(),
            first: first_goal_collision.unwrap_or(Collision::Limits { joint: 0 }),
        });
    }
    // A flag set before the call is honoured before any search.
    if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
        return Err(PlanError::Cancelled { iterations: 0 });
    }
    let mut start_tree = Tree::new();
    start_tree.add(*start, ROOT);
    // A direct connection first: free space is common around a launch pose.
    if let Some(g) = goal_tree
        .nodes
        .iter()
        .find(|g| checker.motion_free(start, g))
    {
        return Ok(vec![*start, *g]);
    }
    let limits = checker.kinematics().limits;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut sample = || -> Joints {
        std::array::from_fn(|j| {
            let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
            limits.min_rad[j] + u * (limits.max_rad[j] - limits.min_rad[j])
        })
    };
    let mut blocked_in_a_row = 0usize;
    for iteration in 0..params.max_iterations {
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(PlanError::Cancelled {
                iterations: iteration,
            });
        }
        let start_is_smaller = start_tree.nodes.len() <= goal_tree.nodes.len();
        let a_is_start = if blocked_in_a_row >= STARVED_AFTER {
            blocked_in_a_row = 0;
            !start_is_smaller
        } else {
            start_is_smaller
        };
        let q = sample();
        let (a, b) = if a_is_start {
            (&mut start_tree, &mut goal_tree)
        } else {
            (&mut goal_tree, &mut start_tree)
        };
        let new = match extend(a, checker, &q, params.range_rad) {
            Extend::Trapped => {
                blocked_in_a_row += 1;
                None
            }
            Extend::Advanced(i) | Extend::Reached(i) => {
                blocked_in_a_row = 0;
                Some(i)
            }
        };
        if let Some(i) = new {
            let target = a.nodes[i];
            if let Extend::Reached(j) = connect(b, checker, &target, params.range_rad) {
                let (si, gj) = if a_is_start { (i, j) } else { (j, i) };
                let mut path = start_tree.path_to(si);
                let mut back = goal_tree.path_to(gj);
                back.reverse();
                // Both ends hold the meeting configuration: keep one.
                path.pop();
                path.extend(back);
                return Ok(path);
            }
        }
    }
    Err(PlanError::BudgetExhausted {
        iterations: params.max_iterations,
        start_nodes: start_tree.nodes.len(),
        goal_nodes: goal_tree.nodes.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steer_limits_the_step() {
        let a = [0.0; 6];
        let b = [1.0, -2.0, 0.5, 0.0, 0.0, 0.0];
        let s = steer(&a, &b, 0.5);
        assert!((max_abs(&a, &s) - 0.5).abs() < 1e-12);
        assert_eq!(steer(&a, &b, 5.0), b);
    }
}
