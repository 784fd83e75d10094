//! Missions in a row in one daemon (issue 24, section 9): `mavlaunch bench
//! soak` on a paused clock, here for 16 missions with three runs kept (the
//! 30-mission run and its figures are in RELIABILITY.md). After the first
//! mission the process's descriptors stay the same and its threads within
//! one (a planner's blocking thread may outlive its mission), the disk
//! stays within what three runs take, and from the fifth mission on the
//! later half's median resident memory stays within 10 % of the earlier
//! half's (one reading swings by a quarter between missions: the bench's
//! doc says why).

use serde_json::Value;

use super::daemon::BIN;

#[test]
fn missions_in_a_row_keep_descriptors_threads_disk_and_memory_flat() {
    let out = std::process::Command::new(BIN)
        .args(["bench", "soak", "--missions", "16", "--keep-runs", "3"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}");
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let (summary, rows) = lines.split_last().unwrap();
    assert_eq!(rows.len(), 16, "{}", String::from_utf8_lossy(&out.stderr));
    for r in rows {
        assert_eq!(r["outcome"], "completed", "{r}");
    }
    let of = |key: &str| -> Vec<u64> { rows.iter().map(|r| r[key].as_u64().unwrap()).collect() };
    let (fds, threads, disk, kept) = (of("fds"), of("threads"), of("state_bytes"), of("runs_kept"));
    assert!(
        fds[1..].iter().all(|&n| n == fds[1]),
        "descriptors: {fds:?}"
    );
    // A planner's blocking thread may outlive its mission (tokio keeps an
    // idle one for 10 s): one more, never a growing count.
    let (lo, hi) = (
        threads[1..].iter().min().unwrap(),
        threads[1..].iter().max().unwrap(),
    );
    assert!(hi - lo <= 1, "threads: {threads:?}");
    assert!(kept[2..].iter().all(|&n| n == 3), "runs kept: {kept:?}");
    assert!(disk[15] * 2 < disk[2] * 3, "disk: {disk:?}");
    assert_eq!(summary["summary"]["flat"], true, "{summary}");
    assert!(out.status.success());
}
