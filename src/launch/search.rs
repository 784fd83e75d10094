//! Algorithm 1: the nearest launch pose around L0 that the arm reaches on a
//! collision-free path and from which the released MAV's takeoff dip is
//! collision-free; and the classification of the whole search region.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Point3, Translation3, Vector3};

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::Joints;
use mavlaunch_hal::models::takeoff::TakeoffPrediction;

use super::swept::{TakeoffVolume, point_aabb_distance_sq};
use crate::collision::CollisionChecker;
use crate::config::SearchRegion;
use crate::planning::{Plan, PlanError, PlannerParams, RrtSession, SessionStats, finish};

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
    /// Check 3: every launch configuration collides as it will be, with
    /// the gripper closed on the MAV (the arm, the gripper or the held
    /// MAV against the map, the carrier or the arm itself).
    HeldCollides,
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
    pub held_collides: usize,
    pub path_infeasible: usize,
}

impl RejectionCounts {
    pub fn count(&mut self, class: CandidateClass) {
        match class {
            CandidateClass::Blocked => self.blocked += 1,
            CandidateClass::TakeoffUnsafe => self.takeoff_unsafe += 1,
            CandidateClass::Unreachable => self.unreachable += 1,
            CandidateClass::HeldCollides => self.held_collides += 1,
            CandidateClass::PathInfeasible => self.path_infeasible += 1,
            CandidateClass::Valid => {}
        }
    }

    pub fn total(&self) -> usize {
        self.blocked
            + self.takeoff_unsafe
            + self.unreachable
            + self.held_collides
            + self.path_infeasible
    }
}

impl std::fmt::Display for RejectionCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} blocked, {} takeoff-unsafe, {} unreachable, {} colliding with the MAV held, {} without a path",
            self.blocked,
            self.takeoff_unsafe,
            self.unreachable,
            self.held_collides,
            self.path_infeasible
        )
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
    #[error("no feasible launch among {examined} candidates: {rejected}")]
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
    let heading = mavlaunch_hal::types::math::yaw_of(&problem.world_from_lattice.rotation);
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
                    mavlaunch_hal::types::math::rotation_z(heading + yaw),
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
/// that are free with the MAV held (the gripper closed on it, as the arm
/// will stand there), where the gripper can open (its open fingers touch
/// nothing: the map, the carrier or the arm) and whose open gripper the
/// sweep misses (the goals for check 4). A configuration where the
/// fingers cannot open is no release at all: takeoff-unsafe.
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
    // The configuration as it will be: the gripper closed on the MAV.
    let held: Vec<Joints> = solutions
        .into_iter()
        .filter(|q| checker.config_free(q))
        .collect();
    if held.is_empty() {
        return (CandidateClass::HeldCollides, Vec::new());
    }
    let goals: Vec<Joints> = held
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
    search(problem, false, cancel).found
}

/// One search: Algorithm 1's answer, what check 4 learnt on the way, and,
/// when asked to explain, the verdict on every candidate it examined.
#[derive(Debug, Clone)]
pub struct Search {
    pub found: Result<LaunchPlan, LaunchError>,
    /// With `explain`: the candidates the search examined, nearest first,
    /// each with the class it gave them (a valid one it path-checked and
    /// could not reach is [`CandidateClass::PathInfeasible`]);
    /// [`classify_rest`] adds the others.
    pub classified: Vec<Classified>,
    /// The candidates check 4 was run on, in order, and what it found.
    pub path_checked: Vec<PathCheck>,
    pub planner: SessionStats,
}

/// A candidate check 4 was run on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathCheck {
    pub candidate: Candidate,
    pub outcome: PathOutcome,
}

/// What check 4 made of a candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathOutcome {
    /// A path: the launch chosen.
    Reached,
    /// Its own query ran out of budget (or all goals collide).
    NoPath,
    /// Its goals join a region an earlier query searched without reaching.
    JoinsUnreached,
    /// The held MAV cannot back out of any of its launch configurations by
    /// one retreat step in any direction: no path ends there with a
    /// straight approach, and none is planned.
    BoxedIn,
}

