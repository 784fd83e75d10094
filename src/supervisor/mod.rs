//! The mission supervisor: the paper's Figure 6 flowchart as typed states
//! over the device traits, the MAV's custody, and the abort ladder.

pub mod abort;
pub mod custody;
pub mod graph;

pub use abort::{
    AbortCause, AbortPlan, Motion, OnAbortGripped, SafeAction, Severity, abort_plan, escalate,
};
pub use custody::Custody;
pub use graph::{StateId, mermaid};
pub mod context;
pub mod events;
pub mod motion;
pub mod runner;
pub mod states;

pub use runner::{Interrupt, Outcome, guarded, run_mission};
