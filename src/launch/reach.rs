//! Check 4 for a whole region at once: which valid candidates the arm
//! reaches from its start on a collision-free path.
//!
//! Neighbouring lattice poses have neighbouring launch configurations, so
//! one path serves many of them. The goal configurations of every valid
//! candidate are joined into components by straight joint motions that the
//! certified motion check passes (a roadmap, as a PRM's local planner
//! builds); a path from the start to any configuration of a component is a
//! path to all of them, the roadmap's motions appended. So RRT-Connect runs
//! once per component, towards all of its configurations together, instead
//! of once per candidate: a component it reaches is reachable, and one it
//! does not reach within the planner's budget is path-infeasible, as a
//! single candidate's failed query is. Components are planned on up to two
//! threads, each with the planner's own seed: the answer does not depend on
//! which thread plans which component.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use mavlaunch_hal::models::kinematics::Joints;

use crate::collision::CollisionChecker;
use crate::planning::{PlanError, PlannerParams, max_abs, rrt_connect};

/// Two configurations this close (largest joint difference, rad) are
/// tried for a straight motion between them. A lattice step of the launch
/// region moves a launch configuration by far less on the same IK branch;
/// configurations further apart are left to RRT-Connect.
pub const JOIN_WITHIN_RAD: f64 = 0.6;

/// Threads that plan components.
const THREADS: usize = 2;

/// Why the reachability of a region could not be decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ReachError {
    #[error("cancelled")]
    Cancelled,
}

/// For each candidate's goal configurations (`goals[i]`, possibly empty),
/// whether any of them is reachable from `start`.
pub fn reachable(
    checker: &CollisionChecker,
    start: &Joints,
    goals: &[Vec<Joints>],
    params: &PlannerParams,
    cancel: Option<&AtomicBool>,
) -> Result<Vec<bool>, ReachError> {
    reachable_on(THREADS, checker, start, goals, params, cancel)
}

/// [`reachable`] with components planned on `threads` threads.
fn reachable_on(
    threads: usize,
    checker: &CollisionChecker,
    start: &Joints,
    goals: &[Vec<Joints>],
    params: &PlannerParams,
    cancel: Option<&AtomicBool>,
) -> Result<Vec<bool>, ReachError> {
    let nodes: Vec<(usize, Joints)> = goals
        .iter()
        .enumerate()
        .flat_map(|(owner, qs)| qs.iter().map(move |q| (owner, *q)))
        .collect();
    let components = components(checker, &nodes, cancel)?;
    let found = plan_components(threads, checker, start, &nodes, &components, params, cancel)?;
    let mut out = vec![false; goals.len()];
    for (members, reached) in components.iter().zip(found) {
        if reached {
            for &n in members {
                out[nodes[n].0] = true;
            }
        }
    }
    Ok(out)
}

/// The nodes joined by certified straight motions: each component's node
/// indices, ascending; components in the order of their first node.
fn components(
    checker: &CollisionChecker,
    nodes: &[(usize, Joints)],
    cancel: Option<&AtomicBool>,
) -> Result<Vec<Vec<usize>>, ReachError> {
    let mut sets = DisjointSets::new(nodes.len());
    for a in 0..nodes.len() {
        if cancel.is_some_and(|f| f.load(Ordering::Relaxed)) {
            return Err(ReachError::Cancelled);
        }
        for b in a + 1..nodes.len() {
            let (qa, qb) = (&nodes[a].1, &nodes[b].1);
            if max_abs(qa, qb) > JOIN_WITHIN_RAD || sets.find(a) == sets.find(b) {
                continue;
            }
            // Both ends are free (check 3 found them so); the motion's
            // check certifies every configuration between.
            if checker.motion_free(qa, qb) {
                sets.union(a, b);
            }
        }
    }
    let mut by_root: Vec<Option<usize>> = vec![None; nodes.len()];
    let mut out: Vec<Vec<usize>> = Vec::new();
    for n in 0..nodes.len() {
        let root = sets.find(n);
        match by_root[root] {
            Some(c) => out[c].push(n),
            None => {
                by_root[root] = Some(out.len());
                out.push(vec![n]);
            }
        }
    }
    Ok(out)
}

