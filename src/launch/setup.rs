//! Everything Algorithm 1 needs at a mission's site, built once from the
//! carrier, the mission and the map of the launch region, and owned in one
//! place: the two collision checkers (MAV in the closed gripper; gripper
//! open, MAV gone), the takeoff prediction and its swept volume, the lattice
//! frame around L0 and the planner's parameters. [`LaunchSetup::problem`]
//! lends them out as a [`LaunchProblem`].

use std::f64::consts::FRAC_PI_2;

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::Joints;
use mavlaunch_hal::models::takeoff::{
    TakeoffError, TakeoffParams, TakeoffPrediction, predict_takeoff,
};

use super::search::LaunchProblem;
use super::swept::TakeoffVolume;
use crate::collision::{Collision, CollisionChecker};
use crate::config::SearchRegion;
use crate::map::OccupancyMap;
use crate::planning::{PlannerParams, RrtParams};
use crate::site::{DockPlate, MapCoverage, Site, SiteError, Tool};

/// The arm's rest configuration, in radians: shoulder lifted (−2.0),
/// elbow folded back over it (2.0), wrist 1 at −90° and wrist 2 at −90°, so
/// the gripper hangs close above the base, pointing down, inside the
/// carrier's footprint. It is where the arm starts a launch unless told
/// otherwise, and it is collision-free in the lab mock-up (a test keeps it
/// so).
pub const REST_JOINTS: Joints = [0.0, -2.0, 2.0, -FRAC_PI_2, -FRAC_PI_2, 0.0];

