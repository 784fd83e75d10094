//! Reading a journal file back: scanning, verifying, recovering a torn
//! tail, and setting a damaged journal aside.

use std::fs::{self, File};
use std::io;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde_json::Value;

use super::frame::{self, Damage, Ending, Scan};
use super::{DAMAGED_JOURNAL_FILE, Fsync, JournalError, OsFsync, Result, io_err};
use crate::state_fs;

/// The damaged end of a journal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TornTail {
    pub offset_bytes: u64,
    pub len_bytes: u64,
    pub damage: Damage,
}

/// A journal that can be used: its good records and a torn tail, if any.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VerifyReport {
    pub records: u64,
    pub good_len_bytes: u64,
    pub file_len_bytes: u64,
    pub torn: Option<TornTail>,
}

/// What [`recover`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverReport {
    /// The journal as found.
    pub verify: VerifyReport,
    /// Where the torn tail's bytes were copied, if there was one.
    pub aside: Option<PathBuf>,
}

/// The largest journal read back, in bytes (256 MiB: a mission writes
/// kilobytes).
pub const MAX_JOURNAL_BYTES: u64 = 256 << 20;

/// A journal's bytes: a regular file (a FIFO or a device is refused without
/// blocking on it) of at most [`MAX_JOURNAL_BYTES`].
fn read_journal(path: &Path) -> Result<Vec<u8>> {
    crate::input::read_regular(path, MAX_JOURNAL_BYTES).map_err(|e| JournalError::Io {
        path: path.to_owned(),
        source: io::Error::new(e.kind(), e.to_string()),
    })
}

/// Reads and scans a journal file without judging it.
pub fn scan_file(path: &Path) -> Result<Scan> {
    let bytes = read_journal(path)?;
    Ok(frame::scan(&bytes))
}

fn report_of(path: &Path, scan: &Scan) -> Result<VerifyReport> {
    let torn = match scan.ending {
        Ending::Clean => None,
        Ending::Torn {
            offset_bytes,
            damage,
        } => Some(TornTail {
            offset_bytes,
            len_bytes: scan.file_len_bytes - offset_bytes,
            damage,
        }),
        Ending::Corrupt {
            offset_bytes,
            damage,
        } => {
            return Err(JournalError::Corrupt {
                path: path.to_owned(),
                offset_bytes,
                damage,
            });
        }
    };
    Ok(VerifyReport {
        records: scan.records.len() as u64,
        good_len_bytes: scan.good_len_bytes,
        file_len_bytes: scan.file_len_bytes,
        torn,
    })
}

/// Checks a journal without changing it: mid-file corruption is an error,
/// a torn tail is reported.
pub fn verify(path: &Path) -> Result<VerifyReport> {
    report_of(path, &scan_file(path)?)
}

/// [`verify`], then, for a torn tail, copies the damaged bytes to
/// `<file>.torn-<offset>`, truncates the file to its good records and
/// fsyncs both and the directory. Mid-file corruption is refused.
pub fn recover(path: &Path) -> Result<RecoverReport> {
    let bytes = read_journal(path)?;
    let scan = frame::scan(&bytes);
    let verify = report_of(path, &scan)?;
    let Some(torn) = &verify.torn else {
        return Ok(RecoverReport {
            verify,
            aside: None,
        });
    };
    let mut aside_name = path.as_os_str().to_owned();
    aside_name.push(format!(".torn-{}", torn.offset_bytes));
    let aside = PathBuf::from(aside_name);
    let tail = usize::try_from(torn.offset_bytes)
        .ok()
        .and_then(|at| bytes.get(at..))
        .unwrap_or_default();
    let mut copy = state_fs::create_file(&aside).map_err(io_err(&aside))?;
    copy.write_all(tail).map_err(io_err(&aside))?;
    copy.sync_all().map_err(io_err(&aside))?;
    let file = File::options()
        .write(true)
        .open(path)
        .map_err(io_err(path))?;
    file.set_len(torn.offset_bytes).map_err(io_err(path))?;
    file.sync_all().map_err(io_err(path))?;
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
    let dir = dir.unwrap_or(Path::new("."));
    OsFsync.sync_dir(dir).map_err(io_err(dir))?;
    Ok(RecoverReport {
        verify,
        aside: Some(aside),
    })
}

/// The good records of a journal, after verification: mid-file corruption
/// is an error; the records before a torn tail are returned (the file is
/// not changed).
pub fn read_records(path: &Path) -> Result<Vec<Value>> {
    let scan = scan_file(path)?;
    report_of(path, &scan)?;
    Ok(scan.records.into_iter().map(|r| r.value).collect())
}

/// Sets a damaged journal aside: renames it to [`DAMAGED_JOURNAL_FILE`] in
/// its directory, makes it read-only (0440) and flushes the directory.
/// Returns its new path. The run then has no journal, so it is no longer
/// the latest run.
pub fn set_aside_damaged(journal: &Path) -> Result<PathBuf> {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = journal.parent().unwrap_or(Path::new("."));
    let kept = dir.join(DAMAGED_JOURNAL_FILE);
    fs::set_permissions(journal, fs::Permissions::from_mode(0o440)).map_err(io_err(journal))?;
    fs::rename(journal, &kept).map_err(io_err(journal))?;
    OsFsync
        .sync_dir(dir)
        .map_err(|source| JournalError::Fsync {
            path: dir.to_owned(),
            source,
        })?;
    Ok(kept)
}
