//! The operator's client: `mavlaunch status | watch | start MISSION |
//! abort [--reason R] | pause | resume | confirm`, over the daemon's socket.
//! Human-readable on a terminal, JSON lines with `--json`.

use super::out::{errln, outln};
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use serde_json::Value;

use mavlaunch::daemon::protocol::Request;
use mavlaunch::daemon::reply::{Reply, Status};

/// Where to find the daemon and how to print.
#[derive(Debug, Args, Clone)]
pub struct ClientArgs {
    /// The daemon's socket.
    #[arg(long, default_value = "/run/mavlaunch/control.sock")]
    pub socket: PathBuf,
    /// Print the daemon's JSON replies as they are.
    #[arg(long)]
    pub json: bool,
}

/// Sends one request and prints the reply (and, for `watch`, the events).
/// An abort goes to the abort socket beside the control socket, which no
/// other client can crowd out; to the control socket only when the daemon
/// has no abort socket.
pub fn request(args: &ClientArgs, request: &Request) -> anyhow::Result<ExitCode> {
    if matches!(request, Request::Abort { .. }) {
        let abort_path = mavlaunch::daemon::abort_socket_beside(&args.socket);
        if let Ok(stream) = UnixStream::connect(&abort_path) {
            return exchange(args, request, &stream);
        }
    }
    let stream = match UnixStream::connect(&args.socket) {
        Ok(s) => s,
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::NotFound | std::io::ErrorKind::ConnectionRefused
            ) =>
        {
            errln!(
                "mavlaunch: the daemon is not running (nothing listens at {})",
                args.socket.display()
            );
            return Ok(ExitCode::FAILURE);
        }
        Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
            errln!(
                "mavlaunch: {}: permission denied (is this user in the daemon's group?)",
                args.socket.display()
            );
            return Ok(ExitCode::FAILURE);
        }
        Err(e) => {
            return Err(e).with_context(|| format!("connecting to {}", args.socket.display()));
        }
    };
    exchange(args, request, &stream)
}

/// Writes the request and prints the replies.
fn exchange(args: &ClientArgs, request: &Request, stream: &UnixStream) -> anyhow::Result<ExitCode> {
    let line = request.to_line();
    // A daemon that refuses a peer answers and closes at once, maybe before
    // the request is written: read its answer all the same.
    if let Err(e) = (&*stream).write_all(line.as_bytes())
        && e.kind() != std::io::ErrorKind::BrokenPipe
    {
        return Err(e).context("sending the request");
    }
    let watching = *request == Request::Watch;
    let mut reader = BufReader::new(stream);
    let human = !args.json && std::io::stdout().is_terminal();
    let mut first = true;
    loop {
        let mut reply = String::new();
        if reader.read_line(&mut reply).context("reading the reply")? == 0 {
            if first {
                errln!("mavlaunch: the daemon closed the connection without a reply");
                return Ok(ExitCode::FAILURE);
            }
            return Ok(ExitCode::SUCCESS);
        }
        // The line as the daemon wrote it, for `--json`, and its meaning.
        let value: Value =
            serde_json::from_str(&reply).context("the daemon's reply is not JSON")?;
        let typed = serde_json::from_value::<Reply>(value.clone()).ok();
        if first && let Some(Reply::Error { error, .. }) = &typed {
            if human || !args.json {
                errln!(
                    "mavlaunch: {}: {}",
                    error.code,
                    mavlaunch_hal::text::escape(&error.message)
                );
            } else {
                outln!("{value}")?;
            }
            return Ok(ExitCode::FAILURE);
        }
        if args.json {
            outln!("{value}")?;
        } else {
            print_human(&mut super::out::stdout(), &value, first)?;
        }
        first = false;
        if !watching || matches!(typed, Some(Reply::Dropped { .. })) {
            return Ok(ExitCode::SUCCESS);
        }
    }
}

