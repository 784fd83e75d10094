//! The one writer of the daemon's journals: a thread that owns the journal
//! of the run in progress (between runs, the last run's), takes every
//! append through one queue in order, writes what has queued up and syncs
//! it once (a group commit), then answers each caller. Nothing else opens a
//! run's journal to append to it, so two appends can never interleave nor
//! share a sequence number, however many clients ask at once.
//!
//! Every caller waits for its answer (a blocking one from a thread, an
//! awaited one from a task), so the queue is bounded by the number of
//! callers, and those are bounded by the sockets' connection caps. Whether
//! the journal's reserve for the closing records is in place is published
//! on a `watch`: the daemon stops a mission when it no longer is.

use std::path::PathBuf;
use std::sync::mpsc;

use serde_json::Value;
use tokio::sync::{oneshot, watch};

use super::{Durability, Journal, JournalError, Reserve};

/// Appends written before one sync, at most.
const MAX_BATCH: usize = 512;

/// Why an append did not make it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WriteErrorKind {
    /// A write or sync failed: the journal refuses every later append.
    Poisoned,
    /// The file system is full.
    OutOfSpace,
    /// The journal cannot be opened or the record was refused.
    Failed,
    /// The writer has stopped (the daemon is going).
    Stopped,
}

/// An append that did not make it, with its kind.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct WriteError {
    pub kind: WriteErrorKind,
    pub message: String,
}

impl From<&JournalError> for WriteError {
    fn from(e: &JournalError) -> Self {
        let kind = match e {
            JournalError::Poisoned { .. } | JournalError::Fsync { .. } => WriteErrorKind::Poisoned,
            JournalError::Io { source, .. } if crate::resources::is_out_of_space(source) => {
                WriteErrorKind::OutOfSpace
            }
            _ => WriteErrorKind::Failed,
        };
        let message = match e {
            JournalError::Io { path, source } => {
                format!(
                    "{}: {}",
                    path.display(),
                    crate::resources::describe_io(source)
                )
            }
            other => other.to_string(),
        };
        Self { kind, message }
    }
}

/// Where an append went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Appended {
    /// Its sequence number in the journal it went to.
    Seq(u64),
    /// There is no run yet (a fresh state directory): nowhere to go.
    NoRun,
}

type Outcome = Result<Appended, WriteError>;

enum Reply {
    Blocking(mpsc::SyncSender<Outcome>),
    Async(oneshot::Sender<Outcome>),
}

impl Reply {
    fn send(self, outcome: Outcome) {
        // A caller that went away no longer needs its answer.
        match self {
            Reply::Blocking(tx) => {
                let _ = tx.send(outcome);
            }
            Reply::Async(tx) => {
                let _ = tx.send(outcome);
            }
        }
    }
}

enum Command {
    Append {
        record: Value,
        durability: Durability,
        reply: Reply,
    },
    /// This journal (a new run's) takes every later append, also after the
    /// run's end, until the next switch.
    Switch(Box<Journal>),
    /// The journal appended to, with a reply once everything before is on
    /// disk (for tests and the end of the daemon).
    Flush(mpsc::SyncSender<Option<PathBuf>>),
}

/// What the appends go to.
enum Target {
    /// No run yet.
    None,
    /// The last run's journal, opened at the first append.
    Lazy(PathBuf),
    Open(Box<Journal>),
}

impl Target {
    fn path(&self) -> Option<PathBuf> {
        match self {
            Target::None => None,
            Target::Lazy(p) => Some(p.clone()),
            Target::Open(j) => Some(j.path().to_owned()),
        }
    }

    fn append(&mut self, record: &Value) -> Outcome {
        if let Target::Lazy(path) = self {
            match Journal::open_append(path) {
                Ok((j, _)) => *self = Target::Open(Box::new(j)),
                Err(e) => return Err(WriteError::from(&e)),
            }
        }
        match self {
            Target::None => Ok(Appended::NoRun),
            Target::Lazy(_) => Err(WriteError {
                kind: WriteErrorKind::Failed,
                message: "the journal could not be opened".into(),
            }),
            Target::Open(j) => j
                .append(record, Durability::Buffered)
                .map(Appended::Seq)
                .map_err(|e| WriteError::from(&e)),
        }
    }

    fn sync(&mut self) -> Result<(), WriteError> {
        match self {
            Target::Open(j) => j.sync().map_err(|e| WriteError::from(&e)),
            _ => Ok(()),
        }
    }

    fn reserve(&self) -> Option<&Reserve> {
        match self {
            Target::Open(j) => Some(j.reserve()),
            _ => None,
        }
    }
}

/// The handle every appender holds; cheap to clone. The thread ends when
/// the last handle goes, after syncing what it wrote.
#[derive(Clone)]
pub struct JournalWriter {
    tx: mpsc::Sender<Command>,
    low_space: watch::Receiver<Option<String>>,
}

