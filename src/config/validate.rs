//! The rules shared by every validation: ranges, finiteness, non-empty lists,
//! poses, names from a closed set. A [`Checker`] collects every problem with
//! its path, so one pass reports all of them; values that fail a rule are
//! still returned (the result is discarded when any problem was found).

use mavlaunch_hal::{Pose, pose_from_xyz_rpy};
use serde::Deserialize;

use super::error::ErrorKind;
use super::source::{ConfigPath, Target};

/// A validation problem, not yet located in the file.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Problem {
    pub(crate) path: ConfigPath,
    pub(crate) target: Target,
    pub(crate) kind: ErrorKind,
    pub(crate) message: String,
    /// For a missing key: the key, under `path` (the table).
    pub(crate) missing_key: Option<String>,
}

/// Collects problems while raw values become validated ones.
#[derive(Debug, Default)]
pub(crate) struct Checker {
    problems: Vec<Problem>,
    /// Deprecated spellings that still load, with their new spelling.
    deprecations: Vec<Problem>,
}

/// A pose as files write it: `{ xyz_m = [x, y, z], rpy_deg = [roll, pitch, yaw] }`,
/// both optional (zeros), rotation `Rz(yaw) * Ry(pitch) * Rx(roll)`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table with `xyz_m` and `rpy_deg`")]
pub(crate) struct RawPose {
    pub(crate) xyz_m: Option<[f64; 3]>,
    pub(crate) rpy_deg: Option<[f64; 3]>,
}

/// The pose a file's `{ xyz_m, rpy_deg }` means: degrees become radians
/// here and nowhere else.
pub(crate) fn pose_from_xyz_rpy_deg(xyz_m: [f64; 3], [roll, pitch, yaw]: [f64; 3]) -> Pose {
    pose_from_xyz_rpy(
        xyz_m,
        roll.to_radians(),
        pitch.to_radians(),
        yaw.to_radians(),
    )
}

/// Longest timeout of a device's table, in seconds.
pub(crate) const MAX_DEVICE_TIMEOUT_SECS: f64 = 600.0;

/// Largest magnitude of an angle in degrees, anywhere.
pub(crate) const MAX_ANGLE_DEG: f64 = 360.0;

impl Checker {
    pub(crate) fn into_problems(self) -> Vec<Problem> {
        self.problems
    }

    pub(crate) fn has_problems(&self) -> bool {
        !self.problems.is_empty()
    }

    /// The deprecated spellings found, which the loader reports as
    /// warnings; taken out, so they are reported once.
    pub(crate) fn take_deprecations(&mut self) -> Vec<Problem> {
        std::mem::take(&mut self.deprecations)
    }

