//! The carrier file: what the robot is. Every key is optional; the defaults
//! are the paper's robot (UR5e-class arm on a mast, Robotiq 2F-140 gripper,
//! RealSense L515 in the hand, a RYZE Tello docked on the base), so a
//! mission file alone suffices.

use mavlaunch_hal::Pose;
use mavlaunch_hal::mav::tello::TelloConfig;
use mavlaunch_hal::models::kinematics::{ArmKinematics, DhFormError, DhParams, JointLimits};
use serde::Deserialize;

use super::arm::{UrSettings, ur};
use super::base::{Nav2Settings, RawBase, nav2};
use super::camera::{CameraDriverSettings, camera_driver};
use super::choices::{ArmBackend, ArmModel, BaseBackend, CameraBackend, GripperBackend};
use super::collision::{CollisionConfig, RawCollision, collision};
use super::devices::{
    DaemonSettings, RawDaemon, RawSim, RawTello, SimSettings, daemon, sim, tello,
};
use super::gripper::{RobotiqSettings, robotiq};
use super::load::Schema;
use super::mav::{MavConfig, RawMav, mav};
use super::ros2::{RawRos2, Ros2Settings, ros2};
use super::source::ConfigPath;
use super::table::backend_table;
use super::validate::{Checker, MAX_ANGLE_DEG, RawPose, pose_from_xyz_rpy_deg};

/// Largest offset of any mounting pose from its parent frame.
pub(super) const MAX_MOUNT_OFFSET_M: f64 = 10.0;
/// Largest magnitude of a DH length (UR arms stay under 1 m).
const MAX_DH_LENGTH_M: f64 = 2.0;
/// Largest joint speed a file may give, in degrees per second.
const MAX_JOINT_VELOCITY_DEG_S: f64 = 360.0;
/// Largest joint acceleration a file may give, in degrees per second².
const MAX_JOINT_ACCELERATION_DEG_S2: f64 = 2000.0;
/// The default joint acceleration, every model: Universal Robots publish
/// none; 360 °/s² takes a UR5e joint to its rated 180 °/s in half a second.
const DEFAULT_MAX_ACCELERATION_DEG_S2: [f64; 6] = [360.0; 6];

/// A validated carrier: SI units, poses named `parent_from_child`.
#[derive(Debug, Clone, PartialEq)]
pub struct Carrier {
    /// A name for messages and logs.
    pub name: String,
    pub arm: ArmConfig,
    pub gripper: GripperConfig,
    pub camera: CameraConfig,
    pub mav: MavConfig,
    pub base: BaseConfig,
    /// Sizes of the collision model and the carrier's own body.
    pub collision: CollisionConfig,
    /// The MAV's SDK link (`[tello]`).
    pub tello: TelloConfig,
    /// How the simulated carrier behaves (`[sim]`).
    pub sim: SimSettings,
    /// The daemon's operator socket (`[daemon]`).
    pub daemon: DaemonSettings,
    /// The executive on ROS 2 (`[ros2]`).
    pub ros2: Ros2Settings,
}

/// The manipulator.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmConfig {
    /// Which arm (it selects the default DH parameters and joint speeds).
    pub model: ArmModel,
    /// Standard DH parameters: the model's published ones, or the file's
    /// `dh` table. Always of the UR form the analytic IK needs.
    pub dh: DhParams,
    /// Joint position limits (the file's `joint_limits_deg`).
    pub joint_limits: JointLimits,
    /// Largest joint speeds, in rad/s.
    pub max_velocity_rad_s: [f64; 6],
    /// Largest joint accelerations, in rad/s².
    pub max_acceleration_rad_s2: [f64; 6],
    /// The arm's base frame `A` in the mobile base frame.
    pub base_from_arm: Pose,
    pub backend: ArmBackend,
    /// The UR backend's keys (src/config/arm.rs).
    pub ur: UrSettings,
}

impl ArmConfig {
    /// The arm's kinematics with `flange_from_tool` on its flange.
    pub fn kinematics(&self, flange_from_tool: Pose) -> ArmKinematics {
        ArmKinematics::new(self.dh, self.joint_limits, flange_from_tool)
    }
}

