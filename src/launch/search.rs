//! Algorithm 1: the nearest launch pose around L0 that the arm reaches on a
//! collision-free path and from which the released MAV's takeoff dip is
//! collision-free; and the classification of the whole search region.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Point3, Translation3, Vector3};

use mavlaunch_hal::Pose;
use mavlaunch_hal::kinematics::Joints;
use mavlaunch_hal::takeoff::TakeoffPrediction;

use super::swept::{TakeoffVolume, point_aabb_distance_sq};
use crate::collision::CollisionChecker;
use crate::config::SearchRegion;
use crate::planning::{Plan, PlannerParams, PlanningError, plan};

/// Everything the search needs. `attached` checks the robot with the MAV
/// in the closed gripper (the launch configuration and the path there);
/// `released` is the robot with the gripper open and no MAV, which the
/// falling MAV must miss.
#[derive(Debug, Clone, Copy)]
pub struct LaunchProblem<'a> {
    pub attached: &'a CollisionChecker,
    pub released: &'a CollisionChecker,
    /// The lattice frame: L0's position, the carrier's heading, level.
    pub world_from_lattice: Pose,
    pub search: SearchRegion,
    pub voxel_m: f64,
    /// MAV yaws relative to the carrier's heading, tried in this order.
    pub yaw_candidates_rad: &'a [f64],
    pub gripper_from_mav: Pose,
    pub volume: TakeoffVolume,
    pub takeoff: &'a TakeoffPrediction,
    /// Where the arm is now: the path starts here.
    pub start: Joints,
    pub planner: &'a PlannerParams,
}

/// One candidate MAV pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Offset from L0 in voxels along the lattice axes.
    pub lattice: [i32; 3],
    pub distance_m: f64,
    pub yaw_rad: f64,
    pub world_from_mav: Pose,
}

/// What the checks made of a candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CandidateClass {
    /// Check 1: the MAV body touches an occupied or unknown voxel or the
    /// carrier.
    Blocked,
    /// Check 2: the takeoff sweep touches the map, the carrier, or the arm
    /// and open gripper in every launch configuration.
    TakeoffUnsafe,
    /// Check 3: no IK solution within the joint limits.
    Unreachable,
    /// Checks 1-3 pass.
    Valid,
    /// Check 4 (when asked): no collision-free trajectory reaches it.
    PathInfeasible,
}

/// How many candidates each check rejected.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectionCounts {
    pub blocked: usize,
    pub takeoff_unsafe: usize,
    pub unreachable: usize,
    pub path_infeasible: usize,
}

impl RejectionCounts {
    fn count(&mut self, class: CandidateClass) {
        match class {
            CandidateClass::Blocked => self.blocked += 1,
            CandidateClass::TakeoffUnsafe => self.takeoff_unsafe += 1,
            CandidateClass::Unreachable => self.unreachable += 1,
            CandidateClass::PathInfeasible => self.path_infeasible += 1,
            CandidateClass::Valid => {}
        }
    }

    pub fn total(&self) -> usize {
        self.blocked + self.takeoff_unsafe + self.unreachable + self.path_infeasible
    }
}

/// The chosen launch: pose, the arm's timed trajectory there (ξref) and
/// the predicted takeoff.
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchPlan {
    pub candidate: Candidate,
    pub plan: Plan,
    pub takeoff: TakeoffPrediction,
    pub rejected: RejectionCounts,
    /// Candidates examined, the winner included.
    pub examined: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LaunchError {
    #[error(
        "no feasible launch among {examined} candidates: {} blocked, {} takeoff-unsafe, {} unreachable, {} without a path",
        rejected.blocked, rejected.takeoff_unsafe, rejected.unreachable, rejected.path_infeasible
    )]
    NoFeasibleLaunch {
        examined: usize,
        rejected: RejectionCounts,
    },
    #[error("launch search cancelled after {examined} candidates")]
    Cancelled {
        examined: usize,
        rejected: RejectionCounts,
    },
}

