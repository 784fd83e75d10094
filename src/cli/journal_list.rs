//! `mavlaunch journal list`: the runs under the state directory, oldest
//! first, each with what its files take, how it ended (from its journal)
//! and what the retention policy makes of it at the next start, with the
//! same plan the daemon applies (`daemon::retention`). Read-only.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use serde_json::{Value, json};

use mavlaunch::config::{self, Carrier};
use mavlaunch::daemon::retention::{self, RunOnDisk, Verdict};
use mavlaunch::journal;

use super::out::{BAD_INPUT, bad_config, errln};

#[derive(Debug, Args)]
pub struct ListArgs {
    /// The daemon's state directory (runs are in its `runs/`).
    #[arg(long, default_value = "/var/lib/mavlaunch")]
    pub state_dir: PathBuf,
    /// The carrier file whose `[daemon]` retention applies; the built-in
    /// carrier's defaults when absent.
    #[arg(long)]
    pub carrier: Option<PathBuf>,
    /// One JSON object per run instead of the readable form.
    #[arg(long)]
    pub json: bool,
}

/// How a run ended, from its journal (read, never repaired).
fn ended(run: &RunOnDisk) -> String {
    let path = run.dir.join(journal::JOURNAL_FILE);
    if !path.is_file() {
        return if run.dir.join(journal::DAMAGED_JOURNAL_FILE).is_file() {
            "journal damaged, set aside".to_owned()
        } else {
            "no journal".to_owned()
        };
    }
    let records = match journal::read_records(&path) {
        Ok(r) => r,
        Err(journal::JournalError::Corrupt { offset_bytes, .. }) => {
            return format!("journal corrupt at byte {offset_bytes}");
        }
        Err(e) => return format!("journal unreadable: {e}"),
    };
    let released = records.iter().rposition(|r| r["kind"] == "hold_released");
    match records.iter().rposition(|r| r["kind"] == "run_end") {
        Some(i) => {
            let r = &records[i];
            let held = r["hold"].is_string() && released.is_none_or(|j| j < i);
            format!(
                "ended in {} (exit {}){}",
                r["state"].as_str().unwrap_or("?"),
                r["exit_code"].as_u64().unwrap_or(0),
                if held { ", holding" } else { "" }
            )
        }
        None if released.is_some() => "hold released".to_owned(),
        None => "no end recorded (in progress, or cut off)".to_owned(),
    }
}

pub fn list(args: &ListArgs) -> anyhow::Result<ExitCode> {
    let carrier = match &args.carrier {
        Some(p) => match config::load_carrier(p) {
            Ok(c) => c,
            Err(errors) => return Ok(bad_config(&errors)),
        },
        None => Carrier::builtin(),
    };
    let settings = &carrier.daemon;
    let runs = match retention::runs_on_disk(&args.state_dir) {
        Ok(r) => r,
        Err(e) => {
            errln!(
                "mavlaunch: {}: {e}",
                args.state_dir.join(journal::RUNS_DIR).display()
            );
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    let verdicts = retention::plan(&runs, settings, &[]);
    let mut out = super::out::stdout();
    let total: u64 = runs.iter().map(|r| r.bytes).sum();
    let (mut going, mut going_bytes) = (0usize, 0u64);
    for (run, verdict) in runs.iter().zip(&verdicts) {
        if *verdict == Verdict::Deleted {
            going += 1;
            going_bytes += run.bytes;
        }
        let end = ended(run);
        if args.json {
            let line = json!({
                "run": run.run_id,
                "dir": run.dir.display().to_string(),
                "bytes": run.bytes,
                "ended": end,
                "retention": match verdict {
                    Verdict::Kept => "kept",
                    Verdict::Protected => "protected",
                    Verdict::Deleted => "deleted_at_next_start",
                },
            });
            writeln!(out, "{line}")?;
        } else {
            let line = format!(
                "{}  {:>9.1} MiB  {:<44}  {}",
                run.run_id,
                mib(run.bytes),
                end,
                verdict.name()
            );
            writeln!(out, "{}", mavlaunch_hal::text::escape(&line))?;
        }
    }
    let summary = format!(
        "{} runs, {:.1} MiB; keep_runs {}, keep_bytes {:.1} MiB: the next start deletes {going} ({:.1} MiB) and keeps {}",
        runs.len(),
        mib(total),
        settings.keep_runs,
        mib(settings.keep_bytes),
        mib(going_bytes),
        runs.len() - going
    );
    if args.json {
        let line: Value = json!({
            "runs": runs.len(),
            "bytes": total,
            "keep_runs": settings.keep_runs,
            "keep_bytes": settings.keep_bytes,
            "deleted_at_next_start": going,
        });
        writeln!(out, "{line}")?;
    } else {
        writeln!(out, "{summary}")?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

fn mib(bytes: u64) -> f64 {
    bytes as f64 / f64::from(1u32 << 20)
}
