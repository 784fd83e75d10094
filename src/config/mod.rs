//! Carrier and mission files: schema, validation, and errors that point at
//! `file:line:column`.
//!
//! Two kinds of file describe a deployment: a *carrier* file (what the
//! robot is; every key optional, [`Carrier::builtin`] is the default) and a
//! *mission* file (what to do). Both are TOML (`.toml`) or YAML (`.yaml`,
//! `.yml`) with the same schema.
//!
//! The pipeline (ripgrep's raw → validated):
//! 1. `source`: TOML or YAML → one tree whose keys and values carry their
//!    line and column;
//! 2. `de`: serde deserializes the raw structs (`deny_unknown_fields`
//!    everywhere) from that tree, with serde_path_to_error for the key path;
//! 3. `carrier` / `mission`: raw → validated types in SI units and radians
//!    (degrees are converted here and nowhere else), every range checked,
//!    every number finite;
//! 4. every problem is located through the tree and reported as
//!    `file:line:column: key.path: message`, all of a file's problems at once.
//!
//! Nothing here panics on any input; nesting is bounded before it is built.

mod arm;
mod base;
mod camera;
mod carrier;
mod choices;
mod collision;
mod de;
mod devices;
mod endpoint;
mod error;
mod gripper;
mod load;
mod mav;
mod mission;
mod navigate;
mod pair;
mod ros2;
mod scene;
mod source;
mod table;
mod validate;

use std::path::Path;

pub use arm::UrSettings;
pub use base::Nav2Settings;
pub use camera::{BagSettings, CameraDriverSettings, L515_RANGE_M, RealSenseSettings};
pub use carrier::{ArmConfig, BaseConfig, CameraConfig, Carrier, GripperConfig};
pub use choices::{ArmBackend, ArmModel, BaseBackend, CameraBackend, GripperBackend, MavBackend};
pub use collision::{CarrierBox, CollisionConfig};
pub use devices::{
    Access, DaemonSettings, ObstacleWhen, SimObstacle, SimSettings, TelloSimSettings,
};
pub use endpoint::Endpoint;
pub use error::{ConfigError, ConfigErrors, ErrorKind, Location};
pub use gripper::{DEFAULT_RTU_TCP_PORT, RobotiqSettings, RtuPlace};
pub use mav::MavConfig;
pub use mission::{
    ConfirmConfig, LaunchConfig, MappingConfig, Mission, OnAbortGripped, PickUpConfig,
    PlanningConfig, ReleaseConfig, ScoutConfig, SearchRegion, SiteConfig, Timeouts, UnknownSpace,
    Waypoint,
};
pub use navigate::NavigateConfig;
pub use ros2::Ros2Settings;
pub use source::Format;

/// Which of the two file kinds a file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    Carrier,
    Mission,
    /// A test or simulation world (boxes and a floor).
    Scene,
}

/// Top-level keys only a mission has.
const MISSION_KEYS: [&str; 2] = ["launch", "site"];
/// Top-level keys only a scene has.
const SCENE_KEYS: [&str; 2] = ["boxes", "bounds"];
/// Top-level keys only a carrier has.
const CARRIER_KEYS: [&str; 7] = [
    "arm",
    "gripper",
    "camera",
    "mav",
    "base",
    "collision",
    "ros2",
];

/// Reads and validates a carrier file.
///
/// # Errors
/// Every problem of the file, or the one that stopped reading it.
pub fn load_carrier(path: impl AsRef<Path>) -> Result<Carrier, ConfigErrors> {
    let (file, text, format) = read(path.as_ref())?;
    let mut carrier = carrier_from_str(&text, &file, format)?;
    // A recording's path is relative to the carrier file's folder.
    if let Some(bag) = &mut carrier.camera.driver.bag
        && bag.path.is_relative()
        && let Some(folder) = path.as_ref().parent()
    {
        bag.path = folder.join(&bag.path);
    }
    Ok(carrier)
}

/// Reads and validates a mission file.
///
/// # Errors
/// Every problem of the file, or the one that stopped reading it.
pub fn load_mission(path: impl AsRef<Path>) -> Result<Mission, ConfigErrors> {
    let (file, text, format) = read(path.as_ref())?;
    mission_from_str(&text, &file, format)
}

/// Reads and validates a mission file for `carrier`: the mission's own
/// rules, then the rules that tie it to the carrier that flies it (the
/// grasp force at most the gripper's), each located in the mission file.
/// `check`, `run` and the daemon all load missions this way.
///
/// # Errors
/// Every problem of the file, or the one that stopped reading it.
pub fn load_mission_for(
    path: impl AsRef<Path>,
    carrier: &Carrier,
) -> Result<Mission, ConfigErrors> {
    let (file, text, format) = read(path.as_ref())?;
    mission_for_carrier_from_str(&text, &file, format, carrier)
}

