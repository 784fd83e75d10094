//! The loading API: file kinds, formats, I/O and syntax errors.

use std::io::Write;

use super::*;

fn write_temp(suffix: &str, text: &str) -> tempfile::NamedTempFile {
    let Ok(mut file) = tempfile::Builder::new().suffix(suffix).tempfile() else {
        panic!("temp file");
    };
    assert!(file.write_all(text.as_bytes()).is_ok());
    file
}

/// A carrier file's text as `c.toml`: the carrier, or its errors one a
/// line (for the table modules' tests).
pub(crate) fn carrier(text: &str) -> Result<Carrier, String> {
    carrier_from_str(text, "c.toml", Format::Toml).map_err(|e| lines(&e).join("\n"))
}

/// [`carrier`], and the warnings it logged, one a line.
pub(crate) fn carrier_warnings(text: &str) -> (Result<Carrier, String>, String) {
    use std::sync::{Arc, Mutex};

    #[derive(Clone, Default)]
    struct Log(Arc<Mutex<Vec<u8>>>);
    impl std::io::Write for Log {
        fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
            if let Ok(mut log) = self.0.lock() {
                log.extend_from_slice(bytes);
            }
            Ok(bytes.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let log = Log::default();
    let writer = log.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_writer(move || writer.clone())
        .with_ansi(false)
        .without_time()
        .with_max_level(tracing::Level::WARN)
        .finish();
    let loaded = tracing::subscriber::with_default(subscriber, || carrier(text));
    let logged = log.0.lock().map(|l| l.clone()).unwrap_or_default();
    (loaded, String::from_utf8_lossy(&logged).into_owned())
}

fn lines(errors: &ConfigErrors) -> Vec<String> {
    errors.iter().map(ToString::to_string).collect()
}

#[test]
fn kinds_are_told_from_top_level_keys() {
    let kind = |text: &str| detect_kind_from_str(text, "f.toml", Format::Toml);
    assert_eq!(kind("[launch]\n"), Ok(FileKind::Mission));
    assert_eq!(kind("site = {}\n[arm]\n"), Ok(FileKind::Mission));
    assert_eq!(kind("name = \"c\"\n[mav]\n"), Ok(FileKind::Carrier));
    assert_eq!(kind("base.backend = \"sim\"\n"), Ok(FileKind::Carrier));
    assert_eq!(
        detect_kind_from_str("gripper: {}\n", "f.yaml", Format::Yaml),
        Ok(FileKind::Carrier)
    );
    assert_eq!(kind("name = \"s\"\n[bounds]\n"), Ok(FileKind::Scene));
    let Err(e) = kind("name = \"x\"\n") else {
        panic!("neither")
    };
    assert_eq!(e.errors()[0].kind, ErrorKind::UnknownFileKind);
    assert_eq!(
        e.to_string(),
        "f.toml: neither a mission, a scene nor a carrier: a mission has a top-level `launch` \
         or `site` key, a scene `boxes` or `bounds`, a carrier one of `arm`, `gripper`, \
         `camera`, `mav`, `base`, `collision`, `ros2`"
    );
    assert_eq!(
        kind("[collision]\nlink_scale = 1.2\n"),
        Ok(FileKind::Carrier)
    );
}

#[test]
fn files_load_by_extension() {
    let mission = "name: y\nsite: {world_from_site: {x_m: 1, y_m: 2}}\nlaunch: {l0: {xyz_m: [0.6, 0, 0.5]}}\n";
    for suffix in [".yaml", ".yml", ".YAML"] {
        let file = write_temp(suffix, mission);
        assert_eq!(detect_kind(file.path()), Ok(FileKind::Mission));
        assert_eq!(
            load_mission(file.path()).map(|m| m.name),
            Ok("y".to_owned())
        );
    }
    let file = write_temp(".toml", "[arm]\nmodel = \"ur3e\"\n");
    assert_eq!(
        load_carrier(file.path()).map(|c| c.arm.model),
        Ok(ArmModel::Ur3e)
    );
}

#[test]
fn unsupported_extensions_and_missing_files_name_the_file() {
    let file = write_temp(".json", "{}");
    let Err(e) = load_mission(file.path()) else {
        panic!("refused")
    };
    assert_eq!(e.errors()[0].kind, ErrorKind::UnsupportedFormat);
    assert_eq!(
        e.to_string(),
        format!(
            "{}: unsupported file type; expected a .toml, .yaml or .yml file",
            file.path().display()
        )
    );
    let Err(e) = load_carrier("no/such/carrier.toml") else {
        panic!("missing")
    };
    assert_eq!(
        e.errors()[0].kind,
        ErrorKind::Io(std::io::ErrorKind::NotFound)
    );
    assert!(
        e.to_string()
            .starts_with("no/such/carrier.toml: cannot read: "),
        "{e}"
    );
    assert!(detect_kind("no/such/mission.yaml").is_err());
}

#[test]
fn syntax_errors_are_located() {
    let Err(e) = mission_from_str("name = \"m\"\n[launch\n", "m.toml", Format::Toml) else {
        panic!("invalid")
    };
    assert_eq!(e.errors()[0].kind, ErrorKind::Syntax);
    assert!(e.to_string().starts_with("m.toml:2:"), "{e}");
    assert!(e.to_string().contains(": invalid TOML: "), "{e}");

    let Err(e) = carrier_from_str("arm:\n  model: [ur5e\n", "c.yaml", Format::Yaml) else {
        panic!("invalid")
    };
    assert_eq!(e.errors()[0].kind, ErrorKind::Syntax);
    assert!(e.to_string().starts_with("c.yaml:"), "{e}");
    assert!(e.to_string().contains(": invalid YAML: "), "{e}");

    let Err(e) = carrier_from_str("arm: 1\narm: 2\n", "c.yaml", Format::Yaml) else {
        panic!("invalid")
    };
    assert_eq!(
        e.to_string(),
        "c.yaml:2:1: invalid YAML: duplicate key `arm`"
    );
}

#[test]
fn the_top_level_must_be_a_table() {
    let Err(e) = carrier_from_str("# a list\n- arm\n", "c.yaml", Format::Yaml) else {
        panic!("invalid")
    };
    assert_eq!(
        lines(&e),
        ["c.yaml:2:1: the top level must be a table of keys"]
    );
}

#[test]
fn yaml_and_toml_locate_the_same_problem_alike() {
    let toml = "[gripper]\nstroke_m = 0.5\n";
    let yaml = "gripper:\n  stroke_m: 0.5\n";
    let (Err(t), Err(y)) = (
        carrier_from_str(toml, "c.toml", Format::Toml),
        carrier_from_str(yaml, "c.yaml", Format::Yaml),
    ) else {
        panic!("both invalid")
    };
    assert_eq!(
        lines(&t),
        ["c.toml:2:12: gripper.stroke_m: must be greater than 0 and at most 0.3, got 0.5"]
    );
    assert_eq!(
        lines(&y),
        ["c.yaml:2:13: gripper.stroke_m: must be greater than 0 and at most 0.3, got 0.5"]
    );
}
