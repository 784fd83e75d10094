//! The daemon against hostile local clients and a damaged state directory:
//! an abort under a connection flood, watchers that go away at a gate, a
//! socket path that is not a socket, and journals that cannot be trusted.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mavlaunch::journal::{self, Durability, Journal};
use mavlaunch::supervisor::Custody;
use mavlaunch::supervisor::events::{Event, EventKind};
use mavlaunch::supervisor::graph::StateId;
use serde_json::{Value, json};

use super::daemon::{
    BIN, abort_via, ask, req, restart, spawn, spawn_in, start, status, wait_at_release_gate,
    wait_status,
};
use super::journal::flip_payload_bits;

const RUN: &str = "000001-20261217T120000Z-lab-mockup";

/// [`abort_via`], and how long it took.
fn timed_abort(socket: &Path, reason: &str) -> (Value, Duration) {
    let started = Instant::now();
    let reply = abort_via(socket, reason);
    (reply, started.elapsed())
}

#[test]
fn an_abort_lands_within_100_ms_under_600_hostile_connections() {
    let d = spawn();
    let abort_socket = d.socket.with_file_name("abort.sock");
    assert_eq!(start(&d)["ok"], true);
    // The MAV gripped at the launch pose, the mission at its release gate:
    // where an operator must be able to abort.
    wait_at_release_gate(&d, Duration::from_secs(120));
    // 200 idle connections, 200 that send a space now and then and never a
    // whole request, and 200 watchers that never read their events.
    let idle: Vec<UnixStream> = (0..200)
        .map(|_| UnixStream::connect(&d.socket).unwrap())
        .collect();
    let slow: Vec<UnixStream> = (0..200)
        .map(|_| {
            let s = UnixStream::connect(&d.socket).unwrap();
            s.set_nonblocking(true).unwrap();
            s
        })
        .collect();
    let watchers: Vec<UnixStream> = (0..200)
        .map(|_| {
            let s = UnixStream::connect(&d.socket).unwrap();
            s.set_nonblocking(true).unwrap();
            let _ = (&s).write_all(format!("{}\n", req("watch")).as_bytes());
            s
        })
        .collect();
    let stop_writing = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let writer = {
        let stop = stop_writing.clone();
        std::thread::spawn(move || {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                for s in &slow {
                    let _ = (&*s).write_all(b" ");
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            slow
        })
    };
    std::thread::sleep(Duration::from_millis(500));
    // The control socket is full: the flood took every slot.
    let mut probe = UnixStream::connect(&d.socket).unwrap();
    probe
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    // Refused, it may be closed before the request is written.
    let _ = writeln!(probe, "{}", req("status"));
    let mut line = String::new();
    let _ = BufReader::new(&probe).read_line(&mut line);
    assert!(
        line.contains("too_many_clients"),
        "the flood did not fill the control socket: {line}"
    );

    let (reply, took) = timed_abort(&abort_socket, "flood test");
    eprintln!("abort under the flood: {took:?}: {reply}");
    assert_eq!(reply["ok"], true, "{reply}");
    assert_eq!(reply["aborting"], "flood test");
    assert!(took < Duration::from_millis(100), "the abort took {took:?}");

    stop_writing.store(true, std::sync::atomic::Ordering::Relaxed);
    let slow = writer.join().unwrap();
    drop((idle, slow, watchers, probe));
    // The mission stops through its ladder, and the daemon answers again.
    let s = wait_status(
        &d,
        "the aborted mission's end",
        Duration::from_secs(60),
        |s| s["ok"] == true && s["phase"] != "running",
    );
    assert_eq!(s["phase"], "holding", "{s}");
    // The journal has the abort with its peer.
    let shown = Command::new(BIN)
        .args(["journal", "show", "latest", "--json", "--state-dir"])
        .arg(&d.state)
        .output()
        .unwrap();
    let records = String::from_utf8_lossy(&shown.stdout);
    assert!(
        records.contains("\"request\":\"abort: flood test\""),
        "{records}"
    );
    assert!(records.contains("\"kind\":\"abort\""), "{records}");
}

#[test]
fn the_abort_socket_takes_only_the_abort_line() {
    let d = spawn();
    let abort_socket = d.socket.with_file_name("abort.sock");
    let mut s = UnixStream::connect(&abort_socket).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    writeln!(s, "{}", req("status")).unwrap();
    let mut reply = String::new();
    s.read_to_string(&mut reply).unwrap();
    assert!(reply.contains("abort_only"), "{reply}");
    // Nothing runs: the abort is answered, and says so.
    let reply = abort_via(&abort_socket, "nothing runs");
    assert_eq!(reply["error"]["code"], "nothing_to_abort", "{reply}");
    assert!(
        reply["error"]["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("nothing to abort")),
        "{reply}"
    );
    // A client that never finishes its line is cut off within a second.
    let silent = UnixStream::connect(&abort_socket).unwrap();
    silent
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    (&silent).write_all(b"{\"v\":1,").unwrap();
    let started = Instant::now();
    let mut rest = String::new();
    let _ = (&silent).read_to_string(&mut rest);
    assert!(started.elapsed() < Duration::from_secs(5), "{rest}");
    // `mavlaunch abort` uses the abort socket.
    let out = Command::new(BIN)
        .args(["abort", "--json", "--socket"])
        .arg(&d.socket)
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("nothing_to_abort"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn watchers_that_go_away_free_their_slots_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let carrier = dir.path().join("carrier.toml");
    std::fs::write(
        &carrier,
        "[daemon]\nmax_clients = 4\nidle_timeout_secs = 60\n",
    )
    .unwrap();
    let d = spawn_in(dir, Some(&carrier));
    // Twenty watchers come and go while nothing is written to them.
    for _ in 0..20 {
        let w = UnixStream::connect(&d.socket).unwrap();
        w.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        writeln!(&w, "{}", req("watch")).unwrap();
        let mut line = String::new();
        BufReader::new(&w).read_line(&mut line).unwrap();
        assert!(line.contains("watching"), "{line}");
        drop(w);
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    for kind in ["status", "pause", "resume"] {
        let r = ask(&d.socket, req(kind));
        assert_ne!(r["error"]["code"], "too_many_clients", "{kind}: {r}");
    }
    assert_eq!(status(&d)["phase"], "idle");
}

#[test]
fn a_socket_path_that_is_a_regular_file_is_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("control.sock");
    std::fs::write(&path, "someone's notes\n").unwrap();
    let out = Command::new(BIN)
        .args(["daemon", "--socket"])
        .arg(&path)
        .arg("--state-dir")
        .arg(dir.path().join("state"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("not a socket"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "someone's notes\n");
}

/// A run cut off with the MAV in the gripper.
fn gripped_run(state: &Path) -> std::path::PathBuf {
    let (mut j, path) = Journal::create(state, RUN).unwrap();
    let e = |t_s: f64, state: &str, what| Event {
        t_s,
        state: state.to_owned(),
        what,
    };
    for event in [
        e(
            0.5,
            "Init",
            EventKind::Transition {
                from: StateId::Init,
                to: StateId::Navigate,
                duration_s: 0.5,
                reason: "ready".into(),
            },
        ),
        e(
            9.0,
            "PickUp/Grasp",
            EventKind::Custody {
                from: Custody::Docked,
                to: Custody::Gripped,
            },
        ),
        e(
            9.5,
            "PickUp/Lift",
            EventKind::Step {
                step: "Lift".into(),
            },
        ),
        e(
            10.0,
            "PickUp/Lift",
            EventKind::Note {
                message: "lifted".into(),
                data: Value::Null,
            },
        ),
    ] {
        j.append(&serde_json::to_value(&event).unwrap(), Durability::Sync)
            .unwrap();
    }
    path
}

#[test]
fn a_corrupt_journal_is_left_by_the_operator_asserting_custody_in_a_new_run() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    let path = gripped_run(&state);
    // A flipped byte in the second record's payload.
    let corrupt_at = flip_payload_bits(&path, 1, 0x10);
    let bytes = std::fs::read(&path).unwrap();

    let mut d = spawn_in(dir, None);
    let s = status(&d);
    assert_eq!(s["phase"], "holding", "{s}");
    assert_eq!(s["custody"], "unknown", "{s}");
    assert!(s["holding"].as_str().unwrap().contains("corrupt"), "{s}");
    // Without the operator's word for the custody, the hold stays.
    for request in [
        json!({ "v": 1, "type": "confirm", "what": "hold" }),
        json!({ "v": 1, "type": "confirm" }),
    ] {
        let r = ask(&d.socket, request);
        assert_eq!(r["error"]["code"], "custody_unknown", "{r}");
    }
    assert_eq!(status(&d)["phase"], "holding");
    let r = ask(
        &d.socket,
        json!({ "v": 1, "type": "confirm", "what": "hold", "custody": "docked" }),
    );
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(status(&d)["phase"], "idle");

    // The damaged journal is kept read-only, byte for byte.
    let kept = path.with_file_name(journal::DAMAGED_JOURNAL_FILE);
    assert!(!path.exists());
    assert_eq!(std::fs::read(&kept).unwrap(), bytes);
    let mode = std::fs::metadata(&kept).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o440, "{mode:o}");
    // A new run records the damage and what the operator asserted.
    let latest = journal::latest_run(&d.state).unwrap().unwrap();
    assert_ne!(latest.run_id, RUN);
    let records = journal::read_records(&latest.journal).unwrap();
    assert_eq!(records[0]["kind"], "journal_damaged", "{records:?}");
    assert_eq!(records[0]["run"], RUN);
    assert_eq!(records[0]["offset_bytes"], corrupt_at);
    assert_eq!(records[1]["kind"], "hold_released");
    assert_eq!(records[1]["custody"], "docked");
    // `journal show` shows the damage, of the old run and in the new one.
    let show = |run: &str| {
        Command::new(BIN)
            .args(["journal", "show", run, "--state-dir"])
            .arg(&d.state)
            .output()
            .unwrap()
    };
    let old = show(RUN);
    assert_eq!(old.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&old.stderr).contains(&format!("corrupt at byte {corrupt_at}")),
        "{}",
        String::from_utf8_lossy(&old.stderr)
    );
    let new = show("latest");
    assert_eq!(new.status.code(), Some(0));
    let text = String::from_utf8_lossy(&new.stdout);
    assert!(
        text.contains("journal is damaged") && text.contains("asserting the MAV docked"),
        "{text}"
    );

    // A restart does not hold again.
    let _ = d.child.kill();
    let _ = d.child.wait();
    let _ = std::fs::remove_file(&d.socket);
    restart(&mut d);
    assert_eq!(status(&d)["phase"], "idle");
}

#[test]
fn an_empty_or_zeroed_journal_holds_with_custody_unknown() {
    for bytes in [Vec::new(), vec![0u8; 4096]] {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("state").join(journal::RUNS_DIR).join(RUN);
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(run.join(journal::JOURNAL_FILE), &bytes).unwrap();
        let d = spawn_in(dir, None);
        let s = status(&d);
        assert_eq!(s["phase"], "holding", "{} bytes: {s}", bytes.len());
        assert_eq!(s["custody"], "unknown", "{} bytes: {s}", bytes.len());
    }
}
