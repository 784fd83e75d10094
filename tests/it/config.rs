//! Every file in `missions/` is valid, and `mavlaunch check` reports files
//! the way operators read them.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mavlaunch::config::{
    self, Carrier, FileKind, Format, SearchRegion, carrier_from_str, detect_kind_from_str,
    mission_from_str,
};
use proptest::prelude::*;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Every configuration file under `missions/`, relative to the package root.
fn mission_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, found: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(root().join(dir)) else {
            panic!("cannot list {}", dir.display());
        };
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok())
            .map(|e| dir.join(e.file_name()))
            .collect();
        paths.sort();
        for path in paths {
            if root().join(&path).is_dir() {
                walk(&path, found);
            } else if Format::from_path(&path).is_some() {
                found.push(path);
            }
        }
    }
    let mut found = Vec::new();
    walk(Path::new("missions"), &mut found);
    found
}

fn check(args: &[&str]) -> Output {
    let output = Command::new(env!("CARGO_BIN_EXE_mavlaunch"))
        .arg("check")
        .args(args)
        .current_dir(root())
        .output();
    match output {
        Ok(output) => output,
        Err(e) => panic!("cannot run mavlaunch: {e}"),
    }
}

fn temp_file(suffix: &str, text: &str) -> tempfile::NamedTempFile {
    let Ok(mut file) = tempfile::Builder::new()
        .prefix("mission-")
        .suffix(suffix)
        .tempfile()
    else {
        panic!("cannot create a temp file");
    };
    assert!(file.write_all(text.as_bytes()).is_ok());
    file
}

const MISSION: &str = "\
name = \"tmp\"
[site]
world_from_site = { x_m = 2.0, y_m = 0.0 }
[launch]
l0 = { xyz_m = [0.65, 0.0, 0.5] }
";

#[test]
fn every_file_in_missions_is_valid() {
    let files = mission_files();
    for expected in [
        "missions/lab-mockup.toml",
        "missions/open-field.yaml",
        "missions/carriers/paper-carrier.toml",
    ] {
        assert!(
            files.iter().any(|f| f == Path::new(expected)),
            "{expected} is missing"
        );
    }
    for file in &files {
        let path = root().join(file);
        let result = match config::detect_kind(&path) {
            Ok(FileKind::Mission) => config::load_mission(&path).map(drop),
            Ok(FileKind::Carrier) => config::load_carrier(&path).map(drop),
            Ok(FileKind::Scene) => config::load_scene(&path).map(drop),
            Err(e) => Err(e),
        };
        if let Err(errors) = result {
            panic!("{} is invalid:\n{errors}", file.display());
        }
    }
}

#[test]
fn the_paper_carrier_file_is_the_builtin_carrier() {
    let carrier = config::load_carrier(root().join("missions/carriers/paper-carrier.toml"));
    assert_eq!(carrier, Ok(Carrier::builtin()));
}

#[test]
fn the_lab_mockup_is_the_papers() {
    let Ok(m) = config::load_mission(root().join("missions/lab-mockup.toml")) else {
        panic!("valid");
    };
    let l0 = m.launch.base_from_l0.translation.vector;
    assert!((0.6..=0.7).contains(&l0.x) && l0.y.abs() < 1e-9 && (l0.z - 0.5).abs() < 0.05);
    assert_eq!(m.launch.voxel_m, 0.05);
    let degrees = |v: &[f64]| v.iter().map(|r| r.to_degrees().round()).collect::<Vec<_>>();
    assert_eq!(degrees(&m.mapping.azimuth_rad), [-30.0, 0.0, 30.0]);
    assert_eq!(degrees(&m.mapping.elevation_rad), [0.0, 30.0]);
    assert!(matches!(m.launch.search, SearchRegion::Box { .. }));
    assert!(m.scout.video && !m.scout.waypoints.is_empty());
    assert!(m.confirm.before_release);
}

#[test]
fn check_accepts_every_file_in_missions() {
    let files: Vec<String> = mission_files()
        .iter()
        .map(|f| f.display().to_string())
        .collect();
    let args: Vec<&str> = files.iter().map(String::as_str).collect();
    let output = check(&args);
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(0),
        "stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    assert_eq!(stdout.lines().count(), files.len(), "{stdout}");
    assert!(
        stdout.contains("missions/lab-mockup.toml: ok (mission \"lab-mockup\")\n"),
        "{stdout}"
    );
    assert!(
        stdout.contains("missions/open-field.yaml: ok (mission \"open-field\")\n"),
        "{stdout}"
    );
    assert!(
        stdout.contains("missions/carriers/paper-carrier.toml: ok (carrier \"paper-carrier\")\n"),
        "{stdout}"
    );
    assert!(stderr.is_empty(), "{stderr}");
}

