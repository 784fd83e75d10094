//! `mavlaunch package-assets DIR` (hidden): the man pages and the shell
//! completions, generated from the command line's one clap definition, so
//! they cannot disagree with the binary that ships them. The Debian
//! package's build (`packaging/build-deb.sh`) runs it before `cargo deb`.
//!
//! It writes `DIR/man/` (one roff page per visible command and subcommand,
//! `mavlaunch.1`, `mavlaunch-abort.1`, `mavlaunch-bench-planning.1`, …,
//! by `clap_mangen`) and `DIR/completions/{bash/mavlaunch,
//! zsh/_mavlaunch, fish/mavlaunch.fish}` (by `clap_complete`), each named
//! as it is installed. Hidden commands (the peer checks, this one) are in
//! neither.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use clap_complete::Shell;

use super::out::outln;

/// The name the completions complete.
const BIN: &str = "mavlaunch";

#[derive(Debug, Args)]
pub struct PackageAssetsArgs {
    /// Where to write `man/` and `completions/` (created when absent;
    /// files of the same names are replaced).
    pub out: PathBuf,
}

/// Each shell, the directory under `completions/` and the file name its
/// completion loader looks for.
const SHELLS: [(Shell, &str, &str); 3] = [
    (Shell::Bash, "bash", BIN),
    (Shell::Zsh, "zsh", "_mavlaunch"),
    (Shell::Fish, "fish", "mavlaunch.fish"),
];

/// `command` is the whole command line (`Cli::command()`), `version` its
/// `--version` text.
pub fn run(
    args: &PackageAssetsArgs,
    command: clap::Command,
    version: &'static str,
) -> anyhow::Result<ExitCode> {
    let man = args.out.join("man");
    create_dir(&man)?;
    clap_mangen::generate_to(command.clone(), &man)
        .with_context(|| format!("writing the man pages to {}", man.display()))?;
    let mut pages: Vec<String> = std::fs::read_dir(&man)
        .with_context(|| format!("listing {}", man.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".1"))
        .collect();
    pages.sort();
    outln!("{}: {} man pages", man.display(), pages.len())?;

    let mut command = visible_only(&command, version);
    for (shell, dir, file) in SHELLS {
        let dir = args.out.join("completions").join(dir);
        create_dir(&dir)?;
        let mut script = Vec::new();
        clap_complete::generate(shell, &mut command, BIN, &mut script);
        let path = dir.join(file);
        std::fs::write(&path, script).with_context(|| format!("writing {}", path.display()))?;
        outln!("{}", path.display())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The same command line without its hidden subcommands: clap_mangen
/// leaves them out, but clap_complete's scripts would offer them. Their
/// root has no arguments of its own but `--help` and `--version`.
fn visible_only(command: &clap::Command, version: &'static str) -> clap::Command {
    let visible = command
        .get_subcommands()
        .filter(|s| !s.is_hide_set())
        .cloned();
    command
        .get_arguments()
        .cloned()
        .fold(clap::Command::new(BIN).version(version), clap::Command::arg)
        .subcommands(visible)
}

fn create_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}
