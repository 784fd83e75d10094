//! The durable run journal: every record of a run, appended to one file,
//! framed and checksummed, fsynced when the caller says it must survive a
//! power cut.
//!
//! Layout: `<state-dir>/runs/<run-id>/journal.mlj`, one file per run. A
//! run id is `<run-seq>-<YYYYMMDDTHHMMSSZ>-<mission>` ([`run_id`]), e.g.
//! `000042-20261217T031500Z-lab-mockup`: the run's sequence number, zero
//! padded to six digits (more once it outgrows them), is one more than the
//! highest under `runs/` ([`Journal::create_next`]). That number, compared
//! as a number, orders the runs, and [`latest_run`] has the highest; the
//! UTC start time is for people only, since the clock may step back (no
//! RTC, NTP not yet synced) and runs may start in the same second. One
//! daemon owns a state directory.
//!
//! Format: see [`frame`]. Each record is a JSON object; the journal adds
//! `seq` (0, 1, 2, … in file order) and `wall_ms` (unix milliseconds).
//!
//! Damage, precisely (see [`frame::scan`]): the first record that fails
//! its framing, checksums, JSON or sequence check ends the good prefix.
//! - **Torn tail**: no well-framed record starts anywhere after that
//!   record's first byte — the damage is confined to the last record
//!   (an incomplete header, a length past the end, a checksum mismatch, or
//!   trailing junk). This is what an interrupted append leaves.
//!   [`recover`] copies the damaged bytes to `journal.mlj.torn-<offset>`
//!   and truncates the file to the good prefix.
//! - **Mid-file corruption**: a well-framed record starts after it. The
//!   file was damaged, not torn; [`verify`], [`recover`] and
//!   [`read_records`] refuse it with [`JournalError::Corrupt`] and its byte
//!   offset, and nothing is repaired automatically.

pub mod frame;
mod read;
mod runs;
pub mod writer;

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::state_fs;

pub use frame::{Damage, Ending, Record, Scan};
pub use read::*;
pub use runs::*;

/// The directory of runs under a state directory.
pub const RUNS_DIR: &str = "runs";
/// The journal's file name in a run's directory.
pub const JOURNAL_FILE: &str = "journal.mlj";
/// A damaged journal's name once an operator has left its hold: kept
/// read-only beside the run's files, never appended to.
pub const DAMAGED_JOURNAL_FILE: &str = "journal.damaged.mlj";
/// The fields the journal adds to every record.
pub const RESERVED_FIELDS: [&str; 2] = ["seq", "wall_ms"];

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("{}: fsync failed; the journal refuses every later append: {source}", path.display())]
    Fsync { path: PathBuf, source: io::Error },
    #[error("{}: the journal is poisoned ({reason}); no further appends", path.display())]
    Poisoned { path: PathBuf, reason: String },
    #[error(
        "invalid run id {0:?}: expected <sequence number>-<YYYYMMDDTHHMMSSZ>-<mission>, e.g. 000042-20261217T031500Z-lab-mockup"
    )]
    InvalidRunId(String),
    #[error("{}: no run sequence number is free after {last_seq}", path.display())]
    NoFreeSeq { path: PathBuf, last_seq: u64 },
    #[error("a journal record must be a JSON object")]
    NotAnObject,
    #[error("the record field {0:?} is reserved for the journal")]
    ReservedField(String),
    #[error("a record of {0} bytes is over the limit")]
    TooLarge(usize),
    #[error(
        "{}: corrupt at byte {offset_bytes}: {damage}; good records follow it, so this is not a torn tail and is not repaired automatically",
        path.display()
    )]
    Corrupt {
        path: PathBuf,
        offset_bytes: u64,
        damage: Damage,
    },
    #[error("serialising a record: {0}")]
    Json(#[from] serde_json::Error),
}

type Result<T> = std::result::Result<T, JournalError>;

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> JournalError + '_ {
    move |source| JournalError::Io {
        path: path.to_owned(),
        source,
    }
}