    /// A key renamed from `old_key` to `new_key` in `table`: the value
    /// given and the key it was given under. The old spelling still loads,
    /// with a deprecation note; both given is an error naming both.
    pub(crate) fn renamed<T>(
        &mut self,
        table: &ConfigPath,
        (new_key, new): (&'static str, Option<T>),
        (old_key, old): (&'static str, Option<T>),
    ) -> (&'static str, Option<T>) {
        match (new, old) {
            (Some(_), Some(_)) => {
                self.invalid(
                    &table.key(old_key),
                    format!("give `{new_key}` or its old spelling `{old_key}`, not both"),
                );
                (new_key, None)
            }
            (None, Some(old)) => {
                self.deprecated(
                    &table.key(old_key),
                    format!("`{old_key}` is deprecated; write `{new_key}`"),
                );
                (old_key, Some(old))
            }
            (new, None) => (new_key, new),
        }
    }

    /// Notes that the key at `path` is an old spelling, which still loads;
    /// `message` names the new spelling.
    pub(crate) fn deprecated(&mut self, path: &ConfigPath, message: impl Into<String>) {
        self.deprecations.push(Problem {
            path: path.clone(),
            target: Target::Key,
            kind: ErrorKind::Invalid,
            message: message.into(),
            missing_key: None,
        });
    }

    /// Records a problem with the value at `path`.
    pub(crate) fn invalid(&mut self, path: &ConfigPath, message: impl Into<String>) {
        self.problems.push(Problem {
            path: path.clone(),
            target: Target::Value,
            kind: ErrorKind::Invalid,
            message: message.into(),
            missing_key: None,
        });
    }

    /// A required key of the table at `table`: records "missing required
    /// key" (located at the table) when absent. Required keys are `Option`
    /// in the raw structs so that all missing keys are reported, not only
    /// serde's first.
    pub(crate) fn required<T>(
        &mut self,
        table: &ConfigPath,
        key: &str,
        value: Option<T>,
    ) -> Option<T> {
        if value.is_none() {
            self.problems.push(Problem {
                path: table.clone(),
                target: Target::Entry,
                kind: ErrorKind::MissingKey,
                message: format!("missing required key `{key}`"),
                missing_key: Some(key.to_owned()),
            });
        }
        value
    }

    /// Whether `value` is finite; records a problem if not.
    pub(crate) fn finite(&mut self, path: &ConfigPath, value: f64) -> bool {
        if !value.is_finite() {
            self.invalid(path, format!("must be a finite number, got {value:?}"));
        }
        value.is_finite()
    }

    /// `value` in `[low, high]`.
    pub(crate) fn between(&mut self, path: &ConfigPath, value: f64, low: f64, high: f64) -> f64 {
        if self.finite(path, value) && !(low..=high).contains(&value) {
            self.invalid(
                path,
                format!("must be between {low} and {high}, got {value:?}"),
            );
        }
        value
    }

    /// A device's timeout key in seconds, in `(0, 600]`; absent,
    /// `default`.
    pub(crate) fn timeout(
        &mut self,
        path: &ConfigPath,
        raw: Option<f64>,
        default: std::time::Duration,
    ) -> std::time::Duration {
        let Some(secs) = raw else { return default };
        let secs = self.positive_at_most(path, secs, MAX_DEVICE_TIMEOUT_SECS);
        std::time::Duration::try_from_secs_f64(secs).unwrap_or(default)
    }

    /// `value` in `(0, high]`.
    pub(crate) fn positive_at_most(&mut self, path: &ConfigPath, value: f64, high: f64) -> f64 {
        self.above_at_most(path, value, 0.0, high)
    }

    /// `value` in `(low, high]`.
    pub(crate) fn above_at_most(
        &mut self,
        path: &ConfigPath,
        value: f64,
        low: f64,
        high: f64,
    ) -> f64 {
        if self.finite(path, value) && !(value > low && value <= high) {
            self.invalid(
                path,
                format!("must be greater than {low} and at most {high}, got {value:?}"),
            );
        }
        value
    }

    /// A whole number in `[low, high]`.
    pub(crate) fn count_between(
        &mut self,
        path: &ConfigPath,
        value: u64,
        low: u64,
        high: u64,
    ) -> u64 {
        if !(low..=high).contains(&value) {
            self.invalid(
                path,
                format!("must be between {low} and {high}, got {value}"),
            );
        }
        value
    }

    /// Each element of `values` in `[low, high]`.
    pub(crate) fn each_between<const N: usize>(
        &mut self,
        path: &ConfigPath,
        values: [f64; N],
        low: f64,
        high: f64,
    ) -> [f64; N] {
        for (i, v) in values.iter().enumerate() {
            self.between(&path.index(i), *v, low, high);
        }
        values
    }

    /// A non-empty list of angles in degrees, each in `[low, high]`,
    /// converted to radians.
    pub(crate) fn angles_rad(
        &mut self,
        path: &ConfigPath,
        values_deg: &[f64],
        low_deg: f64,
        high_deg: f64,
    ) -> Vec<f64> {
        if values_deg.is_empty() {
            self.invalid(path, "must not be empty");
        }
        values_deg
            .iter()
            .enumerate()
            .map(|(i, v)| {
                self.between(&path.index(i), *v, low_deg, high_deg)
                    .to_radians()
            })
            .collect()
    }

    /// A non-blank string.
    pub(crate) fn name(&mut self, path: &ConfigPath, name: String) -> String {
        if name.trim().is_empty() {
            self.invalid(path, "must not be empty");
        }
        name
    }

    /// A pose, each coordinate within `±max_abs_m`; `None` means `default`.
    pub(crate) fn pose(
        &mut self,
        path: &ConfigPath,
        raw: Option<RawPose>,
        default: Pose,
        max_abs_m: f64,
    ) -> Pose {
        let Some(raw) = raw else { return default };
        let xyz_m = self.each_between(
            &path.key("xyz_m"),
            raw.xyz_m.unwrap_or_default(),
            -max_abs_m,
            max_abs_m,
        );
        let [roll, pitch, yaw] = self.each_between(
            &path.key("rpy_deg"),
            raw.rpy_deg.unwrap_or_default(),
            -MAX_ANGLE_DEG,
            MAX_ANGLE_DEG,
        );
        pose_from_xyz_rpy_deg(xyz_m, [roll, pitch, yaw])
    }

    /// One of a closed set of names; `None` means `default`.
    pub(crate) fn choice<T: Choice>(
        &mut self,
        path: &ConfigPath,
        raw: Option<String>,
        default: T,
    ) -> T {
        let Some(raw) = raw else { return default };
        match T::ALL.iter().find(|c| c.name() == raw) {
            Some(choice) => *choice,
            None => {
                let accepted: Vec<&str> = T::ALL.iter().map(|c| c.name()).collect();
                self.invalid(path, T::unknown_message(&raw, &accepted.join(", ")));
                default
            }
        }
    }
}

/// A closed set of names a file may use (backends, arm models).
pub(crate) trait Choice: Copy + 'static {
    /// Every accepted value, in the order messages list them.
    const ALL: &'static [Self];
    /// The name files use.
    fn name(self) -> &'static str;
    /// The message for a name not in the set.
    fn unknown_message(raw: &str, accepted: &str) -> String;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn messages(ck: Checker) -> Vec<String> {
        ck.into_problems()
            .into_iter()
            .map(|p| format!("{}: {}", p.path, p.message))
            .collect()
    }

    #[test]
    fn range_messages() {
        let mut ck = Checker::default();
        let p = ConfigPath::root().key("v");
        ck.between(&p, 2.0, 0.01, 0.5);
        ck.between(&p, 0.5, 0.01, 0.5);
        ck.between(&p, -361.0, -360.0, 360.0);
        ck.positive_at_most(&p, 0.0, 0.3);
        ck.positive_at_most(&p, 0.3, 0.3);
        ck.between(&p, f64::NAN, 0.0, 1.0);
        ck.positive_at_most(&p, f64::INFINITY, 1.0);
        ck.above_at_most(&p, 1.0, 1.0, 5.0);
        ck.above_at_most(&p, 5.0, 1.0, 5.0);
        ck.count_between(&p, 99, 100, 1000);
        ck.count_between(&p, 100, 100, 1000);
        ck.count_between(&p, 1000, 100, 1000);
        ck.count_between(&p, 1001, 100, 1000);
        assert_eq!(
            messages(ck),
            [
                "v: must be between 0.01 and 0.5, got 2.0",
                "v: must be between -360 and 360, got -361.0",
                "v: must be greater than 0 and at most 0.3, got 0.0",
                "v: must be a finite number, got NaN",
                "v: must be a finite number, got inf",
                "v: must be greater than 1 and at most 5, got 1.0",
                "v: must be between 100 and 1000, got 99",
                "v: must be between 100 and 1000, got 1001",
            ]
        );
    }

    #[test]
    fn lists_and_names() {
        let mut ck = Checker::default();
        let p = ConfigPath::root().key("az");
        assert_eq!(
            ck.angles_rad(&p, &[180.0], -180.0, 180.0),
            [std::f64::consts::PI]
        );
        ck.angles_rad(&p, &[], -180.0, 180.0);
        ck.angles_rad(&p, &[0.0, 200.0], -180.0, 180.0);
        ck.name(&ConfigPath::root().key("name"), "  ".into());
        assert_eq!(
            messages(ck),
            [
                "az: must not be empty",
                "az[1]: must be between -180 and 180, got 200.0",
                "name: must not be empty",
            ]
        );
    }

    #[test]
    fn poses_convert_degrees_and_default_missing_parts_to_zero() {
        let mut ck = Checker::default();
        let p = ConfigPath::root().key("pose");
        let raw = RawPose {
            xyz_m: None,
            rpy_deg: Some([0.0, -90.0, 0.0]),
        };
        let pose = ck.pose(&p, Some(raw), Pose::identity(), 10.0);
        let expected = pose_from_xyz_rpy([0.0; 3], 0.0, -std::f64::consts::FRAC_PI_2, 0.0);
        assert!((pose.rotation.angle_to(&expected.rotation)).abs() < 1e-12);
        assert_eq!(pose.translation.vector, nalgebra::Vector3::zeros());
        let raw = RawPose {
            xyz_m: Some([0.0, 11.0, 0.0]),
            rpy_deg: Some([0.0, 0.0, 400.0]),
        };
        ck.pose(&p, Some(raw), Pose::identity(), 10.0);
        assert_eq!(
            messages(ck),
            [
                "pose.xyz_m[1]: must be between -10 and 10, got 11.0",
                "pose.rpy_deg[2]: must be between -360 and 360, got 400.0",
            ]
        );
    }
}