fn print_human(out: &mut impl Write, value: &Value, first: bool) -> std::io::Result<()> {
    if let Some(event) = value.get("event") {
        let t = event["t_s"].as_f64().unwrap_or(0.0);
        let state = event["state"].as_str().unwrap_or("");
        let gist = match event["kind"].as_str() {
            Some("transition") => format!(
                "{} -> {} ({:.2} s): {}",
                event["from"].as_str().unwrap_or("?"),
                event["to"].as_str().unwrap_or("?"),
                event["duration_s"].as_f64().unwrap_or(0.0),
                event["reason"].as_str().unwrap_or("")
            ),
            Some("custody") => format!(
                "custody {} -> {}",
                event["from"].as_str().unwrap_or("?"),
                event["to"].as_str().unwrap_or("?")
            ),
            Some("command") => format!(
                "{}: {} = {}",
                event["device"].as_str().unwrap_or("?"),
                event["command"].as_str().unwrap_or("?"),
                event["result"].as_str().unwrap_or("?")
            ),
            Some(kind) => format!(
                "{kind}: {}",
                event
                    .get("message")
                    .or(event.get("request"))
                    .or(event.get("error"))
                    .and_then(Value::as_str)
                    .unwrap_or("")
            ),
            None => event.to_string(),
        };
        line(out, format_args!("{t:9.2} s  {state:24} {gist}"))?;
        return Ok(());
    }
    if let Some(dropped) = value.get("dropped") {
        line(
            out,
            format_args!(
                "(the daemon dropped this watch: {})",
                dropped.as_str().unwrap_or("too slow")
            ),
        )?;
        return Ok(());
    }
    if first
        && value.get("phase").is_some()
        && let Ok(status) = serde_json::from_value::<Status>(value.clone())
    {
        return print_status(out, &status);
    }
    let mut fields: Vec<String> = value
        .as_object()
        .map(|o| {
            o.iter()
                .filter(|(k, _)| !matches!(k.as_str(), "v" | "ok" | "id"))
                .map(|(k, v)| format!("{k}: {}", v.as_str().map_or(v.to_string(), str::to_owned)))
                .collect()
        })
        .unwrap_or_default();
    if fields.is_empty() {
        fields.push("ok".into());
    }
    line(out, format_args!("{}", fields.join(", ")))
}

/// The `status` reply, one field a line; what is absent is left out.
fn print_status(out: &mut impl Write, status: &Status) -> std::io::Result<()> {
    let text = |v: &Option<String>| v.clone();
    let files_failed = (!status.files_failed.is_empty())
        .then(|| Value::from(status.files_failed.clone()).to_string());
    let fields: [(&str, Option<String>); 11] = [
        ("phase", Some(status.phase.clone())),
        ("mission", text(&status.mission)),
        ("state_path", text(&status.state_path)),
        ("custody", status.custody.map(|c| c.to_string())),
        ("holding", text(&status.holding)),
        ("paused", Some(status.paused.to_string())),
        (
            "progress",
            status.progress.map(|p| Value::from(p).to_string()),
        ),
        ("last_fault", text(&status.last_fault)),
        ("run_dir", text(&status.run_dir)),
        ("disk_full", text(&status.disk_full)),
        ("files_failed", files_failed),
    ];
    for (key, value) in fields {
        if let Some(value) = value {
            line(out, format_args!("{key:>11}: {value}"))?;
        }
    }
    Ok(())
}

/// One line of the readable form. What the daemon reports (mission names,
/// paths, reasons) came from outside: control characters are escaped, so
/// that none reaches the operator's terminal.
fn line(out: &mut impl Write, text: std::fmt::Arguments<'_>) -> std::io::Result<()> {
    writeln!(out, "{}", mavlaunch_hal::text::escape(&text.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_readable_form_escapes_what_came_from_outside() {
        let status = serde_json::json!({
            "phase": "running",
            "mission": "/srv/m\u{1b}[2J\u{1b}]0;pwned\u{7}.toml",
            "state_path": "Navigate",
        });
        let mut out = Vec::new();
        print_human(&mut out, &status, true).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(
            !text.contains('\u{1b}') && !text.contains('\u{7}'),
            "{text:?}"
        );
        assert!(
            text.contains("mission: /srv/m\\u{1b}[2J\\u{1b}]0;pwned\\u{7}.toml"),
            "{text}"
        );
        let event = serde_json::json!({"event": {"t_s": 1.0, "state": "Init", "kind": "note",
            "message": "line one\nINFO forged"}});
        let mut out = Vec::new();
        print_human(&mut out, &event, false).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
    }
}