/// How far an append goes before it returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Written and `fsync`ed (`sync_data`): on disk when `append` returns.
    /// For transitions and custody changes, before the next physical action.
    Sync,
    /// Written to the kernel only; made durable by the next `Sync` append
    /// or [`Journal::sync`].
    Buffered,
}

/// The flushes the journal needs, behind a trait so that tests can make
/// them fail. [`OsFsync`] is the real one.
pub trait Fsync: Send + std::fmt::Debug {
    /// Makes the file's written data durable (`fdatasync`).
    fn sync_file(&mut self, file: &File) -> io::Result<()>;
    /// Makes a directory's entries durable.
    fn sync_dir(&mut self, dir: &Path) -> io::Result<()>;
    /// Reserves the blocks of `len_bytes` from `offset_bytes` without
    /// changing the file's size (`fallocate` with `FALLOC_FL_KEEP_SIZE`),
    /// so that records written there cannot fail for want of space.
    fn reserve(&mut self, file: &File, offset_bytes: u64, len_bytes: u64) -> io::Result<()> {
        rustix::fs::fallocate(
            file,
            rustix::fs::FallocateFlags::KEEP_SIZE,
            offset_bytes,
            len_bytes,
        )
        .map_err(io::Error::from)
    }
}

/// `File::sync_data`, and `sync_all` on the directory opened read-only.
#[derive(Debug, Default, Clone, Copy)]
pub struct OsFsync;

impl Fsync for OsFsync {
    fn sync_file(&mut self, file: &File) -> io::Result<()> {
        file.sync_data()
    }
    fn sync_dir(&mut self, dir: &Path) -> io::Result<()> {
        File::open(dir)?.sync_all()
    }
}

/// The space kept reserved beyond a journal's end (256 KiB): the records
/// that close a run (the abort ladder's, `run_end`, a hold's release) are a
/// few kilobytes, so they fit even when the file system is full.
pub const RESERVE_BYTES: u64 = 256 * 1024;

/// Whether the journal's reserve is in place.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reserve {
    /// [`RESERVE_BYTES`] are reserved beyond the end, or at least half.
    Held,
    /// The file system cannot reserve (`EOPNOTSUPP`): appends go on without.
    Unsupported,
    /// The reserve could not be renewed for want of space: what is left of
    /// it (at least half) still takes the closing records.
    Low(String),
}

/// One run's journal, open for appending. Owned by whoever writes the run.
///
/// After any failed write or fsync the journal is *poisoned*: every later
/// append and sync fails. A failed fsync is never retried, because after
/// one the kernel may already have dropped the dirty pages (and cleared
/// the error), so a retry that succeeds would claim durability for data
/// that never reached the disk. The run must stop relying on this file.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
    next_seq: u64,
    poisoned: Option<String>,
    fsync: Box<dyn Fsync>,
    /// The file's length: what the appends have written.
    len_bytes: u64,
    /// Blocks are reserved up to here (see [`RESERVE_BYTES`]).
    reserved_to_bytes: u64,
    reserve: Reserve,
}

impl Journal {
    /// Creates `<state_dir>/runs/<run_id>/journal.mlj` (the run directory
    /// must not exist yet) and fsyncs the directories that gained entries.
    /// Returns the journal and the file's path.
    pub fn create(state_dir: &Path, run_id: &str) -> Result<(Self, PathBuf)> {
        Self::create_with_fsync(state_dir, run_id, Box::new(OsFsync))
    }

    /// [`Journal::create`] with the given flushes.
    pub fn create_with_fsync(
        state_dir: &Path,
        run_id: &str,
        fsync: Box<dyn Fsync>,
    ) -> Result<(Self, PathBuf)> {
        validate_run_id(run_id)?;
        let runs = state_dir.join(RUNS_DIR);
        state_fs::create_dir_all(&runs).map_err(io_err(&runs))?;
        let run_dir = runs.join(run_id);
        state_fs::create_dir(&run_dir).map_err(io_err(&run_dir))?;
        let journal = Self::create_in(state_dir, &run_dir, fsync)?;
        let path = journal.path.clone();
        Ok((journal, path))
    }

