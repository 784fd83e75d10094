//! Captures the commit the binary is built from, for `mavlaunch --version`.
//!
//! In order: `MAVLAUNCH_COMMIT` from the environment (a build from a source
//! tarball, where there is no repository, can say it), else `git rev-parse`
//! in the source tree, else `unknown`. A build never fails for want of git.

use std::path::Path;
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=MAVLAUNCH_COMMIT");
    let commit = std::env::var("MAVLAUNCH_COMMIT")
        .ok()
        .map(|c| c.trim().to_owned())
        .filter(|c| is_commit_name(c))
        .or_else(git_commit)
        .unwrap_or_else(|| "unknown".to_owned());
    println!("cargo:rustc-env=MAVLAUNCH_COMMIT={commit}");
}

/// A commit name safe to print: a short run of letters, digits, `.`, `-`
/// and `_` (a hash, or a tag a packager chose).
fn is_commit_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'))
}

/// One line of git's answer, if git is there and answers.
fn git(args: &[&str]) -> Option<String> {
    let dir = std::env::var_os("CARGO_MANIFEST_DIR")?;
    let out = Command::new("git")
        .args(args)
        .current_dir(&dir)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let line = String::from_utf8(out.stdout).ok()?.trim().to_owned();
    (!line.is_empty()).then_some(line)
}

/// The checked-out commit, and the files whose change moves it (HEAD, the
/// branch HEAD names, the packed refs), so the build script runs again
/// after a commit or a checkout.
fn git_commit() -> Option<String> {
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).filter(|c| is_commit_name(c))?;
    let mut watched = vec!["HEAD".to_owned(), "packed-refs".to_owned()];
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watched.push(branch);
    }
    let dir = std::env::var_os("CARGO_MANIFEST_DIR")?;
    for name in watched {
        // Relative paths are the source tree's, as cargo reads them. A
        // missing one would make cargo run this script on every build.
        if let Some(path) = git(&["rev-parse", "--git-path", &name])
            && Path::new(&dir).join(&path).exists()
        {
            println!("cargo:rerun-if-changed={path}");
        }
    }
    Some(commit)
}