/// Whether RRT-Connect reaches each component from `start`.
fn plan_components(
    threads: usize,
    checker: &CollisionChecker,
    start: &Joints,
    nodes: &[(usize, Joints)],
    components: &[Vec<usize>],
    params: &PlannerParams,
    cancel: Option<&AtomicBool>,
) -> Result<Vec<bool>, ReachError> {
    let next = AtomicUsize::new(0);
    let cancelled = AtomicBool::new(false);
    let work = || {
        let mut mine = Vec::new();
        loop {
            let c = next.fetch_add(1, Ordering::Relaxed);
            let Some(members) = components.get(c) else {
                break;
            };
            let goals: Vec<Joints> = members.iter().map(|&n| nodes[n].1).collect();
            match rrt_connect(checker, start, &goals, &params.rrt, cancel) {
                Ok(_) => mine.push((c, true)),
                Err(PlanError::Cancelled { .. }) => {
                    cancelled.store(true, Ordering::Relaxed);
                    break;
                }
                Err(_) => mine.push((c, false)),
            }
        }
        mine
    };
    let threads = threads.min(components.len()).max(1);
    let results: Vec<Vec<(usize, bool)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (1..threads).map(|_| scope.spawn(work)).collect();
        let mut all = vec![work()];
        for h in handles {
            // A planning thread that panicked is a bug: it goes on up as
            // it would have on the caller's thread, never as an answer.
            all.push(h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
        }
        all
    });
    if cancelled.load(Ordering::Relaxed) {
        return Err(ReachError::Cancelled);
    }
    let mut out = vec![false; components.len()];
    for (c, reached) in results.into_iter().flatten() {
        out[c] = reached;
    }
    Ok(out)
}

/// Union–find with path halving.
struct DisjointSets {
    parent: Vec<usize>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
        }
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        // The smaller index roots: the components' order stays that of
        // their first node whatever the order of the unions.
        if ra < rb {
            self.parent[rb] = ra;
        } else if rb < ra {
            self.parent[ra] = rb;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{self, Carrier};
    use crate::launch::{LaunchSetup, classify, find_launch};
    use crate::map::OccupancyMap;

    fn lab() -> LaunchSetup {
        let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
        let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
        let map = OccupancyMap::from_scene(&scene, mission.launch.voxel_m).unwrap();
        LaunchSetup::nominal(&Carrier::builtin(), &mission, &map, None).unwrap()
    }

    /// The winner's launch configurations, a free neighbour of one of them
    /// (joined to it by a straight motion: the same component), one that
    /// collides, and none: reachable, reachable, not, not; on one thread
    /// and on two alike.
    #[test]
    fn a_component_reached_is_reached_for_all_its_configurations() {
        let setup = lab();
        let problem = setup.problem();
        let winner = find_launch(&problem, None).unwrap();
        let (_, goals) = classify(&problem, &winner.candidate);
        assert!(!goals.is_empty());
        let end = *winner.plan.waypoints.last().unwrap();
        let mut near = end;
        near[5] += 0.05;
        assert!(setup.attached.config_free(&near));
        assert!(setup.attached.motion_free(&end, &near));
        // Folded onto the carrier: the arm's links meet.
        let folded = [0.0, 0.0, 3.1, 0.0, 0.0, 0.0];
        assert!(!setup.attached.config_free(&folded));
        let asked = vec![goals.clone(), vec![near], vec![folded], Vec::new()];
        let components = components(
            &setup.attached,
            &asked
                .iter()
                .enumerate()
                .flat_map(|(o, qs)| qs.iter().map(move |q| (o, *q)))
                .collect::<Vec<_>>(),
            None,
        )
        .unwrap();
        assert!(components.iter().any(|c| c.len() >= 2), "{components:?}");
        for threads in [1, 2] {
            let got = reachable_on(
                threads,
                &setup.attached,
                &setup.start,
                &asked,
                &setup.planner,
                None,
            )
            .unwrap();
            assert_eq!(got, vec![true, true, false, false], "{threads} threads");
        }
    }

    #[test]
    fn a_set_flag_cancels() {
        let setup = lab();
        let problem = setup.problem();
        let winner = find_launch(&problem, None).unwrap();
        let (_, goals) = classify(&problem, &winner.candidate);
        let cancel = AtomicBool::new(true);
        let got = reachable(
            &setup.attached,
            &setup.start,
            &[goals],
            &setup.planner,
            Some(&cancel),
        );
        assert_eq!(got, Err(ReachError::Cancelled));
    }

    #[test]
    fn disjoint_sets_root_at_the_smallest_index() {
        let mut s = DisjointSets::new(5);
        s.union(4, 2);
        s.union(2, 3);
        s.union(1, 0);
        assert_eq!(s.find(4), 2);
        assert_eq!(s.find(3), 2);
        assert_eq!(s.find(1), 0);
        s.union(3, 0);
        assert_eq!((0..5).map(|i| s.find(i)).collect::<Vec<_>>(), vec![0; 5]);
    }
}
