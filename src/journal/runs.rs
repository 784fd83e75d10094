//! The runs under a state directory: their ids, sequence numbers and
//! listing.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use super::{JOURNAL_FILE, JournalError, RUNS_DIR, Result, io_err};

/// One run in a state directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunInfo {
    pub run_id: String,
    /// The run id's sequence number: the runs' order.
    pub seq: u64,
    pub journal: PathBuf,
}

impl RunInfo {
    /// The run's folder: its journal and the files the run produced.
    pub fn dir(&self) -> &Path {
        self.journal.parent().unwrap_or(Path::new("."))
    }
}

/// `<state_dir>/runs/<run_id>/journal.mlj`.
pub fn journal_path(state_dir: &Path, run_id: &str) -> PathBuf {
    state_dir.join(RUNS_DIR).join(run_id).join(JOURNAL_FILE)
}

/// The names in `runs` that are run ids, with their sequence numbers;
/// none when there is no such directory.
fn run_entries(runs: &Path) -> Result<Vec<(u64, String)>> {
    let entries = match fs::read_dir(runs) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_err(runs)(e)),
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(io_err(runs))?;
        let Some(name) = entry.file_name().to_str().map(str::to_owned) else {
            continue;
        };
        if let Some(seq) = run_seq(&name) {
            out.push((seq, name));
        }
    }
    Ok(out)
}

/// The highest sequence number of any run id in `runs`, with a journal or
/// not (a run whose creation was cut off still used its number).
pub(super) fn highest_seq(runs: &Path) -> Result<Option<u64>> {
    Ok(run_entries(runs)?.into_iter().map(|(seq, _)| seq).max())
}

/// The runs with a journal under `state_dir`, oldest (lowest sequence
/// number) first; names that are not run ids are ignored; none when there
/// is no `runs` directory.
pub fn list_runs(state_dir: &Path) -> Result<Vec<RunInfo>> {
    let runs = state_dir.join(RUNS_DIR);
    let mut out: Vec<RunInfo> = run_entries(&runs)?
        .into_iter()
        .map(|(seq, run_id)| RunInfo {
            journal: runs.join(&run_id).join(JOURNAL_FILE),
            run_id,
            seq,
        })
        .filter(|run| run.journal.is_file())
        .collect();
    // Equal numbers only if a run directory was made by hand.
    out.sort_by(|a, b| a.seq.cmp(&b.seq).then_with(|| a.run_id.cmp(&b.run_id)));
    Ok(out)
}

/// The newest run under `state_dir` (the highest sequence number), if any.
pub fn latest_run(state_dir: &Path) -> Result<Option<RunInfo>> {
    Ok(list_runs(state_dir)?.pop())
}

/// The sequence number's digits at the least.
pub const SEQ_DIGITS: usize = 6;
/// The mission part's bytes at the most.
const MISSION_MAX_BYTES: usize = 150;

/// A run id: `<seq>-<YYYYMMDDTHHMMSSZ>-<mission>`, `seq` zero-padded to
/// [`SEQ_DIGITS`] digits, the time `unix_s` seconds since the epoch (UTC),
/// the mission name with anything but ASCII letters, digits and `-`
/// replaced by `_` (`_` for an empty name), cut to 150 bytes.
pub fn run_id(seq: u64, unix_s: u64, mission: &str) -> String {
    let mut safe: String = mission
        .chars()
        .take(MISSION_MAX_BYTES)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if safe.is_empty() {
        safe.push('_');
    }
    format!(
        "{seq:0width$}-{}-{safe}",
        utc_stamp(unix_s),
        width = SEQ_DIGITS
    )
}

/// The sequence number of a run id, or `None` if `name` is not one:
/// [`SEQ_DIGITS`] or more digits without a needless leading zero, `-`,
/// `YYYYMMDDTHHMMSSZ` (more year digits after the year 9999), `-`, then
/// one or more ASCII letters, digits, `-` or `_` (at most 200 bytes in
/// all). Every id [`run_id`] makes is one.
pub fn run_seq(name: &str) -> Option<u64> {
    if name.len() > 200 {
        return None;
    }
    let (digits, rest) = name.split_once('-')?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let seq: u64 = digits.parse().ok()?;
    if format!("{seq:0width$}", width = SEQ_DIGITS) != digits {
        return None;
    }
    let (stamp, mission) = rest.split_once('-')?;
    // Eight or more date digits: a clock set past the year 9999 must not
    // hide a run.
    let stamp_ok = stamp.len() >= 16
        && stamp.bytes().rev().enumerate().all(|(i, b)| match i {
            0 => b == b'Z',
            7 => b == b'T',
            _ => b.is_ascii_digit(),
        });
    let mission_ok = !mission.is_empty()
        && mission
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_'));
    (stamp_ok && mission_ok).then_some(seq)
}

/// `YYYYMMDDTHHMMSSZ` for seconds since the epoch.
pub fn utc_stamp(unix_s: u64) -> String {
    let (y, m, d) = civil_from_days(unix_s / 86_400);
    let rem = unix_s % 86_400;
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// `YYYY-MM-DDTHH:MM:SS.mmmZ` for milliseconds since the epoch.
pub fn utc_iso_ms(unix_ms: u64) -> String {
    let secs = unix_ms / 1000;
    let (y, m, d) = civil_from_days(secs / 86_400);
    let rem = secs % 86_400;
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        unix_ms % 1000
    )
}

/// Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
fn civil_from_days(days: u64) -> (i64, i64, i64) {
    let z = i64::try_from(days).unwrap_or(i64::MAX / 2) + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Checks that `run_id` is a run id as [`run_id`] makes them (see
/// [`run_seq`]); such an id names one directory under `runs/`.
pub fn validate_run_id(run_id: &str) -> Result<()> {
    match run_seq(run_id) {
        Some(_) => Ok(()),
        None => Err(JournalError::InvalidRunId(run_id.to_owned())),
    }
}
