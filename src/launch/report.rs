//! The launch search's results as files: `plan.json`'s parts (the chosen
//! pose, the arm's trajectory, the takeoff prediction, the counts) and the
//! region's figure, shared by `mavlaunch plan` and the supervisor's
//! PlanLaunch.

use std::path::{Path, PathBuf};

use mavlaunch_hal::Pose;
use serde_json::{Value, json};

use super::figure::{
    FigureError, RegionView, class_name, wrapped_deg, write_region_json, write_region_png,
};
use super::search::{Classified, LaunchPlan, PathCheck, RejectionCounts};
use super::setup::LaunchSetup;
use crate::map::{OccupancyMap, VoxelState};

pub use super::figure::CLASSES;

pub fn xyz(p: &Pose) -> [f64; 3] {
    let t = p.translation.vector;
    [t.x, t.y, t.z]
}

pub fn matrix(p: &Pose) -> Value {
    let m = p.to_homogeneous();
    json!(
        (0..4)
            .map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<f64>>())
            .collect::<Vec<_>>()
    )
}

pub fn counts_json(r: &RejectionCounts) -> Value {
    json!({
        "blocked": r.blocked,
        "takeoff_unsafe": r.takeoff_unsafe,
        "unreachable": r.unreachable,
        "held_collides": r.held_collides,
        "path_infeasible": r.path_infeasible,
    })
}

pub fn launch_json(l: &LaunchPlan) -> Value {
    let c = &l.candidate;
    json!({
        "xyz_m": xyz(&c.world_from_mav),
        "yaw_deg": wrapped_deg(c.yaw_rad),
        "lattice": c.lattice,
        "distance_m": c.distance_m,
        "world_from_mav": matrix(&c.world_from_mav),
        "joints_rad": l.plan.waypoints.last(),
    })
}

pub fn trajectory_json(setup: &LaunchSetup, l: &LaunchPlan) -> Value {
    let t = &l.plan.trajectory;
    json!({
        "start_rad": setup.start,
        "waypoints_rad": l.plan.waypoints,
        "waypoint_times_s": t.waypoint_times_s,
        "sample_period_s": t.dt_s,
        "rate_hz": setup.planner.rate_hz,
        "duration_s": t.duration_s,
        "positions_rad": t.positions_rad,
    })
}

pub fn takeoff_json(setup: &LaunchSetup) -> Value {
    let p = &setup.takeoff;
    let column = |f: fn(&mavlaunch_hal::models::takeoff::TakeoffSample) -> f64| {
        p.samples.iter().map(f).collect::<Vec<f64>>()
    };
    let v = &setup.volume;
    json!({
        "dip_m": p.dip_m,
        "lowest_at_s": p.lowest_at_s,
        "overshoot_m": p.overshoot_m,
        "settle_time_s": p.settle_time_s,
        "hover_z_m": p.hover_z_m,
        "samples": {
            "t_s": column(|s| s.t_s),
            "z_m": column(|s| s.z_m),
            "vz_m_s": column(|s| s.vz_m_s),
            "thrust_m_s2": column(|s| s.thrust_m_s2),
        },
        "volume": {
            "size_m": [v.size_m.x, v.size_m.y, v.size_m.z],
            "guard_margin_m": v.guard_margin_m,
            "drift_margin_m": v.drift_margin_m,
            "dip_m": v.dip_m,
        },
    })
}

pub fn region_summary(classified: &[Classified], paths: bool) -> Value {
    let mut counts = serde_json::Map::new();
    for class in CLASSES {
        let n = classified.iter().filter(|c| c.class == class).count();
        counts.insert(class_name(class).to_owned(), json!(n));
    }
    json!({
        "candidates": classified.len(),
        "paths_checked": paths,
        "counts": counts,
    })
}

/// Check 4's candidates as `plan.json` lists them, in the order the
/// search path-checked them.
pub fn path_checked_json(checked: &[PathCheck]) -> Value {
    json!(
        checked
            .iter()
            .map(|p| {
                let c = &p.candidate;
                json!({
                    "lattice": c.lattice,
                    "xyz_m": xyz(&c.world_from_mav),
                    "yaw_deg": wrapped_deg(c.yaw_rad),
                    "distance_m": c.distance_m,
                    "outcome": p.outcome.name(),
                })
            })
            .collect::<Vec<_>>()
    )
}

/// One search's results, as its files say them.
#[derive(Debug, Clone, Copy)]
pub struct PlanReport<'a> {
    /// The figure's heading.
    pub title: &'a str,
    pub setup: &'a LaunchSetup,
    pub map: &'a OccupancyMap,
    pub launch: Option<&'a LaunchPlan>,
    /// The search's counts over the candidates it examined.
    pub rejected: &'a RejectionCounts,
    pub examined: usize,
    /// The region, nearest first: the search's verdicts on the first
    /// `examined`, checks 1–3 (or the region's check 4, with `paths`) on
    /// the rest.
    pub classified: &'a [Classified],
    pub path_checked: &'a [PathCheck],
    /// Whether the candidates beyond the search were path-checked too.
    pub paths: bool,
}

impl PlanReport<'_> {
    /// `plan.json`'s document; `extra` is merged in (timings, the
    /// caller's own keys).
    pub fn plan_json(&self, extra: Value) -> Value {
        let (setup, launch) = (self.setup, self.launch);
        let mut doc = json!({
            "format": "mavlaunch-plan/1",
            "found": launch.is_some(),
            "l0_xyz_m": xyz(&setup.world_from_l0),
            "launch": launch.map(launch_json),
            "trajectory": launch.map(|l| trajectory_json(setup, l)),
            "takeoff": takeoff_json(setup),
            "rejected": counts_json(self.rejected),
            "examined": self.examined,
            "path_checked": path_checked_json(self.path_checked),
            "region": region_summary(self.classified, self.paths),
        });
        if let (Some(doc), Value::Object(extra)) = (doc.as_object_mut(), extra) {
            doc.extend(extra);
        }
        doc
    }

    /// Writes `plan.json`, `launch-region.json` and, with `figure`,
    /// `launch-region.png` into `dir`; returns their paths.
    pub fn write(
        &self,
        dir: &Path,
        extra: Value,
        figure: bool,
    ) -> Result<Vec<PathBuf>, FigureError> {
        let plan_path = dir.join("plan.json");
        let png_path = dir.join("launch-region.png");
        let region_path = dir.join("launch-region.json");
        let doc = self.plan_json(extra);
        std::fs::write(&plan_path, doc.to_string()).map_err(|source| FigureError::Io {
            path: plan_path.clone(),
            source,
        })?;
        write_region_json(&region_path, self.classified)?;
        if !figure {
            return Ok(vec![plan_path, region_path]);
        }
        let view = RegionView {
            title: self.title.to_owned(),
            world_from_lattice: self.setup.world_from_lattice,
            voxel_m: self.setup.voxel_m,
            map_voxel_m: self.map.resolution_m(),
            examined: self.examined,
        };
        let model = self.map.sensor_model();
        let occupied = self
            .map
            .iter_known()
            .filter(|(_, v)| model.classify(*v) == VoxelState::Occupied)
            .map(|(k, _)| self.map.center_of(k));
        write_region_png(
            &png_path,
            self.classified,
            &view,
            occupied,
            self.launch.map(|l| &l.candidate),
        )?;
        Ok(vec![plan_path, png_path, region_path])
    }
}
