//! `mavlaunch journal show RUN`: a run's journal, readable or as JSON
//! lines. Read-only: a torn tail is reported, never cut here. `journal
//! list`: the runs kept, and what retention will do (`journal_list.rs`).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Subcommand};
use serde_json::Value;

use mavlaunch::journal::{self, Damage, Ending, JournalError};

use super::out::{BAD_INPUT, errln};

#[derive(Debug, Args)]
pub struct JournalArgs {
    #[command(subcommand)]
    pub command: JournalCommand,
}

#[derive(Debug, Subcommand)]
pub enum JournalCommand {
    /// Print a run's records, one per line (exit 1 on mid-file corruption).
    Show(ShowArgs),
    /// The runs under the state directory, oldest first: their size and
    /// end, and what the retention policy (the carrier's `[daemon]`
    /// `keep_runs`, `keep_bytes`) keeps at the next start.
    List(super::journal_list::ListArgs),
}

#[derive(Debug, Args)]
pub struct ShowArgs {
    /// A run id under the state directory (such as
    /// `000042-20261217T031500Z-lab-mockup`), `latest` (the run with the
    /// highest sequence number), a run directory or a journal file.
    pub run: String,
    /// One JSON object per line instead of the readable form.
    #[arg(long)]
    pub json: bool,
    /// The daemon's state directory (runs are in its `runs/`).
    #[arg(long, default_value = "/var/lib/mavlaunch")]
    pub state_dir: PathBuf,
}

pub fn run(args: &JournalArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        JournalCommand::Show(show_args) => show(show_args),
        JournalCommand::List(list_args) => super::journal_list::list(list_args),
    }
}

/// The journal file RUN names, or why there is none.
fn resolve(run: &str, state_dir: &Path) -> Result<PathBuf, String> {
    let as_path = Path::new(run);
    if as_path.is_file() {
        return Ok(as_path.to_owned());
    }
    if as_path.is_dir() {
        let file = as_path.join(journal::JOURNAL_FILE);
        if file.is_file() {
            return Ok(file);
        }
        let damaged = as_path.join(journal::DAMAGED_JOURNAL_FILE);
        if damaged.is_file() {
            return Ok(damaged);
        }
        return Err(format!(
            "{}: a directory without a {}",
            as_path.display(),
            journal::JOURNAL_FILE
        ));
    }
    if run == "latest" {
        return match journal::latest_run(state_dir) {
            Ok(Some(info)) => Ok(info.journal),
            Ok(None) => Err(format!("no runs under {}", state_dir.display())),
            Err(e) => Err(e.to_string()),
        };
    }
    if journal::validate_run_id(run).is_ok() {
        let file = journal::journal_path(state_dir, run);
        if file.is_file() {
            return Ok(file);
        }
        let damaged = file.with_file_name(journal::DAMAGED_JOURNAL_FILE);
        if damaged.is_file() {
            return Ok(damaged);
        }
        return Err(format!(
            "{run}: no such journal file, and no run {run} under {} (no {})",
            state_dir.display(),
            file.display()
        ));
    }
    Err(format!(
        "{run}: no such file, and not a run id (<sequence number>-<YYYYMMDDTHHMMSSZ>-<mission>)"
    ))
}

