//! The depth camera's driver settings in the carrier's `[camera]` table:
//! the recording a `bag` camera plays, and the live `realsense` L515's
//! device, depth mode and timeouts. A key that belongs to another backend
//! than the one chosen is an error, so a setting is never silently unused.

use std::path::PathBuf;
use std::time::Duration;

use mavlaunch_hal::camera::realsense::Pace;

use super::carrier::RawCameraDriver;
use super::choices::CameraBackend;
use super::source::ConfigPath;
use super::validate::Checker;

/// The L515's depth range (0.25 m to 9 m).
pub const L515_RANGE_M: (f64, f64) = (0.25, 9.0);
/// The longest a file may make the camera wait for a frame.
const MAX_FRAME_TIMEOUT_SECS: f64 = 60.0;

/// The `bag` backend: a librealsense recording played as the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct BagSettings {
    /// The `.bag` file. `load_carrier` resolves a relative path against
    /// the carrier file's folder.
    pub path: PathBuf,
    pub pace: Pace,
}

/// The `realsense` backend: the live L515 through librealsense.
#[derive(Debug, Clone, PartialEq)]
pub struct RealSenseSettings {
    /// The camera's serial number; the first camera found when absent.
    pub serial: Option<String>,
    /// The depth mode: 640 × 480 or 320 × 240.
    pub width_px: u32,
    pub height_px: u32,
    pub frame_rate_hz: u32,
    /// A frame that does not arrive within this is a `Timeout`.
    pub frame_timeout: Duration,
}

impl Default for RealSenseSettings {
    fn default() -> Self {
        Self {
            serial: None,
            width_px: 640,
            height_px: 480,
            frame_rate_hz: 30,
            frame_timeout: Duration::from_secs(1),
        }
    }
}

/// The driver settings of `[camera]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraDriverSettings {
    /// Depths kept, metres (`min_range_m`, `max_range_m`); the others are
    /// NaN. For the `bag` and `realsense` backends (the simulated camera's
    /// range is its model's).
    pub range_m: (f64, f64),
    /// Set when the backend is `bag`.
    pub bag: Option<BagSettings>,
    pub realsense: RealSenseSettings,
}

impl Default for CameraDriverSettings {
    fn default() -> Self {
        Self {
            range_m: L515_RANGE_M,
            bag: None,
            realsense: RealSenseSettings::default(),
        }
    }
}

/// Validates the driver keys of `[camera]` (at `at`) for `backend`.
pub(super) fn camera_driver(
    ck: &mut Checker,
    at: &ConfigPath,
    backend: CameraBackend,
    raw: RawCameraDriver,
) -> CameraDriverSettings {
    let d = CameraDriverSettings::default();
    let only_for = |ck: &mut Checker, key: &str, given: bool, backends: &[CameraBackend]| {
        if given && !backends.contains(&backend) {
            let names: Vec<&str> = backends.iter().map(|b| backend_name(*b)).collect();
            ck.invalid(
                &at.key(key),
                format!(
                    "only for backend {} (this table's backend is {:?})",
                    names.join(" or "),
                    backend_name(backend)
                ),
            );
        }
    };
    use CameraBackend::{Bag, Realsense};
    only_for(ck, "path", raw.path.is_some(), &[Bag]);
    only_for(ck, "pace", raw.pace.is_some(), &[Bag]);
    only_for(
        ck,
        "min_range_m",
        raw.min_range_m.is_some(),
        &[Bag, Realsense],
    );
    only_for(
        ck,
        "max_range_m",
        raw.max_range_m.is_some(),
        &[Bag, Realsense],
    );
    only_for(ck, "serial", raw.serial.is_some(), &[Realsense]);
    only_for(ck, "resolution", raw.resolution.is_some(), &[Realsense]);
    only_for(
        ck,
        "frame_rate_hz",
        raw.frame_rate_hz.is_some(),
        &[Realsense],
    );
    only_for(
        ck,
        "frame_timeout_secs",
        raw.frame_timeout_secs.is_some(),
        &[Realsense],
    );

    let min = raw.min_range_m.map_or(d.range_m.0, |v| {
        ck.between(&at.key("min_range_m"), v, 0.0, L515_RANGE_M.1)
    });
    let max = raw.max_range_m.map_or(d.range_m.1, |v| {
        ck.positive_at_most(&at.key("max_range_m"), v, L515_RANGE_M.1)
    });
    if min >= max {
        let key = if raw.max_range_m.is_some() {
            "max_range_m"
        } else {
            "min_range_m"
        };
        ck.invalid(
            &at.key(key),
            format!("the range must not be empty: min_range_m {min} >= max_range_m {max}"),
        );
    }

    let bag = (backend == Bag).then(|| {
        let path = match raw.path {
            Some(p) if p.trim().is_empty() => {
                ck.invalid(&at.key("path"), "must not be empty");
                PathBuf::new()
            }
            Some(p) => PathBuf::from(p),
            None => {
                ck.invalid(
                    &at.key("backend"),
                    "the bag backend needs `path = \"….bag\"`, the recording to play",
                );
                PathBuf::new()
            }
        };
        let pace = match raw.pace.as_deref() {
            None | Some("as_fast_as_asked") => Pace::AsFastAsAsked,
            Some("recorded") => Pace::Recorded,
            Some(other) => {
                ck.invalid(
                    &at.key("pace"),
                    format!("must be \"as_fast_as_asked\" or \"recorded\", got {other:?}"),
                );
                Pace::AsFastAsAsked
            }
        };
        BagSettings { path, pace }
    });

    let r = RealSenseSettings::default();
    let (width_px, height_px) = resolution(
        ck,
        &at.key("resolution"),
        raw.resolution.as_deref(),
        (r.width_px, r.height_px),
    );
    let realsense = RealSenseSettings {
        serial: raw.serial.map(|s| ck.name(&at.key("serial"), s)),
        width_px,
        height_px,
        frame_rate_hz: raw.frame_rate_hz.map_or(r.frame_rate_hz, |v| {
            ck.count_between(&at.key("frame_rate_hz"), v, 1, 30) as u32
        }),
        frame_timeout: raw.frame_timeout_secs.map_or(r.frame_timeout, |v| {
            let secs =
                ck.positive_at_most(&at.key("frame_timeout_secs"), v, MAX_FRAME_TIMEOUT_SECS);
            Duration::try_from_secs_f64(secs).unwrap_or(r.frame_timeout)
        }),
    };
    CameraDriverSettings {
        range_m: (min, max),
        bag,
        realsense,
    }
}

