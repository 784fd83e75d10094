//! Nothing lost, nothing stuck (issue 24): the daemon binary under
//! concurrent aborts idle and mid-mission, a connection flood at systemd's
//! default 1,024 descriptors, a product it cannot write, a full disk (a
//! 3 MiB tmpfs), run retention, and a hold released with the arm away from
//! rest.

use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use mavlaunch::journal::{self, Durability, Journal};
use serde_json::{Value, json};

use super::daemon::{
    BIN, Daemon, abort_via, ask, req, spawn_cmd, start, status, wait_at_release_gate, wait_run_end,
    wait_status,
};

const RUN: &str = "000001-20261217T120000Z-lab-mockup";

/// A daemon on the simulated carrier in `dir`: the carrier file's text if
/// given, the open-file limit `fd_limit` if given (through the shell's
/// `ulimit`), its log in `dir/daemon.log`.
fn daemon(dir: tempfile::TempDir, carrier: Option<&str>, fd_limit: Option<u32>) -> Daemon {
    let cmd = match fd_limit {
        Some(n) => {
            let mut c = Command::new("sh");
            c.arg("-c")
                .arg(format!("ulimit -n {n} && exec \"$0\" \"$@\""))
                .arg(BIN);
            c
        }
        None => Command::new(BIN),
    };
    let carrier = carrier.map(|text| {
        let path = dir.path().join("carrier.toml");
        std::fs::write(&path, text).unwrap();
        path
    });
    let log = std::fs::File::create(dir.path().join("daemon.log")).unwrap();
    spawn_cmd(cmd, dir, carrier.as_deref(), Stdio::from(log))
}

fn log_of(d: &Daemon) -> String {
    std::fs::read_to_string(d._dir.path().join("daemon.log")).unwrap_or_default()
}

/// A process's thread count.
fn threads_of(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Threads:"))
                .and_then(|v| v.trim().parse().ok())
        })
        .unwrap_or(0)
}

/// The largest thread count of `pid` while it is sampled.
struct ThreadWatch {
    stop: Arc<AtomicBool>,
    max: Arc<AtomicU64>,
    sampler: Option<std::thread::JoinHandle<()>>,
}

impl ThreadWatch {
    fn start(pid: u32) -> Self {
        let (stop, max) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicU64::new(0)),
        );
        let (s, m) = (stop.clone(), max.clone());
        let sampler = std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                m.fetch_max(threads_of(pid), Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        Self {
            stop,
            max,
            sampler: Some(sampler),
        }
    }

    fn max(mut self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(s) = self.sampler.take() {
            s.join().unwrap();
        }
        self.max.load(Ordering::Relaxed)
    }
}

/// `n` aborts from 32 threads at once; their replies.
fn concurrent_aborts(socket: &Path, n: usize, reason: &str) -> Vec<Value> {
    let threads: Vec<_> = (0..32)
        .map(|t| {
            let (socket, reason) = (socket.to_owned(), reason.to_owned());
            std::thread::spawn(move || {
                (t..n)
                    .step_by(32)
                    .map(|_| abort_via(&socket, &reason))
                    .collect::<Vec<_>>()
            })
        })
        .collect();
    threads
        .into_iter()
        .flat_map(|t| t.join().unwrap())
        .collect()
}

fn code(reply: &Value) -> &str {
    if reply["ok"] == true {
        "ok"
    } else {
        reply["error"]["code"].as_str().unwrap_or("?")
    }
}

/// A finished run: started, ended idle.
fn finished_run(state: &Path, run_id: &str, hold: Option<&str>) -> PathBuf {
    let (mut j, path) = Journal::create(state, run_id).unwrap();
    for record in [
        json!({ "kind": "operator", "request": "start m from uid 0", "peer": "uid 0" }),
        json!({ "kind": "run_end", "state": "Done", "custody": "landed", "exit_code": 0, "fault": null, "hold": hold }),
        json!({ "kind": "hold_released", "reason": "test", "peer": "uid 0", "custody": "docked" }),
    ] {
        j.append(&record, Durability::Sync).unwrap();
    }
    path
}