fn show(args: &ShowArgs) -> anyhow::Result<ExitCode> {
    let path = match resolve(&args.run, &args.state_dir) {
        Ok(p) => p,
        Err(msg) => {
            errln!("mavlaunch: {msg}");
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    let scan = match journal::scan_file(&path) {
        Ok(s) => s,
        Err(e) => {
            errln!("mavlaunch: {e}");
            return Ok(ExitCode::from(BAD_INPUT));
        }
    };
    if scan.records.is_empty()
        && matches!(
            scan.ending,
            Ending::Torn {
                offset_bytes: 0,
                damage: Damage::BadMagic
            }
        )
    {
        errln!(
            "mavlaunch: {}: not a journal (no record at its start)",
            path.display()
        );
        return Ok(ExitCode::from(BAD_INPUT));
    }
    let mut out = super::out::stdout();
    {
        // The run's folder (the journal's directory) and the files the run
        // left beside it, on stderr: stdout is the records.
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut files: Vec<String> = std::fs::read_dir(dir)
            .map(|entries| {
                entries
                    .filter_map(Result::ok)
                    .filter_map(|e| e.file_name().into_string().ok())
                    .filter(|name| name != journal::JOURNAL_FILE)
                    .filter(|name| path.file_name().is_none_or(|own| own != name.as_str()))
                    .collect()
            })
            .unwrap_or_default();
        files.sort();
        errln!(
            "mavlaunch: run folder {}: {}",
            dir.display(),
            if files.is_empty() {
                "no files besides the journal".to_owned()
            } else {
                files.join(", ")
            }
        );
    }
    for record in &scan.records {
        let line = if args.json {
            record.value.to_string()
        } else {
            // Mission names, paths and reasons come from outside: escaped.
            mavlaunch_hal::text::escape(&readable(&record.value)).into_owned()
        };
        writeln!(out, "{line}")?;
    }
    out.flush()?;
    match scan.ending {
        Ending::Clean => Ok(ExitCode::SUCCESS),
        Ending::Torn {
            offset_bytes,
            damage,
        } => {
            errln!(
                "mavlaunch: {}: torn tail at byte {offset_bytes} ({} bytes: {damage}); the {} records before it are shown; not repaired here (recovery cuts it off)",
                path.display(),
                scan.file_len_bytes - offset_bytes,
                scan.records.len()
            );
            Ok(ExitCode::SUCCESS)
        }
        Ending::Corrupt {
            offset_bytes,
            damage,
        } => {
            errln!(
                "mavlaunch: {}; the {} records before the damage are shown, what follows it is not; the file is not changed here",
                JournalError::Corrupt {
                    path,
                    offset_bytes,
                    damage,
                },
                scan.records.len()
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

/// A fault's cause: its name, with its fields when it has any
/// (`device_fault (arm_stopped: true)`).
fn cause_of(v: &Value) -> String {
    match v.get("cause") {
        Some(Value::String(s)) => s.clone(),
        Some(Value::Object(o)) => o
            .iter()
            .map(|(name, fields)| match fields.as_object() {
                Some(f) if !f.is_empty() => {
                    let inner: Vec<String> = f.iter().map(|(k, x)| format!("{k}: {x}")).collect();
                    format!("{name} ({})", inner.join(", "))
                }
                _ => name.clone(),
            })
            .collect::<Vec<_>>()
            .join(", "),
        _ => "?".to_owned(),
    }
}

fn str_of<'a>(v: &'a Value, key: &str) -> &'a str {
    v.get(key).and_then(Value::as_str).unwrap_or("?")
}

/// `seq  time  t_s  state  kind  gist` for one record.
fn readable(v: &Value) -> String {
    let seq = v.get("seq").and_then(Value::as_u64).unwrap_or(0);
    let time = v
        .get("wall_ms")
        .and_then(Value::as_u64)
        .map_or_else(|| "?".to_owned(), journal::utc_iso_ms);
    let t = v
        .get("t_s")
        .and_then(Value::as_f64)
        .map_or_else(|| "-".to_owned(), |t| format!("{t:.3}s"));
    let state = v.get("state").and_then(Value::as_str).unwrap_or("-");
    let kind = v.get("kind").and_then(Value::as_str).unwrap_or("-");
    format!(
        "{seq:>5}  {time}  {t:>9}  {state:<20}  {kind:<10}  {}",
        gist(kind, v)
    )
}

/// The gist of a record, for the kinds the supervisor's `EventKind` writes;
/// the other fields as JSON for anything else.
fn gist(kind: &str, v: &Value) -> String {
    match kind {
        "transition" => format!(
            "{} -> {} after {:.3} s: {}",
            str_of(v, "from"),
            str_of(v, "to"),
            v.get("duration_s")
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN),
            str_of(v, "reason")
        ),
        "command" => format!(
            "{} {}: {}",
            str_of(v, "device"),
            str_of(v, "command"),
            str_of(v, "result")
        ),
        "custody" => format!("{} -> {}", str_of(v, "from"), str_of(v, "to")),
        "step" => str_of(v, "step").to_owned(),
        "run_end" => format!(
            "ended in {}, MAV {}, exit {}{}",
            str_of(v, "state"),
            str_of(v, "custody"),
            v.get("exit_code").and_then(Value::as_u64).unwrap_or(0),
            v.get("hold")
                .and_then(Value::as_str)
                .map_or(String::new(), |h| format!("; holds: {h}"))
        ),
        "operator" => str_of(v, "request").to_owned(),
        "hold_released" => format!(
            "{} released the hold, asserting the MAV {}: {}",
            str_of(v, "peer"),
            v.get("custody")
                .and_then(Value::as_str)
                .unwrap_or("(not asserted)"),
            str_of(v, "reason")
        ),
        "journal_damaged" => format!(
            "run {}'s journal is damaged at byte {} ({}); kept read-only as {}; {} asserted the custody",
            str_of(v, "run"),
            v.get("offset_bytes").and_then(Value::as_u64).unwrap_or(0),
            str_of(v, "damage"),
            str_of(v, "journal"),
            str_of(v, "peer")
        ),
        "fault" => format!(
            "{}: {} (attempt {}): {}",
            cause_of(v),
            str_of(v, "action"),
            v.get("attempt").and_then(Value::as_u64).unwrap_or(0),
            str_of(v, "error")
        ),
        "abort" => {
            let actions: Vec<&str> = v
                .get("actions")
                .and_then(Value::as_array)
                .map(|a| a.iter().filter_map(Value::as_str).collect())
                .unwrap_or_default();
            let holds = v.get("holds").and_then(Value::as_bool).unwrap_or(false);
            format!(
                "{}{}: {}",
                str_of(v, "severity"),
                if holds { ", holds" } else { "" },
                actions.join(", ")
            )
        }
        "note" => match v.get("data") {
            None | Some(Value::Null) => str_of(v, "message").to_owned(),
            Some(data) => format!("{} {data}", str_of(v, "message")),
        },
        _ => {
            let mut rest = v.as_object().cloned().unwrap_or_default();
            for k in ["seq", "wall_ms", "t_s", "state", "kind"] {
                rest.remove(k);
            }
            Value::Object(rest).to_string()
        }
    }
}
