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

use mavlaunch_hal::models::kinematics::Joints;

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
    /// Every free goal joins, by a certified straight motion, a region an
    /// earlier query of the same [`RrtSession`] grew its goal tree in and
    /// did not reach from the start within its budget: the same verdict.
    #[error(
        "all {goals} goal configurations join a region an earlier query searched without reaching it"
    )]
    KnownUnreachable { goals: usize },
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
    RrtSession::new(checker, start, *params)?.plan(goals, cancel)
}

/// RRT-Connect queries from one start to one goal set after another (the
/// launch search's check 4, candidate after candidate), keeping what each
/// query learnt for the next:
/// - the start tree: every configuration it holds is reached from the
///   start by certified motions, so a later query starts from all of
///   them instead of growing the same tree again;
/// - the goal trees of the queries that failed: each is a region of
///   configurations joined by certified motions that the start tree did
///   not reach within a whole budget. A later goal that joins one of them
///   by a certified straight motion gets that region's verdict at the
///   cost of one motion check, as the components of
///   `launch::reach` share theirs.
///
/// The first query of a session is exactly [`rrt_connect`]'s.
pub struct RrtSession<'a> {
    checker: &'a CollisionChecker,
    start: Joints,
    start_tree: Tree,
    failed: Vec<Tree>,
    params: RrtParams,
    queries: u64,
    known_unreachable: u64,
}

/// What a session's queries did, for the record.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SessionStats {
    pub queries: u64,
    /// Queries answered by a region a failed query had searched.
    pub known_unreachable: u64,
    pub start_tree_nodes: usize,
    pub failed_regions: usize,
}

impl<'a> RrtSession<'a> {
    /// A session from `start`, which must be free.
    pub fn new(
        checker: &'a CollisionChecker,
        start: &Joints,
        params: RrtParams,
    ) -> Result<Self, PlanError> {
        if let Some(c) = checker.check(start) {
            return Err(PlanError::StartInCollision(c));
        }
        let mut start_tree = Tree::new();
        start_tree.add(*start, ROOT);
        Ok(Self {
            checker,
            start: *start,
            start_tree,
            failed: Vec::new(),
            params,
            queries: 0,
            known_unreachable: 0,
        })
    }

    pub fn stats(&self) -> SessionStats {
        SessionStats {
            queries: self.queries,
            known_unreachable: self.known_unreachable,
            start_tree_nodes: self.start_tree.nodes.len(),
            failed_regions: self.failed.len(),
        }
    }

    /// Whether `g` joins a region a failed query searched: its nearest
    /// configuration there within one extension step, by a certified
    /// straight motion.
    fn in_failed_region(&self, g: &Joints) -> bool {
        self.failed.iter().any(|tree| {
            let near = tree.nodes[tree.nearest(g)];
            max_abs(&near, g) <= self.params.range_rad && self.checker.motion_free(&near, g)
        })
    }

    /// Plans from the start to any of `goals`: the raw waypoint path,
    /// start first, ending on one of the goals.
    pub fn plan(
        &mut self,
        goals: &[Joints],
        cancel: Option<&AtomicBool>,
    ) -> Result<Vec<Joints>, PlanError> {
        self.plan_with(goals, &[], cancel)
    }

    /// [`RrtSession::plan`] with the goal tree seeded by `approaches`: each
    /// a chain of configurations that starts on one of `goals` and leads
    /// away from it, every motion between neighbours in the chain
    /// certified free by the caller (a retreat of the tool out of a
    /// pocket, say). A goal deep in a narrow passage then starts with a
    /// tree that already leads out of it.
    pub fn plan_with(
        &mut self,
        goals: &[Joints],
        approaches: &[Vec<Joints>],
        cancel: Option<&AtomicBool>,
    ) -> Result<Vec<Joints>, PlanError> {
        let checker = self.checker;
        if goals.is_empty() {
            return Err(PlanError::GoalUnreachable);
        }
        let query = self.queries;
        self.queries += 1;
        let mut first_goal_collision = None;
        let mut free = Vec::with_capacity(goals.len());
        for g in goals {
            match checker.check(g) {
                None => free.push(*g),
                Some(c) => {
                    first_goal_collision.get_or_insert(c);
                }
            }
        }
        if free.is_empty() {
            return Err(PlanError::AllGoalsInCollision {
                goals: goals.len(),
                first: first_goal_collision.unwrap_or(Collision::Limits { joint: 0 }),
            });
        }
        // A flag set before the call is honoured before any search.
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(PlanError::Cancelled { iterations: 0 });
        }
        let open: Vec<Joints> = free
            .iter()
            .copied()
            .filter(|g| !self.in_failed_region(g))
            .collect();
        if open.is_empty() {
            self.known_unreachable += 1;
            return Err(PlanError::KnownUnreachable { goals: free.len() });
        }
        let mut goal_tree = Tree::new();
        for g in &open {
            goal_tree.add(*g, ROOT);
        }
        for chain in approaches {
            let Some(root) = chain
                .first()
                .and_then(|first| open.iter().position(|g| g == first))
            else {
                continue;
            };
            let mut parent = root;
            for q in &chain[1..] {
                parent = goal_tree.add(*q, parent);
            }
        }
        // A direct connection first: free space is common around a launch
        // pose. From the start itself, then (in a later query) from the
        // start tree's configuration nearest each goal.
        if let Some(g) = open.iter().find(|g| checker.motion_free(&self.start, g)) {
            return Ok(vec![self.start, *g]);
        }
        if self.start_tree.nodes.len() > 1 {
            for g in &open {
                let near = self.start_tree.nearest(g);
                if checker.motion_free(&self.start_tree.nodes[near], g) {
                    let mut path = self.start_tree.path_to(near);
                    path.push(*g);
                    return Ok(path);
                }
            }
        }
        let limits = checker.kinematics().limits;
        let mut rng = ChaCha8Rng::seed_from_u64(self.params.seed);
        // The first query draws the plain planner's samples; each later one
        // a stream of its own.
        if query > 0 {
            rng.set_stream(query);
        }
        let mut sample = || -> Joints {
            std::array::from_fn(|j| {
                let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                limits.min_rad[j] + u * (limits.max_rad[j] - limits.min_rad[j])
            })
        };
        let start_tree = &mut self.start_tree;
        let range = self.params.range_rad;
        let mut blocked_in_a_row = 0usize;
        for iteration in 0..self.params.max_iterations {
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
                (&mut *start_tree, &mut goal_tree)
            } else {
                (&mut goal_tree, &mut *start_tree)
            };
            let new = match extend(a, checker, &q, range) {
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
                if let Extend::Reached(j) = connect(b, checker, &target, range) {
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
        let err = PlanError::BudgetExhausted {
            iterations: self.params.max_iterations,
            start_nodes: start_tree.nodes.len(),
            goal_nodes: goal_tree.nodes.len(),
        };
        self.failed.push(goal_tree);
        Err(err)
    }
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