/// `check` of the mission with `line` appended refuses it (exit 2) and
/// names the file followed by `located` (line, column, field and why).
fn check_refuses_appended(line: &str, located: &str) -> Output {
    let file = temp_file(".toml", &format!("{MISSION}{line}"));
    let name = file.path().display().to_string();
    let output = check(&[&name]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(&format!("{name}{located}")), "{stderr}");
    output
}

#[test]
fn check_reports_a_typo_with_its_location() {
    // Line 6 is the typo, its key at column 1.
    let output = check_refuses_appended(
        "voxl_m = 0.05\n",
        ":6:1: launch.voxl_m: unknown key; did you mean `voxel_m`?",
    );
    assert!(output.stdout.is_empty());
}

#[test]
fn check_reports_a_range_error_with_its_location() {
    // Line 6 is `voxel_m = 2.0`: the value starts at column 11.
    check_refuses_appended(
        "voxel_m = 2.0\n",
        ":6:11: launch.voxel_m: must be between 0.01 and 0.5, got 2",
    );
}

#[test]
fn check_reports_each_file_and_fails_if_any_is_invalid() {
    let bad = temp_file(".yaml", "arm:\n  backend: rtde\n");
    let bad_name = bad.path().display().to_string();
    let output = check(&["missions/lab-mockup.toml", &bad_name, "missions/nope.toml"]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2));
    assert_eq!(
        stdout,
        "missions/lab-mockup.toml: ok (mission \"lab-mockup\")\n"
    );
    assert!(
        stderr.contains(&format!(
            "{bad_name}:2:12: arm.backend: unknown backend \"rtde\"; this build has: sim, ur\n"
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains("missions/nope.toml: cannot read: "),
        "{stderr}"
    );
}

#[test]
fn carrier_files_given_with_carrier_are_validated_as_carriers() {
    let output = check(&["--carrier", "missions/carriers/paper-carrier.toml"]);
    assert_eq!(output.status.code(), Some(0));
    // A mission given as a carrier: its keys are not a carrier's.
    let output = check(&["--carrier", "missions/lab-mockup.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr.starts_with("missions/lab-mockup.toml:"), "{stderr}");
    assert!(
        stderr.contains(": site: unknown key; expected one of `name`, `arm`,"),
        "{stderr}"
    );
}

#[test]
fn check_without_files_is_a_usage_error() {
    let output = check(&[]);
    assert_ne!(output.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&output.stderr).contains("Usage"));
}

/// Pieces of plausible files, so random inputs reach the schema and the
/// validation rather than stopping at the first syntax error.
const FRAGMENTS: &[&str] = &[
    "name = \"m\"\n",
    "[site]\n",
    "world_from_site = { x_m = 1, y_m = 2 }\n",
    "[launch]\n",
    "l0 = { xyz_m = [0.6, 0, 0.5] }\n",
    "voxel_m = ",
    "2.0\n",
    "nan\n",
    "-inf\n",
    "\"x\"\n",
    "[1, 2]\n",
    "{}\n",
    "search = { radius_m = 0.1, half_extents_m = [1, 1, 1] }\n",
    "[[scout.waypoints]]\n",
    "xyz_m = [1e308, -1e308, 0]\n",
    "[arm]\n",
    "model = \"ur5e\"\n",
    "backend = \"rtde\"\n",
    "[mav]\n",
    "size_m = [0, 0, 0]\n",
    "name: m\n",
    "site:\n",
    "  world_from_site: {x_m: 1, y_m: 2}\n",
    "launch:\n",
    "  l0: {xyz_m: [0.6, 0, 0.5]}\n",
    "  voxel_m: .nan\n",
    "- ",
    "&a [1, *a]\n",
    "*a\n",
    "? ",
    ": ",
    "!!float x\n",
    "---\n",
    "[",
    "]",
    "{",
    "}",
    ",",
    "'",
    "\"",
    "#",
    "\t",
    " ",
    "\n",
    "é",
    "\u{feff}",
];

fn parse_everything(text: &str) {
    for format in [Format::Toml, Format::Yaml] {
        let _ = carrier_from_str(text, "fuzz", format);
        let _ = mission_from_str(text, "fuzz", format);
        let _ = detect_kind_from_str(text, "fuzz", format);
    }
}

proptest! {
    #[test]
    fn parsers_never_panic_on_any_string(text in any::<String>()) {
        parse_everything(&text);
    }

    #[test]
    fn parsers_never_panic_on_any_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        parse_everything(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn parsers_never_panic_on_plausible_files(
        pieces in proptest::collection::vec(proptest::sample::select(FRAGMENTS), 0..60)
    ) {
        parse_everything(&pieces.concat());
    }
}

#[test]
fn deep_nesting_is_an_error_not_a_crash() {
    for text in [
        "- ".repeat(100_000),
        "[".repeat(100_000),
        "a = ".to_owned() + &"[".repeat(100_000),
    ] {
        for format in [Format::Toml, Format::Yaml] {
            let what = format!("{format:?} {}…", &text[..8]);
            for result in [
                carrier_from_str(&text, "deep", format).map(|_| ()),
                mission_from_str(&text, "deep", format).map(|_| ()),
            ] {
                let errors = result.expect_err(&what);
                let e = errors.iter().next().expect("at least one error");
                assert!(e.location.is_some_and(|l| l.line >= 1), "{what}: {e}");
                assert!(e.to_string().starts_with("deep:"), "{what}: {e}");
                if format == Format::Yaml && text.starts_with("- ") {
                    // YAML's own nesting guard, not a stack overflow.
                    assert!(e.message.contains("nesting is deeper than"), "{what}: {e}");
                }
            }
        }
    }
}

#[test]
fn check_expands_a_directory_into_its_config_files() {
    let output = check(&["missions"]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(output.status.code(), Some(0), "{stdout}");
    assert_eq!(stdout.lines().count(), mission_files().len(), "{stdout}");
    assert!(
        stdout.contains("missions/carriers/paper-carrier.toml: ok"),
        "{stdout}"
    );
}

/// `load_mission` of `path` on a thread, failing the test if it has not
/// returned within 10 s (a FIFO's open or read would block forever).
fn load_promptly(path: &Path) -> Result<config::Mission, config::ConfigErrors> {
    let (tx, rx) = std::sync::mpsc::channel();
    let path = path.to_owned();
    std::thread::spawn(move || {
        // The receiver is gone only if the test already failed.
        let _ = tx.send(config::load_mission(&path));
    });
    match rx.recv_timeout(std::time::Duration::from_secs(10)) {
        Ok(result) => result,
        Err(e) => panic!("load_mission did not return: {e}"),
    }
}

/// The single error of a load that must fail.
fn the_error(result: Result<config::Mission, config::ConfigErrors>) -> config::ConfigError {
    let errors = result.expect_err("the file must be refused");
    assert_eq!(errors.len(), 1, "{errors}");
    errors.errors()[0].clone()
}

#[test]
fn a_fifo_is_refused_promptly_as_not_a_regular_file() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("m.toml");
    let status = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(status.success(), "mkfifo failed");
    let err = the_error(load_promptly(&fifo));
    assert_eq!(err.file, fifo.display().to_string());
    let shown = err.to_string();
    assert!(
        shown.starts_with(&format!("{}: ", fifo.display())),
        "{shown}"
    );
    assert!(shown.contains("not a regular file"), "{shown}");
}

#[test]
fn a_symlink_to_a_device_is_refused_as_not_a_regular_file() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("x.toml");
    std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
    let shown = the_error(load_promptly(&link)).to_string();
    assert!(
        shown.starts_with(&format!("{}: ", link.display())),
        "{shown}"
    );
    assert!(shown.contains("not a regular file"), "{shown}");
}

/// [`MISSION`] padded with a comment to `len_bytes`.
fn mission_of_len(len_bytes: usize) -> String {
    let mut text = format!("{MISSION}#");
    text.push_str(&" ".repeat(len_bytes - text.len() - 1));
    text.push('\n');
    assert_eq!(text.len(), len_bytes);
    text
}

#[test]
fn a_file_over_1_mib_is_refused_as_too_large() {
    for len_bytes in [2 << 20, (1 << 20) + 1] {
        let file = temp_file(".toml", &mission_of_len(len_bytes));
        let err = the_error(config::load_mission(file.path()));
        let shown = err.to_string();
        assert!(
            shown.starts_with(&format!("{}: ", file.path().display())),
            "{shown}"
        );
        assert!(shown.contains("larger than 1 MiB"), "{len_bytes}: {shown}");
    }
}

#[test]
fn a_regular_file_of_up_to_1_mib_still_loads() {
    for text in [MISSION.to_owned(), mission_of_len(1 << 20)] {
        let file = temp_file(".toml", &text);
        let mission = config::load_mission(file.path()).unwrap();
        assert_eq!(mission.name, "tmp");
    }
    let file = temp_file(".toml", "");
    std::fs::write(file.path(), b"name = \"\xff\"\n").unwrap();
    let shown = the_error(config::load_mission(file.path())).to_string();
    assert!(shown.contains("cannot read: not UTF-8"), "{shown}");
}
