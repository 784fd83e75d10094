//! The carrier at one site: where its base really stands, and what every
//! plan made there derives from it: the arm's and L0's frames, the launch
//! search region, where unknown space is an obstacle, the planning region
//! and its collision environment, and the tool setups (gripper open and
//! empty, or closed on the MAV). The supervisor builds one from the pose
//! the base reached; offline tools (`plan`, `bench planning`) from the
//! mission's nominal site. Viewpoints, the launch search, the pick-up, the
//! retract and the return to the dock all plan in one [`Site`]: the arm and
//! everything it touches stand where the base stopped, while L0, the
//! launch lattice and the launch region stay where the mission put them in
//! the world (the site's frame: the nominal base pose), unless the mission
//! says `launch.l0_moves_with_base`.

use std::sync::Arc;

use nalgebra::{Point3, Translation3, Vector3};

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::Joints;

use crate::collision::{
    CheckerError, CollisionChecker, EnvError, Environment, GripperState, RobotGeometry, ToolSetup,
    UnknownPolicy, UnknownRule, dock_plate, robot_bodies,
};
use crate::config::{Carrier, Mission, SearchRegion, UnknownSpace};
use crate::map::{Aabb, OccupancyMap};

/// How far around the arm base the planning region reaches: arm reach
/// plus tool, drone and margin.
pub const REGION_HALF_EXTENT_M: f64 = 1.35;

/// The margin around the launch region where unknown space still counts
/// when the mission treats it as an obstacle everywhere but the map covers
/// only the launch region ([`MapCoverage::LaunchRegion`]).
pub const DEFAULT_UNKNOWN_MARGIN_M: f64 = 0.1;

/// Why a site gives no collision model.
#[derive(Debug, thiserror::Error)]
pub enum SiteError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Checker(#[from] CheckerError),
}

/// What a map covers, which decides what "unknown is an obstacle
/// everywhere" can mean in it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapCoverage {
    /// The whole planning region was observed or rasterised (a scene, or
    /// a map of the whole site): the mission's `unknown_space` holds as it
    /// says.
    Whole,
    /// Only the launch region was mapped (the supervisor's wrist-camera
    /// map): the carrier's own surroundings, where the pick-up runs, are
    /// never seen, so "obstacle everywhere" means the launch region grown
    /// by [`DEFAULT_UNKNOWN_MARGIN_M`].
    LaunchRegion,
}

/// The tool on the flange.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tool {
    /// The gripper open, nothing in it.
    OpenEmpty,
    /// The gripper closed on the MAV.
    ClosedWithMav,
}

/// Whether the dock plate belongs to the carrier's body in a checker: the
/// fingers reach round the docked MAV to its plate, so the straight moves
/// at the dock leave it out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DockPlate {
    Included,
    Excluded,
}

/// The carrier at one site.
#[derive(Debug, Clone)]
pub struct Site {
    carrier: Arc<Carrier>,
    mission: Arc<Mission>,
    /// Where the base stands: the arm, its collision model and every arm
    /// motion hang on it.
    world_from_base: Pose,
    /// The frame L0, the lattice and the launch region hang on: the
    /// mission's nominal base pose at the site, or the base's own pose
    /// when the mission's L0 moves with the base.
    world_from_site: Pose,
    /// The arm's rest configuration, where it stands between missions and
    /// while the site is mapped.
    rest_rad: Joints,
}

/// The carrier's base at the mission's site, as planned: on the ground
/// plane, turned by the site's yaw. A real base stops near it; plans use
/// the pose it reached ([`Site::new`]).
pub fn nominal_world_from_base(mission: &Mission) -> Pose {
    let site = mission.site.world_from_site;
    Pose::from_parts(
        Translation3::new(site.translation.x, site.translation.y, 0.0),
        mavlaunch_hal::types::math::rotation_z(mavlaunch_hal::types::math::atan2(
            site.rotation.im,
            site.rotation.re,
        )),
    )
}

