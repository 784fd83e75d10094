//! The mission supervisor: the paper's Figure 6 flowchart as typed states
//! over the device traits, the MAV's custody, and the abort ladder.

pub mod abort;
pub mod abort_line;
pub mod custody;
pub mod graph;

pub use abort::{AbortCause, AbortPlan, Motion, SafeAction, Severity, abort_plan, escalate};
pub use abort_line::AbortLine;
pub use custody::Custody;
pub use graph::{StateId, mermaid};
pub mod context;
pub mod events;
pub mod fault;
pub mod motion;
pub mod poll_time;
pub mod products;
pub mod reposition;
pub mod runner;
pub mod runtime;
pub mod states;
pub mod tape;

// By its old path too: the daemon releases holds through it.
pub use motion::retract;
pub use runner::{Interrupt, Outcome, guarded, run_mission};