/// [`load_mission_for`] on text; `file` names it in errors.
///
/// # Errors
/// Every problem of the text, or the syntax error that stopped parsing.
pub fn mission_for_carrier_from_str(
    text: &str,
    file: &str,
    format: Format,
    carrier: &Carrier,
) -> Result<Mission, ConfigErrors> {
    let tree = load::parse_tree(file, text, format)?;
    load::load_tree_with(file, tree, |m: &Mission, ck| pair::check(m, carrier, ck))
}

/// Reads and validates a scene file.
///
/// # Errors
/// Every problem of the file, or the one that stopped reading it.
pub fn load_scene(path: impl AsRef<Path>) -> Result<mavlaunch_hal::Scene, ConfigErrors> {
    let (file, text, format) = read(path.as_ref())?;
    scene_from_str(&text, &file, format)
}

/// Validates scene text; `file` names it in errors.
///
/// # Errors
/// Every problem of the text, or the syntax error that stopped parsing.
pub fn scene_from_str(
    text: &str,
    file: &str,
    format: Format,
) -> Result<mavlaunch_hal::Scene, ConfigErrors> {
    load::load_tree(file, load::parse_tree(file, text, format)?)
}

/// Validates carrier text; `file` names it in errors.
///
/// # Errors
/// Every problem of the text, or the syntax error that stopped parsing.
pub fn carrier_from_str(text: &str, file: &str, format: Format) -> Result<Carrier, ConfigErrors> {
    load::load_tree(file, load::parse_tree(file, text, format)?)
}

/// Validates mission text; `file` names it in errors.
///
/// # Errors
/// Every problem of the text, or the syntax error that stopped parsing.
pub fn mission_from_str(text: &str, file: &str, format: Format) -> Result<Mission, ConfigErrors> {
    load::load_tree(file, load::parse_tree(file, text, format)?)
}

/// Tells a carrier file from a mission file by its top-level keys: `launch`
/// or `site` make a mission; otherwise any of `arm`, `gripper`, `camera`,
/// `mav`, `base`, `collision`, `ros2` make a carrier.
///
/// # Errors
/// The file cannot be read or parsed, or has none of those keys.
pub fn detect_kind(path: impl AsRef<Path>) -> Result<FileKind, ConfigErrors> {
    let (file, text, format) = read(path.as_ref())?;
    detect_kind_from_str(&text, &file, format)
}

/// [`detect_kind`] for text; `file` names it in errors.
///
/// # Errors
/// The text cannot be parsed, or has none of the telling keys.
pub fn detect_kind_from_str(
    text: &str,
    file: &str,
    format: Format,
) -> Result<FileKind, ConfigErrors> {
    let tree = load::parse_tree(file, text, format)?;
    let has = |keys: &[&str]| tree.keys().any(|k| keys.contains(&k));
    if has(&MISSION_KEYS) {
        Ok(FileKind::Mission)
    } else if has(&SCENE_KEYS) {
        Ok(FileKind::Scene)
    } else if has(&CARRIER_KEYS) {
        Ok(FileKind::Carrier)
    } else {
        Err(ConfigError::whole_file(
            file,
            ErrorKind::UnknownFileKind,
            "neither a mission, a scene nor a carrier: a mission has a top-level `launch` or \
             `site` key, a scene `boxes` or `bounds`, a carrier one of `arm`, `gripper`, \
             `camera`, `mav`, `base`, `collision`, `ros2`",
        )
        .into())
    }
}

/// The largest configuration file read, in bytes (1 MiB).
const MAX_FILE_BYTES: u64 = 1 << 20;

/// The display name, text and format of a file: a regular file (a FIFO or
/// a device is refused, without blocking on it) of at most 1 MiB.
fn read(path: &Path) -> Result<(String, String, Format), ConfigErrors> {
    let file = path.display().to_string();
    let Some(format) = Format::from_path(path) else {
        return Err(ConfigError::whole_file(
            &file,
            ErrorKind::UnsupportedFormat,
            "unsupported file type; expected a .toml, .yaml or .yml file",
        )
        .into());
    };
    let refuse = |kind: std::io::ErrorKind, message: String| -> ConfigErrors {
        ConfigError::whole_file(&file, ErrorKind::Io(kind), message).into()
    };
    let text = crate::input::read_regular_text(path, MAX_FILE_BYTES).map_err(|e| {
        let message = match &e {
            crate::input::ReadError::TooLarge { .. } => "cannot read: larger than 1 MiB".to_owned(),
            other => other.to_string(),
        };
        match &e {
            // The reader ran out of descriptors: the file is not at fault.
            crate::input::ReadError::Io(io) if crate::resources::is_out_of_fds(io) => {
                ConfigError::whole_file(&file, ErrorKind::OutOfDescriptors, message).into()
            }
            _ => refuse(e.kind(), message),
        }
    })?;
    Ok((file, text, format))
}

#[cfg(test)]
mod tests;
