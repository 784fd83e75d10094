//! The Debian package's inputs, without building the package (CI builds,
//! installs, runs and purges it with `packaging/check.sh`): `--version`,
//! what `package-assets` writes, every asset `[package.metadata.deb]`
//! names, the changelog's version, the maintainer scripts' syntax.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_mavlaunch");

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn stdout(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// The subcommands `mavlaunch --help` lists (the visible ones).
fn visible_subcommands() -> Vec<String> {
    let help = stdout(Command::new(BIN).arg("--help"));
    help.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .map(str::to_owned)
        .collect()
}

#[test]
fn version_names_the_commit_it_was_built_from() {
    let line = stdout(Command::new(BIN).arg("--version"));
    let prefix = format!("mavlaunch {} (commit ", env!("CARGO_PKG_VERSION"));
    let commit = line
        .trim_end()
        .strip_prefix(&prefix)
        .and_then(|rest| rest.strip_suffix(')'))
        .unwrap_or_else(|| panic!("--version says {line:?}"));
    // The build script's answer, which the tests are built with too.
    assert_eq!(commit, env!("MAVLAUNCH_COMMIT"));
    let git = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output();
    match git {
        // Unless a packager named the commit (MAVLAUNCH_COMMIT), it is HEAD's.
        Ok(o) if o.status.success() && std::env::var_os("MAVLAUNCH_COMMIT").is_none() => {
            let head = String::from_utf8_lossy(&o.stdout).trim().to_owned();
            assert_eq!(commit, head, "--version's commit is not HEAD's");
        }
        _ => eprintln!("no git checkout here (or MAVLAUNCH_COMMIT set): commit {commit}"),
    }
}

#[test]
fn package_assets_writes_a_page_per_command_and_three_completions() {
    let dir = tempfile::tempdir().unwrap();
    stdout(Command::new(BIN).arg("package-assets").arg(dir.path()));
    let man = dir.path().join("man");
    let page = |name: &str| std::fs::read_to_string(man.join(format!("{name}.1")));
    let top = page("mavlaunch").unwrap();
    assert!(top.contains(".TH mavlaunch 1"), "{top}");
    let subs = visible_subcommands();
    assert!(subs.len() > 15, "{subs:?}");
    for sub in &subs {
        let text = page(&format!("mavlaunch-{sub}"))
            .unwrap_or_else(|e| panic!("no page for `mavlaunch {sub}`: {e}"));
        assert!(text.contains(".SH SYNOPSIS"), "mavlaunch-{sub}.1");
        // roff escapes each hyphen.
        let listed = format!("mavlaunch-{sub}(1)").replace('-', "\\-");
        assert!(top.contains(&listed), "mavlaunch.1 does not list {listed}");
    }
    // Subcommands of subcommands have theirs; hidden commands have none.
    for nested in [
        "mavlaunch-journal-show",
        "mavlaunch-kin-ik",
        "mavlaunch-bench-planning",
    ] {
        assert!(page(nested).is_ok(), "no {nested}.1");
    }
    for hidden in ["bag-peer", "ros2-peer-check", "package-assets"] {
        assert!(page(&format!("mavlaunch-{hidden}")).is_err(), "{hidden}");
        assert!(!top.contains(hidden), "the page lists {hidden}");
    }

    let completions = dir.path().join("completions");
    let bash = std::fs::read_to_string(completions.join("bash/mavlaunch")).unwrap();
    let zsh = std::fs::read_to_string(completions.join("zsh/_mavlaunch")).unwrap();
    let fish = std::fs::read_to_string(completions.join("fish/mavlaunch.fish")).unwrap();
    assert!(zsh.starts_with("#compdef mavlaunch"), "{}", &zsh[..40]);
    assert!(fish.contains("complete -c mavlaunch"));
    for sub in &subs {
        assert!(bash.contains(sub.as_str()), "bash lacks {sub}");
        assert!(fish.contains(&format!("-a \"{sub}\"")), "fish lacks {sub}");
    }
    for (shell, script) in [("bash", &bash), ("zsh", &zsh), ("fish", &fish)] {
        for hidden in ["bag-peer", "ros2-peer-check", "package-assets"] {
            assert!(!script.contains(hidden), "{shell} completes {hidden}");
        }
    }
    // Bash itself completes `mavlaunch ab` to `abort`.
    let reply = stdout(
        Command::new("bash")
            .arg("-c")
            .arg(
                r#"source "$1"; COMP_WORDS=(mavlaunch ab); COMP_CWORD=1
                   COMP_LINE="mavlaunch ab"; COMP_POINT=${#COMP_LINE}
                   _mavlaunch mavlaunch ab mavlaunch; echo "${COMPREPLY[*]}""#,
            )
            .arg("bash")
            .arg(completions.join("bash/mavlaunch")),
    );
    assert_eq!(reply.trim(), "abort");
}

/// `[package.metadata.deb]` as Cargo.toml has it.
fn deb_metadata() -> toml_edit::Table {
    let manifest: toml_edit::DocumentMut = std::fs::read_to_string(repo("Cargo.toml"))
        .unwrap()
        .parse()
        .unwrap();
    manifest["package"]["metadata"]["deb"]
        .as_table()
        .expect("[package.metadata.deb]")
        .clone()
}

/// (source, destination) of each asset.
fn assets(deb: &toml_edit::Table) -> Vec<(String, String)> {
    deb["assets"]
        .as_array()
        .expect("assets = [...]")
        .iter()
        .map(|a| {
            let a = a.as_array().expect("[source, dest, mode]");
            let s = |i: usize| a.get(i).and_then(|v| v.as_str()).unwrap().to_owned();
            (s(0), s(1))
        })
        .collect()
}

#[test]
fn every_packaged_file_is_in_the_tree_and_every_example_mission_is_packaged() {
    let deb = deb_metadata();
    let assets = assets(&deb);
    for (src, dest) in &assets {
        // target/release/ is cargo-deb's name for the build's output: the
        // binary and what build-deb.sh generates there.
        if let Some(built) = src.strip_prefix("target/release/") {
            assert!(
                built == "mavlaunch" || built.starts_with("package-assets/"),
                "{src}"
            );
            continue;
        }
        assert!(
            repo(src).is_file(),
            "{src} (for /{dest}) is not in the tree"
        );
    }
    let dest_of = |src: &str| {
        assets
            .iter()
            .find(|(s, _)| s == src)
            .map(|(_, d)| d.as_str())
            .unwrap_or_else(|| panic!("{src} is not packaged"))
    };
    assert_eq!(
        dest_of("missions/carriers/paper-carrier.toml"),
        "etc/mavlaunch/carrier.toml"
    );
    assert_eq!(
        dest_of("systemd/mavlaunch.service"),
        "usr/lib/systemd/system/"
    );
    // Every example mission, and every scene one names, under
    // /etc/mavlaunch/missions/ where the service may read them.
    for entry in std::fs::read_dir(repo("missions")).unwrap() {
        let path = entry.unwrap().path();
        if !path.is_file() {
            continue;
        }
        let rel = format!("missions/{}", path.file_name().unwrap().to_string_lossy());
        assert_eq!(dest_of(&rel), "etc/mavlaunch/missions/", "{rel}");
        let mission = mavlaunch::config::load_mission(&path).unwrap();
        if let Some(scene) = mission.site.scene {
            let scene = scene.display().to_string();
            let dir = Path::new(&scene).parent().unwrap().display().to_string();
            assert_eq!(
                dest_of(&format!("missions/{scene}")),
                format!("etc/mavlaunch/missions/{dir}/"),
                "{rel}'s scene"
            );
        }
    }
}

#[test]
fn the_changelog_is_at_the_crates_version_and_the_scripts_parse() {
    let deb = deb_metadata();
    let changelog = std::fs::read_to_string(repo(deb["changelog"].as_str().unwrap())).unwrap();
    let first = changelog.lines().next().unwrap();
    let expected = format!("mavlaunch ({}-", env!("CARGO_PKG_VERSION"));
    assert!(
        first.starts_with(&expected),
        "the changelog's latest entry {first:?} is not version {}",
        env!("CARGO_PKG_VERSION")
    );
    let scripts = repo(deb["maintainer-scripts"].as_str().unwrap());
    for name in ["postinst", "prerm", "postrm"] {
        let path = scripts.join(name);
        let mode = {
            use std::os::unix::fs::PermissionsExt;
            std::fs::metadata(&path).unwrap().permissions().mode()
        };
        assert_eq!(mode & 0o111, 0o111, "{name} is not executable");
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("#!/bin/sh\n"), "{name}");
        assert!(text.contains("\nset -e\n"), "{name}");
        stdout(Command::new("sh").arg("-n").arg(&path));
        // Nothing is started or enabled by the package (comments and
        // messages to the admin aside).
        for line in text.lines().map(str::trim) {
            if line.starts_with('#') || line.starts_with("echo ") || line.starts_with('"') {
                continue;
            }
            for forbidden in [
                "systemctl start",
                "systemctl enable",
                "deb-systemd-invoke start",
            ] {
                assert!(!line.contains(forbidden), "{name}: {line}");
            }
        }
    }
}
