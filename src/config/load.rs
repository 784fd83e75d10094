//! The pipeline from text to a validated value: parse into the span tree,
//! deserialize the raw serde structs (with paths), validate raw →
//! validated, and locate every problem through the tree.
//!
//! serde stops at its first error. To report all of them, the entry that
//! failed (an unknown key, a value of the wrong type) is removed from the
//! tree and deserialization runs again, until it succeeds. Required keys
//! are `Option`s in the raw structs and checked by validation, so removing
//! one never stops the search, and all missing keys are reported; a key
//! that is "missing" only because it was removed is not reported again.
//! Validation then runs on what remains, so its problems are reported in
//! the same pass as the schema's.

use serde::de::DeserializeOwned;

use super::de::DeError;
use super::error::{ConfigError, ConfigErrors, ErrorKind, Location};
use super::source::{self, ConfigPath, Format, Node, Target, Value};
use super::validate::{Checker, Problem};

/// Stop collecting after this many errors in one file.
const MAX_ERRORS: usize = 50;

/// A validated configuration type and its raw serde form.
pub(crate) trait Schema: Sized {
    type Raw: DeserializeOwned;
    /// Validates, recording every problem in `ck`; the value returned is
    /// only used when there is none.
    fn validate(raw: Self::Raw, ck: &mut Checker) -> Self;
}

/// Parses `text` into its tree, which must be a table at the top level.
pub(crate) fn parse_tree(file: &str, text: &str, format: Format) -> Result<Node, ConfigErrors> {
    let tree = source::parse(text, format).map_err(|e| {
        let syntax = match format {
            Format::Toml => "TOML",
            Format::Yaml => "YAML",
        };
        ConfigError {
            file: file.to_owned(),
            location: e.location,
            path: String::new(),
            kind: ErrorKind::Syntax,
            message: format!("invalid {syntax}: {}", e.message),
        }
    })?;
    if !matches!(tree.value, Value::Map(_)) {
        return Err(ConfigError {
            file: file.to_owned(),
            location: Some(tree.location),
            path: String::new(),
            kind: ErrorKind::WrongType,
            message: "the top level must be a table of keys".to_owned(),
        }
        .into());
    }
    Ok(tree)
}

/// Deserializes and validates a parsed tree.
pub(crate) fn load_tree<S: Schema>(file: &str, tree: Node) -> Result<S, ConfigErrors> {
    load_tree_with(file, tree, |_: &S, _: &mut Checker| {})
}

/// [`load_tree`], then `rules` on the valid value: checks that need more
/// than the file (another file's values), whose problems are located in
/// this file like its own.
pub(crate) fn load_tree_with<S: Schema>(
    file: &str,
    mut tree: Node,
    rules: impl FnOnce(&S, &mut Checker),
) -> Result<S, ConfigErrors> {
    let mut errors = Vec::new();
    let mut removed: Vec<ConfigPath> = Vec::new();
    let raw = loop {
        let error = match serde_path_to_error::deserialize::<_, S::Raw>(&tree) {
            Ok(raw) => break Some(raw),
            Err(error) => error,
        };
        let path = ConfigPath::from_serde(error.path());
        let problem = match error.into_inner() {
            DeError::UnknownKey { field, expected } => Some(Problem {
                message: unknown_key_message(&field, expected),
                path: path.clone(),
                target: Target::Key,
                kind: ErrorKind::UnknownKey,
                missing_key: None,
            }),
            DeError::MissingKey(field) if removed.contains(&path.key(field)) => None,
            DeError::MissingKey(field) => Some(Problem {
                message: format!("missing required key `{field}`"),
                path: path.clone(),
                target: Target::Entry,
                kind: ErrorKind::MissingKey,
                missing_key: Some(field.to_owned()),
            }),
            DeError::Other(message) => Some(Problem {
                message,
                path: path.clone(),
                target: Target::Value,
                kind: ErrorKind::WrongType,
                missing_key: None,
            }),
        };
        if let Some(problem) = problem {
            errors.push(locate(file, &tree, problem));
        }
        match path.through_last_key() {
            Some(skip) if errors.len() < MAX_ERRORS && tree.remove(&skip) => removed.push(skip),
            _ => break None,
        }
    };
    if let Some(raw) = raw {
        let mut ck = Checker::default();
        let value = S::validate(raw, &mut ck);
        for note in ck.take_deprecations() {
            let note = locate(file, &tree, note);
            tracing::warn!("{note}");
        }
        if errors.is_empty() && !ck.has_problems() {
            rules(&value, &mut ck);
        }
        // A key removed above was reported there, not missing.
        let reported = |p: &Problem| {
            p.missing_key
                .as_ref()
                .is_some_and(|key| removed.contains(&p.path.key(key)))
        };
        errors.extend(
            ck.into_problems()
                .into_iter()
                .filter(|p| !reported(p))
                .map(|p| locate(file, &tree, p)),
        );
        if errors.is_empty() {
            return Ok(value);
        }
    }
    match ConfigErrors::from_vec(errors) {
        Some(errors) => Err(errors),
        // Unreachable: a failed deserialization records an error or follows
        // a removal that did; keep a message rather than a panic.
        None => {
            Err(
                ConfigError::whole_file(file, ErrorKind::Syntax, "cannot be read as configuration")
                    .into(),
            )
        }
    }
}