impl std::fmt::Debug for JournalWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JournalWriter").finish_non_exhaustive()
    }
}

fn stopped() -> WriteError {
    WriteError {
        kind: WriteErrorKind::Stopped,
        message: "the journal's writer has stopped".into(),
    }
}

impl JournalWriter {
    /// Starts the writer; between runs it appends to `latest` (the last
    /// run's journal, opened at the first append), or nowhere before the
    /// first run.
    ///
    /// # Errors
    /// When the thread cannot be started.
    pub fn spawn(latest: Option<PathBuf>) -> std::io::Result<Self> {
        let (tx, rx) = mpsc::channel();
        let (low_tx, low_space) = watch::channel(None);
        let target = latest.map_or(Target::None, Target::Lazy);
        std::thread::Builder::new()
            .name("journal-writer".into())
            .spawn(move || run(&rx, target, &low_tx))?;
        Ok(Self { tx, low_space })
    }

    /// Appends `record`, waiting on this thread for the answer (from code
    /// that is not a task: the supervisor's record sinks, other threads).
    ///
    /// # Errors
    /// The append's failure, with its kind.
    pub fn append_blocking(&self, record: Value, durability: Durability) -> Outcome {
        let (reply, answer) = mpsc::sync_channel(1);
        self.tx
            .send(Command::Append {
                record,
                durability,
                reply: Reply::Blocking(reply),
            })
            .map_err(|_| stopped())?;
        answer.recv().map_err(|_| stopped())?
    }

    /// Appends `record` and awaits the answer (from a task).
    ///
    /// # Errors
    /// The append's failure, with its kind.
    pub async fn append(&self, record: Value, durability: Durability) -> Outcome {
        let (reply, answer) = oneshot::channel();
        self.tx
            .send(Command::Append {
                record,
                durability,
                reply: Reply::Async(reply),
            })
            .map_err(|_| stopped())?;
        answer.await.map_err(|_| stopped())?
    }

    /// `journal` (a new run's) takes every later append.
    pub fn switch(&self, journal: Journal) {
        if self.tx.send(Command::Switch(Box::new(journal))).is_err() {
            tracing::error!("the journal's writer has stopped: the run is not journaled");
        }
    }

    /// Waits until everything queued before is on disk; the journal it
    /// went to.
    pub fn flush(&self) -> Option<PathBuf> {
        let (reply, answer) = mpsc::sync_channel(1);
        self.tx.send(Command::Flush(reply)).ok()?;
        answer.recv().ok().flatten()
    }

    /// `Some(why)` while the journal's reserve could not be renewed for
    /// want of space.
    pub fn low_space(&self) -> watch::Receiver<Option<String>> {
        self.low_space.clone()
    }
}

/// Writes what is pending, syncs once if any of it must be durable, says
/// how the reserve stands, then answers every caller.
fn commit(
    target: &mut Target,
    pending: &mut Vec<(Reply, Outcome, bool)>,
    low: &watch::Sender<Option<String>>,
) {
    if pending.iter().any(|(_, _, sync)| *sync)
        && let Err(e) = target.sync()
    {
        for (_, outcome, sync) in pending.iter_mut() {
            if *sync {
                *outcome = Err(e.clone());
            }
        }
    }
    let now = match target.reserve() {
        Some(Reserve::Low(why)) => Some(why.clone()),
        _ => None,
    };
    low.send_if_modified(|was| {
        if *was == now {
            false
        } else {
            match &now {
                Some(why) => tracing::error!("{why}"),
                None => tracing::info!("the journal's reserve is in place again"),
            }
            was.clone_from(&now);
            true
        }
    });
    for (reply, outcome, _) in pending.drain(..) {
        reply.send(outcome);
    }
}