/// Section 1: with nothing to abort, 1,000 concurrent aborts are each
/// answered "nothing to abort" and none reaches the finished run's
/// journal (which they used to corrupt: `sequence number 47 where 49 was
/// due`), and no thread is spawned per abort (4 rose to 122).
#[test]
fn a_thousand_concurrent_aborts_with_nothing_to_abort_leave_the_journal_alone() {
    let dir = tempfile::tempdir().unwrap();
    let journal = finished_run(&dir.path().join("state"), RUN, None);
    let records_before = journal::read_records(&journal).unwrap();
    let d = daemon(dir, None, None);
    assert_eq!(status(&d)["phase"], "idle");
    let abort_socket = d.socket.with_file_name("abort.sock");
    let threads = ThreadWatch::start(d.child.id());
    let replies = concurrent_aborts(&abort_socket, 1000, "burst");
    let max_threads = threads.max();
    assert_eq!(replies.len(), 1000);
    // The finished run's journal is as it was: whole, nothing appended.
    let report = journal::verify(&journal).unwrap();
    assert!(report.torn.is_none(), "{report:?}");
    assert_eq!(journal::read_records(&journal).unwrap(), records_before);
    eprintln!("daemon threads during 1,000 idle aborts: at most {max_threads}");
    assert!(max_threads <= 32, "{max_threads} threads");
    for r in &replies {
        assert_eq!(code(r), "nothing_to_abort", "{r}");
        assert!(
            r["error"]["message"]
                .as_str()
                .unwrap()
                .starts_with("nothing to abort: no mission is running"),
            "{r}"
        );
    }
    // The control socket's abort says the same.
    assert_eq!(code(&ask(&d.socket, req("abort"))), "nothing_to_abort");
    // Where a user looks: the daemon's log, one line for the burst.
    let log = log_of(&d);
    let lines = log.matches("nothing to abort").count();
    assert!((1..=5).contains(&lines), "{lines} lines:\n{log}");
}

/// Section 1, mid-mission: 1,000 concurrent aborts while the mission
/// runs; each one that was sent is journaled with its peer, in order,
/// through the one writer, and the journal reads whole.
#[test]
fn a_thousand_concurrent_aborts_mid_mission_are_journaled_whole() {
    let d = daemon(tempfile::tempdir().unwrap(), None, None);
    assert_eq!(start(&d)["ok"], true);
    wait_status(&d, "the drive", Duration::from_secs(60), |s| {
        s["phase"] == "running" && s["state"] == "navigate"
    });
    let abort_socket = d.socket.with_file_name("abort.sock");
    let threads = ThreadWatch::start(d.child.id());
    let replies = concurrent_aborts(&abort_socket, 1000, "burst mid-mission");
    let max_threads = threads.max();
    let sent = replies.iter().filter(|r| code(r) == "ok").count();
    let nothing = replies
        .iter()
        .filter(|r| code(r) == "nothing_to_abort")
        .count();
    assert_eq!(sent + nothing, 1000, "{replies:?}");
    assert!(sent >= 1);
    eprintln!("{sent} aborts sent, {nothing} after the end; at most {max_threads} threads");
    assert!(max_threads <= 48, "{max_threads} threads");
    let end = wait_run_end(&d, "the abort's end", Duration::from_secs(60));
    assert_eq!(end["state_path"], "Aborted", "{end}");
    // Each abort's record follows its reply: wait for the last of them.
    let latest = journal::latest_run(&d.state).unwrap().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    let records = loop {
        let records = journal::read_records(&latest.journal).unwrap();
        // The daemon's records with the peer (the supervisor records the
        // abort it acts on too, without one).
        let journaled = records
            .iter()
            .filter(|r| r["request"] == "abort: burst mid-mission" && r["peer"].is_string())
            .count();
        if journaled >= sent {
            assert_eq!(journaled, sent);
            break records;
        }
        assert!(Instant::now() < deadline, "{journaled} of {sent} journaled");
        std::thread::sleep(Duration::from_millis(100));
    };
    let report = journal::verify(&latest.journal).unwrap();
    assert!(report.torn.is_none(), "{report:?}");
    for (i, r) in records.iter().enumerate() {
        assert_eq!(r["seq"], i as u64, "{r}");
    }
    assert!(records.iter().any(|r| r["kind"] == "run_end"));
    // A restarted daemon reads it: the hold it left, not a damaged journal.
    let shown = Command::new(BIN)
        .args(["journal", "show", "latest", "--state-dir"])
        .arg(&d.state)
        .output()
        .unwrap();
    assert_eq!(shown.status.code(), Some(0));
}

/// Raises this process's soft open-file limit to its hard one (the flood
/// below needs a few thousand).
fn raise_own_fd_limit() {
    use rustix::process::{Resource, getrlimit, setrlimit};
    let mut limit = getrlimit(Resource::Nofile);
    limit.current = limit.maximum;
    let _ = setrlimit(Resource::Nofile, limit);
}

