//! The service unit and the sysusers snippet under systemd's own checkers:
//! `systemd-analyze verify`, `systemd-analyze security` (exposure at most
//! 2.0) and `systemd-sysusers`. CI has them; on a machine without them the
//! tests say so and pass only when not under CI.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_mavlaunch");
/// The highest exposure (0 safest, 10 unsafe) the unit may have.
const MAX_EXPOSURE: f64 = 2.0;
const EXEC_START: &str = "ExecStart=/usr/bin/mavlaunch daemon --carrier /etc/mavlaunch/carrier.toml --socket /run/mavlaunch/control.sock --state-dir /var/lib/mavlaunch";

fn repo_file(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn unit_text() -> String {
    std::fs::read_to_string(repo_file("systemd/mavlaunch.service")).unwrap()
}

fn have(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Whether `tool` is there; if not, fails under CI and skips otherwise.
fn require(tool: &str) -> bool {
    if have(tool) {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "CI must install {tool} (Debian package systemd)"
    );
    eprintln!("{tool} not installed: skipping the unit check");
    false
}

/// The settings the daemon relies on, whether or not systemd is installed.
#[test]
fn unit_has_the_settings_the_daemon_relies_on() {
    let unit = unit_text();
    let lines: Vec<&str> = unit.lines().map(str::trim).collect();
    for setting in [
        "Type=notify",
        "NotifyAccess=main",
        "WatchdogSec=10s",
        EXEC_START,
        "Restart=on-failure",
        "KillMode=mixed",
        "TimeoutStopSec=60s",
        "User=mavlaunch",
        "Group=mavlaunch",
        "RuntimeDirectory=mavlaunch",
        "RuntimeDirectoryMode=0750",
        "StateDirectory=mavlaunch",
        "ConfigurationDirectory=mavlaunch",
        "UMask=0007",
        "DevicePolicy=closed",
        "IPAddressDeny=any",
        "SystemCallFilter=~@privileged @resources",
        "SystemCallFilter=setpriority sched_setscheduler",
    ] {
        assert!(lines.contains(&setting), "the unit lacks `{setting}`");
    }
    // The socket, state and config paths of ExecStart are the directories
    // systemd creates for the unit.
    assert!(EXEC_START.contains("/run/mavlaunch/"));
    assert!(EXEC_START.contains("/var/lib/mavlaunch"));
    assert!(EXEC_START.contains("/etc/mavlaunch/"));
}

/// `verify` also checks that ExecStart's program exists; /usr/bin/mavlaunch
/// is not installed on a build machine, so a copy of the unit whose
/// ExecStart runs the binary just built (same arguments) is verified.
#[test]
fn unit_passes_systemd_analyze_verify() {
    if !require("systemd-analyze") {
        return;
    }
    let unit = unit_text();
    let built = unit.replace(
        "ExecStart=/usr/bin/mavlaunch ",
        &format!("ExecStart={BIN} "),
    );
    assert_ne!(
        built, unit,
        "no ExecStart=/usr/bin/mavlaunch line to point at the build"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mavlaunch.service");
    std::fs::write(&path, built).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "systemd-analyze verify failed:\n{report}"
    );
    // Unknown or misspelt settings are only warnings: none may be about us.
    let ours: Vec<&str> = report
        .lines()
        .filter(|l| l.contains("mavlaunch.service"))
        .collect();
    assert!(
        ours.is_empty(),
        "systemd-analyze verify warns:\n{}",
        ours.join("\n")
    );
}

/// The exposure from "→ Overall exposure level for NAME: 1.5 OK 🙂".
fn overall_exposure(report: &str) -> Option<f64> {
    let line = report
        .lines()
        .find(|l| l.contains("Overall exposure level for"))?;
    let (_, rest) = line.rsplit_once(": ")?;
    rest.split_whitespace().next()?.parse().ok()
}

#[test]
fn exposure_line_parses() {
    let report = "✗ UMask=  Files created ...  0.1\n\n→ Overall exposure level for mavlaunch.service: 1.5 OK 🙂\n";
    assert_eq!(overall_exposure(report), Some(1.5));
    assert_eq!(overall_exposure("no summary"), None);
}

#[test]
fn unit_exposure_is_at_most_2() {
    if !require("systemd-analyze") {
        return;
    }
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=yes", "--no-pager"])
        .arg(repo_file("systemd/mavlaunch.service"))
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "systemd-analyze security failed:\n{report}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let exposure =
        overall_exposure(&report).unwrap_or_else(|| panic!("no overall exposure in:\n{report}"));
    eprintln!("systemd-analyze security: mavlaunch.service exposure {exposure}");
    assert!(
        exposure <= MAX_EXPOSURE,
        "exposure {exposure} > {MAX_EXPOSURE}:\n{report}"
    );
}

/// The snippet creates the user and group mavlaunch (in a scratch root, so
/// the machine's own users are untouched).
#[test]
fn sysusers_snippet_creates_the_user_and_group() {
    if !require("systemd-sysusers") {
        return;
    }
    let root = tempfile::tempdir().unwrap();
    std::fs::create_dir(root.path().join("etc")).unwrap();
    let snippet = std::fs::read(repo_file("systemd/mavlaunch.sysusers")).unwrap();
    let mut child = Command::new("systemd-sysusers")
        .arg(format!("--root={}", root.path().display()))
        .arg("-")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(&snippet).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "systemd-sysusers failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let passwd = std::fs::read_to_string(root.path().join("etc/passwd")).unwrap();
    let group = std::fs::read_to_string(root.path().join("etc/group")).unwrap();
    let user = passwd
        .lines()
        .find(|l| l.starts_with("mavlaunch:"))
        .unwrap_or_else(|| panic!("no user mavlaunch in:\n{passwd}"));
    let fields: Vec<&str> = user.split(':').collect();
    assert_eq!(fields.get(5), Some(&"/var/lib/mavlaunch"), "{user}");
    let gid = fields.get(3).unwrap();
    let grp = group
        .lines()
        .find(|l| l.starts_with("mavlaunch:"))
        .unwrap_or_else(|| panic!("no group mavlaunch in:\n{group}"));
    assert_eq!(grp.split(':').nth(2), Some(*gid), "{user} / {grp}");
    // A system user: below the usual first regular uid.
    let uid: u32 = fields.get(2).unwrap().parse().unwrap();
    assert!(uid < 1000, "{user}");
}