    /// Creates the next run's journal: the run id [`run_id`] gives for the
    /// sequence number one more than the highest under
    /// `<state_dir>/runs` (1 for the first), `unix_s` seconds since the
    /// epoch and `mission`. If that run directory appears meanwhile, the
    /// next number is taken. Returns the journal and the run.
    pub fn create_next(state_dir: &Path, unix_s: u64, mission: &str) -> Result<(Self, RunInfo)> {
        Self::create_next_with_fsync(state_dir, unix_s, mission, Box::new(OsFsync))
    }

    /// [`Journal::create_next`] with the given flushes.
    pub fn create_next_with_fsync(
        state_dir: &Path,
        unix_s: u64,
        mission: &str,
        fsync: Box<dyn Fsync>,
    ) -> Result<(Self, RunInfo)> {
        let runs = state_dir.join(RUNS_DIR);
        state_fs::create_dir_all(&runs).map_err(io_err(&runs))?;
        let first_seq = match highest_seq(&runs)? {
            Some(seq) => seq.checked_add(1).ok_or(JournalError::NoFreeSeq {
                path: runs.clone(),
                last_seq: seq,
            })?,
            None => 1,
        };
        Self::create_from(state_dir, first_seq, unix_s, mission, fsync)
    }

    /// Creates the run directory for `first_seq` with `create_dir`, which
    /// fails if it exists; then for the next number, and so on.
    fn create_from(
        state_dir: &Path,
        first_seq: u64,
        unix_s: u64,
        mission: &str,
        fsync: Box<dyn Fsync>,
    ) -> Result<(Self, RunInfo)> {
        /// Run directories that may appear between listing and creating.
        const ATTEMPTS: u64 = 1000;
        let runs = state_dir.join(RUNS_DIR);
        let mut seq = first_seq;
        for _ in 0..ATTEMPTS {
            let run_id = run_id(seq, unix_s, mission);
            let run_dir = runs.join(&run_id);
            match state_fs::create_dir(&run_dir) {
                Ok(()) => {
                    let journal = Self::create_in(state_dir, &run_dir, fsync)?;
                    let run = RunInfo {
                        run_id,
                        seq,
                        journal: journal.path.clone(),
                    };
                    return Ok((journal, run));
                }
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(io_err(&run_dir)(e)),
            }
            let Some(next) = seq.checked_add(1) else {
                break;
            };
            seq = next;
        }
        Err(JournalError::NoFreeSeq {
            path: runs,
            last_seq: seq,
        })
    }

    /// Creates the journal file in the new, empty `run_dir` and fsyncs the
    /// directories that gained entries.
    fn create_in(state_dir: &Path, run_dir: &Path, mut fsync: Box<dyn Fsync>) -> Result<Self> {
        let path = run_dir.join(JOURNAL_FILE);
        let file = state_fs::file_options()
            .append(true)
            .create_new(true)
            .open(&path)
            .map_err(io_err(&path))?;
        let runs = state_dir.join(RUNS_DIR);
        // The new file's entry, then the new run directory's entry.
        for dir in [run_dir, runs.as_path(), state_dir] {
            fsync.sync_dir(dir).map_err(|source| JournalError::Fsync {
                path: dir.to_owned(),
                source,
            })?;
        }
        let mut journal = Self {
            path,
            file,
            next_seq: 0,
            poisoned: None,
            fsync,
            len_bytes: 0,
            reserved_to_bytes: 0,
            reserve: Reserve::Held,
        };
        journal.renew_reserve();
        Ok(journal)
    }

