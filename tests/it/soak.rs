//! Missions in a row in one daemon (issue 24, section 9): `mavlaunch bench
//! soak` on a paused clock, here for 8 missions with three runs kept (the
//! 30-mission run and its figures are in RELIABILITY.md). After the first
//! mission the process's descriptors and threads stay the same, the disk
//! stays within what three runs take, and resident memory stays within
//! 10 % from the fifth mission on.

use serde_json::Value;

use super::daemon::BIN;

#[test]
fn missions_in_a_row_keep_descriptors_threads_disk_and_memory_flat() {
    let out = std::process::Command::new(BIN)
        .args(["bench", "soak", "--missions", "8", "--keep-runs", "3"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}");
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let (summary, rows) = lines.split_last().unwrap();
    assert_eq!(rows.len(), 8, "{}", String::from_utf8_lossy(&out.stderr));
    for r in rows {
        assert_eq!(r["outcome"], "completed", "{r}");
    }
    let of = |key: &str| -> Vec<u64> { rows.iter().map(|r| r[key].as_u64().unwrap()).collect() };
    let (fds, threads, disk, kept) = (of("fds"), of("threads"), of("state_bytes"), of("runs_kept"));
    assert!(
        fds[1..].iter().all(|&n| n == fds[1]),
        "descriptors: {fds:?}"
    );
    assert!(
        threads[1..].iter().all(|&n| n == threads[1]),
        "threads: {threads:?}"
    );
    assert!(kept[2..].iter().all(|&n| n == 3), "runs kept: {kept:?}");
    assert!(disk[7] * 2 < disk[2] * 3, "disk: {disk:?}");
    assert_eq!(summary["summary"]["flat"], true, "{summary}");
    assert!(out.status.success());
}
