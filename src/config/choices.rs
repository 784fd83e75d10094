//! The closed sets of names files may use: each device's backends, arm
//! models and the planner's treatment of unknown space. The files and
//! their messages follow from [`Choice::ALL`].

use std::fmt;

use mavlaunch_hal::models::kinematics::DhParams;

use super::validate::Choice;

/// Declares one device's closed set of backends: an enum whose variants
/// are the names a carrier file's `backend` key accepts for that device.
/// Each device has its own set, so a backend of one device is an error on
/// another. A real driver adds its variant here, its settings to the
/// device's table, and its construction to `crate::devices`.
macro_rules! backends {
    ($(#[$meta:meta])* $name:ident { $( $(#[$vmeta:meta])* $variant:ident => $text:literal ),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
        pub enum $name {
            #[default]
            $( $(#[$vmeta])* $variant, )+
        }

        impl Choice for $name {
            const ALL: &'static [Self] = &[$( $name::$variant ),+];

            fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $text, )+
                }
            }

            fn unknown_message(raw: &str, accepted: &str) -> String {
                format!("unknown backend {raw:?}; this build has: {accepted}")
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

backends! {
    /// What drives the arm.
    ArmBackend {
        /// The simulated arm, in the simulated carrier's world.
        Sim => "sim",
        /// The real UR e-Series driver (RTDE, dashboard, our URScript
        /// program) at `host`, or against the UR controller simulator that
        /// `run` and the daemon start in-process (`endpoint = "in-process"`).
        Ur => "ur",
    }
}

backends! {
    /// What drives the gripper.
    GripperBackend {
        /// The simulated gripper, in the simulated carrier's world.
        Sim => "sim",
        /// The real Robotiq 2F driver over the URCap's socket on the UR
        /// controller (`urcap_addr`), or against the Robotiq simulator that
        /// `run` and the daemon start in-process (`endpoint = "in-process"`).
        RobotiqUrcap => "robotiq-urcap",
        /// The real Robotiq 2F driver over Modbus RTU: a serial device
        /// (`rtu_device`) or RTU over TCP (`rtu_tcp_addr`), or the
        /// in-process simulator (`endpoint = "in-process"`).
        RobotiqRtu => "robotiq-rtu",
    }
}

backends! {
    /// What drives the depth camera.
    CameraBackend {
        /// The simulated L515, ray-cast in the simulated carrier's world.
        Sim => "sim",
        /// A librealsense recording (`.bag`, `[camera] path`) played back,
        /// read in pure Rust; every build has it.
        Bag => "bag",
        /// The live L515 through librealsense 2.54; only a build with
        /// `--features realsense` can start it (others refuse at start).
        Realsense => "realsense",
    }
}

backends! {
    /// What drives the mobile base.
    BaseBackend {
        /// The simulated base, in the simulated carrier's world.
        Sim => "sim",
        /// ROS 2 Nav2's `NavigateToPose` action and a pose topic, over
        /// DDS (only a build with the `ros2` feature can start it), or the
        /// simulated Nav2 that `run` and the daemon start in-process
        /// (`endpoint = "in-process"`).
        Nav2 => "nav2",
    }
}

backends! {
    /// What drives the MAV.
    MavBackend {
        /// The real Tello SDK 2.0 driver: at the carrier file's
        /// `[tello] drone_addr`, or (`endpoint = "in-process"`) against the
        /// Tello simulator, held by the simulated gripper.
        Tello => "tello",
    }
}

backends! {
    /// The words `[mav] backend` accepts: the MAV's backends, and `sim`,
    /// the old spelling of `backend = "tello"` with
    /// `endpoint = "in-process"`.
    MavBackendWord {
        /// Deprecated: the Tello driver against the in-process simulator.
        Sim => "sim",
        /// [`MavBackend::Tello`].
        Tello => "tello",
    }
}

/// The arm's model, which selects its kinematics and default joint speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ArmModel {
    /// Universal Robots UR3e.
    Ur3e,
    /// Universal Robots UR5e: 0.85 m reach, 5 kg payload (the paper's arm).
    #[default]
    Ur5e,
    /// Universal Robots UR10e.
    Ur10e,
    /// Universal Robots UR16e.
    Ur16e,
}

impl ArmModel {
    /// The model's DH parameters, as Universal Robots publish them.
    pub fn dh(self) -> DhParams {
        match self {
            ArmModel::Ur3e => DhParams::ur3e(),
            ArmModel::Ur5e => DhParams::ur5e(),
            ArmModel::Ur10e => DhParams::ur10e(),
            ArmModel::Ur16e => DhParams::ur16e(),
        }
    }

    /// The model's rated joint speeds, in degrees per second, base joint
    /// first (the e-Series user manuals' technical specifications).
    fn max_velocity_deg_s(self) -> [f64; 6] {
        match self {
            ArmModel::Ur3e => [180.0, 180.0, 180.0, 360.0, 360.0, 360.0],
            ArmModel::Ur5e => [180.0; 6],
            ArmModel::Ur10e | ArmModel::Ur16e => [120.0, 120.0, 180.0, 180.0, 180.0, 180.0],
        }
    }

    /// [`ArmModel::max_velocity_deg_s`] in radians per second.
    pub fn max_velocity_rad_s(self) -> [f64; 6] {
        self.max_velocity_deg_s().map(f64::to_radians)
    }
}

impl Choice for ArmModel {
    const ALL: &'static [Self] = &[
        ArmModel::Ur3e,
        ArmModel::Ur5e,
        ArmModel::Ur10e,
        ArmModel::Ur16e,
    ];

    fn name(self) -> &'static str {
        match self {
            ArmModel::Ur3e => "ur3e",
            ArmModel::Ur5e => "ur5e",
            ArmModel::Ur10e => "ur10e",
            ArmModel::Ur16e => "ur16e",
        }
    }

    fn unknown_message(raw: &str, accepted: &str) -> String {
        format!("unknown arm model {raw:?}; accepted: {accepted}")
    }
}

/// A name that is no arm model [`ArmModel`] knows.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}", ArmModel::unknown_message(name, &ArmModel::names()))]
pub struct UnknownArmModel {
    pub name: String,
}

impl ArmModel {
    /// The names files use, comma-separated.
    fn names() -> String {
        let names: Vec<&str> = ArmModel::ALL.iter().map(|m| m.name()).collect();
        names.join(", ")
    }
}

impl std::str::FromStr for ArmModel {
    type Err = UnknownArmModel;

    /// A model by the name files use (`ur5e`); the error lists the names.
    fn from_str(name: &str) -> Result<Self, UnknownArmModel> {
        ArmModel::ALL
            .iter()
            .copied()
            .find(|m| m.name() == name)
            .ok_or_else(|| UnknownArmModel {
                name: name.to_owned(),
            })
    }
}

impl fmt::Display for ArmModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where the planner treats unknown voxels as obstacles, by the names a
/// mission's `planning.unknown_space` uses. The validated form,
/// [`super::mission::UnknownSpace`], carries the margin too.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub(crate) enum UnknownSpaceMode {
    /// Everywhere in the planning region.
    #[default]
    Obstacle,
    /// Only in the launch search region around L0, grown by a margin.
    ObstacleInLaunchRegion,
}

