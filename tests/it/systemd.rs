//! The service unit and the sysusers and tmpfiles snippets under systemd's
//! own checkers: `systemd-analyze verify`, `systemd-analyze security`
//! (exposure at most 2.0), `systemd-sysusers` and `systemd-tmpfiles`. CI has
//! them; on a machine without them the tests say so and pass only when not
//! under CI.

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
        "CI must install {tool} (Debian packages systemd, man-db)"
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
        // Above systemd's default 1024: the abort socket's cap is derived
        // from it (RELIABILITY.md, the flood at 1,024 descriptors).
        "LimitNOFILE=4096",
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

/// The unit's `LimitNOFILE=` and the abort socket's cap agree: one value
/// (soft and hard alike) above systemd's default 1,024, from which the
/// daemon, with the packaged carrier, derives a cap that keeps its reserve
/// of descriptors below the limit (one descriptor more, one connection
/// more: not clamped at either end).
#[test]
fn unit_limit_nofile_leaves_the_abort_sockets_reserve() {
    use mavlaunch::daemon::listener::{FD_RESERVE, abort_connection_cap};
    let unit = unit_text();
    let v = unit_value(&unit, "LimitNOFILE");
    let limit: u64 = v
        .parse()
        .unwrap_or_else(|_| panic!("LimitNOFILE={v}: one number, soft and hard alike"));
    assert!(
        limit > 1024,
        "LimitNOFILE={limit} is not above systemd's default"
    );
    let carrier =
        mavlaunch::config::load_carrier(repo_file("missions/carriers/paper-carrier.toml")).unwrap();
    let cap = abort_connection_cap(Some(limit), &carrier.daemon);
    assert_eq!(
        abort_connection_cap(Some(limit + 1), &carrier.daemon),
        cap + 1,
        "the cap at LimitNOFILE={limit} is clamped, not derived from the limit"
    );
    assert!(cap as u64 + FD_RESERVE < limit, "cap {cap} at {limit}");
    assert!(cap > abort_connection_cap(Some(1024), &carrier.daemon));
}

/// `verify` also checks that ExecStart's program exists and that each
/// `Documentation=man:` page opens; neither is installed on a build
/// machine, so a copy of the unit whose ExecStart runs the binary just
/// built (same arguments) is verified, with the man pages that binary
/// generates on `MANPATH`.
#[test]
fn unit_passes_systemd_analyze_verify() {
    if !require("systemd-analyze") || !require("man") {
        return;
    }
    let pages = tempfile::tempdir().unwrap();
    let generated = Command::new(BIN)
        .arg("package-assets")
        .arg(pages.path())
        .output()
        .unwrap();
    assert!(generated.status.success(), "package-assets failed");
    let man1 = pages.path().join("manpath/man1");
    std::fs::create_dir_all(&man1).unwrap();
    for page in std::fs::read_dir(pages.path().join("man")).unwrap() {
        let page = page.unwrap().path();
        std::fs::copy(&page, man1.join(page.file_name().unwrap())).unwrap();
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
        .env("MANPATH", pages.path().join("manpath"))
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

/// The value of `Key=` in the unit (the first).
fn unit_value(unit: &str, key: &str) -> String {
    unit.lines()
        .find_map(|l| l.trim().strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("the unit has no {key}="))
        .to_owned()
}

/// The state directory's tmpfiles entry, the unit and the sysusers
/// snippet agree: one user and group, the socket's group, the state
/// directory's path and mode; and the README tells operators to join that
/// group.
#[test]
fn tmpfiles_sysusers_unit_and_readme_name_one_user_group_and_state_directory() {
    let unit = unit_text();
    let tmpfiles = std::fs::read_to_string(repo_file("systemd/mavlaunch.tmpfiles")).unwrap();
    let entries: Vec<Vec<&str>> = tmpfiles
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(entries.len(), 1, "{entries:?}");
    let e = &entries[0];
    let state = format!("/var/lib/{}", unit_value(&unit, "StateDirectory"));
    let mode = unit_value(&unit, "StateDirectoryMode");
    let (user, group) = (unit_value(&unit, "User"), unit_value(&unit, "Group"));
    assert_eq!(
        e[..5],
        [
            "d",
            state.as_str(),
            mode.as_str(),
            user.as_str(),
            group.as_str()
        ]
    );
    assert!(EXEC_START.contains(&format!("--state-dir {state}")));
    // The sysusers line makes that user (with a group of its name) and
    // that home.
    let sysusers = std::fs::read_to_string(repo_file("systemd/mavlaunch.sysusers")).unwrap();
    let line = sysusers
        .lines()
        .find(|l| l.starts_with("u "))
        .expect("a `u` line");
    let fields: Vec<&str> = line.split_whitespace().collect();
    assert_eq!((fields[1], user.as_str()), (group.as_str(), group.as_str()));
    assert!(line.ends_with(&format!("{state} -")), "{line}");
    // The socket's group is the unit's Group=: the runtime directory is
    // group-traversable, the umask keeps the sockets group-writable.
    assert_eq!(unit_value(&unit, "RuntimeDirectoryMode"), "0750");
    assert_eq!(unit_value(&unit, "UMask"), "0007");
    let readme = std::fs::read_to_string(repo_file("README.md")).unwrap();
    assert!(
        readme.contains(&format!("usermod -aG {group} ")),
        "the README does not say `usermod -aG {group} NAME`"
    );
}

/// systemd-tmpfiles makes the state directory, owned by the user the
/// sysusers snippet makes, with the mode the unit gives it (in a scratch
/// root; it chowns, so as root only).
#[test]
fn tmpfiles_entry_makes_the_state_directory() {
    if !require("systemd-tmpfiles") || !require("systemd-sysusers") {
        return;
    }
    if !is_root() {
        assert!(std::env::var_os("CI").is_none(), "CI runs as root");
        eprintln!("not root: systemd-tmpfiles cannot chown; skipping");
        return;
    }
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let root = tempfile::tempdir().unwrap();
    for (dir, file, name) in [
        (
            "usr/lib/sysusers.d",
            "systemd/mavlaunch.sysusers",
            "mavlaunch.conf",
        ),
        (
            "usr/lib/tmpfiles.d",
            "systemd/mavlaunch.tmpfiles",
            "mavlaunch.conf",
        ),
    ] {
        std::fs::create_dir_all(root.path().join(dir)).unwrap();
        std::fs::copy(repo_file(file), root.path().join(dir).join(name)).unwrap();
    }
    std::fs::create_dir_all(root.path().join("var/lib")).unwrap();
    std::fs::create_dir_all(root.path().join("etc")).unwrap();
    let run = |tool: &str, args: &[&str]| {
        let out = Command::new(tool)
            .arg(format!("--root={}", root.path().display()))
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{tool}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run("systemd-sysusers", &["mavlaunch.conf"]);
    run("systemd-tmpfiles", &["--create", "mavlaunch.conf"]);
    let passwd = std::fs::read_to_string(root.path().join("etc/passwd")).unwrap();
    let uid: u32 = passwd
        .lines()
        .find(|l| l.starts_with("mavlaunch:"))
        .and_then(|l| l.split(':').nth(2))
        .unwrap()
        .parse()
        .unwrap();
    let meta = std::fs::metadata(root.path().join("var/lib/mavlaunch")).unwrap();
    assert!(meta.is_dir());
    assert_eq!(meta.permissions().mode() & 0o7777, 0o750);
    assert_eq!(meta.uid(), uid);
}

fn is_root() -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0)
}
