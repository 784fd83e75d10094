//! `mavlaunch check`: validate carrier and mission files offline.
//!
//! One line per valid file on stdout (`FILE: ok (mission "name")`), one
//! line per problem on stderr (`FILE:LINE:COL: key.path: message`); exit
//! status 2 when any file is invalid.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use mavlaunch::config::{self, ConfigErrors, FileKind};

use super::out::errln;

/// Exit status when at least one file is invalid.
const INVALID: u8 = 2;

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// A carrier file, validated as a carrier whatever its content (repeatable).
    #[arg(long = "carrier", value_name = "FILE")]
    pub carriers: Vec<PathBuf>,

    /// Carrier or mission files (TOML or YAML); the kind is told from the
    /// top-level keys. A directory stands for every .toml, .yaml and .yml
    /// file under it.
    #[arg(value_name = "FILE", required_unless_present = "carriers")]
    pub files: Vec<PathBuf>,
}

/// Validates every file given, reporting each.
///
/// # Errors
/// Only when writing the report fails.
pub fn run(args: &CheckArgs) -> anyhow::Result<ExitCode> {
    let stderr = std::io::stderr();
    let mut out = super::out::stdout();
    let mut err = stderr.lock();
    let mut all_valid = true;
    // Missions are checked for the carriers given with --carrier (each of
    // them), or for the built-in carrier.
    let mut flown_by: Vec<config::Carrier> = args
        .carriers
        .iter()
        .filter_map(|p| config::load_carrier(p).ok())
        .collect();
    if args.carriers.is_empty() {
        flown_by.push(config::Carrier::builtin());
    }
    let carriers = args
        .carriers
        .iter()
        .map(|path| (path, Some(FileKind::Carrier)));
    let files = expand_directories(&args.files);
    let detected = files.iter().map(|path| (path, None));
    for (path, kind) in carriers.chain(detected) {
        match check_one(path, kind, &flown_by) {
            Ok(summary) => writeln!(out, "{}: ok ({summary})", path.display()),
            Err(errors) => {
                all_valid = false;
                errors.iter().try_for_each(|e| writeln!(err, "{e}"))
            }
        }
        .context("cannot write the report")?;
    }
    out.flush().context("cannot write the report")?;
    Ok(if all_valid {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(INVALID)
    })
}

/// `mission "name"`, `scene "name"` or `carrier "name"` for a valid file;
/// a mission is valid when it is valid for every carrier in `flown_by`.
fn check_one(
    path: &PathBuf,
    kind: Option<FileKind>,
    flown_by: &[config::Carrier],
) -> Result<String, ConfigErrors> {
    let kind = match kind {
        Some(kind) => kind,
        None => config::detect_kind(path)?,
    };
    Ok(match kind {
        FileKind::Carrier => format!("carrier {:?}", config::load_carrier(path)?.name),
        FileKind::Mission => {
            let mut name = String::new();
            for carrier in flown_by {
                name = config::load_mission_for(path, carrier)?.name;
            }
            format!("mission {name:?}")
        }
        FileKind::Scene => format!("scene {:?}", config::load_scene(path)?.name),
    })
}

/// Replaces each directory by the config files under it (recursively, in
/// name order); other paths pass through unchanged, so a missing file is
/// reported by the check itself. Links to directories inside a directory
/// are not followed (a note says so on stderr), and no directory is walked
/// twice, so a link loop cannot make the walk explode or report a file
/// again.
fn expand_directories(paths: &[PathBuf]) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut visited = std::collections::HashSet::new();
    for path in paths {
        if path.is_dir() {
            collect(path, &mut out, &mut visited);
        } else {
            out.push(path.clone());
        }
    }
    out
}

fn collect(
    dir: &std::path::Path,
    out: &mut Vec<PathBuf>,
    visited: &mut std::collections::HashSet<PathBuf>,
) {
    // A directory given twice, or reached again some other way, is walked once.
    if let Ok(canonical) = dir.canonicalize()
        && !visited.insert(canonical)
    {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        // Unreadable: let the check report it as a file it cannot read.
        out.push(dir.to_path_buf());
        return;
    };
    let mut found: Vec<(PathBuf, Option<std::fs::FileType>)> = entries
        .filter_map(Result::ok)
        .map(|e| (e.path(), e.file_type().ok()))
        .collect();
    found.sort_by(|a, b| a.0.cmp(&b.0));
    for (path, kind) in found {
        // The entry itself, not what a link points at.
        let is_link = kind.is_some_and(|k| k.is_symlink());
        if is_link && path.is_dir() {
            errln!(
                "mavlaunch: {}: a link to a directory, not followed",
                path.display()
            );
        } else if kind.is_some_and(|k| k.is_dir()) {
            collect(&path, out, visited);
        } else if config::Format::from_path(&path).is_some() {
            out.push(path);
        }
    }
}
