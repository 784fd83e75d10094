//! What a mission produces besides its record: the map, the launch plan
//! with its classified region, and the scout video. States hand them to a
//! [`ProductSink`] the moment they exist (so a mission that aborts later
//! still leaves them); whoever started the run decides where they go
//! (`crate::run_folder::RunFolder` writes the run folder). States never
//! write files themselves.

use std::sync::Arc;

use mavlaunch_hal::device::VideoSink;

use crate::launch::{Classified, LaunchPlan, LaunchSetup, PathCheck, PlanReport, RejectionCounts};
use crate::map::OccupancyMap;

/// The launch search's result and what explains it.
#[derive(Debug, Clone)]
pub struct LaunchProducts {
    /// What the figure's title says.
    pub title: String,
    pub setup: LaunchSetup,
    pub map: Arc<OccupancyMap>,
    /// The launch found, if any.
    pub plan: Option<LaunchPlan>,
    /// The search's counts over the candidates it examined.
    pub rejected: RejectionCounts,
    pub examined: usize,
    /// The lattice candidates of the region, nearest first: the search's
    /// verdicts on the examined ones; checks 1–3 on the rest once
    /// [`LaunchProducts::classify_rest`] has run.
    pub classified: Vec<Classified>,
    /// The candidates check 4 was run on, and what it found.
    pub path_checked: Vec<PathCheck>,
    /// More for `plan.json` (the mission's and carrier's names).
    pub extra: serde_json::Value,
}

impl LaunchProducts {
    /// The region's candidates beyond those the search examined,
    /// classified by checks 1–3 (for the figure; the run folder's writer
    /// does it, off the mission's way).
    pub fn classify_rest(&mut self) {
        crate::launch::classify_rest(&self.setup.problem(), &mut self.classified);
    }

    /// What the run folder writes of it.
    pub fn report(&self) -> PlanReport<'_> {
        PlanReport {
            title: &self.title,
            setup: &self.setup,
            map: &self.map,
            launch: self.plan.as_ref(),
            rejected: &self.rejected,
            examined: self.examined,
            classified: &self.classified,
            path_checked: &self.path_checked,
            paths: false,
        }
    }
}

/// One product.
#[derive(Debug, Clone)]
pub enum Product {
    /// The map of the launch region, as the launch was planned in it.
    Map(Arc<OccupancyMap>),
    Launch(Box<LaunchProducts>),
}

/// Where products go.
pub trait ProductSink: Send {
    /// Takes a product; never blocks on I/O (a writer does that elsewhere)
    /// and never fails the mission: a product that cannot be kept is
    /// logged by the sink.
    fn put(&mut self, product: Product);

    /// Where the MAV's video goes, if this run keeps it.
    fn video(&mut self) -> Option<VideoSink>;

    /// Whether products are kept at all: what only explains the run (the
    /// classified region behind the figure) is not computed otherwise.
    fn keeps(&self) -> bool {
        true
    }
}

/// Keeps nothing (tests, benches).
#[derive(Debug, Default, Clone, Copy)]
pub struct Discard;

impl ProductSink for Discard {
    fn put(&mut self, _product: Product) {}

    fn video(&mut self) -> Option<VideoSink> {
        None
    }

    fn keeps(&self) -> bool {
        false
    }
}