/// The candidates, nearest to L0 first; ties in distance go by z, then y,
/// then x offset (each ascending), then the yaw's place in the list.
pub fn candidates(problem: &LaunchProblem<'_>) -> Vec<Candidate> {
    let v = problem.voxel_m;
    let search = problem.search;
    let reach = match search {
        SearchRegion::Box { half_extents_m } => half_extents_m,
        SearchRegion::Ball { radius_m } => Vector3::repeat(radius_m),
    };
    let inside = |p: &Vector3<f64>| match search {
        SearchRegion::Box { half_extents_m: h } => (0..3).all(|i| p[i].abs() <= h[i] + 1e-9),
        SearchRegion::Ball { radius_m } => p.norm() <= radius_m + 1e-9,
    };
    let n = reach.map(|r| (r / v + 1e-9).floor() as i32);
    let mut cells = Vec::new();
    for k in -n.z..=n.z {
        for j in -n.y..=n.y {
            for i in -n.x..=n.x {
                let offset = Vector3::new(f64::from(i), f64::from(j), f64::from(k)) * v;
                if inside(&offset) {
                    cells.push(([i, j, k], offset));
                }
            }
        }
    }
    cells.sort_by(|a, b| {
        let (da, db) = (a.1.norm_squared(), b.1.norm_squared());
        da.total_cmp(&db)
            .then(a.0[2].cmp(&b.0[2]))
            .then(a.0[1].cmp(&b.0[1]))
            .then(a.0[0].cmp(&b.0[0]))
    });
    let heading = mavlaunch_hal::math::yaw_of(&problem.world_from_lattice.rotation);
    let mut out = Vec::with_capacity(cells.len() * problem.yaw_candidates_rad.len());
    for (lattice, offset) in cells {
        let p = problem.world_from_lattice * Point3::from(offset);
        for &yaw in problem.yaw_candidates_rad {
            out.push(Candidate {
                lattice,
                distance_m: offset.norm(),
                yaw_rad: heading + yaw,
                world_from_mav: Pose::from_parts(
                    Translation3::from(p.coords),
                    mavlaunch_hal::math::rotation_z(heading + yaw),
                ),
            });
        }
    }
    out
}

/// Checks 1 and 2 against the map and the carrier, which need no arm: the
/// cheap prune before any inverse kinematics.
pub fn prune(problem: &LaunchProblem<'_>, c: &Candidate) -> Option<CandidateClass> {
    let env = problem.attached.environment();
    let body = problem.volume.body_box(&c.world_from_mav, c.yaw_rad);
    if env.box_collides(&body) || touches_carrier(problem.attached, &body) {
        return Some(CandidateClass::Blocked);
    }
    let sweep = problem.volume.outer_box(&c.world_from_mav, c.yaw_rad);
    if env.box_collides(&sweep) || touches_carrier(problem.attached, &sweep) {
        return Some(CandidateClass::TakeoffUnsafe);
    }
    None
}

fn touches_carrier(checker: &CollisionChecker, b: &crate::map::Aabb) -> bool {
    // The carrier boxes turned into the world, as their axis-aligned hulls.
    let wfb = checker.world_from_base();
    checker.carrier_boxes().iter().any(|cb| {
        let c = wfb * cb.center_in_base;
        let r = wfb.rotation.to_rotation_matrix();
        let h = r.matrix().abs() * cb.half_extents_m;
        (0..3).all(|i| c[i] - h[i] < b.max[i] && c[i] + h[i] > b.min[i])
    })
}

/// Whether the sweep misses the robot (open gripper) at `q`.
fn sweep_misses_robot(problem: &LaunchProblem<'_>, c: &Candidate, q: &Joints) -> bool {
    let sweep = problem.volume.robot_box(&c.world_from_mav, c.yaw_rad);
    problem
        .released
        .world_spheres(q)
        .iter()
        .all(|(_, center, r)| point_aabb_distance_sq(center, &sweep) > r * r)
}