fn run(rx: &mpsc::Receiver<Command>, mut target: Target, low: &watch::Sender<Option<String>>) {
    let mut pending = Vec::new();
    while let Ok(first) = rx.recv() {
        let mut batch = vec![first];
        while batch.len() < MAX_BATCH {
            match rx.try_recv() {
                Ok(c) => batch.push(c),
                Err(_) => break,
            }
        }
        for command in batch {
            match command {
                Command::Append {
                    record,
                    durability,
                    reply,
                } => {
                    let outcome = target.append(&record);
                    let sync =
                        durability == Durability::Sync && matches!(outcome, Ok(Appended::Seq(_)));
                    pending.push((reply, outcome, sync));
                }
                Command::Switch(journal) => {
                    commit(&mut target, &mut pending, low);
                    target = Target::Open(journal);
                }
                Command::Flush(reply) => {
                    if let Err(e) = target.sync() {
                        tracing::error!("flushing the journal: {e}");
                    }
                    commit(&mut target, &mut pending, low);
                    let _ = reply.send(target.path());
                }
            }
        }
        commit(&mut target, &mut pending, low);
    }
    if let Err(e) = target.sync() {
        tracing::error!("the journal's last sync: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::journal;
    use serde_json::json;

    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn concurrent_appends_from_tasks_and_threads_read_back_whole_and_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let (j, run) = Journal::create_next(dir.path(), 0, "m").unwrap();
        let writer = JournalWriter::spawn(None).unwrap();
        writer.switch(j);
        let mut tasks = Vec::new();
        for t in 0..32 {
            let w = writer.clone();
            tasks.push(tokio::spawn(async move {
                for n in 0..50 {
                    let r = json!({ "kind": "operator", "request": format!("abort {t}/{n}"), "peer": "test" });
                    w.append(r, Durability::Sync).await.unwrap();
                }
            }));
        }
        let threads: Vec<_> = (0..4)
            .map(|t| {
                let w = writer.clone();
                std::thread::spawn(move || {
                    for n in 0..50 {
                        let r = json!({ "kind": "note", "n": n, "thread": t });
                        w.append_blocking(r, Durability::Buffered).unwrap();
                    }
                })
            })
            .collect();
        for t in tasks {
            t.await.unwrap();
        }
        for t in threads {
            t.join().unwrap();
        }
        assert_eq!(writer.flush().as_deref(), Some(run.journal.as_path()));
        let records = journal::read_records(&run.journal).unwrap();
        assert_eq!(records.len(), 32 * 50 + 4 * 50);
        // Each task's records in its own order.
        for t in 0..32 {
            let mine: Vec<String> = records
                .iter()
                .filter_map(|r| r["request"].as_str())
                .filter(|r| r.starts_with(&format!("abort {t}/")))
                .map(str::to_owned)
                .collect();
            let want: Vec<String> = (0..50).map(|n| format!("abort {t}/{n}")).collect();
            assert_eq!(mine, want);
        }
    }

    #[test]
    fn between_runs_it_appends_to_the_last_run_and_before_the_first_nowhere() {
        let dir = tempfile::tempdir().unwrap();
        let nowhere = JournalWriter::spawn(None).unwrap();
        assert_eq!(
            nowhere.append_blocking(json!({ "kind": "x" }), Durability::Sync),
            Ok(Appended::NoRun)
        );
        let (mut j, run) = Journal::create_next(dir.path(), 0, "m").unwrap();
        j.append(&json!({ "kind": "first" }), Durability::Sync)
            .unwrap();
        drop(j);
        let writer = JournalWriter::spawn(Some(run.journal.clone())).unwrap();
        assert_eq!(
            writer.append_blocking(json!({ "kind": "second" }), Durability::Sync),
            Ok(Appended::Seq(1))
        );
        let records = journal::read_records(&run.journal).unwrap();
        assert_eq!(records[1]["kind"], "second");
    }

    /// Reserves fail for want of space after the first: the reserve is
    /// reported low, and appends go on into what is left of it.
    #[test]
    fn a_reserve_that_cannot_be_renewed_is_reported_and_appends_go_on() {
        #[derive(Debug)]
        struct FullAfterFirst(u32);
        impl journal::Fsync for FullAfterFirst {
            fn sync_file(&mut self, file: &std::fs::File) -> std::io::Result<()> {
                file.sync_data()
            }
            fn sync_dir(&mut self, _dir: &std::path::Path) -> std::io::Result<()> {
                Ok(())
            }
            fn reserve(
                &mut self,
                _file: &std::fs::File,
                _offset_bytes: u64,
                _len_bytes: u64,
            ) -> std::io::Result<()> {
                self.0 += 1;
                if self.0 > 1 {
                    Err(std::io::Error::from_raw_os_error(libc::ENOSPC))
                } else {
                    Ok(())
                }
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let (j, run) =
            Journal::create_next_with_fsync(dir.path(), 0, "m", Box::new(FullAfterFirst(0)))
                .unwrap();
        assert_eq!(j.reserve(), &Reserve::Held);
        let writer = JournalWriter::spawn(None).unwrap();
        writer.switch(j);
        let low = writer.low_space();
        let big = "x".repeat(1024);
        // Half the reserve written: the renewal fails.
        for _ in 0..(journal::RESERVE_BYTES / 2 / 1024 + 1) {
            writer
                .append_blocking(json!({ "kind": "note", "pad": big }), Durability::Sync)
                .unwrap();
        }
        let why = low.borrow().clone().expect("the reserve is reported low");
        assert!(why.contains("no space left"), "{why}");
        writer
            .append_blocking(json!({ "kind": "run_end" }), Durability::Sync)
            .unwrap();
        writer.flush();
        let records = journal::read_records(&run.journal).unwrap();
        assert_eq!(records.last().unwrap()["kind"], "run_end");
    }
}