    /// Reopens an existing journal to append to it (after a restart):
    /// [`recover`]s it first, then continues its sequence.
    pub fn open_append(path: &Path) -> Result<(Self, RecoverReport)> {
        let report = recover(path)?;
        let file = File::options()
            .append(true)
            .open(path)
            .map_err(io_err(path))?;
        let mut journal = Self {
            path: path.to_owned(),
            file,
            next_seq: report.verify.records,
            poisoned: None,
            fsync: Box::new(OsFsync),
            len_bytes: report.verify.good_len_bytes,
            reserved_to_bytes: 0,
            reserve: Reserve::Held,
        };
        journal.renew_reserve();
        Ok((journal, report))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The `seq` the next record will get.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Why the journal refuses appends, if it does.
    pub fn poisoned(&self) -> Option<&str> {
        self.poisoned.as_deref()
    }

    /// Whether the reserve for the closing records is in place.
    pub fn reserve(&self) -> &Reserve {
        &self.reserve
    }

    /// Renews the reserve once less than half of it is left beyond the
    /// end. A file system without `fallocate` goes on without one; one
    /// without space leaves the reserve [`Reserve::Low`] (what is left of
    /// it still takes the closing records) and is tried again at the next
    /// append.
    fn renew_reserve(&mut self) {
        if self.reserve == Reserve::Unsupported
            || self.reserved_to_bytes.saturating_sub(self.len_bytes) >= RESERVE_BYTES / 2
        {
            return;
        }
        match self
            .fsync
            .reserve(&self.file, self.len_bytes, RESERVE_BYTES)
        {
            Ok(()) => {
                self.reserved_to_bytes = self.len_bytes + RESERVE_BYTES;
                self.reserve = Reserve::Held;
            }
            Err(e) if !crate::resources::is_out_of_space(&e) => {
                tracing::warn!(
                    "{}: this file system cannot reserve space ({e}); the journal goes on without a reserve",
                    self.path.display()
                );
                self.reserve = Reserve::Unsupported;
            }
            Err(e) => {
                let left = self.reserved_to_bytes.saturating_sub(self.len_bytes);
                self.reserve = Reserve::Low(format!(
                    "{}: the journal's reserve of {} KiB could not be renewed ({}); {} KiB of it are left for the closing records",
                    self.path.display(),
                    RESERVE_BYTES / 1024,
                    crate::resources::describe_io(&e),
                    left / 1024
                ));
            }
        }
    }

    /// Appends `record` (a JSON object without `seq` or `wall_ms`) with the
    /// next `seq` and the current wall-clock time; returns its `seq`.
    /// Bad records are refused without touching the file or the journal.
    pub fn append(&mut self, record: &Value, durability: Durability) -> Result<u64> {
        self.check_poisoned()?;
        let Value::Object(fields) = record else {
            return Err(JournalError::NotAnObject);
        };
        if let Some(f) = RESERVED_FIELDS.iter().find(|f| fields.contains_key(**f)) {
            return Err(JournalError::ReservedField((*f).to_owned()));
        }
        let seq = self.next_seq;
        let mut full = Map::new();
        full.insert("seq".into(), seq.into());
        full.insert("wall_ms".into(), unix_ms().into());
        full.extend(fields.iter().map(|(k, v)| (k.clone(), v.clone())));
        let payload = serde_json::to_vec(&Value::Object(full))?;
        let framed = frame::encode(&payload).ok_or(JournalError::TooLarge(payload.len()))?;
        if let Err(source) = self.file.write_all(&framed) {
            // Part of the record may be in the file: later records would
            // follow a torn one, which reads as corruption. Stop here.
            self.poisoned = Some(format!("a write failed: {source}"));
            return Err(JournalError::Io {
                path: self.path.clone(),
                source,
            });
        }
        self.next_seq += 1;
        self.len_bytes += framed.len() as u64;
        self.renew_reserve();
        if durability == Durability::Sync {
            self.sync()?;
        }
        Ok(seq)
    }

    /// Makes every record appended so far durable.
    pub fn sync(&mut self) -> Result<()> {
        self.check_poisoned()?;
        if let Err(source) = self.fsync.sync_file(&self.file) {
            self.poisoned = Some(format!("an fsync failed: {source}"));
            return Err(JournalError::Fsync {
                path: self.path.clone(),
                source,
            });
        }
        Ok(())
    }

    fn check_poisoned(&self) -> Result<()> {
        match &self.poisoned {
            Some(reason) => Err(JournalError::Poisoned {
                path: self.path.clone(),
                reason: reason.clone(),
            }),
            None => Ok(()),
        }
    }
}

fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))
}

#[cfg(test)]
mod tests;