impl Site {
    /// The carrier with its base at `world_from_base`; L0 where the
    /// mission puts it (the nominal site, or this base pose when
    /// `launch.l0_moves_with_base`).
    pub fn new(carrier: Arc<Carrier>, mission: Arc<Mission>, world_from_base: Pose) -> Self {
        let world_from_site = if mission.launch.l0_moves_with_base {
            world_from_base
        } else {
            nominal_world_from_base(&mission)
        };
        Self {
            carrier,
            mission,
            world_from_base,
            world_from_site,
            rest_rad: crate::launch::REST_JOINTS,
        }
    }

    /// The same site with the arm resting at `rest_rad` (the arm's own
    /// rest configuration; [`crate::launch::REST_JOINTS`] unless told).
    pub fn with_rest_joints(mut self, rest_rad: Joints) -> Self {
        self.rest_rad = rest_rad;
        self
    }

    /// The same site with the base at `world_from_base` (a reposition):
    /// L0 stays where it was in the world unless it moves with the base.
    pub fn with_base(&self, world_from_base: Pose) -> Self {
        Self::new(self.carrier.clone(), self.mission.clone(), world_from_base)
            .with_rest_joints(self.rest_rad)
    }

    /// The carrier at the mission's nominal site.
    pub fn nominal(carrier: Arc<Carrier>, mission: Arc<Mission>) -> Self {
        let world_from_base = nominal_world_from_base(&mission);
        Self::new(carrier, mission, world_from_base)
    }

