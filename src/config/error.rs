//! Errors of configuration files: each names the file, and where it can, the
//! line, column and key path of the offending value.
//!
//! The rendering is fixed, because operators and tests read it:
//! `missions/x.toml:12:11: launch.voxel_m: must be between 0.01 and 0.5, got 2.0`.
//! Callers that need to react to an error branch on [`ErrorKind`], never on
//! the message.

use std::fmt;

/// A 1-based line and column (columns count characters, not bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Location {
    /// 1-based line.
    pub line: usize,
    /// 1-based column, in characters.
    pub column: usize,
}

impl Location {
    /// The start of a file.
    pub const START: Location = Location { line: 1, column: 1 };
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// What went wrong, for callers that branch on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The file could not be read (missing, unreadable, not UTF-8).
    Io(std::io::ErrorKind),
    /// The reader has no file descriptor left (EMFILE, ENFILE): the file
    /// is not at fault.
    OutOfDescriptors,
    /// The file name has no `.toml`, `.yaml` or `.yml` extension.
    UnsupportedFormat,
    /// The text is not valid TOML or YAML (or uses YAML features we refuse).
    Syntax,
    /// The content is neither a carrier nor a mission.
    UnknownFileKind,
    /// A key the schema does not have (usually a typo).
    UnknownKey,
    /// A required key is absent.
    MissingKey,
    /// A value of the wrong type or shape (a string for a number, two
    /// coordinates for three).
    WrongType,
    /// A well-typed value outside its allowed range or set.
    Invalid,
}

/// One problem in one file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}", Rendered(self))]
pub struct ConfigError {
    /// The file as the user named it (e.g. on the command line).
    pub file: String,
    /// Where in the file, when known.
    pub location: Option<Location>,
    /// The key path (`launch.voxel_m`, `scout.waypoints[1].xyz_m[2]`); empty
    /// for errors about the file as a whole.
    pub path: String,
    /// What went wrong, for branching.
    pub kind: ErrorKind,
    /// The human explanation, without file, location or path.
    pub message: String,
}

impl ConfigError {
    /// An error about the file as a whole (no location, no path).
    pub(crate) fn whole_file(file: &str, kind: ErrorKind, message: impl Into<String>) -> Self {
        ConfigError {
            file: file.to_owned(),
            location: None,
            path: String::new(),
            kind,
            message: message.into(),
        }
    }
}

struct Rendered<'a>(&'a ConfigError);

impl fmt::Display for Rendered<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let e = self.0;
        f.write_str(&e.file)?;
        if let Some(location) = e.location {
            write!(f, ":{location}")?;
        }
        f.write_str(": ")?;
        if !e.path.is_empty() {
            write!(f, "{}: ", e.path)?;
        }
        f.write_str(&e.message)
    }
}

/// All the problems found in one file, in file order; never empty.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}", Lines(&self.0))]
pub struct ConfigErrors(Vec<ConfigError>);

impl ConfigErrors {
    /// Wraps a list of errors, sorted by location; `None` if it is empty.
    pub(crate) fn from_vec(mut errors: Vec<ConfigError>) -> Option<Self> {
        if errors.is_empty() {
            return None;
        }
        // Stable: errors without a location keep their order, first.
        errors.sort_by_key(|e| e.location);
        Some(ConfigErrors(errors))
    }

    /// Wraps a single error.
    pub(crate) fn one(error: ConfigError) -> Self {
        ConfigErrors(vec![error])
    }

    /// The errors, in file order.
    pub fn errors(&self) -> &[ConfigError] {
        &self.0
    }

    /// Iterates over the errors, in file order.
    pub fn iter(&self) -> std::slice::Iter<'_, ConfigError> {
        self.0.iter()
    }

    /// The number of errors (at least 1).
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Always `false`: there is at least one error.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The errors, by value.
    pub fn into_vec(self) -> Vec<ConfigError> {
        self.0
    }
}

impl From<ConfigError> for ConfigErrors {
    fn from(error: ConfigError) -> Self {
        ConfigErrors::one(error)
    }
}

impl IntoIterator for ConfigErrors {
    type Item = ConfigError;
    type IntoIter = std::vec::IntoIter<ConfigError>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.into_iter()
    }
}

impl<'a> IntoIterator for &'a ConfigErrors {
    type Item = &'a ConfigError;
    type IntoIter = std::slice::Iter<'a, ConfigError>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.iter()
    }
}

struct Lines<'a>(&'a [ConfigError]);

impl fmt::Display for Lines<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str("\n")?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error(location: Option<Location>, path: &str) -> ConfigError {
        ConfigError {
            file: "missions/x.toml".into(),
            location,
            path: path.into(),
            kind: ErrorKind::Invalid,
            message: "must be between 0.01 and 0.5, got 2.0".into(),
        }
    }

    #[test]
    fn renders_file_location_path_message() {
        let e = error(
            Some(Location {
                line: 12,
                column: 9,
            }),
            "launch.voxel_m",
        );
        assert_eq!(
            e.to_string(),
            "missions/x.toml:12:9: launch.voxel_m: must be between 0.01 and 0.5, got 2.0"
        );
    }

    #[test]
    fn omits_what_is_unknown() {
        assert_eq!(
            error(None, "").to_string(),
            "missions/x.toml: must be between 0.01 and 0.5, got 2.0"
        );
    }

    #[test]
    fn errors_sort_by_location_and_render_one_per_line() {
        let late = error(Some(Location { line: 9, column: 1 }), "b");
        let early = error(Some(Location { line: 2, column: 5 }), "a");
        let Some(all) = ConfigErrors::from_vec(vec![late, early]) else {
            panic!("not empty");
        };
        let text = all.to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert!(lines[0].starts_with("missions/x.toml:2:5: a: "));
        assert!(ConfigErrors::from_vec(Vec::new()).is_none());
    }
}
