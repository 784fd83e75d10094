//! Run retention: before each start the oldest runs are deleted until at
//! most `keep_runs - 1` remain (room for the new one) and they take at
//! most `keep_bytes` in all. Never deleted: the last run (recovery reads
//! it, and between runs the journal appends to it), the run of a hold not
//! yet released, and the one in progress. `mavlaunch journal list` shows
//! the same plan without acting on it.

use std::path::{Path, PathBuf};

use crate::config::DaemonSettings;
use crate::journal::{self, RUNS_DIR};

use super::core::Phase;

/// One run directory under the state directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunOnDisk {
    pub run_id: String,
    pub seq: u64,
    pub dir: PathBuf,
    /// What its files take, in bytes.
    pub bytes: u64,
}

/// What retention does with a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Kept: within the limits.
    Kept,
    /// Kept whatever the limits: the last run, a held one or the one in
    /// progress.
    Protected,
    /// Deleted at the next start.
    Deleted,
}

impl Verdict {
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Kept => "kept",
            Verdict::Protected => "kept (protected)",
            Verdict::Deleted => "deleted at the next start",
        }
    }
}

/// The runs retention must not delete, given the daemon's phase.
pub fn protected(phase: &Phase) -> Vec<PathBuf> {
    match phase {
        Phase::Idle => Vec::new(),
        Phase::Running { run_dir, .. } => vec![run_dir.clone()],
        Phase::Holding { run_dir, .. } => run_dir.iter().cloned().collect(),
    }
}

/// Bytes under `dir` (files and links, not following links).
pub fn bytes_under(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(Result::ok)
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => bytes_under(&e.path()),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

/// Every run directory under `state_dir`, oldest first (with a journal or
/// not: a damaged one set aside, or one whose creation was cut off).
///
/// # Errors
/// `runs/` cannot be read.
pub fn runs_on_disk(state_dir: &Path) -> Result<Vec<RunOnDisk>, std::io::Error> {
    let runs = state_dir.join(RUNS_DIR);
    let entries = match std::fs::read_dir(&runs) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e),
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry?;
        let Some(name) = entry.file_name().to_str().map(str::to_owned) else {
            continue;
        };
        let Some(seq) = journal::run_seq(&name) else {
            continue;
        };
        if !entry.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        let dir = entry.path();
        out.push(RunOnDisk {
            bytes: bytes_under(&dir),
            run_id: name,
            seq,
            dir,
        });
    }
    out.sort_by(|a, b| a.seq.cmp(&b.seq).then_with(|| a.run_id.cmp(&b.run_id)));
    Ok(out)
}

/// What retention makes of `runs` (oldest first) before a start: each
/// run's verdict, in the same order. The newest run and those in
/// `protected` are never deleted; otherwise the oldest go until
/// `keep_runs - 1` remain (the new run makes `keep_runs`) and the rest
/// take at most `keep_bytes`.
pub fn plan(runs: &[RunOnDisk], settings: &DaemonSettings, protected: &[PathBuf]) -> Vec<Verdict> {
    let newest = runs.len().checked_sub(1);
    let is_protected =
        |i: usize, r: &RunOnDisk| Some(i) == newest || protected.iter().any(|p| p == &r.dir);
    let mut verdicts: Vec<Verdict> = runs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            if is_protected(i, r) {
                Verdict::Protected
            } else {
                Verdict::Kept
            }
        })
        .collect();
    let mut count = runs.len();
    let mut bytes: u64 = runs.iter().map(|r| r.bytes).sum();
    let room_for = settings.keep_runs.saturating_sub(1);
    for (i, r) in runs.iter().enumerate() {
        if count <= room_for && bytes <= settings.keep_bytes {
            break;
        }
        if verdicts[i] == Verdict::Protected {
            continue;
        }
        verdicts[i] = Verdict::Deleted;
        count -= 1;
        bytes = bytes.saturating_sub(r.bytes);
    }
    verdicts
}