/// The two-finger gripper.
#[derive(Debug, Clone, PartialEq)]
pub struct GripperConfig {
    /// The virtual end-effector `G` (centroid of the closed finger pads) in
    /// the arm's tool flange frame.
    pub flange_from_gripper: Pose,
    /// Full opening, in metres.
    pub stroke_m: f64,
    /// Largest grip force, in newtons.
    pub max_force_n: f64,
    pub backend: GripperBackend,
    /// The Robotiq backends' settings (`robotiq-urcap`, `robotiq-rtu`).
    pub robotiq: RobotiqSettings,
}

/// The depth camera in the hand.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// The camera's optical frame `C` in the gripper frame (hand-eye).
    pub gripper_from_camera: Pose,
    pub backend: CameraBackend,
    /// The `bag` and `realsense` backends' settings.
    pub driver: CameraDriverSettings,
}

/// The mobile base.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseConfig {
    pub backend: BaseBackend,
    /// The `nav2` backend's settings.
    pub nav2: Nav2Settings,
}

impl Carrier {
    /// The paper's carrier; also what every absent key of a carrier file
    /// means. `missions/carriers/paper-carrier.toml` spells it out.
    pub fn builtin() -> Carrier {
        Carrier {
            name: "paper-carrier".to_owned(),
            arm: ArmConfig {
                model: ArmModel::Ur5e,
                dh: ArmModel::Ur5e.dh(),
                joint_limits: JointLimits::ur_default(),
                max_velocity_rad_s: ArmModel::Ur5e.max_velocity_rad_s(),
                max_acceleration_rad_s2: DEFAULT_MAX_ACCELERATION_DEG_S2.map(f64::to_radians),
                // The arm sits on a mast on the base.
                base_from_arm: pose_from_xyz_rpy_deg([0.20, 0.0, 0.60], [0.0; 3]),
                backend: ArmBackend::Sim,
                ur: UrSettings::default(),
            },
            gripper: GripperConfig {
                // Robotiq 2F-140: the closed pads' centroid, 0.20 m out.
                flange_from_gripper: pose_from_xyz_rpy_deg([0.0, 0.0, 0.20], [0.0; 3]),
                stroke_m: 0.140,
                max_force_n: 125.0,
                backend: GripperBackend::Sim,
                robotiq: RobotiqSettings::default(),
            },
            camera: CameraConfig {
                gripper_from_camera: pose_from_xyz_rpy_deg([0.0, -0.085, -0.13], [0.0; 3]),
                backend: CameraBackend::Sim,
                driver: CameraDriverSettings::default(),
            },
            mav: MavConfig::builtin(),
            base: BaseConfig {
                backend: BaseBackend::Sim,
                nav2: Nav2Settings::default(),
            },
            collision: CollisionConfig::builtin(),
            tello: TelloConfig::default(),
            sim: SimSettings::default(),
            daemon: DaemonSettings::default(),
            ros2: Ros2Settings::default(),
        }
    }
}

impl Carrier {
    /// The arm's kinematics, with the gripper's virtual end-effector `G`
    /// as the tool (`flange_from_tool` = `gripper.flange_from_gripper`), so
    /// `base_from_tool` is `arm_from_gripper`.
    pub fn arm_kinematics(&self) -> ArmKinematics {
        self.arm.kinematics(self.gripper.flange_from_gripper)
    }
}