/// Section 3: RELIABILITY.md's flood again, with the daemon at systemd's
/// default limit of 1,024 open files, and 2,000 silent connections on the
/// abort socket itself besides 300 on the control socket. The abort lands
/// within 100 ms (0.86–0.88 s before), and the log stays short (2,318
/// ERROR lines in 20 s before).
#[test]
fn an_abort_lands_within_100_ms_under_a_flood_at_1024_descriptors() {
    raise_own_fd_limit();
    let d = daemon(tempfile::tempdir().unwrap(), None, Some(1024));
    let limits = std::fs::read_to_string(format!("/proc/{}/limits", d.child.id())).unwrap();
    assert!(
        limits
            .lines()
            .any(|l| l.starts_with("Max open files") && l.contains(" 1024 ")),
        "{limits}"
    );
    let abort_socket = d.socket.with_file_name("abort.sock");
    assert_eq!(start(&d)["ok"], true);
    wait_at_release_gate(&d, Duration::from_secs(120));
    let control: Vec<UnixStream> = (0..300)
        .filter_map(|_| UnixStream::connect(&d.socket).ok())
        .collect();
    // Silent connections, opened without blocking on a full listen queue.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let flood: Vec<tokio::net::UnixStream> = rt.block_on(async {
        let mut held = Vec::new();
        for _ in 0..2000 {
            if let Ok(s) = tokio::net::UnixStream::connect(&abort_socket).await {
                held.push(s);
            }
        }
        held
    });
    eprintln!(
        "flood: {} control, {} abort connections opened",
        control.len(),
        flood.len()
    );
    assert!(flood.len() > 1024, "the flood opened only {}", flood.len());
    let started = Instant::now();
    let reply = abort_via(&abort_socket, "flood at 1024");
    let took = started.elapsed();
    eprintln!("abort under the flood at 1,024 descriptors: {took:?}: {reply}");
    assert_eq!(reply["aborting"], "flood at 1024", "{reply}");
    assert!(took < Duration::from_millis(100), "the abort took {took:?}");
    drop((control, flood));
    let s = wait_status(&d, "the abort's end", Duration::from_secs(60), |s| {
        s["ok"] == true && s["phase"] != "running"
    });
    assert_eq!(s["phase"], "holding", "{s}");
    let log = log_of(&d);
    let errors = log.lines().filter(|l| l.contains("ERROR")).count();
    let warnings = log
        .lines()
        .filter(|l| l.contains("the abort socket serves"))
        .count();
    eprintln!("log: {errors} ERROR lines, {warnings} lines about the abort socket's cap");
    assert!(errors <= 5, "{errors} ERROR lines:\n{log}");
    assert!((1..=10).contains(&warnings), "{warnings} lines:\n{log}");
    assert!(!log.contains("Too many open files (os error"), "{log}");
}

/// Section 3: a product the run folder cannot write (here `map.bt`, where
/// a directory stands in its way) is journaled and shown in `status`, not
/// only in the summary at the end.
#[test]
fn a_product_that_cannot_be_written_is_journaled_and_shown() {
    let d = daemon(tempfile::tempdir().unwrap(), None, None);
    let started = start(&d);
    assert_eq!(started["ok"], true, "{started}");
    let run_dir = PathBuf::from(started["run_dir"].as_str().unwrap());
    std::fs::create_dir(run_dir.join("map.bt")).unwrap();
    let s = wait_status(&d, "the failed map.bt", Duration::from_secs(120), |s| {
        s["files_failed"].as_array().is_some_and(|f| !f.is_empty())
    });
    let failed = s["files_failed"][0].as_str().unwrap();
    assert!(failed.starts_with("map.bt: "), "{s}");
    assert!(abort_via(&d.socket.with_file_name("abort.sock"), "test")["ok"] == true);
    wait_run_end(&d, "the end", Duration::from_secs(60));
    let records = journal::read_records(&run_dir.join(journal::JOURNAL_FILE)).unwrap();
    assert!(
        records
            .iter()
            .any(|r| r["kind"] == "file_failed" && r["file"] == "map.bt"),
        "no file_failed record"
    );
    assert!(!run_dir.join("map.bt.tmp").exists());
}

fn is_root() -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0)
}