/// Checks 1-3; returns the class and, when valid, the launch configurations
/// where the gripper can open (its open fingers touch nothing: the map, the
/// carrier or the arm) and whose open gripper the sweep misses (the goals
/// for check 4). A configuration where the fingers cannot open is no
/// release at all: takeoff-unsafe.
pub fn classify(problem: &LaunchProblem<'_>, c: &Candidate) -> (CandidateClass, Vec<Joints>) {
    if let Some(class) = prune(problem, c) {
        return (class, Vec::new());
    }
    let world_from_gripper = c.world_from_mav * problem.gripper_from_mav.inverse();
    let checker = problem.attached;
    let arm_from_tool = checker.world_from_arm().inverse() * world_from_gripper;
    let Ok(solutions) = checker
        .kinematics()
        .ik_tool(&arm_from_tool, Some(&problem.start))
    else {
        return (CandidateClass::Unreachable, Vec::new());
    };
    let goals: Vec<Joints> = solutions
        .into_iter()
        .filter(|q| problem.released.config_free(q) && sweep_misses_robot(problem, c, q))
        .collect();
    if goals.is_empty() {
        (CandidateClass::TakeoffUnsafe, goals)
    } else {
        (CandidateClass::Valid, goals)
    }
}

/// Algorithm 1: the first candidate, nearest first, that passes all four
/// checks.
pub fn find_launch(
    problem: &LaunchProblem<'_>,
    cancel: Option<&AtomicBool>,
) -> Result<LaunchPlan, LaunchError> {
    let mut rejected = RejectionCounts::default();
    let mut examined = 0;
    for c in candidates(problem) {
        if cancel.is_some_and(|f| f.load(Ordering::Relaxed)) {
            return Err(LaunchError::Cancelled { examined, rejected });
        }
        examined += 1;
        let (class, goals) = classify(problem, &c);
        if class != CandidateClass::Valid {
            rejected.count(class);
            continue;
        }
        match plan(
            problem.attached,
            &problem.start,
            &goals,
            problem.planner,
            cancel,
        ) {
            Ok(plan) => {
                return Ok(LaunchPlan {
                    candidate: c,
                    plan,
                    takeoff: problem.takeoff.clone(),
                    rejected,
                    examined,
                });
            }
            Err(PlanningError::Plan(crate::planning::PlanError::Cancelled { .. })) => {
                return Err(LaunchError::Cancelled { examined, rejected });
            }
            Err(_) => rejected.count(CandidateClass::PathInfeasible),
        }
    }
    Err(LaunchError::NoFeasibleLaunch { examined, rejected })
}

/// One classified candidate of the region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Classified {
    pub candidate: Candidate,
    pub class: CandidateClass,
}

/// Classifies every candidate (checks 1-3; with `paths`, check 4 on the
/// valid ones too, for the whole region at once: [`super::reach`]).
/// `progress` hears (done, total) now and then, over checks 1-3.
pub fn classify_region(
    problem: &LaunchProblem<'_>,
    paths: bool,
    cancel: Option<&AtomicBool>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<Classified>, LaunchError> {
    let all = candidates(problem);
    let total = all.len();
    let mut out = Vec::with_capacity(total);
    let mut goals = Vec::new();
    let mut rejected = RejectionCounts::default();
    for (i, c) in all.into_iter().enumerate() {
        if cancel.is_some_and(|f| f.load(Ordering::Relaxed)) {
            return Err(LaunchError::Cancelled {
                examined: i,
                rejected,
            });
        }
        let (class, valid_goals) = classify(problem, &c);
        rejected.count(class);
        out.push(Classified {
            candidate: c,
            class,
        });
        if paths {
            goals.push(valid_goals);
        }
        if i % 256 == 0 || i + 1 == total {
            progress(i + 1, total);
        }
    }
    if paths {
        let reached = super::reach::reachable(
            problem.attached,
            &problem.start,
            &goals,
            problem.planner,
            cancel,
        )
        .map_err(
            |super::reach::ReachError::Cancelled| LaunchError::Cancelled {
                examined: total,
                rejected,
            },
        )?;
        for (c, reached) in out.iter_mut().zip(reached) {
            if c.class == CandidateClass::Valid && !reached {
                c.class = CandidateClass::PathInfeasible;
            }
        }
    }
    Ok(out)
}