impl Default for Carrier {
    fn default() -> Self {
        Carrier::builtin()
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
pub(crate) struct RawCarrier {
    name: Option<String>,
    arm: Option<RawArm>,
    gripper: Option<RawGripper>,
    camera: Option<RawCamera>,
    mav: Option<RawMav>,
    base: Option<RawBase>,
    collision: Option<RawCollision>,
    tello: Option<RawTello>,
    sim: Option<RawSim>,
    daemon: Option<RawDaemon>,
    ros2: Option<RawRos2>,
}

backend_table! {
    /// The `[arm]` table, as read.
    struct RawArm {
        model: String,
        dh: RawDh,
        joint_limits_deg: RawJointLimits,
        max_velocity_deg_s: [f64; 6],
        max_acceleration_deg_s2: [f64; 6],
        base_from_arm: RawPose,
        backend: String,
    }
    /// The `[arm]` table's keys of the UR backend (src/config/arm.rs).
    keys RawUr by ur_keys, first by any_set {
        endpoint: String,
        in_process_sim: bool,
        host: String,
        dashboard_port: u64,
        rtde_port: u64,
        script_port: u64,
        connect_timeout_secs: f64,
        dashboard_timeout_secs: f64,
        watchdog_secs: f64,
        stop_deceleration_deg_s2: f64,
        upper_registers: bool,
        goal_tolerance_deg: f64,
        settle_timeout_secs: f64,
    }
}

/// A whole DH table; all three keys are required.
#[derive(Debug, Deserialize)]
#[serde(
    deny_unknown_fields,
    expecting = "a table with `d_m`, `a_m` and `alpha_deg`"
)]
pub(super) struct RawDh {
    d_m: Option<[f64; 6]>,
    a_m: Option<[f64; 6]>,
    alpha_deg: Option<[f64; 6]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table with `min` and `max`")]
pub(super) struct RawJointLimits {
    min: Option<[f64; 6]>,
    max: Option<[f64; 6]>,
}

backend_table! {
    /// The `[gripper]` table, as read.
    struct RawGripper {
        flange_from_gripper: RawPose,
        stroke_m: f64,
        max_force_n: f64,
        backend: String,
    }
    /// The `[gripper]` table's keys of the Robotiq backends
    /// (src/config/gripper.rs).
    keys RawRobotiq by robotiq_keys {
        endpoint: String,
        in_process_sim: bool,
        urcap_addr: String,
        rtu_device: String,
        rtu_tcp_addr: String,
        device_id: u64,
        baud_rate: u64,
        reply_timeout_secs: f64,
        retries: u64,
        activation_timeout_secs: f64,
        stall_timeout_secs: f64,
        poll_interval_secs: f64,
    }
}

backend_table! {
    /// The `[camera]` table, as read.
    struct RawCamera {
        gripper_from_camera: RawPose,
        backend: String,
    }
    /// The `[camera]` table's keys of the bag and realsense backends
    /// (src/config/camera.rs).
    keys RawCameraDriver by driver_keys {
        path: String,
        pace: String,
        min_range_m: f64,
        max_range_m: f64,
        serial: String,
        resolution: String,
        frame_rate_hz: u64,
        frame_timeout_secs: f64,
    }
}

impl Schema for Carrier {
    type Raw = RawCarrier;