impl PathOutcome {
    pub fn name(self) -> &'static str {
        match self {
            PathOutcome::Reached => "reached",
            PathOutcome::NoPath => "no_path",
            PathOutcome::JoinsUnreached => "joins_unreached_region",
            PathOutcome::BoxedIn => "boxed_in",
        }
    }
}

/// Algorithm 1, one planner session for every check 4 of the search (what
/// a failed query learnt serves the next), and with `explain` its verdict
/// on each candidate it examined, for the figure.
pub fn search(problem: &LaunchProblem<'_>, explain: bool, cancel: Option<&AtomicBool>) -> Search {
    let mut rejected = RejectionCounts::default();
    let mut examined = 0;
    let mut classified = Vec::new();
    let mut path_checked = Vec::new();
    // Made at the first valid candidate: most searches end before one.
    let mut session: Option<RrtSession<'_>> = None;
    let mut found: Option<LaunchPlan> = None;
    let mut cancelled = false;
    for c in candidates(problem) {
        if cancel.is_some_and(|f| f.load(Ordering::Relaxed)) {
            cancelled = true;
            break;
        }
        let (class, goals) = classify(problem, &c);
        examined += 1;
        let class = if class == CandidateClass::Valid {
            let outcome = check_path(problem, &mut session, &c, &goals, cancel);
            let outcome = match outcome {
                Err(Cancelled) => {
                    cancelled = true;
                    break;
                }
                Ok(Ok(plan)) => {
                    found = Some(LaunchPlan {
                        candidate: c,
                        plan,
                        takeoff: problem.takeoff.clone(),
                        rejected,
                        examined,
                    });
                    PathOutcome::Reached
                }
                Ok(Err(outcome)) => outcome,
            };
            path_checked.push(PathCheck {
                candidate: c,
                outcome,
            });
            if outcome == PathOutcome::Reached {
                CandidateClass::Valid
            } else {
                CandidateClass::PathInfeasible
            }
        } else {
            class
        };
        rejected.count(class);
        if explain {
            classified.push(Classified {
                candidate: c,
                class,
            });
        }
        if found.is_some() {
            break;
        }
    }
    let found = match (found, cancelled) {
        (Some(plan), false) => Ok(plan),
        (_, true) => Err(LaunchError::Cancelled { examined, rejected }),
        (None, false) => Err(LaunchError::NoFeasibleLaunch { examined, rejected }),
    };
    Search {
        found,
        classified,
        path_checked,
        planner: session.map(|s| s.stats()).unwrap_or_default(),
    }
}

/// Appends to `classified` (a search's verdicts on the candidates it
/// examined, nearest first) the region's other candidates, classified by
/// checks 1–3 only: the whole region for the figure, the search's own
/// story untouched.
pub fn classify_rest(problem: &LaunchProblem<'_>, classified: &mut Vec<Classified>) {
    let done = classified.len();
    classified.extend(
        candidates(problem)
            .into_iter()
            .skip(done)
            .map(|c| Classified {
                class: classify(problem, &c).0,
                candidate: c,
            }),
    );
}

/// The search was cancelled.
struct Cancelled;

/// How far one step of a retreat moves the tool, and how many steps.
const RETREAT_STEP_M: f64 = 0.05;
const RETREAT_STEPS: usize = 6;

/// The retreats from launch configuration `goal`: the tool, holding the
/// MAV level, moved in steps of [`RETREAT_STEP_M`] along each world axis
/// (back along the lattice's axes and up and down), each step's joints the
/// IK solution nearest the last on its branch, as far as every straight
/// motion between them is free (certified) and stays on the branch. Chains
/// start at `goal`; one that cannot take a first step is left out.
fn retreats(problem: &LaunchProblem<'_>, candidate: &Candidate, goal: &Joints) -> Vec<Vec<Joints>> {
    let axes = [
        Vector3::x(),
        -Vector3::x(),
        Vector3::y(),
        -Vector3::y(),
        Vector3::z(),
        -Vector3::z(),
    ];
    axes.iter()
        .filter_map(|axis| {
            let mut chain = vec![*goal];
            for k in 1..=RETREAT_STEPS {
                let Some(&last) = chain.last() else { break };
                match retreat_step(
                    problem,
                    candidate,
                    &last,
                    &(axis * (RETREAT_STEP_M * k as f64)),
                ) {
                    Some(q) => chain.push(q),
                    None => break,
                }
            }
            (chain.len() > 1).then_some(chain)
        })
        .collect()
}

