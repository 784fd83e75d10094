//! The daemon end to end: the operator socket against a daemon on the
//! simulated carrier (real time), bad input, access, and crash recovery.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use mavlaunch::daemon::record::JournalRecord;
use mavlaunch::daemon::recovery::Record;

pub(crate) const BIN: &str = env!("CARGO_BIN_EXE_mavlaunch");

pub(crate) struct Daemon {
    pub(crate) child: Child,
    pub(crate) socket: PathBuf,
    pub(crate) state: PathBuf,
    pub(crate) _dir: tempfile::TempDir,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub(crate) fn spawn_in(dir: tempfile::TempDir, carrier: Option<&Path>) -> Daemon {
    spawn_cmd(Command::new(BIN), dir, carrier, Stdio::null())
}

/// The daemon in `dir` as `cmd` starts it (the binary, or a wrapper that
/// execs it), its standard error to `stderr`; back once it listens.
pub(crate) fn spawn_cmd(
    cmd: Command,
    dir: tempfile::TempDir,
    carrier: Option<&Path>,
    stderr: Stdio,
) -> Daemon {
    let socket = dir.path().join("control.sock");
    let state = dir.path().join("state");
    let child = listening(cmd, &socket, &state, carrier, stderr);
    Daemon {
        child,
        socket,
        state,
        _dir: dir,
    }
}

/// The daemon on `socket` and `state` as `cmd` starts it, its standard
/// error to `stderr`; back once it listens.
fn listening(
    mut cmd: Command,
    socket: &Path,
    state: &Path,
    carrier: Option<&Path>,
    stderr: Stdio,
) -> Child {
    cmd.args([
        "daemon",
        "--scene",
        "missions/scenes/lab-mockup.toml",
        "--socket",
    ])
    .arg(socket)
    .arg("--state-dir")
    .arg(state)
    .stdout(Stdio::null())
    .stderr(stderr);
    if let Some(c) = carrier {
        cmd.arg("--carrier").arg(c);
    }
    let child = cmd.spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while UnixStream::connect(socket).is_err() {
        assert!(Instant::now() < deadline, "the daemon never listened");
        std::thread::sleep(Duration::from_millis(100));
    }
    child
}

/// Starts `d`'s daemon again (its process killed) on the same socket and
/// state directory, with the built-in carrier; back once it listens.
pub(crate) fn restart(d: &mut Daemon) {
    d.child = listening(Command::new(BIN), &d.socket, &d.state, None, Stdio::null());
}

pub(crate) fn spawn() -> Daemon {
    spawn_in(tempfile::tempdir().unwrap(), None)
}

/// One request, one reply.
pub(crate) fn ask(socket: &Path, request: Value) -> Value {
    let mut stream = UnixStream::connect(socket).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    writeln!(stream, "{request}").unwrap();
    let mut line = String::new();
    BufReader::new(&stream).read_line(&mut line).unwrap();
    serde_json::from_str(&line).unwrap()
}

/// One abort line to the abort socket at `socket`, and its reply.
pub(crate) fn abort_via(socket: &Path, reason: &str) -> Value {
    ask(socket, json!({ "v": 1, "type": "abort", "reason": reason }))
}

pub(crate) fn req(kind: &str) -> Value {
    json!({ "v": 1, "type": kind })
}

pub(crate) fn status(d: &Daemon) -> Value {
    ask(&d.socket, req("status"))
}

/// The latest run's journal under `state`, as `journal show --json`
/// prints it (which must succeed: the journal verifies), each record
/// checked to read back as the daemon's typed record or an event; `when`
/// names the moment in a failure.
pub(crate) fn journal_shown(state: &Path, when: &str) -> Vec<Value> {
    let shown = Command::new(BIN)
        .args(["journal", "show", "latest", "--json", "--state-dir"])
        .arg(state)
        .output()
        .unwrap();
    assert_eq!(
        shown.status.code(),
        Some(0),
        "{when}: {}",
        String::from_utf8_lossy(&shown.stderr)
    );
    let records: Vec<Value> = String::from_utf8_lossy(&shown.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    for r in &records {
        let daemons = ["operator", "run_end", "hold_released", "journal_damaged"];
        if r.get("t_s").is_none() && daemons.iter().any(|k| r["kind"] == *k) {
            assert!(
                matches!(Record::parse(r.clone()), Record::Daemon(_)),
                "{when}: not the daemon's record: {r}"
            );
        }
    }
    records
}

/// The operators' requests among `records`, with their peers, read as the
/// daemon's typed records.
pub(crate) fn operator_requests(records: &[Value]) -> Vec<(String, String)> {
    records
        .iter()
        .filter_map(|r| match Record::parse(r.clone()) {
            Record::Daemon(JournalRecord::Operator { request, peer }) => Some((request, peer)),
            _ => None,
        })
        .collect()
}
pub(crate) fn mission() -> String {
    std::fs::canonicalize("missions/lab-mockup.toml")
        .unwrap()
        .display()
        .to_string()
}

pub(crate) fn start(d: &Daemon) -> Value {
    ask(
        &d.socket,
        json!({ "v": 1, "type": "start", "mission": mission() }),
    )
}

/// Polls status until `pred` holds.
pub(crate) fn wait_status(
    d: &Daemon,
    what: &str,
    timeout: Duration,
    pred: impl Fn(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let s = status(d);
        if pred(&s) {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "waited {timeout:?} for {what}; last status {s}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Waits up to `timeout` for the run to end (no longer `running`: done,
/// aborted or holding); the status then.
pub(crate) fn wait_run_end(d: &Daemon, what: &str, timeout: Duration) -> Value {
    wait_status(d, what, timeout, |s| s["phase"] != "running")
}

/// Waits up to `timeout` for the mission to hold at its release gate
/// (the MAV gripped at the launch pose); the status there.
pub(crate) fn wait_at_release_gate(d: &Daemon, timeout: Duration) -> Value {
    wait_status(d, "the release gate", timeout, |s| {
        s["holding"]
            .as_str()
            .is_some_and(|h| h.contains("confirm the release"))
    })
}

#[test]
fn a_mission_over_the_socket_with_watch_pause_confirm_and_abort() {
    let d = spawn();
    let s = status(&d);
    assert_eq!(
        (s["v"].clone(), s["ok"].clone(), s["phase"].clone()),
        (json!(1), json!(true), json!("idle"))
    );

    // A watcher sees the run's events.
    let watcher = UnixStream::connect(&d.socket).unwrap();
    writeln!(&watcher, "{}", req("watch")).unwrap();
    let mut watch = BufReader::new(watcher.try_clone().unwrap());
    let mut line = String::new();
    watch.read_line(&mut line).unwrap();
    assert_eq!(
        serde_json::from_str::<Value>(&line).unwrap()["watching"],
        true
    );

    let started = start(&d);
    assert_eq!(started["ok"], true, "{started}");
    // A second start while one runs is refused.
    let busy = start(&d);
    assert_eq!(busy["error"]["code"], "busy");
    // A confirm nothing waits for is refused (and not kept for later).
    assert_eq!(
        ask(&d.socket, req("confirm"))["error"]["code"],
        "nothing_to_confirm"
    );

    // Pause holds before the next state; resume goes on.
    assert_eq!(ask(&d.socket, req("pause"))["ok"], true);
    let held = wait_status(&d, "the pause", Duration::from_secs(60), |s| {
        s["holding"].as_str().is_some_and(|h| h.contains("paused"))
    });
    let held_at = held["state_path"].clone();
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(
        status(&d)["state_path"],
        held_at,
        "nothing moves while paused"
    );
    assert_eq!(ask(&d.socket, req("resume"))["ok"], true);

    // The mission holds at the release gate until confirmed.
    let gate = wait_at_release_gate(&d, Duration::from_secs(120));
    assert_eq!(gate["custody"], "gripped");
    assert_eq!(gate["state_path"], "Release/ConfirmRelease");
    let confirmed = ask(&d.socket, req("confirm"));
    assert_eq!(confirmed["ok"], true, "{confirmed}");
    wait_status(&d, "the scouting flight", Duration::from_secs(60), |s| {
        s["state"] == "scout"
    });
    let aborted = ask(
        &d.socket,
        json!({ "v": 1, "type": "abort", "reason": "test: wind" }),
    );
    assert_eq!(aborted["ok"], true, "{aborted}");
    let end = wait_run_end(&d, "the abort", Duration::from_secs(60));
    assert_eq!(end["state_path"], "Aborted");
    assert_eq!(
        end["custody"], "landed",
        "the abort in Scout lands the MAV: {end}"
    );
    assert!(end["last_fault"].as_str().unwrap().contains("test: wind"));
    // The MAV landed away from its dock: nothing starts until a person
    // re-docks it and confirms.
    assert_eq!(end["phase"], "holding", "{end}");
    assert_eq!(start(&d)["error"]["code"], "holding");
    // A confirm meant for a gate does not release the hold.
    let for_a_gate = ask(
        &d.socket,
        json!({ "v": 1, "type": "confirm", "what": "gate" }),
    );
    assert_eq!(for_a_gate["error"]["code"], "not_waiting", "{for_a_gate}");
    assert_eq!(status(&d)["phase"], "holding");
    let released = ask(
        &d.socket,
        json!({ "v": 1, "type": "confirm", "what": "hold" }),
    );
    assert_eq!(released["ok"], true, "{released}");
    let idle = status(&d);
    assert_eq!(
        (&idle["phase"], &idle["custody"]),
        (&json!("idle"), &json!("docked"))
    );

    // The watcher saw the transitions, the custody changes and the abort.
    watcher
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut kinds = Vec::new();
    loop {
        line.clear();
        match watch.read_line(&mut line) {
            Ok(0) | Err(_) => break,
            Ok(_) => {
                let v: Value = serde_json::from_str(&line).unwrap();
                assert_eq!(v["v"], 1);
                kinds.push(v["event"]["kind"].as_str().unwrap_or("").to_owned());
                if v["event"]["kind"] == "abort" {
                    break;
                }
            }
        }
    }
    for kind in ["transition", "custody", "command", "operator", "abort"] {
        assert!(
            kinds.iter().any(|k| k == kind),
            "the watch lacks {kind}: {kinds:?}"
        );
    }
    // The run's journal holds the whole run and verifies; the released
    // hold was journaled before the reply.
    let records = journal_shown(&d.state, "after the run");
    let operators = operator_requests(&records);
    let operator = |prefix: &str| {
        operators.iter().any(|(request, peer)| {
            request.starts_with(prefix)
                && (peer.starts_with("uid ") || request.contains("from uid "))
        })
    };
    // Each operator request is in the run, with its peer: the start first.
    let first_operator = records.iter().find(|r| r["kind"] == "operator").unwrap();
    assert!(
        first_operator["request"]
            .as_str()
            .is_some_and(|q| q.starts_with("start ") && q.contains("from uid ")),
        "{first_operator}"
    );
    for prefix in ["pause", "resume", "confirm: ", "abort: test: wind"] {
        assert!(operator(prefix), "no `{prefix}` record with its peer");
    }
    // The pause held between two motions: no device command while paused.
    let note = |m: &str| {
        records
            .iter()
            .position(|r| r["kind"] == "note" && r["message"] == m)
            .unwrap_or_else(|| panic!("no `{m}` note"))
    };
    let (paused, resumed) = (note("paused"), note("resumed"));
    assert!(paused < resumed);
    assert!(
        records[paused..resumed]
            .iter()
            .all(|r| r["kind"] != "command"),
        "a device was commanded while paused"
    );
    // The run's end, then (among the operator's requests) the release of
    // the hold it left.
    let kinds: Vec<&str> = records
        .iter()
        .rev()
        .map(|r| r["kind"].as_str().unwrap())
        .filter(|k| *k != "operator")
        .take(2)
        .collect();
    assert_eq!(kinds, ["hold_released", "run_end"]);
    // The run's summary has the supervisor loop's own time, as `run`'s does.
    let run = std::fs::read_dir(d.state.join("runs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("summary.json").is_file())
        .expect("a run folder with its summary");
    let summary: Value =
        serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap();
    let supervisor = &summary["supervisor"];
    assert!(supervisor["polls"].as_u64().unwrap() > 10, "{supervisor}");
    assert!(
        supervisor["poll_cpu_s"].as_f64().unwrap() > 0.0,
        "{supervisor}"
    );
}

#[test]
fn bad_input_is_refused_while_a_mission_runs() {
    let d = spawn();
    assert_eq!(start(&d)["ok"], true);
    let raw = |bytes: &[u8]| -> Value {
        let mut s = UnixStream::connect(&d.socket).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let _ = s.write_all(bytes);
        let mut line = String::new();
        BufReader::new(&s).read_line(&mut line).unwrap();
        serde_json::from_str(&line).unwrap()
    };
    assert_eq!(raw(b"{nope\n")["error"]["code"], "bad_json");
    assert_eq!(
        raw(b"{\"v\":1,\"type\":\"launch\"}\n")["error"]["code"],
        "unknown_type"
    );
    assert_eq!(
        raw(b"{\"v\":1,\"type\":\"status\",\"x\":1}\n")["error"]["code"],
        "unknown_field"
    );
    assert_eq!(
        raw(b"{\"v\":9,\"type\":\"status\"}\n")["error"]["code"],
        "bad_version"
    );
    // The cap is exact: 64 KiB is a line (here not JSON), one byte more
    // is refused.
    for (len, code) in [(64 * 1024, "bad_json"), (64 * 1024 + 1, "line_too_long")] {
        let mut long = vec![b'a'; len];
        long.push(b'\n');
        assert_eq!(raw(&long)["error"]["code"], code, "a line of {len} bytes");
    }
    // The connection goes on after a bad line.
    let mut s = UnixStream::connect(&d.socket).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    writeln!(s, "garbage").unwrap();
    writeln!(s, "{}", req("status")).unwrap();
    let mut r = BufReader::new(s.try_clone().unwrap());
    let (mut a, mut b) = (String::new(), String::new());
    r.read_line(&mut a).unwrap();
    r.read_line(&mut b).unwrap();
    assert_eq!(serde_json::from_str::<Value>(&a).unwrap()["ok"], false);
    assert_eq!(
        serde_json::from_str::<Value>(&b).unwrap()["phase"],
        "running"
    );
    // A flood of clients: past the limit, refused.
    let flood: Vec<UnixStream> = (0..40)
        .map(|_| UnixStream::connect(&d.socket).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(500));
    let mut refused = 0;
    for c in &flood {
        c.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let mut line = String::new();
        if BufReader::new(c).read_line(&mut line).is_ok_and(|n| n > 0) {
            let v: Value = serde_json::from_str(&line).unwrap();
            assert_eq!(v["error"]["code"], "too_many_clients");
            refused += 1;
        }
    }
    // 16 slots, and two more kept for operators (this test runs as one).
    assert!(refused >= 40 - 16 - 2, "only {refused} refused");
    drop(flood);
    std::thread::sleep(Duration::from_millis(300));
    // The mission carried on.
    let s = status(&d);
    assert_eq!(s["phase"], "running", "{s}");
    assert_eq!(ask(&d.socket, req("abort"))["ok"], true);
}

/// Clients that never read their replies lose their slots; watchers keep
/// theirs, yet an operator still gets one of the reserved slots.
#[test]
fn clients_that_take_no_replies_are_dropped_and_operators_keep_a_slot() {
    let dir = tempfile::tempdir().unwrap();
    let carrier = dir.path().join("carrier.toml");
    std::fs::write(
        &carrier,
        "[daemon]\nmax_clients = 2\nidle_timeout_secs = 60\n",
    )
    .unwrap();
    let d = spawn_in(dir, Some(&carrier));
    let try_status = || -> Value {
        let mut s = UnixStream::connect(&d.socket).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        writeln!(s, "{}", req("status")).unwrap();
        let mut line = String::new();
        BufReader::new(&s).read_line(&mut line).unwrap();
        serde_json::from_str(&line).unwrap()
    };
    // Clients that ask and ask and never read, until the daemon hangs up
    // on them: four fill the two slots and (these being operators) the two
    // reserved ones. One more is added while a slot is still free (the
    // start-up check's own connection may not have been let go yet).
    let stuck_client = || {
        let s = UnixStream::connect(&d.socket).unwrap();
        s.set_write_timeout(Some(Duration::from_secs(30))).unwrap();
        std::thread::spawn(move || {
            let line = format!("{}\n", req("status"));
            let started = Instant::now();
            while (&s).write_all(line.as_bytes()).is_ok() {
                assert!(started.elapsed() < Duration::from_secs(30), "never dropped");
            }
            started.elapsed()
        })
    };
    // A slot is let go once the daemon has seen its client hang up: give
    // it a moment after each short-lived connection.
    let settle = || std::thread::sleep(Duration::from_millis(300));
    settle();
    let mut stuck: Vec<_> = (0..4).map(|_| stuck_client()).collect();
    settle();
    let mut refused = try_status();
    while refused["ok"] == true && stuck.len() < 8 {
        settle();
        stuck.push(stuck_client());
        settle();
        refused = try_status();
    }
    assert_eq!(refused["error"]["code"], "too_many_clients", "{refused}");
    // Within the reply timeout (5 s) they are dropped and the slots free.
    for client in stuck {
        let dropped_after = client.join().unwrap();
        assert!(dropped_after < Duration::from_secs(15), "{dropped_after:?}");
    }
    std::thread::sleep(Duration::from_millis(200));
    let s = try_status();
    assert_eq!(s["ok"], true, "{s}");

    // Two watchers fill the slots for good; an operator still gets in.
    let watchers: Vec<UnixStream> = (0..2)
        .map(|_| {
            let w = UnixStream::connect(&d.socket).unwrap();
            writeln!(&w, "{}", req("watch")).unwrap();
            let mut line = String::new();
            BufReader::new(&w).read_line(&mut line).unwrap();
            assert!(line.contains("watching"), "{line}");
            w
        })
        .collect();
    let s = try_status();
    assert_eq!(s["ok"], true, "an operator beyond max_clients: {s}");
    drop(watchers);
}

/// `setpriv` runs a client as another user.
fn setpriv() -> Option<PathBuf> {
    ["/usr/bin/setpriv", "/bin/setpriv"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists())
}

#[test]
fn peers_are_checked_against_the_allow_list() {
    let Some(setpriv) = setpriv() else {
        assert!(std::env::var_os("CI").is_none(), "setpriv is needed in CI");
        eprintln!("skipped: no setpriv to run a client as another user");
        return;
    };
    if !nix_is_root() {
        eprintln!("skipped: needs root to run a client as another user");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let carrier = dir.path().join("carrier.toml");
    // uid 65534 may observe; uid 65533 nothing.
    std::fs::write(
        &carrier,
        "[daemon]\nobserve_uids = [65534]\noperate_gids = [4242]\nobserve_gids = [4343]\n",
    )
    .unwrap();
    let d = spawn_in(dir, Some(&carrier));
    // Open the socket to everyone, so that the daemon's own check decides.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&d.socket, std::fs::Permissions::from_mode(0o666)).unwrap();
    std::fs::set_permissions(
        d.socket.parent().unwrap(),
        std::fs::Permissions::from_mode(0o755),
    )
    .unwrap();
    // The client as user `uid` with primary group `uid` and only the
    // supplementary `groups` (none: cleared).
    let run_as = |uid: &str, groups: Option<&str>, cmd: &str| -> (Option<i32>, String) {
        let groups = groups.map_or("--clear-groups".to_owned(), |g| format!("--groups={g}"));
        let out = Command::new(&setpriv)
            .args([
                &format!("--reuid={uid}"),
                &format!("--regid={uid}"),
                &groups,
                BIN,
                cmd,
                "--json",
                "--socket",
            ])
            .arg(&d.socket)
            .output()
            .unwrap();
        (
            out.status.code(),
            format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ),
        )
    };
    let as_user = |uid: &str, cmd: &str| run_as(uid, None, cmd);
    let (code, out) = as_user("65534", "status");
    assert_eq!(code, Some(0), "{out}");
    let (code, out) = as_user("65534", "abort");
    assert_eq!(code, Some(1));
    assert!(out.contains("forbidden"), "{out}");
    let (code, out) = as_user("65533", "status");
    assert_eq!(code, Some(1));
    assert!(out.contains("forbidden"), "{out}");

    // By supplementary group, as `usermod -aG` grants it: the primary
    // group is the user's own.
    let as_member = |group: &str, cmd: &str| run_as("65533", Some(group), cmd);
    // Group 4242 operates: abort gets past the check (nothing runs).
    let (code, out) = as_member("4242", "abort");
    assert_eq!(code, Some(1));
    assert!(
        out.contains("nothing_to_abort") && !out.contains("forbidden"),
        "{out}"
    );
    // Group 4343 observes.
    let (code, out) = as_member("4343", "status");
    assert_eq!(code, Some(0), "{out}");
    let (code, out) = as_member("4343", "abort");
    assert_eq!(code, Some(1));
    assert!(out.contains("forbidden"), "{out}");
    // The daemon's own group (here root's, 0) operates too.
    let (code, out) = as_member("0", "abort");
    assert!(out.contains("nothing_to_abort"), "{code:?} {out}");
}

fn nix_is_root() -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0)
}

/// kill -9 at seeded instants of a mission: the journal verifies up to the
/// last record, the restarted daemon holds with the last custody, and
/// nothing starts until an operator confirms.
#[test]
fn killed_anywhere_it_restarts_holding() {
    let dir = tempfile::tempdir().unwrap();
    let keep = dir.path().to_owned();
    let mut d = spawn_in(dir, None);
    // Seeded instants (seconds into the mission), one in each stretch: from
    // Init to the last waypoints.
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut instants = Vec::new();
    for range in [
        (0.5, 4.0),
        (4.0, 10.0),
        (10.0, 17.0),
        (17.0, 24.0),
        (24.0, 32.0),
    ] {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        let f = (seed % 1000) as f64 / 1000.0;
        instants.push(range.0 + f * (range.1 - range.0));
    }
    for t in instants {
        assert_eq!(start(&d)["ok"], true);
        // Run to the instant, confirming the release gate on the way so that
        // the late instants fall in the flight.
        let until = Instant::now() + Duration::from_secs_f64(t);
        while Instant::now() < until {
            if status(&d)["holding"]
                .as_str()
                .is_some_and(|h| h.contains("confirm the release"))
            {
                ask(&d.socket, req("confirm"));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let before = status(&d);
        let _ = d.child.kill();
        let _ = d.child.wait();
        // The journal verifies up to its last record.
        let records = journal_shown(&d.state, &format!("killed at {t:.1} s"));
        let last_custody = records
            .iter()
            .rev()
            .find(|r| r["kind"] == "custody")
            .map_or(json!("docked"), |r| r["to"].clone());
        // A gripper command sent and never answered (killed while the
        // fingers moved): the recovery says custody unknown, whatever
        // custody the journal kept last.
        let gripper_cut_off = records
            .iter()
            .rev()
            .find(|r| r["kind"] == "command" && r["device"] == "gripper")
            .is_some_and(|r| r["result"] == "sent");
        let recovered_custody = if gripper_cut_off {
            json!("unknown")
        } else {
            last_custody
        };
        // What the journal kept is what the daemon last showed, or (killed
        // just after a change) the one change after it.
        let changes: Vec<&Value> = records.iter().filter(|r| r["kind"] == "custody").collect();
        let shown_last = changes.last().map_or(json!("docked"), |r| r["to"].clone());
        let just_changed = changes
            .last()
            .is_some_and(|r| r["from"] == before["custody"]);
        assert!(
            before["custody"] == shown_last || just_changed,
            "killed at {t:.1} s: the journal's custody {shown_last} is not the shown {}",
            before["custody"]
        );
        // Restart in the same state dir.
        restart(&mut d);
        let s = status(&d);
        assert_eq!(s["phase"], "holding", "killed at {t:.1} s ({before}): {s}");
        assert_eq!(s["custody"], recovered_custody, "killed at {t:.1} s: {s}");
        // Nothing moves without an operator.
        let refused = start(&d);
        assert_eq!(refused["error"]["code"], "holding", "{refused}");
        std::thread::sleep(Duration::from_millis(500));
        assert_eq!(status(&d)["phase"], "holding");
        // The operator's decision releases the hold.
        assert_eq!(ask(&d.socket, req("confirm"))["ok"], true);
        assert_eq!(status(&d)["phase"], "idle");
    }
    drop(keep);
}

#[test]
fn sigterm_runs_the_abort_ladder_then_exits_and_a_second_does_not_skip_it() {
    let mut d = spawn();
    assert_eq!(start(&d)["ok"], true);
    wait_status(&d, "the mapping", Duration::from_secs(60), |s| {
        s["state"] == "reconstruct"
    });
    let pid = d.child.id().to_string();
    for _ in 0..2 {
        assert!(
            Command::new("kill")
                .args(["-TERM", &pid])
                .status()
                .unwrap()
                .success()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let deadline = Instant::now() + Duration::from_secs(60);
    let code = loop {
        if let Some(status) = d.child.try_wait().unwrap() {
            break status.code();
        }
        assert!(Instant::now() < deadline, "the daemon did not stop");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(code, Some(0));
    let records = journal_shown(&d.state, "after the stop");
    let abort = records
        .iter()
        .find(|r| r["kind"] == "abort")
        .expect("the ladder ran");
    assert_eq!(abort["actions"][0], "stop the arm");
    assert!(
        records
            .iter()
            .any(|r| r["kind"] == "command" && r["command"] == "stop (abort)")
    );
    assert_eq!(records.last().unwrap()["kind"], "run_end");
    assert!(!d.socket.exists(), "the socket is removed on a clean stop");
}

/// Killed while the fingers close on the MAV, the daemon comes back
/// holding with the MAV's custody unknown (it may be in the gripper or on
/// its dock), names the state and step it was cut off in, and tells the
/// operator to check the gripper: never "docked".
#[test]
fn killed_during_a_grasp_it_holds_with_custody_unknown() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = spawn_in(dir, None);
    assert_eq!(start(&d)["ok"], true);
    let deadline = Instant::now() + Duration::from_secs(240);
    loop {
        let s = status(&d);
        if s["state_path"] == "PickUp/Grasp" {
            break;
        }
        assert!(Instant::now() < deadline, "never reached the grasp: {s}");
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = d.child.kill();
    let _ = d.child.wait();
    restart(&mut d);
    let s = status(&d);
    assert_eq!(s["phase"], "holding", "{s}");
    assert_eq!(s["custody"], "unknown", "{s}");
    let reason = s["holding"].as_str().unwrap();
    assert!(reason.contains("cut off in PickUp/Grasp"), "{reason}");
    assert!(reason.contains("check the gripper"), "{reason}");
    assert!(!reason.contains("docked"), "{reason}");
    // The status names the run's folder, where the journal is.
    let run_dir = PathBuf::from(s["run_dir"].as_str().unwrap());
    assert!(run_dir.join("journal.mlj").is_file(), "{s}");
    // Without the operator's word for it, custody unknown is not released
    // (it used to be, and recorded `docked`).
    let refused = ask(
        &d.socket,
        json!({ "v": 1, "type": "confirm", "what": "hold" }),
    );
    assert_eq!(refused["error"]["code"], "custody_unknown", "{refused}");
    assert!(
        refused["error"]["message"]
            .as_str()
            .unwrap()
            .contains("--custody docked"),
        "{refused}"
    );
    assert_eq!(status(&d)["phase"], "holding");
    // A release of a hold whose custody the daemon does not know takes the
    // operator's word for it, journaled.
    let released = ask(
        &d.socket,
        json!({ "v": 1, "type": "confirm", "what": "hold", "custody": "docked" }),
    );
    assert_eq!(released["ok"], true, "{released}");
    assert_eq!(status(&d)["phase"], "idle");
}

/// The resident high-water mark of process `pid`, in bytes.
fn vm_hwm_bytes(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    line.split_whitespace()
        .nth(1)
        .unwrap()
        .parse::<u64>()
        .unwrap()
        * 1024
}

/// Issue 12's hostile mission files sent with `start`: each is refused as
/// a bad mission within 2 s, the daemon keeps answering, and its resident
/// high-water mark grows by less than 64 MB over all of them (a 950 KB
/// alias bomb killed it before; 88,000 keys blocked its loop 15.5 s).
#[test]
fn hostile_mission_files_are_refused_and_the_daemon_stays_small() {
    let d = spawn();
    let files = d._dir.path().join("hostile");
    std::fs::create_dir(&files).unwrap();
    let bomb = |string_bytes: usize, aliases: usize| {
        let mut text = format!(
            "name: bomb\nlaunch:\n  voxel_m: 0.05\ns: &s \"{}\"\nl:\n",
            "x".repeat(string_bytes)
        );
        text.push_str(&"  - *s\n".repeat(aliases));
        text
    };
    let mut keys = String::from("name: wide\nlaunch:\n  voxel_m: 0.05\nwide:\n");
    for i in 0..88_000 {
        keys.push_str(&format!(" k{i:05}: 1\n"));
    }
    std::fs::write(files.join("bomb-950k.yaml"), bomb(900_000, 9_990)).unwrap();
    std::fs::write(files.join("bomb-132k.yaml"), bomb(90_000, 8_400)).unwrap();
    std::fs::write(files.join("keys.yaml"), keys).unwrap();
    assert!(
        Command::new("mkfifo")
            .arg(files.join("fifo.yaml"))
            .status()
            .unwrap()
            .success()
    );
    let before = vm_hwm_bytes(d.child.id());
    for name in ["bomb-950k.yaml", "bomb-132k.yaml", "keys.yaml", "fifo.yaml"] {
        let path = files.join(name).display().to_string();
        let asked = Instant::now();
        let reply = ask(
            &d.socket,
            json!({ "v": 1, "type": "start", "mission": path }),
        );
        let took = asked.elapsed();
        assert_eq!(reply["ok"], false, "{name}: {reply}");
        assert_eq!(reply["error"]["code"], "bad_mission", "{name}: {reply}");
        assert!(took < Duration::from_secs(2), "{name}: {took:?}");
        assert_eq!(status(&d)["phase"], "idle", "{name}");
    }
    let grown = vm_hwm_bytes(d.child.id()).saturating_sub(before);
    eprintln!(
        "daemon: {:.1} MB resident before, grown by {:.1} MB",
        before as f64 / 1e6,
        grown as f64 / 1e6
    );
    assert!(grown < 64 << 20, "grown by {grown} bytes");
}
