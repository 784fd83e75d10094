//! Standard output for the commands: a write that fails (the reader of a
//! pipe has gone, as in `mavlaunch status | head -1`) is an error the
//! command returns, never a panic, and `main` ends quietly on a closed
//! pipe ([`closed_pipe`]). Standard error: every line the commands print
//! there (their errors, the simulators' banners) goes through
//! [`err_line`], and bad input ends with [`BAD_INPUT`].
//!
//! Errors of this writer are marked as standard output's, so that a
//! broken pipe elsewhere (a socket to the daemon) is never mistaken for a
//! reader that has gone.

use std::io::{self, StdoutLock, Write};

/// Exit status for bad input (a file that cannot be used, a malformed
/// value or log), as every command has it.
pub const BAD_INPUT: u8 = 2;

/// Prints every problem of a configuration file on standard error, one
/// a line; the exit status for bad input.
pub fn bad_config(errors: &mavlaunch::config::ConfigErrors) -> std::process::ExitCode {
    for e in errors.iter() {
        err_line(format_args!("{e}"));
    }
    std::process::ExitCode::from(BAD_INPUT)
}

/// Writes one line to standard error. Not `eprintln!`: that panics when
/// standard error is a closed pipe; a line nobody can read is lost.
pub fn err_line(line: std::fmt::Arguments<'_>) {
    let _ = writeln!(io::stderr(), "{line}");
}

/// Standard output, locked; every error marked as its own.
pub struct Out(StdoutLock<'static>);

/// Locks standard output.
pub fn stdout() -> Out {
    Out(io::stdout().lock())
}

/// A failed write to standard output.
#[derive(Debug, thiserror::Error)]
#[error("writing to standard output: {0}")]
pub struct StdoutError(io::Error);

fn mark(e: io::Error) -> io::Error {
    io::Error::new(e.kind(), StdoutError(e))
}

impl Write for Out {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.write(buf).map_err(mark)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.0.flush().map_err(mark)
    }
}

/// Whether `err` is standard output's reader having gone.
pub fn closed_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|cause| {
        let ours = cause.downcast_ref::<StdoutError>().or_else(|| {
            cause
                .downcast_ref::<io::Error>()
                .and_then(io::Error::get_ref)
                .and_then(|inner| inner.downcast_ref::<StdoutError>())
        });
        ours.is_some_and(|StdoutError(e)| e.kind() == io::ErrorKind::BrokenPipe)
    })
}

/// `println!` through [`stdout`]: returns the write's `io::Result`.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!($crate::cli::out::stdout(), $($arg)*)
    }};
}
pub(crate) use outln;

/// `eprintln!` through [`err_line`].
macro_rules! errln {
    ($($arg:tt)*) => {
        $crate::cli::out::err_line(format_args!($($arg)*))
    };
}
pub(crate) use errln;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_standard_outputs_broken_pipe_is_a_closed_pipe() {
        let ours = anyhow::Error::from(mark(io::ErrorKind::BrokenPipe.into()));
        assert!(closed_pipe(&ours));
        assert!(closed_pipe(&ours.context("printing the status")));
        let socket = anyhow::Error::from(io::Error::from(io::ErrorKind::BrokenPipe));
        assert!(!closed_pipe(&socket));
        let full = anyhow::Error::from(mark(io::ErrorKind::StorageFull.into()));
        assert!(!closed_pipe(&full));
    }
}