    pub fn carrier(&self) -> &Carrier {
        &self.carrier
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    pub fn world_from_base(&self) -> &Pose {
        &self.world_from_base
    }

    /// The frame of L0 and the lattice (see [`Site::new`]).
    pub fn world_from_site(&self) -> &Pose {
        &self.world_from_site
    }

    /// The arm's base frame.
    pub fn world_from_arm(&self) -> Pose {
        self.world_from_base * self.carrier.arm.base_from_arm
    }

    /// The nominal launch pose L0: the mission's `launch.l0` in the site's
    /// frame.
    pub fn world_from_l0(&self) -> Pose {
        self.world_from_site * self.mission.launch.base_from_l0
    }

    /// The launch lattice's frame: L0's position, the site's heading,
    /// level.
    pub fn world_from_lattice(&self) -> Pose {
        // The C library's transcendentals differ in the last bit between
        // CPUs; these give the same lattice everywhere.
        let heading_rad = mavlaunch_hal::types::math::yaw_of(&self.world_from_site.rotation);
        Pose::from_parts(
            Translation3::from(self.world_from_l0().translation.vector),
            mavlaunch_hal::types::math::rotation_z(heading_rad),
        )
    }

    /// Half extents of the launch search region around L0, in the site
    /// frame's axes.
    pub fn launch_half_extents_m(&self) -> Vector3<f64> {
        match self.mission.launch.search {
            SearchRegion::Box { half_extents_m } => half_extents_m,
            SearchRegion::Ball { radius_m } => Vector3::repeat(radius_m),
        }
    }

    /// The launch search region around L0 grown by `margin_m`, as a world
    /// box (a box axis-aligned in the site frame is bounded by its turned
    /// extents).
    pub fn launch_region(&self, margin_m: f64) -> Aabb {
        let half = match self.mission.launch.search {
            SearchRegion::Box { half_extents_m } => {
                self.world_from_site
                    .rotation
                    .to_rotation_matrix()
                    .matrix()
                    .abs()
                    * half_extents_m
            }
            SearchRegion::Ball { radius_m } => Vector3::repeat(radius_m),
        } + Vector3::repeat(margin_m);
        let l0 = Point3::from(self.world_from_l0().translation.vector);
        Aabb::new(l0 - half, l0 + half)
    }

    /// Where unknown voxels are obstacles in a map of `coverage`: the
    /// mission's `planning.unknown_space`, everywhere or in the launch
    /// region grown by its margin (see [`MapCoverage`] for what
    /// "everywhere" means in a map of the launch region alone).
    pub fn unknown_policy(&self, coverage: MapCoverage) -> UnknownPolicy {
        let margin_m = match (self.mission.planning.unknown_space, coverage) {
            (UnknownSpace::Obstacle, MapCoverage::Whole) => return UnknownPolicy::Obstacle,
            (UnknownSpace::Obstacle, MapCoverage::LaunchRegion) => DEFAULT_UNKNOWN_MARGIN_M,
            (UnknownSpace::ObstacleInLaunchRegion { margin_m }, _) => margin_m,
        };
        UnknownPolicy::ObstacleInside(self.launch_region(margin_m))
    }

    /// [`Site::unknown_policy`] with the robot's own body carved out. The
    /// space the robot stands in holds no obstacle: the carrier's arm base
    /// housing stands fixed where nothing unseen can be, and the arm at
    /// rest (where it waits while the site is mapped, its gripper open and
    /// empty) fills what it fills; no camera view sees either. So an
    /// unknown voxel that could touch one of those spheres (its centre
    /// within the sphere grown by half the voxel's diagonal) is the robot,
    /// not an obstacle, as a depth camera's self-filter removes the robot
    /// from its cloud. Without it, a launch region that reaches the
    /// carrier (L0 fixed in the world, a base stopped past its goal) makes
    /// the arm at rest, and so every path from there, collide.
    pub fn unknown_rule(&self, coverage: MapCoverage) -> UnknownRule {
        let half_diagonal_m = 0.5 * 3f64.sqrt() * self.mission.launch.voxel_m;
        let world_from_arm = self.world_from_arm();
        let carrier = &self.carrier;
        let flange_from_camera =
            carrier.gripper.flange_from_gripper * carrier.camera.gripper_from_camera;
        let bodies = robot_bodies(
            &RobotGeometry::from_carrier(carrier),
            &flange_from_camera,
            &self.tool(Tool::OpenEmpty),
        );
        let frames = carrier.arm_kinematics().link_frames(&self.rest_rad);
        let own_body = bodies
            .iter()
            .flat_map(|b| b.spheres.iter().map(move |s| (b.frame, s)))
            .map(|(frame, s)| {
                (
                    world_from_arm * (frames[frame] * s.center),
                    s.radius_m + half_diagonal_m,
                )
            })
            .collect();
        UnknownRule {
            policy: self.unknown_policy(coverage),
            own_body,
        }
    }

    /// The planning region: a cube of half edge [`REGION_HALF_EXTENT_M`]
    /// around the arm's base, floored one voxel of `resolution_m` below
    /// the ground the carrier stands on (nothing the arm may reach lies
    /// below the floor).
    pub fn planning_region(&self, resolution_m: f64) -> Aabb {
        let c = self.world_from_arm().translation.vector;
        let floor_z_m = self.world_from_base.translation.z - resolution_m;
        let h = REGION_HALF_EXTENT_M;
        Aabb::new(
            Point3::new(c.x - h, c.y - h, (c.z - h).max(floor_z_m)),
            Point3::new(c.x + h, c.y + h, c.z + h),
        )
    }

    /// The obstacles of the planning region in `map`: occupied voxels,
    /// and unknown ones where [`Site::unknown_policy`] says.
    pub fn environment(
        &self,
        map: &OccupancyMap,
        coverage: MapCoverage,
    ) -> Result<Environment, SiteError> {
        let region = self.planning_region(map.resolution_m());
        Ok(Environment::from_map_with(
            map,
            &region,
            &self.unknown_rule(coverage),
        )?)
    }

    /// The tool's collision setup.
    pub fn tool(&self, tool: Tool) -> ToolSetup {
        match tool {
            Tool::OpenEmpty => ToolSetup {
                gripper: GripperState::Open,
                mav: None,
            },
            Tool::ClosedWithMav => ToolSetup {
                gripper: GripperState::Closed,
                mav: Some((
                    self.carrier.gripper.flange_from_gripper * self.carrier.mav.gripper_from_mav,
                    self.carrier.mav.size_m,
                )),
            },
        }
    }

    /// The carrier's collision checker with `tool` in `env`: the carrier's
    /// body (with or without the dock plate), the arm with its gripper,
    /// camera and, when closed on it, the MAV.
    pub fn checker(
        &self,
        env: Environment,
        tool: Tool,
        plate: DockPlate,
    ) -> Result<CollisionChecker, SiteError> {
        let carrier = &self.carrier;
        let geometry = RobotGeometry::from_carrier(carrier);
        let dock = dock_plate(&carrier.mav.base_from_dock, carrier.mav.size_m.z);
        let boxes = geometry
            .carrier_boxes
            .iter()
            .copied()
            .filter(|b| plate == DockPlate::Included || *b != dock)
            .collect();
        let flange_from_camera =
            carrier.gripper.flange_from_gripper * carrier.camera.gripper_from_camera;
        let bodies = robot_bodies(&geometry, &flange_from_camera, &self.tool(tool));
        Ok(CollisionChecker::new(
            carrier.arm_kinematics(),
            self.world_from_base,
            carrier.arm.base_from_arm,
            &bodies,
            boxes,
            env,
        )?)
    }

    /// [`Site::environment`] then [`Site::checker`].
    pub fn checker_in(
        &self,
        map: &OccupancyMap,
        coverage: MapCoverage,
        tool: Tool,
        plate: DockPlate,
    ) -> Result<CollisionChecker, SiteError> {
        self.checker(self.environment(map, coverage)?, tool, plate)
    }

    /// World poses of the gripper for the pick-up at the dock: `approach_m`
    /// back from the MAV along the gripper's axis, round it, and lifted
    /// `lift_m` straight up.
    pub fn pick_up_poses(&self) -> [Pose; 3] {
        let (carrier, mission) = (&self.carrier, &self.mission);
        let world_from_grasp = self.world_from_base
            * carrier.mav.base_from_dock
            * carrier.mav.gripper_from_mav.inverse();
        let pregrasp = world_from_grasp * Translation3::new(0.0, 0.0, -mission.pick_up.approach_m);
        let lift = Translation3::new(0.0, 0.0, mission.pick_up.lift_m) * world_from_grasp;
        [pregrasp, world_from_grasp, lift]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    fn lab() -> Site {
        let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
        Site::nominal(Arc::new(Carrier::builtin()), Arc::new(mission))
    }

    /// The base stopped 3 cm short and 2 degrees off.
    fn reached() -> Pose {
        Pose::from_parts(
            Translation3::new(1.97, 0.01, 0.0),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 2f64.to_radians()),
        )
    }

    #[test]
    fn l0_stays_in_the_world_and_the_arm_moves_with_the_base() {
        let site = lab();
        let l0 = site.world_from_l0().translation.vector;
        assert!((l0 - Vector3::new(2.65, 0.0, 0.5)).norm() < 1e-12);
        let moved = Site::new(site.carrier.clone(), site.mission.clone(), reached());
        // L0, the lattice and the launch region stay where the mission put
        // them: the nominal site's.
        assert_eq!(moved.world_from_l0(), site.world_from_l0());
        assert_eq!(moved.world_from_lattice(), site.world_from_lattice());
        let (_, _, yaw) = moved.world_from_lattice().rotation.euler_angles();
        assert_eq!(yaw, 0.0);
        assert_eq!(moved.launch_region(0.0), site.launch_region(0.0));
        // The arm stands where the base stopped.
        let arm = reached() * site.carrier.arm.base_from_arm;
        assert!(
            (moved.world_from_arm().translation.vector - arm.translation.vector).norm() < 1e-12
        );
        assert_eq!(moved.world_from_base(), &reached());
        // A reposition keeps L0 too.
        let again = moved.with_base(Pose::identity());
        assert_eq!(again.world_from_l0(), site.world_from_l0());
    }

    #[test]
    fn l0_moves_with_the_base_when_the_mission_says() {
        let site = lab();
        let mut mission = site.mission.as_ref().clone();
        mission.launch.l0_moves_with_base = true;
        let moved = Site::new(site.carrier.clone(), Arc::new(mission), reached());
        let expected = reached() * site.mission.launch.base_from_l0;
        assert!(
            (moved.world_from_l0().translation.vector - expected.translation.vector).norm() < 1e-12
        );
        let (_, _, yaw) = moved.world_from_lattice().rotation.euler_angles();
        assert!((yaw - 2f64.to_radians()).abs() < 1e-12);
        let b = moved.launch_region(0.0);
        let c = nalgebra::center(&b.min, &b.max);
        assert!((c.coords - expected.translation.vector).norm() < 1e-12);
    }

    #[test]
    fn the_unknown_policy_follows_the_mission_and_the_coverage() {
        let site = lab();
        // The lab mission: the launch region grown by its 5 cm margin.
        let UnknownPolicy::ObstacleInside(b) = site.unknown_policy(MapCoverage::Whole) else {
            panic!("the lab mission limits unknown space to the launch region")
        };
        let bare = site.launch_region(0.0);
        let grown = bare.min.x - b.min.x;
        assert!((grown - 0.05).abs() < 1e-9, "grown by {grown}");
        assert!(
            (b.max.z - bare.max.z - grown).abs() < 1e-12,
            "the same on every side"
        );
        let mut everywhere = site.mission.as_ref().clone();
        everywhere.planning.unknown_space = UnknownSpace::Obstacle;
        let site = Site::nominal(site.carrier.clone(), Arc::new(everywhere));
        assert_eq!(
            site.unknown_policy(MapCoverage::Whole),
            UnknownPolicy::Obstacle
        );
        let UnknownPolicy::ObstacleInside(b) = site.unknown_policy(MapCoverage::LaunchRegion)
        else {
            panic!("a map of the launch region alone cannot honour `everywhere`")
        };
        // Grown by the default margin.
        assert!((bare.min.x - b.min.x - DEFAULT_UNKNOWN_MARGIN_M).abs() < 1e-12);
    }

    /// A launch region reaching into the carrier (the base stopped 25 cm
    /// past its goal, L0 fixed in the world) holds unknown voxels where
    /// the arm's base housing and the arm at rest stand: they are the robot,
    /// never obstacles, while unknown voxels of the region away from it
    /// still are.
    #[test]
    fn unknown_space_where_the_robot_stands_is_not_an_obstacle() {
        let site = lab();
        let past = site.with_base(Pose::from_parts(
            Translation3::new(2.25, 0.0, 0.0),
            nalgebra::UnitQuaternion::identity(),
        ));
        let rule = past.unknown_rule(MapCoverage::LaunchRegion);
        let UnknownPolicy::ObstacleInside(b) = rule.policy else {
            panic!("inside the launch region")
        };
        let housing = past.world_from_arm() * nalgebra::Point3::origin();
        let in_box =
            |p: &nalgebra::Point3<f64>| (0..3).all(|i| p[i] >= b.min[i] && p[i] <= b.max[i]);
        let at_housing = nalgebra::Point3::new(housing.x + 0.05, housing.y, housing.z);
        assert!(in_box(&at_housing), "the region reaches the housing");
        assert!(!rule.blocks(&at_housing), "the housing is the robot");
        // Far from the robot, inside the region: still an obstacle.
        let far = nalgebra::Point3::from(site.world_from_l0().translation.vector);
        assert!(in_box(&far) && rule.blocks(&far));
        // An empty map: the arm at rest is free in it although the region
        // around it is all unknown.
        let map = OccupancyMap::new(0.05).unwrap();
        let checker = past
            .checker_in(
                &map,
                MapCoverage::LaunchRegion,
                Tool::OpenEmpty,
                DockPlate::Included,
            )
            .unwrap();
        assert_eq!(checker.check(&crate::launch::REST_JOINTS), None);
        let plain = Environment::from_map(&map, &past.planning_region(0.05), rule.policy).unwrap();
        let bare = past
            .checker(plain, Tool::OpenEmpty, DockPlate::Included)
            .unwrap();
        assert!(
            bare.check(&crate::launch::REST_JOINTS).is_some(),
            "without the carve-out the arm at rest collides"
        );
    }
}