fn locate(file: &str, tree: &Node, problem: Problem) -> ConfigError {
    let location: Location = tree.locate(&problem.path, problem.target);
    ConfigError {
        file: file.to_owned(),
        location: Some(location),
        path: problem.path.to_string(),
        kind: problem.kind,
        message: problem.message,
    }
}

/// "unknown key; did you mean `voxel_m`?", or the list of accepted keys.
fn unknown_key_message(key: &str, expected: &[&str]) -> String {
    let key_chars = key.chars().count();
    let limit = if key_chars >= 6 { 2 } else { 1 };
    let close = expected
        .iter()
        // Lengths further apart than the limit cannot be within it: a long
        // key (up to the whole file) is never aligned, which would cost its
        // length times each candidate's, in time and memory.
        .filter(|candidate| {
            key_chars.abs_diff(candidate.chars().count()) <= limit || candidate.starts_with(key)
        })
        .map(|candidate| (edit_distance(key, candidate), *candidate))
        .filter(|(distance, candidate)| {
            *distance <= limit
                || candidate
                    .strip_prefix(key)
                    .is_some_and(|unit| unit.starts_with('_'))
        })
        .min_by_key(|(distance, _)| *distance);
    match (close, expected) {
        (Some((_, candidate)), _) => format!("unknown key; did you mean `{candidate}`?"),
        (None, []) => "unknown key; this table takes none".to_owned(),
        (None, _) => {
            let list: Vec<String> = expected.iter().map(|k| format!("`{k}`")).collect();
            format!("unknown key; expected one of {}", list.join(", "))
        }
    }
}

/// Edit distance in characters, a swap of neighbours counting as one edit
/// (optimal string alignment): `modle` is one edit from `model`.
fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    // rows[i][j]: distance between a[..i] and b[..j].
    let mut rows = vec![vec![0_usize; b.len() + 1]; a.len() + 1];
    for (i, row) in rows.iter_mut().enumerate() {
        row[0] = i;
    }
    for (j, cell) in rows[0].iter_mut().enumerate() {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut best = (rows[i - 1][j] + 1)
                .min(rows[i][j - 1] + 1)
                .min(rows[i - 1][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                best = best.min(rows[i - 2][j - 2] + 1);
            }
            rows[i][j] = best;
        }
    }
    rows[a.len()][b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions() {
        let keys = ["l0", "voxel_m", "yaw_candidates_deg", "search"];
        assert_eq!(
            unknown_key_message("voxl_m", &keys),
            "unknown key; did you mean `voxel_m`?"
        );
        assert_eq!(
            unknown_key_message("voxel", &keys),
            "unknown key; did you mean `voxel_m`?"
        );
        assert_eq!(
            unknown_key_message("yaw_candidate_deg", &keys),
            "unknown key; did you mean `yaw_candidates_deg`?"
        );
        assert_eq!(
            unknown_key_message("x", &keys),
            "unknown key; expected one of `l0`, `voxel_m`, `yaw_candidates_deg`, `search`"
        );
        // A key of a megabyte is not aligned with every candidate.
        let long = "k".repeat(1 << 20);
        assert!(unknown_key_message(&long, &keys).starts_with("unknown key; expected one of"));
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("modle", "model"), 1);
        assert_eq!(edit_distance("", "abc"), 3);
    }
}
