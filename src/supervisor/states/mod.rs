//! The flowchart's states, one file each. Each is a type holding what it
//! was handed; its `run` returns only the successors the flowchart allows
//! (the [`flowchart!`] declaration below), so an illegal transition does
//! not compile. The arm's motions the states share live in
//! [`super::motion`].

mod confirm_hover;
mod execute_launch;
mod init;
mod navigate;
mod pick_up;
mod plan_launch;
mod reconstruct;
mod release;
mod reposition;
mod scout;

pub use confirm_hover::{ConfirmHover, HoverReport};
pub use execute_launch::{ExecuteLaunch, LastLookRecord};
pub use init::Init;
pub use navigate::Navigate;
pub use pick_up::PickUp;
pub use plan_launch::{LaunchChoice, PlanLaunch};
pub use reconstruct::{MappingReport, Reconstruct};
pub use release::Release;
pub use reposition::{Reposition, RepositionRecord};
pub use scout::Scout;

use super::context::{Ctx, Fault};
use super::graph::{StateId, flowchart};
// By its old path too: the daemon asks through it whether the arm is at rest.
pub use super::motion::at_joints;

flowchart! {
    Init -> InitNext { Navigate }
    Navigate -> NavigateNext { Reconstruct }
    Reconstruct -> ReconstructNext { PlanLaunch }
    PlanLaunch -> PlanLaunchNext { PickUp, Reposition, Aborted }
    Reposition -> RepositionNext { Reconstruct, Aborted }
    PickUp -> PickUpNext { ExecuteLaunch }
    ExecuteLaunch -> ExecuteLaunchNext { Release }
    Release -> ReleaseNext { ConfirmHover }
    ConfirmHover -> ConfirmHoverNext { Scout }
    Scout -> ScoutNext { Done }
}

/// A state with what it holds: the supervisor's position in the flowchart.
#[derive(Debug)]
pub enum Stage {
    Init(Init),
    Navigate(Navigate),
    Reconstruct(Reconstruct),
    PlanLaunch(PlanLaunch),
    Reposition(Reposition),
    PickUp(PickUp),
    ExecuteLaunch(ExecuteLaunch),
    Release(Release),
    ConfirmHover(ConfirmHover),
    Scout(Scout),
    Done(Done),
    Aborted(Aborted),
}

impl Stage {
    pub fn id(&self) -> StateId {
        match self {
            Stage::Init(_) => StateId::Init,
            Stage::Navigate(_) => StateId::Navigate,
            Stage::Reconstruct(_) => StateId::Reconstruct,
            Stage::PlanLaunch(_) => StateId::PlanLaunch,
            Stage::Reposition(_) => StateId::Reposition,
            Stage::PickUp(_) => StateId::PickUp,
            Stage::ExecuteLaunch(_) => StateId::ExecuteLaunch,
            Stage::Release(_) => StateId::Release,
            Stage::ConfirmHover(_) => StateId::ConfirmHover,
            Stage::Scout(_) => StateId::Scout,
            Stage::Done(_) => StateId::Done,
            Stage::Aborted(_) => StateId::Aborted,
        }
    }

    /// Runs a non-terminal state to its successor; a terminal one is
    /// returned as it is.
    pub async fn step(self, ctx: &mut Ctx) -> Result<Stage, Fault> {
        Ok(match self {
            Stage::Init(s) => s.run(ctx).await?.into(),
            Stage::Navigate(s) => s.run(ctx).await?.into(),
            Stage::Reconstruct(s) => s.run(ctx).await?.into(),
            Stage::PlanLaunch(s) => s.run(ctx).await?.into(),
            Stage::Reposition(s) => s.run(ctx).await?.into(),
            Stage::PickUp(s) => s.run(ctx).await?.into(),
            Stage::ExecuteLaunch(s) => s.run(ctx).await?.into(),
            Stage::Release(s) => s.run(ctx).await?.into(),
            Stage::ConfirmHover(s) => s.run(ctx).await?.into(),
            Stage::Scout(s) => s.run(ctx).await?.into(),
            terminal @ (Stage::Done(_) | Stage::Aborted(_)) => terminal,
        })
    }
}

/// The mission completed.
#[derive(Debug)]
pub struct Done {
    pub hover: Option<HoverReport>,
    pub video: Option<mavlaunch_hal::device::VideoStats>,
    pub launch: Option<LaunchChoice>,
    /// Why the carrier must hold although the mission completed (the arm
    /// could not come back to rest), if it must.
    pub hold: Option<String>,
}

/// The mission stopped; the abort ladder has run or runs next.
#[derive(Debug)]
pub struct Aborted {
    pub fault: Fault,
}