/// Applies [`plan`] to the state directory: deletes the runs it condemns,
/// oldest first. Returns those deleted; a run that cannot be deleted is
/// logged and left.
pub fn make_room(
    state_dir: &Path,
    settings: &DaemonSettings,
    protected: &[PathBuf],
) -> Vec<RunOnDisk> {
    let runs = match runs_on_disk(state_dir) {
        Ok(r) => r,
        Err(e) => {
            tracing::error!(
                "retention: listing the runs under {}: {e}",
                state_dir.display()
            );
            return Vec::new();
        }
    };
    let verdicts = plan(&runs, settings, protected);
    let mut deleted = Vec::new();
    for (run, verdict) in runs.into_iter().zip(verdicts) {
        if verdict != Verdict::Deleted {
            continue;
        }
        match std::fs::remove_dir_all(&run.dir) {
            Ok(()) => {
                tracing::info!(
                    "retention: deleted run {} ({:.1} MiB; keep_runs {}, keep_bytes {})",
                    run.run_id,
                    super::core::mib(run.bytes),
                    settings.keep_runs,
                    settings.keep_bytes
                );
                deleted.push(run);
            }
            Err(e) => tracing::error!("retention: deleting run {}: {e}", run.run_id),
        }
    }
    deleted
}

#[cfg(test)]
mod tests {
    use super::*;

    fn runs(sizes: &[u64]) -> Vec<RunOnDisk> {
        sizes
            .iter()
            .enumerate()
            .map(|(i, &bytes)| {
                let seq = i as u64 + 1;
                let run_id = journal::run_id(seq, 0, "m");
                RunOnDisk {
                    dir: PathBuf::from("/state/runs").join(&run_id),
                    run_id,
                    seq,
                    bytes,
                }
            })
            .collect()
    }

    fn settings(keep_runs: usize, keep_bytes: u64) -> DaemonSettings {
        DaemonSettings {
            keep_runs,
            keep_bytes,
            ..DaemonSettings::default()
        }
    }

    #[test]
    fn the_oldest_go_first_until_both_limits_hold_with_room_for_the_new_run() {
        use Verdict::{Deleted, Kept, Protected};
        let r = runs(&[10, 10, 10, 10, 10]);
        assert_eq!(
            plan(&r, &settings(3, 1000), &[]),
            [Deleted, Deleted, Deleted, Kept, Protected]
        );
        assert_eq!(
            plan(&r, &settings(100, 25), &[]),
            [Deleted, Deleted, Deleted, Kept, Protected]
        );
        assert_eq!(
            plan(&r, &settings(100, 1000), &[]),
            [Kept, Kept, Kept, Kept, Protected]
        );
    }

    #[test]
    fn a_held_run_and_the_last_are_never_deleted() {
        use Verdict::{Deleted, Protected};
        let r = runs(&[10, 10, 10]);
        let held = r[0].dir.clone();
        // keep_runs 1: only the new run would be kept, but the held and
        // the last stay.
        assert_eq!(
            plan(&r, &settings(1, 1 << 20), &[held]),
            [Protected, Deleted, Protected]
        );
    }

    #[test]
    fn make_room_deletes_what_the_plan_condemns() {
        let dir = tempfile::tempdir().unwrap();
        for seq in 1..=4 {
            let run = dir.path().join(RUNS_DIR).join(journal::run_id(seq, 0, "m"));
            std::fs::create_dir_all(&run).unwrap();
            std::fs::write(run.join("run.mcap"), vec![0u8; 1000]).unwrap();
        }
        std::fs::create_dir_all(dir.path().join(RUNS_DIR).join("not-a-run")).unwrap();
        let deleted = make_room(dir.path(), &settings(2, 1 << 40), &[]);
        assert_eq!(deleted.iter().map(|d| d.seq).collect::<Vec<_>>(), [1, 2, 3]);
        let left = runs_on_disk(dir.path()).unwrap();
        assert_eq!(left.iter().map(|d| d.seq).collect::<Vec<_>>(), [4]);
        assert!(dir.path().join(RUNS_DIR).join("not-a-run").is_dir());
    }
}