fn backend_name(b: CameraBackend) -> &'static str {
    use super::validate::Choice;
    b.name()
}

/// `resolution`: one of the L515's depth modes, "640x480" or "320x240",
/// as (width, height) in pixels; `default` when not given (or invalid).
pub(super) fn resolution(
    ck: &mut Checker,
    path: &ConfigPath,
    raw: Option<&str>,
    default: (u32, u32),
) -> (u32, u32) {
    match raw {
        None => default,
        Some("640x480") => (640, 480),
        Some("320x240") => (320, 240),
        Some(other) => {
            ck.invalid(
                path,
                format!(
                    "must be \"640x480\" or \"320x240\" (the L515's depth modes), got {other:?}"
                ),
            );
            default
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Carrier, ConfigErrors, Format, carrier_from_str};

    fn toml(text: &str) -> Result<Carrier, ConfigErrors> {
        carrier_from_str(text, "c.toml", Format::Toml)
    }

    fn errors(text: &str) -> Vec<String> {
        match toml(text) {
            Ok(c) => panic!("expected errors, got {:?}", c.camera),
            Err(e) => e.iter().map(ToString::to_string).collect(),
        }
    }

    #[test]
    fn a_bag_camera_plays_its_path_and_a_realsense_one_has_its_mode() {
        let c = toml("[camera]\nbackend = \"bag\"\npath = \"rec/lab.bag\"\npace = \"recorded\"\nmax_range_m = 3\n")
            .unwrap();
        assert_eq!(c.camera.backend, CameraBackend::Bag);
        let bag = c.camera.driver.bag.clone().unwrap();
        assert_eq!(bag.path, PathBuf::from("rec/lab.bag"));
        assert_eq!(bag.pace, Pace::Recorded);
        assert_eq!(c.camera.driver.range_m, (0.25, 3.0));

        let c = toml(
            "[camera]\nbackend = \"realsense\"\nserial = \"f0123456\"\nresolution = \"320x240\"\n\
             frame_rate_hz = 30\nframe_timeout_secs = 0.5\nmin_range_m = 0.3\n",
        )
        .unwrap();
        let r = &c.camera.driver.realsense;
        assert_eq!(r.serial.as_deref(), Some("f0123456"));
        assert_eq!((r.width_px, r.height_px, r.frame_rate_hz), (320, 240, 30));
        assert_eq!(r.frame_timeout, Duration::from_millis(500));
        assert_eq!(c.camera.driver.range_m, (0.3, 9.0));
        assert_eq!(c.camera.driver.bag, None);
        assert_eq!(
            Carrier::builtin().camera.driver,
            CameraDriverSettings::default()
        );
    }

    #[test]
    fn every_camera_key_is_checked_where_it_is_written() {
        assert_eq!(
            errors("[camera]\nbackend = \"bag\"\n"),
            [
                "c.toml:2:11: camera.backend: the bag backend needs `path = \"….bag\"`, the recording to play"
            ]
        );
        assert_eq!(
            errors(
                "[camera]\nbackend = \"bag\"\npath = \"\"\npace = \"slow\"\nserial = \"x\"\n\
                 min_range_m = 5\nmax_range_m = 4\n"
            ),
            [
                "c.toml:3:8: camera.path: must not be empty",
                "c.toml:4:8: camera.pace: must be \"as_fast_as_asked\" or \"recorded\", got \"slow\"",
                "c.toml:5:10: camera.serial: only for backend realsense (this table's backend is \"bag\")",
                "c.toml:7:15: camera.max_range_m: the range must not be empty: min_range_m 5 >= max_range_m 4",
            ]
        );
        assert_eq!(
            errors(
                "[camera]\nbackend = \"realsense\"\nresolution = \"1024x768\"\nframe_rate_hz = 60\n\
                 frame_timeout_secs = 0\npath = \"a.bag\"\nmax_range_m = 12\n"
            ),
            [
                "c.toml:3:14: camera.resolution: must be \"640x480\" or \"320x240\" (the L515's depth modes), got \"1024x768\"",
                "c.toml:4:17: camera.frame_rate_hz: must be between 1 and 30, got 60",
                "c.toml:5:22: camera.frame_timeout_secs: must be greater than 0 and at most 60, got 0.0",
                "c.toml:6:8: camera.path: only for backend bag (this table's backend is \"realsense\")",
                "c.toml:7:15: camera.max_range_m: must be greater than 0 and at most 9, got 12.0",
            ]
        );
        assert_eq!(
            errors("[camera]\nmax_range_m = 3\nbag_path = \"x\"\n").len(),
            2,
            "an unknown key and a key of another backend"
        );
    }
}