/// The launch configuration `from`'s tool moved by `shift_m` (world) from
/// the candidate's pose, on `from`'s branch, when the straight motion
/// there is free.
fn retreat_step(
    problem: &LaunchProblem<'_>,
    candidate: &Candidate,
    from: &Joints,
    shift_m: &Vector3<f64>,
) -> Option<Joints> {
    let checker = problem.attached;
    let world_from_gripper = candidate.world_from_mav * problem.gripper_from_mav.inverse();
    let target =
        checker.world_from_arm().inverse() * (Translation3::from(*shift_m) * world_from_gripper);
    let q = checker
        .kinematics()
        .ik_tool(&target, Some(from))
        .ok()?
        .first()
        .copied()?;
    (crate::planning::max_abs(from, &q) <= BRANCH_STEP_RAD && checker.motion_free(from, &q))
        .then_some(q)
}

/// Whether the held MAV at `goal` cannot back out one retreat step in any
/// of the 26 directions of a cube's faces, edges and corners: every way
/// out of the launch pose is closed within [`RETREAT_STEP_M`], so no path
/// can end there with a straight approach. (Only asked when the six axes,
/// [`retreats`], gave nothing.)
fn boxed_in(problem: &LaunchProblem<'_>, candidate: &Candidate, goal: &Joints) -> bool {
    // The 20 edge and corner directions (the six faces were tried).
    let diagonals = (0..27).map(|i| {
        Vector3::new(
            f64::from(i % 3) - 1.0,
            f64::from(i / 3 % 3) - 1.0,
            f64::from(i / 9) - 1.0,
        )
    });
    !diagonals.filter(|d| d.norm_squared() > 1.5).any(|d| {
        retreat_step(problem, candidate, goal, &(d.normalize() * RETREAT_STEP_M)).is_some()
    })
}

/// A retreat step that moves a joint further than this left the IK branch
/// (or met a singularity): the chain ends there.
const BRANCH_STEP_RAD: f64 = 0.5;

/// Check 4 on one valid candidate's goals, in the search's one planner
/// session (made at the first call).
fn check_path<'a>(
    problem: &LaunchProblem<'a>,
    session: &mut Option<RrtSession<'a>>,
    candidate: &Candidate,
    goals: &[Joints],
    cancel: Option<&AtomicBool>,
) -> Result<Result<Plan, PathOutcome>, Cancelled> {
    let session = match session {
        Some(s) => s,
        None => match RrtSession::new(problem.attached, &problem.start, problem.planner.rrt) {
            Ok(s) => session.insert(s),
            // The setup refuses a colliding start; a session that cannot
            // start reaches nothing.
            Err(_) => return Ok(Err(PathOutcome::NoPath)),
        },
    };
    let mut approaches = Vec::new();
    let mut open = Vec::with_capacity(goals.len());
    for g in goals {
        let chains = retreats(problem, candidate, g);
        if chains.is_empty() && boxed_in(problem, candidate, g) {
            continue;
        }
        approaches.extend(chains);
        open.push(*g);
    }
    if open.is_empty() {
        return Ok(Err(PathOutcome::BoxedIn));
    }
    match session.plan_with(&open, &approaches, cancel) {
        Ok(raw) => {
            Ok(finish(problem.attached, &raw, problem.planner).map_err(|_| PathOutcome::NoPath))
        }
        Err(PlanError::Cancelled { .. }) => Err(Cancelled),
        Err(PlanError::KnownUnreachable { .. }) => Ok(Err(PathOutcome::JoinsUnreached)),
        Err(_) => Ok(Err(PathOutcome::NoPath)),
    }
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
