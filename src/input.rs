//! Reading whole files named from outside (a scan log, a `.bt` map, a
//! poses file, a journal, a configuration file): a regular file only,
//! opened without blocking, and never more than a stated number of bytes.
//!
//! `/dev/zero` would be read until memory runs out and a FIFO would block
//! the command forever; both are refused before a byte is read. A file
//! that grows after its length was checked is still cut at the limit:
//! at most `limit_bytes + 1` bytes are ever read.

use std::io::Read as _;
use std::path::Path;

use mavlaunch_hal::file::{OpenError, open_regular};

/// Why [`read_regular`] read nothing.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// Something other than a regular file; what it is.
    #[error("cannot read: not a regular file (a {0})")]
    NotRegular(&'static str),
    #[error("cannot read: larger than {}, the most this command reads", size(*.limit_bytes))]
    TooLarge { limit_bytes: u64 },
    #[error("cannot read: {}", crate::resources::describe_io(.0))]
    Io(#[from] std::io::Error),
}

impl ReadError {
    /// The I/O error kind this is closest to.
    pub fn kind(&self) -> std::io::ErrorKind {
        match self {
            ReadError::NotRegular(_) => std::io::ErrorKind::InvalidInput,
            ReadError::TooLarge { .. } => std::io::ErrorKind::FileTooLarge,
            ReadError::Io(e) => e.kind(),
        }
    }
}

/// `1 MiB`, `512 MiB`, `3 GiB`, or bytes.
fn size(bytes: u64) -> String {
    match bytes {
        b if b >= 1 << 30 && b % (1 << 30) == 0 => format!("{} GiB", b >> 30),
        b if b >= 1 << 20 && b % (1 << 20) == 0 => format!("{} MiB", b >> 20),
        b if b >= 1 << 10 && b % (1 << 10) == 0 => format!("{} KiB", b >> 10),
        b => format!("{b} bytes"),
    }
}

/// The bytes of the regular file at `path`, of at most `limit_bytes`.
///
/// # Errors
/// It cannot be opened or read, is not a regular file, or is larger.
pub fn read_regular(path: &Path, limit_bytes: u64) -> Result<Vec<u8>, ReadError> {
    let (file, len) = open_within(path, limit_bytes)?;
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(limit_bytes.saturating_add(1))
        .read_to_end(&mut bytes)?;
    if u64::try_from(bytes.len()).map_or(true, |n| n > limit_bytes) {
        return Err(ReadError::TooLarge { limit_bytes });
    }
    Ok(bytes)
}

/// The regular file at `path`, opened for reading as a stream of at most
/// `limit_bytes` (a file that grows past it ends there).
///
/// # Errors
/// It cannot be opened, is not a regular file, or is larger.
pub fn open_regular_capped(
    path: &Path,
    limit_bytes: u64,
) -> Result<std::io::Take<std::fs::File>, ReadError> {
    let (file, _) = open_within(path, limit_bytes)?;
    Ok(file.take(limit_bytes))
}

/// The regular file at `path` and its length, refused when it is larger
/// than `limit_bytes`.
fn open_within(path: &Path, limit_bytes: u64) -> Result<(std::fs::File, u64), ReadError> {
    let (file, len) = open_regular(path).map_err(|e| match e {
        OpenError::NotRegular(what) => ReadError::NotRegular(what),
        OpenError::Io(e) => ReadError::Io(e),
    })?;
    if len > limit_bytes {
        return Err(ReadError::TooLarge { limit_bytes });
    }
    Ok((file, len))
}

/// [`read_regular`], as UTF-8 text.
///
/// # Errors
/// As [`read_regular`], or the bytes are not UTF-8 (naming the byte).
pub fn read_regular_text(path: &Path, limit_bytes: u64) -> Result<String, ReadError> {
    String::from_utf8(read_regular(path, limit_bytes)?).map_err(|e| {
        ReadError::Io(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 (at byte {})", e.utf8_error().valid_up_to()),
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_what_is_not_a_regular_file_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("fifo");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        // No writer: a plain open would block here forever.
        let e = read_regular(&fifo, 1 << 20).unwrap_err();
        assert_eq!(e.to_string(), "cannot read: not a regular file (a FIFO)");
        let e = read_regular(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        assert_eq!(
            e.to_string(),
            "cannot read: not a regular file (a character device)"
        );
        let e = read_regular(dir.path(), 1 << 20).unwrap_err();
        assert_eq!(
            e.to_string(),
            "cannot read: not a regular file (a directory)"
        );
    }

    #[test]
    fn caps_the_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f");
        std::fs::write(&path, vec![b'a'; 2048]).unwrap();
        assert_eq!(read_regular(&path, 2048).unwrap().len(), 2048);
        let e = read_regular(&path, 1024).unwrap_err();
        assert_eq!(
            e.to_string(),
            "cannot read: larger than 1 KiB, the most this command reads"
        );
        assert_eq!(e.kind(), std::io::ErrorKind::FileTooLarge);
        std::fs::write(&path, [0xff, b'a']).unwrap();
        let e = read_regular_text(&path, 1024).unwrap_err();
        assert_eq!(e.to_string(), "cannot read: not UTF-8 (at byte 0)");
    }
}