/// A tmpfs mounted for a test; unmounted (lazily) when dropped.
struct Mounted(PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// Section 4, on a real small file system: the state directory on a
/// 3 MiB tmpfs (needs root). The mission fills it, stops through its
/// ladder with its closing records in the journal's reserve, and the
/// daemon holds "disk full" (it went idle, with `summary.json` 0 bytes and
/// the abort, the transition and `run_end` lost, before); it refuses to
/// release until space is back, then `confirm --hold` resumes.
#[test]
fn a_full_disk_holds_until_space_is_back() {
    if !is_root() {
        eprintln!(
            "skipped: mounting a 3 MiB tmpfs needs root (the fault-injecting tests cover the library)"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    std::fs::create_dir(&state).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=3m,mode=0750", "tmpfs"])
        .arg(&state)
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        // A container without CAP_SYS_ADMIN: root, but no mounts.
        assert!(
            std::env::var_os("CI").is_none(),
            "mounting a tmpfs is needed in CI"
        );
        eprintln!("skipped: this root cannot mount a tmpfs");
        return;
    }
    let _mount = Mounted(state.clone());
    let d = daemon(dir, Some("[daemon]\nmin_free_bytes = 1048576\n"), None);
    let started = start(&d);
    assert_eq!(started["ok"], true, "{started}");
    let run_dir = PathBuf::from(started["run_dir"].as_str().unwrap());
    let s = wait_run_end(&d, "the mission's end", Duration::from_secs(180));
    eprintln!("after the disk filled: {s}");
    assert_eq!(s["phase"], "holding", "{s}");
    assert!(
        s["holding"].as_str().unwrap().starts_with("disk full: "),
        "{s}"
    );
    assert!(s["disk_full"].is_string(), "{s}");
    // The journal is whole and has the run's closing records.
    let path = run_dir.join(journal::JOURNAL_FILE);
    let report = journal::verify(&path).unwrap();
    assert!(report.torn.is_none(), "{report:?}");
    let records = journal::read_records(&path).unwrap();
    let has = |kind: &str| records.iter().any(|r| r["kind"] == kind);
    assert!(has("abort") && has("run_end"), "{records:?}");
    assert!(
        records
            .iter()
            .any(|r| r["kind"] == "transition" && r["to"] == "Aborted")
    );
    let end = records.iter().rfind(|r| r["kind"] == "run_end").unwrap();
    assert!(end["disk_full"].is_string(), "{end}");
    // No file is half there: whole, or absent.
    let summary = run_dir.join("summary.json");
    if summary.exists() {
        let text = std::fs::read(&summary).unwrap();
        assert!(!text.is_empty());
        serde_json::from_slice::<Value>(&text).unwrap();
    }
    for entry in std::fs::read_dir(&run_dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        assert!(!name.ends_with(".tmp"), "{name} left behind");
    }
    // Nothing starts, and the hold stays while the disk is full.
    assert_eq!(start(&d)["error"]["code"], "holding");
    let release = json!({ "v": 1, "type": "confirm", "what": "hold", "custody": "docked" });
    let refused = ask(&d.socket, release.clone());
    assert_eq!(refused["error"]["code"], "disk_full", "{refused}");
    assert_eq!(status(&d)["phase"], "holding");
    // Space back: the recording goes.
    std::fs::remove_file(run_dir.join("run.mcap")).unwrap();
    let released = ask(&d.socket, release);
    assert_eq!(released["ok"], true, "{released}");
    let idle = status(&d);
    assert_eq!(idle["phase"], "idle", "{idle}");
    assert!(idle["disk_full"].is_null(), "{idle}");
    let again = start(&d);
    assert_eq!(again["ok"], true, "{again}");
    assert_eq!(
        abort_via(&d.socket.with_file_name("abort.sock"), "done")["ok"],
        true
    );
    wait_run_end(&d, "the second run's end", Duration::from_secs(60));
}

/// Section 5: `keep_runs = 3` in the carrier's `[daemon]` table: before
/// the start the oldest runs go, leaving two and the new one; `journal
/// list` says beforehand what will go, and after, what is kept.
#[test]
fn retention_keeps_keep_runs_and_journal_list_shows_it() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    for seq in 1..=5 {
        let id = journal::run_id(seq, 1_800_000_000 + seq, "old");
        finished_run(&state, &id, Some("put it back on the dock"));
        std::fs::write(
            state.join("runs").join(&id).join("run.mcap"),
            vec![0u8; 100_000],
        )
        .unwrap();
    }
    let carrier = "[daemon]\nkeep_runs = 3\n";
    std::fs::write(dir.path().join("carrier.toml"), carrier).unwrap();
    let list = |state: &Path, carrier: &Path| -> Vec<Value> {
        let out = Command::new(BIN)
            .args(["journal", "list", "--json", "--state-dir"])
            .arg(state)
            .arg("--carrier")
            .arg(carrier)
            .output()
            .unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let carrier_file = dir.path().join("carrier.toml");
    let before = list(&state, &carrier_file);
    let verdicts: Vec<&str> = before
        .iter()
        .filter_map(|r| r["retention"].as_str())
        .collect();
    assert_eq!(
        verdicts,
        [
            "deleted_at_next_start",
            "deleted_at_next_start",
            "deleted_at_next_start",
            "kept",
            "protected"
        ]
    );
    assert!(before[0]["bytes"].as_u64().unwrap() >= 100_000);
    assert_eq!(before[4]["ended"], "ended in Done (exit 0)");
    let d = daemon(dir, Some(carrier), None);
    assert_eq!(status(&d)["phase"], "idle");
    let started = start(&d);
    assert_eq!(started["ok"], true, "{started}");
    let kept: Vec<u64> = journal::list_runs(&d.state)
        .unwrap()
        .iter()
        .map(|r| r.seq)
        .collect();
    assert_eq!(kept, [4, 5, 6]);
    let run_dir = PathBuf::from(started["run_dir"].as_str().unwrap());
    let records = journal::read_records(&run_dir.join(journal::JOURNAL_FILE)).unwrap();
    let retention = records.iter().find(|r| r["kind"] == "retention").unwrap();
    assert_eq!(
        retention["deleted"].as_array().unwrap().len(),
        3,
        "{retention}"
    );
    assert_eq!(
        abort_via(&d.socket.with_file_name("abort.sock"), "done")["ok"],
        true
    );
    wait_run_end(&d, "the end", Duration::from_secs(60));
    let after = list(&d.state, &d._dir.path().join("carrier.toml"));
    assert_eq!(after.iter().filter(|r| r["run"].is_string()).count(), 3);
    assert_eq!(after.last().unwrap()["runs"], 3);
}

/// Section 6: an abort at the release gate leaves the MAV gripped at the
/// launch pose. Releasing that hold brings the arm home first (it used to
/// say idle with the arm still out, and the next start failed its
/// preflight), so the next mission passes its preflight.
#[test]
fn releasing_a_hold_brings_the_arm_home_before_idle() {
    let d = daemon(tempfile::tempdir().unwrap(), None, None);
    assert_eq!(start(&d)["ok"], true);
    wait_at_release_gate(&d, Duration::from_secs(120));
    assert_eq!(
        abort_via(&d.socket.with_file_name("abort.sock"), "at the gate")["ok"],
        true
    );
    let held = wait_run_end(&d, "the hold", Duration::from_secs(60));
    assert_eq!(
        (&held["phase"], &held["custody"]),
        (&json!("holding"), &json!("gripped")),
        "{held}"
    );
    let released = ask(
        &d.socket,
        json!({ "v": 1, "type": "confirm", "what": "hold", "custody": "docked" }),
    );
    assert_eq!(released["ok"], true, "{released}");
    let idle = status(&d);
    assert_eq!(idle["phase"], "idle", "{idle}");
    // The next mission's preflight finds the arm at rest.
    assert_eq!(start(&d)["ok"], true);
    // (The base is at the site already: the drive may take no time.)
    wait_status(
        &d,
        "the next mission past Init",
        Duration::from_secs(60),
        |s| {
            assert_ne!(s["state_path"], "Aborted", "the next mission failed: {s}");
            s["phase"] == "running" && s["state"] != "init"
        },
    );
    assert_eq!(
        abort_via(&d.socket.with_file_name("abort.sock"), "done")["ok"],
        true
    );
    wait_run_end(&d, "the end", Duration::from_secs(60));
    assert_eq!(released["arm"], "brought to rest", "{released}");
    // The way home is in the run's journal, before the release.
    let latest = journal::list_runs(&d.state).unwrap();
    let first = &latest[latest.len() - 2];
    let records = journal::read_records(&first.journal).unwrap();
    let step = records
        .iter()
        .position(|r| r["kind"] == "step" && r["step"] == "RetractAfterHold")
        .expect("the retract after the hold is journaled");
    let release = records
        .iter()
        .position(|r| r["kind"] == "hold_released")
        .unwrap();
    assert!(step < release);
}
