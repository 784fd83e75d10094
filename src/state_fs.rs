//! The modes of what a run keeps on disk: directories 0750 (the state
//! directory, `runs/`, each run's folder) and files 0640 (journals, the
//! run's products), so that only the service's user and group read them,
//! whoever made the directory and whatever the umask (which can only take
//! more away). Under the service, systemd makes the state directory with
//! `StateDirectoryMode=0750`; by hand, `daemon --state-dir` and `run
//! --out` make theirs here.

use std::fs::{DirBuilder, File, OpenOptions};
use std::io;
use std::os::unix::fs::{DirBuilderExt as _, OpenOptionsExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};

/// A directory a run keeps things in.
pub const DIR_MODE: u32 = 0o750;
/// A file a run keeps.
pub const FILE_MODE: u32 = 0o640;

/// `mkdir -p` with [`DIR_MODE`] for what it makes (existing directories
/// keep theirs).
///
/// # Errors
/// As [`DirBuilder::create`].
pub fn create_dir_all(path: &Path) -> io::Result<()> {
    DirBuilder::new()
        .recursive(true)
        .mode(DIR_MODE)
        .create(path)
}

/// `mkdir` with [`DIR_MODE`]; fails if `path` exists.
///
/// # Errors
/// As [`DirBuilder::create`].
pub fn create_dir(path: &Path) -> io::Result<()> {
    DirBuilder::new().mode(DIR_MODE).create(path)
}

/// Options that create a file with [`FILE_MODE`].
pub fn file_options() -> OpenOptions {
    let mut options = File::options();
    options.mode(FILE_MODE);
    options
}

/// Creates or truncates a file for writing, [`FILE_MODE`] if new.
///
/// # Errors
/// As [`OpenOptions::open`].
pub fn create_file(path: &Path) -> io::Result<File> {
    file_options()
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)
}

/// Writes `path` whole or not at all: into `<path>.tmp` ([`FILE_MODE`]),
/// synced (a full disk shows there, not later), then renamed over `path`.
/// On any error the temporary file is removed and `path` is untouched.
///
/// # Errors
/// The first error of the creation, `write`, the sync or the rename.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut File) -> io::Result<()>,
) -> io::Result<()> {
    let mut name = path.as_os_str().to_owned();
    name.push(".tmp");
    let tmp = PathBuf::from(name);
    let result = create_file(&tmp).and_then(|mut f| {
        write(&mut f)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Narrows a file that a library wrote with its own mode to [`FILE_MODE`].
///
/// # Errors
/// As [`std::fs::set_permissions`].
pub fn narrow(path: &Path) -> io::Result<()> {
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(FILE_MODE))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(path: &Path) -> u32 {
        std::fs::metadata(path).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn directories_0750_and_files_0640() {
        let dir = tempfile::tempdir().unwrap();
        let deep = dir.path().join("a/b");
        create_dir_all(&deep).unwrap();
        assert_eq!(mode(&dir.path().join("a")), 0o750);
        assert_eq!(mode(&deep), 0o750);
        create_dir(&deep.join("c")).unwrap();
        assert_eq!(mode(&deep.join("c")), 0o750);
        let file = deep.join("f");
        create_file(&file).unwrap();
        assert_eq!(mode(&file), 0o640);
        std::fs::write(deep.join("g"), "x").unwrap();
        narrow(&deep.join("g")).unwrap();
        assert_eq!(mode(&deep.join("g")), 0o640);
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.json");
        write_atomically(&path, |f| {
            use std::io::Write as _;
            f.write_all(b"{}")
        })
        .unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"{}");
        assert_eq!(mode(&path), 0o640);
        let failed = write_atomically(&path, |f| {
            use std::io::Write as _;
            f.write_all(b"{\"half")?;
            Err(io::Error::from_raw_os_error(libc::ENOSPC))
        });
        assert_eq!(failed.unwrap_err().raw_os_error(), Some(libc::ENOSPC));
        assert_eq!(
            std::fs::read(&path).unwrap(),
            b"{}",
            "the old file stays whole"
        );
        assert!(!dir.path().join("summary.json.tmp").exists());
    }
}
