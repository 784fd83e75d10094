//! Launch planning: the paper's Algorithm 1 with the MAV's takeoff dip, and
//! the classification of the launch region (Figure 7). Pure and
//! synchronous like the planner it calls; cancellable through a flag.
//! `setup` builds and owns a search's inputs at a site; `verify` is the
//! independent second opinion on a chosen launch before it is flown;
//! `figure` and `report` turn results into the region's PNG, its JSON and
//! `plan.json` (the callers decide where files go).

mod figure;
pub mod last_look;
mod reach;
pub mod report;
mod search;
mod setup;
mod swept;
mod verify;

pub use figure::{
    CHOSEN, FigureError, RegionView, class_color, class_name, wrapped_deg, write_region_json,
    write_region_png,
};
pub use report::PlanReport;
pub use search::{
    Candidate, CandidateClass, Classified, LaunchError, LaunchPlan, LaunchProblem, PathCheck,
    PathOutcome, RejectionCounts, Search, candidates, classify, classify_region, classify_rest,
    find_launch, prune, search,
};
pub use setup::{LaunchSetup, LaunchSetupError, REST_JOINTS};
pub use swept::{TakeoffVolume, point_aabb_distance_sq};
pub use verify::{Verdict, verify_launch};