impl Choice for UnknownSpaceMode {
    const ALL: &'static [Self] = &[
        UnknownSpaceMode::Obstacle,
        UnknownSpaceMode::ObstacleInLaunchRegion,
    ];

    fn name(self) -> &'static str {
        match self {
            UnknownSpaceMode::Obstacle => "obstacle",
            UnknownSpaceMode::ObstacleInLaunchRegion => "obstacle_in_launch_region",
        }
    }

    fn unknown_message(raw: &str, accepted: &str) -> String {
        format!("unknown treatment of unknown space {raw:?}; accepted: {accepted}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::source::ConfigPath;
    use crate::config::validate::Checker;

    #[test]
    fn names_round_trip_and_unknown_names_list_the_accepted_ones() {
        let mut ck = Checker::default();
        let p = ConfigPath::root().key("arm").key("backend");
        assert_eq!(
            ck.choice(&p, Some("sim".into()), ArmBackend::Sim),
            ArmBackend::Sim
        );
        ck.choice(&p, Some("rtde".into()), ArmBackend::Sim);
        let m = ConfigPath::root().key("arm").key("model");
        assert_eq!(
            ck.choice(&m, Some("ur10e".into()), ArmModel::Ur5e),
            ArmModel::Ur10e
        );
        assert_eq!(ck.choice(&m, None, ArmModel::Ur5e), ArmModel::Ur5e);
        ck.choice(&m, Some("UR5e".into()), ArmModel::Ur5e);
        let messages: Vec<String> = ck
            .into_problems()
            .into_iter()
            .map(|p| format!("{}: {}", p.path, p.message))
            .collect();
        assert_eq!(
            messages,
            [
                "arm.backend: unknown backend \"rtde\"; this build has: sim, ur",
                "arm.model: unknown arm model \"UR5e\"; accepted: ur3e, ur5e, ur10e, ur16e",
            ]
        );
        assert_eq!(ArmModel::Ur16e.to_string(), "ur16e");
        assert_eq!("ur10e".parse(), Ok(ArmModel::Ur10e));
        assert_eq!(
            "UR5e".parse::<ArmModel>().map_err(|e| e.to_string()),
            Err("unknown arm model \"UR5e\"; accepted: ur3e, ur5e, ur10e, ur16e".to_owned())
        );
        assert_eq!(ArmBackend::Sim.to_string(), "sim");
    }
}
