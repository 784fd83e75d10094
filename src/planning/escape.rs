//! Planning from a configuration that is already in contact: an arm that
//! stopped where the model says it touches something (the open fingers
//! beside the closed ones' pair, the fingers round the dock plate after a
//! grasp) may keep touching only what it already touches, and only until
//! it leaves that contact. The escape is a straight joint move towards
//! one of the given configurations, checked state by state: every state
//! before the first free one may hold only the start's contacts; from the
//! first free state on, the path is planned and checked as usual.

use std::sync::atomic::AtomicBool;

use mavlaunch_hal::models::kinematics::Joints;

use super::{Plan, PlannerParams, PlanningError, plan, time_parameterize};
use crate::collision::{Collision, CollisionChecker};

/// Why no path leaves the start's contact.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EscapeError {
    #[error(
        "the start is in contact ({contacts:?}) and no straight move towards {tried} configurations leaves it without touching something new"
    )]
    NoEscape {
        contacts: Vec<Collision>,
        tried: usize,
    },
    #[error("a joint is outside its limits: {0:?}")]
    Limits(Collision),
    #[error(transparent)]
    Planning(#[from] PlanningError),
}

/// Plans from `start` to any of `goals`. A free start plans as
/// [`plan`] does; one in contact first escapes along a straight move
/// towards the first of `towards` (then of `goals`) that leaves the
/// contact touching nothing new, and plans on from there.
pub fn plan_from_contact(
    checker: &CollisionChecker,
    start: &Joints,
    goals: &[Joints],
    towards: &[Joints],
    params: &PlannerParams,
    cancel: Option<&AtomicBool>,
) -> Result<Plan, EscapeError> {
    let contacts = checker.collisions(start);
    if contacts.is_empty() {
        return Ok(plan(checker, start, goals, params, cancel)?);
    }
    if let Some(c) = contacts
        .iter()
        .find(|c| matches!(c, Collision::Limits { .. }))
    {
        return Err(EscapeError::Limits(*c));
    }
    let tried = towards.len() + goals.len();
    for target in towards.iter().chain(goals) {
        let Some(free) = escape_point(checker, start, target, &contacts) else {
            continue;
        };
        let Ok(rest) = plan(checker, &free, goals, params, cancel) else {
            continue;
        };
        let mut waypoints = Vec::with_capacity(rest.waypoints.len() + 1);
        waypoints.push(*start);
        waypoints.extend(rest.waypoints);
        let trajectory = time_parameterize(
            &waypoints,
            &params.max_velocity_rad_s,
            &params.max_acceleration_rad_s2,
            params.rate_hz,
        )
        .map_err(PlanningError::from)?;
        return Ok(Plan {
            raw_waypoints: rest.raw_waypoints + 1,
            waypoints,
            trajectory,
        });
    }
    Err(EscapeError::NoEscape { contacts, tried })
}

/// The first free state on the straight move from `start` to `target`,
/// when every state before it holds only `contacts`.
fn escape_point(
    checker: &CollisionChecker,
    start: &Joints,
    target: &Joints,
    contacts: &[Collision],
) -> Option<Joints> {
    // States no point of the robot moves more than half a voxel between.
    let lever = checker.lever_arms_m();
    let travel_m: f64 = (0..6)
        .map(|j| (target[j] - start[j]).abs() * lever[j])
        .sum();
    let step_m = checker.environment().voxel_m() / 2.0;
    if !travel_m.is_finite() || travel_m / step_m > 1e6 {
        return None;
    }
    let n = ((travel_m / step_m).ceil() as usize).max(1);
    for i in 1..=n {
        let t = i as f64 / n as f64;
        let q: Joints = std::array::from_fn(|j| start[j] + t * (target[j] - start[j]));
        let now = checker.collisions(&q);
        if now.is_empty() {
            return Some(q);
        }
        if !now.iter().all(|c| contacts.contains(c)) {
            return None;
        }
    }
    None
}