    fn validate(raw: RawCarrier, ck: &mut Checker) -> Carrier {
        let d = Carrier::builtin();
        let root = ConfigPath::root();
        let name = raw.name.map_or(d.name, |n| ck.name(&root.key("name"), n));

        let arm = arm(ck, &root.key("arm"), raw.arm.unwrap_or_default(), &d.arm);

        let at = root.key("gripper");
        let mut gripper = raw.gripper.unwrap_or_default();
        let backend = ck.choice(
            &at.key("backend"),
            gripper.backend.take(),
            d.gripper.backend,
        );
        let robotiq_keys = gripper.robotiq_keys();
        let gripper = GripperConfig {
            flange_from_gripper: ck.pose(
                &at.key("flange_from_gripper"),
                gripper.flange_from_gripper,
                d.gripper.flange_from_gripper,
                MAX_MOUNT_OFFSET_M,
            ),
            stroke_m: gripper.stroke_m.map_or(d.gripper.stroke_m, |v| {
                ck.positive_at_most(&at.key("stroke_m"), v, 0.3)
            }),
            max_force_n: gripper.max_force_n.map_or(d.gripper.max_force_n, |v| {
                ck.positive_at_most(&at.key("max_force_n"), v, 1000.0)
            }),
            backend,
            robotiq: robotiq(ck, &at, robotiq_keys, backend),
        };

        let at = root.key("camera");
        let mut camera = raw.camera.unwrap_or_default();
        let backend = ck.choice(&at.key("backend"), camera.backend.take(), d.camera.backend);
        let driver = camera.driver_keys();
        let camera = CameraConfig {
            gripper_from_camera: ck.pose(
                &at.key("gripper_from_camera"),
                camera.gripper_from_camera,
                d.camera.gripper_from_camera,
                MAX_MOUNT_OFFSET_M,
            ),
            backend,
            driver: camera_driver(ck, &at, backend, driver),
        };

        let mav = mav(ck, &root.key("mav"), raw.mav.unwrap_or_default(), &d.mav);

        let mut base = raw.base.unwrap_or_default();
        let at = root.key("base");
        let backend = ck.choice(&at.key("backend"), base.backend.take(), d.base.backend);
        let base = BaseConfig {
            backend,
            nav2: nav2(ck, &at, base.nav2_keys(), backend),
        };

        let collision = collision(
            ck,
            &root.key("collision"),
            raw.collision.unwrap_or_default(),
            &d.collision,
        );

        let tello = tello(ck, &root.key("tello"), raw.tello.unwrap_or_default());
        let sim = sim(ck, &root.key("sim"), raw.sim.unwrap_or_default());
        if arm.backend == ArmBackend::Ur {
            // The carrier's injected faults act on the simulated devices'
            // calls; the UR driver's arm has its faults in the UR
            // controller simulator (`mavlaunch ur-sim`'s flags, tests).
            for (i, f) in sim.faults.iter().enumerate() {
                if f.device == mavlaunch_hal::Device::Arm {
                    ck.invalid(
                        &root.key("sim").key("faults").index(i).key("device"),
                        "arm faults act on the sim arm backend only; with backend \"ur\" inject them in the UR controller simulator",
                    );
                }
            }
        }
        if camera.backend != CameraBackend::Sim && !sim.obstacles.is_empty() {
            // An obstacle appears in the simulated world, which only the
            // simulated camera sees.
            ck.invalid(
                &root.key("sim").key("faults"),
                "obstacle faults appear in the simulated world, which only camera backend \"sim\" sees",
            );
        }
        let daemon = daemon(ck, &root.key("daemon"), raw.daemon.unwrap_or_default());
        let ros2 = ros2(ck, &root.key("ros2"), raw.ros2.unwrap_or_default());

        Carrier {
            name,
            arm,
            gripper,
            camera,
            mav,
            base,
            collision,
            tello,
            sim,
            daemon,
            ros2,
        }
    }
}

fn arm(ck: &mut Checker, at: &ConfigPath, mut raw: RawArm, d: &ArmConfig) -> ArmConfig {
    let backend = ck.choice(&at.key("backend"), raw.backend.take(), d.backend);
    let ur_keys = raw.ur_keys();
    let model = ck.choice(&at.key("model"), raw.model, d.model);
    // The velocity default follows the model; so do the DH parameters.
    let per_joint = |ck: &mut Checker, key: &str, values: [f64; 6], max: f64| {
        let path = at.key(key);
        for (i, v) in values.iter().enumerate() {
            ck.positive_at_most(&path.index(i), *v, max);
        }
        values.map(f64::to_radians)
    };
    ArmConfig {
        model,
        dh: raw
            .dh
            .map_or_else(|| model.dh(), |dh| custom_dh(ck, &at.key("dh"), dh, model)),
        joint_limits: raw.joint_limits_deg.map_or(d.joint_limits, |limits| {
            joint_limits(ck, &at.key("joint_limits_deg"), limits)
        }),
        max_velocity_rad_s: raw.max_velocity_deg_s.map_or_else(
            || model.max_velocity_rad_s(),
            |v| per_joint(ck, "max_velocity_deg_s", v, MAX_JOINT_VELOCITY_DEG_S),
        ),
        max_acceleration_rad_s2: raw.max_acceleration_deg_s2.map_or(
            d.max_acceleration_rad_s2,
            |v| {
                per_joint(
                    ck,
                    "max_acceleration_deg_s2",
                    v,
                    MAX_JOINT_ACCELERATION_DEG_S2,
                )
            },
        ),
        base_from_arm: ck.pose(
            &at.key("base_from_arm"),
            raw.base_from_arm,
            d.base_from_arm,
            MAX_MOUNT_OFFSET_M,
        ),
        backend,
        ur: ur(ck, at, ur_keys, backend),
    }
}

/// Why a DH table must have the UR form, for messages.
const UR_FORM: &str = "the analytic IK needs the UR form";

/// A file's DH table: every value in range, and of the UR form (the
/// analytic IK needs it); `model`'s table stands in while it is invalid.
fn custom_dh(ck: &mut Checker, at: &ConfigPath, raw: RawDh, model: ArmModel) -> DhParams {
    let d_m = ck.required(at, "d_m", raw.d_m);
    let a_m = ck.required(at, "a_m", raw.a_m);
    let alpha_deg = ck.required(at, "alpha_deg", raw.alpha_deg);
    let (Some(d_m), Some(a_m), Some(alpha_deg)) = (d_m, a_m, alpha_deg) else {
        return model.dh();
    };
    let in_range = |ck: &mut Checker, key: &str, values: [f64; 6], max: f64| {
        ck.each_between(&at.key(key), values, -max, max)
            .iter()
            .all(|v| v.abs() <= max)
    };
    let d_ok = in_range(ck, "d_m", d_m, MAX_DH_LENGTH_M);
    let a_ok = in_range(ck, "a_m", a_m, MAX_DH_LENGTH_M);
    let alpha_ok = in_range(ck, "alpha_deg", alpha_deg, MAX_ANGLE_DEG);
    let dh = DhParams {
        d_m,
        a_m,
        alpha_rad: alpha_deg.map(f64::to_radians),
    };
    if !(d_ok && a_ok && alpha_ok) {
        return model.dh();
    }
    let problems = dh.ur_form_problems();
    for problem in &problems {
        match *problem {
            DhFormError::Twist {
                joint,
                expected_rad,
                ..
            } => ck.invalid(
                &at.key("alpha_deg").index(joint),
                format!(
                    "must be {} ({UR_FORM}), got {:?}",
                    expected_rad.to_degrees().round(),
                    alpha_deg[joint]
                ),
            ),
            DhFormError::NonZeroLength { joint, got_m } => ck.invalid(
                &at.key("a_m").index(joint),
                format!("must be 0 ({UR_FORM}), got {got_m:?}"),
            ),
            DhFormError::ZeroLength { joint } => ck.invalid(
                &at.key("a_m").index(joint),
                format!(
                    "must not be 0: it is the {} ({UR_FORM})",
                    if joint == 1 { "upper arm" } else { "forearm" }
                ),
            ),
            DhFormError::ZeroShoulderOffset => ck.invalid(
                &at.key("d_m").index(3),
                format!(
                    "d_m[1] + d_m[2] + d_m[3] must not be 0: it is the shoulder offset ({UR_FORM})"
                ),
            ),
            // Ranges were checked above.
            DhFormError::NonFinite => {}
        }
    }
    if problems.is_empty() { dh } else { model.dh() }
}

/// `{ min = [...], max = [...] }` in degrees, each within ±360 (absent:
/// -360 and 360), every minimum below its maximum.
fn joint_limits(ck: &mut Checker, at: &ConfigPath, raw: RawJointLimits) -> JointLimits {
    let bound = |ck: &mut Checker, key: &str, values: Option<[f64; 6]>, default: f64| {
        values.map_or([default; 6], |v| {
            ck.each_between(&at.key(key), v, -MAX_ANGLE_DEG, MAX_ANGLE_DEG)
        })
    };
    let min_given = raw.min.is_some();
    let max_given = raw.max.is_some();
    let min_deg = bound(ck, "min", raw.min, -MAX_ANGLE_DEG);
    let max_deg = bound(ck, "max", raw.max, MAX_ANGLE_DEG);
    for j in 0..6 {
        if min_deg[j] < max_deg[j] || !(min_deg[j].is_finite() && max_deg[j].is_finite()) {
            continue;
        }
        if max_given {
            ck.invalid(
                &at.key("max").index(j),
                format!(
                    "must be greater than min[{j}] ({}), got {:?}",
                    min_deg[j], max_deg[j]
                ),
            );
        } else if min_given {
            ck.invalid(
                &at.key("min").index(j),
                format!(
                    "must be less than max[{j}] ({}, the default), got {:?}",
                    max_deg[j], min_deg[j]
                ),
            );
        }
    }
    JointLimits {
        min_rad: min_deg.map(f64::to_radians),
        max_rad: max_deg.map(f64::to_radians),
    }
}

#[cfg(test)]
#[path = "carrier_tests.rs"]
mod tests;