/// Why there is no launch setup.
#[derive(Debug, thiserror::Error)]
pub enum LaunchSetupError {
    /// The map, planning region or robot model does not make a checker.
    #[error("setting up the site: {0}")]
    Site(#[from] SiteError),
    /// The carrier's takeoff model gives no prediction.
    #[error("predicting the takeoff: {0}")]
    Takeoff(#[from] TakeoffError),
    /// The arm's start configuration collides (with the map, the carrier or
    /// itself) or leaves its limits: no path can start there.
    #[error("the arm's start configuration {start_rad:?} is not collision-free: {collision:?}")]
    StartInCollision {
        start_rad: Joints,
        collision: Collision,
    },
}

/// The launch search's inputs at one site, owned.
#[derive(Debug, Clone)]
pub struct LaunchSetup {
    /// The robot with the MAV in the closed gripper.
    pub attached: CollisionChecker,
    /// The robot with the gripper open and no MAV.
    pub released: CollisionChecker,
    /// The nominal launch pose L0 (world frame).
    pub world_from_l0: Pose,
    /// L0's position, the carrier's heading, level.
    pub world_from_lattice: Pose,
    pub search: SearchRegion,
    /// The lattice step (the mission's `launch.voxel_m`).
    pub voxel_m: f64,
    /// MAV yaws relative to the carrier's heading, in the mission's order.
    pub yaw_candidates_rad: Vec<f64>,
    pub gripper_from_mav: Pose,
    /// The carrier's takeoff parameters as the prediction used them (the
    /// thrust delay zeroed: the release is timed to the thrust).
    pub takeoff_params: TakeoffParams,
    pub takeoff: TakeoffPrediction,
    pub volume: TakeoffVolume,
    /// Where the arm starts.
    pub start: Joints,
    pub planner: PlannerParams,
}

impl LaunchSetup {
    /// Builds the setup at `site` in `map` (whose coverage decides what
    /// unknown space means there), the arm starting at `start`
    /// ([`REST_JOINTS`] when `None`).
    ///
    /// # Errors
    /// The map and region give no environment, the robot model is too big,
    /// the takeoff model gives no prediction, or the start collides.
    pub fn new(
        site: &Site,
        map: &OccupancyMap,
        coverage: MapCoverage,
        start: Option<Joints>,
    ) -> Result<Self, LaunchSetupError> {
        Self::in_environment(site, site.environment(map, coverage)?, start)
    }

    /// [`LaunchSetup::new`] in an environment already built from the map
    /// at this site ([`Site::environment`]), which a caller that builds
    /// other checkers there too builds once.
    ///
    /// # Errors
    /// As [`LaunchSetup::new`].
    pub fn in_environment(
        site: &Site,
        env: crate::collision::Environment,
        start: Option<Joints>,
    ) -> Result<Self, LaunchSetupError> {
        let (carrier, mission) = (site.carrier(), site.mission());
        let attached = site.checker(env.clone(), Tool::ClosedWithMav, DockPlate::Included)?;
        let released = site.checker(env, Tool::OpenEmpty, DockPlate::Included)?;

        let start = start.unwrap_or(REST_JOINTS);
        if let Some(collision) = attached.check(&start) {
            return Err(LaunchSetupError::StartInCollision {
                start_rad: start,
                collision,
            });
        }

        // The release is timed to the thrust: the gripper opens once the
        // takeoff command's thrust delay has passed, so the MAV falls only
        // while its thrust rises from zero (see ARCHITECTURE.md, Decisions).
        let takeoff_params = TakeoffParams {
            thrust_delay_secs: 0.0,
            ..carrier.mav.takeoff_params()
        };
        let takeoff = predict_takeoff(&takeoff_params)?;
        let volume = TakeoffVolume {
            size_m: carrier.mav.size_m,
            guard_margin_m: carrier.mav.guard_margin_m,
            drift_margin_m: takeoff_params.drift_margin_m,
            dip_m: takeoff.dip_m,
        };
        let planner = PlannerParams {
            rrt: RrtParams {
                max_iterations: mission.planning.planning_iterations,
                ..RrtParams::default()
            },
            max_velocity_rad_s: carrier.arm.max_velocity_rad_s,
            max_acceleration_rad_s2: carrier.arm.max_acceleration_rad_s2,
            ..PlannerParams::default()
        };
        Ok(Self {
            attached,
            released,
            world_from_l0: site.world_from_l0(),
            world_from_lattice: site.world_from_lattice(),
            search: mission.launch.search,
            voxel_m: mission.launch.voxel_m,
            yaw_candidates_rad: mission.launch.yaw_candidates_rad.clone(),
            gripper_from_mav: carrier.mav.gripper_from_mav,
            takeoff_params,
            takeoff,
            volume,
            start,
            planner,
        })
    }

    /// [`LaunchSetup::new`] at the mission's nominal site, in a map of the
    /// whole site (a scene, a `.bt` map): what offline planning uses.
    pub fn nominal(
        carrier: &crate::config::Carrier,
        mission: &crate::config::Mission,
        map: &OccupancyMap,
        start: Option<Joints>,
    ) -> Result<Self, LaunchSetupError> {
        let site = Site::nominal(
            std::sync::Arc::new(carrier.clone()),
            std::sync::Arc::new(mission.clone()),
        );
        Self::new(&site, map, MapCoverage::Whole, start)
    }

    /// The problem for [`super::find_launch`] and [`super::classify_region`].
    pub fn problem(&self) -> LaunchProblem<'_> {
        LaunchProblem {
            attached: &self.attached,
            released: &self.released,
            world_from_lattice: self.world_from_lattice,
            search: self.search,
            voxel_m: self.voxel_m,
            yaw_candidates_rad: &self.yaw_candidates_rad,
            gripper_from_mav: self.gripper_from_mav,
            volume: self.volume,
            takeoff: &self.takeoff,
            start: self.start,
            planner: &self.planner,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    fn lab() -> (Site, crate::config::Mission, OccupancyMap) {
        let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
        let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
        let map = OccupancyMap::from_scene(&scene, mission.launch.voxel_m).unwrap();
        let site = Site::nominal(
            std::sync::Arc::new(crate::config::Carrier::builtin()),
            std::sync::Arc::new(mission.clone()),
        );
        (site, mission, map)
    }

    #[test]
    fn the_lab_setup_has_its_frames_tools_and_takeoff() {
        let (site, mission, map) = lab();
        let s = LaunchSetup::new(&site, &map, MapCoverage::Whole, None).unwrap();
        assert_eq!(s.start, REST_JOINTS);
        // L0 at (2.65, 0, 0.5); the lattice shares its position, level.
        let l0 = s.world_from_lattice.translation.vector;
        assert!((l0 - nalgebra::Vector3::new(2.65, 0.0, 0.5)).norm() < 1e-12);
        assert_eq!(
            s.world_from_lattice.translation,
            s.world_from_l0.translation
        );
        let (roll, pitch, _) = s.world_from_lattice.rotation.euler_angles();
        assert_eq!((roll, pitch), (0.0, 0.0));
        // The attached checker carries the MAV, the released one does not.
        use crate::collision::Part;
        assert!(s.attached.bodies().iter().any(|b| b.part == Part::Mav));
        assert!(!s.released.bodies().iter().any(|b| b.part == Part::Mav));
        assert!(s.takeoff.dip_m > 0.0);
        assert_eq!(s.volume.dip_m, s.takeoff.dip_m);
        assert_eq!(
            s.planner.rrt.max_iterations,
            mission.planning.planning_iterations
        );
        let p = s.problem();
        assert_eq!(p.yaw_candidates_rad, &mission.launch.yaw_candidates_rad[..]);
        assert_eq!(p.start, REST_JOINTS);
    }

    #[test]
    fn the_rest_configuration_is_free_in_the_lab() {
        let (site, _, map) = lab();
        let s = LaunchSetup::new(&site, &map, MapCoverage::Whole, None).unwrap();
        assert_eq!(s.attached.check(&REST_JOINTS), None);
        assert_eq!(s.released.check(&REST_JOINTS), None);
    }

    #[test]
    fn a_colliding_start_is_a_typed_error() {
        let (site, _, map) = lab();
        // The elbow far outside its joint limits (±360°).
        let start = [0.0, -2.0, 9.0, 0.0, 0.0, 0.0];
        match LaunchSetup::new(&site, &map, MapCoverage::Whole, Some(start)) {
            Err(LaunchSetupError::StartInCollision { start_rad, .. }) => {
                assert_eq!(start_rad, start);
            }
            other => panic!("expected a start in collision, got {other:?}"),
        }
    }
}
