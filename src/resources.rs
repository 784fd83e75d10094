//! What the process can run out of, named plainly: file descriptors (its
//! `RLIMIT_NOFILE`, how many are open) and disk space (what `statvfs` says
//! is free to an unprivileged writer); and a limiter for the log line that
//! such a shortage repeats.

use std::io;
use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

/// The process's soft limit of open files (`RLIMIT_NOFILE`), `None` when
/// unlimited.
pub fn fd_soft_limit() -> Option<u64> {
    rustix::process::getrlimit(rustix::process::Resource::Nofile).current
}

/// Descriptors open now, from `/proc/self/fd`.
///
/// # Errors
/// When `/proc/self/fd` cannot be read (itself one descriptor more).
pub fn open_fds() -> io::Result<usize> {
    // The directory's own descriptor is counted too.
    Ok(std::fs::read_dir("/proc/self/fd")?
        .count()
        .saturating_sub(1))
}

/// Gives the memory the allocator holds free back to the system: glibc's
/// `malloc_trim(0)`, which releases the free pages of every arena. A
/// long-running process with many threads (the runtime's workers, the
/// blocking pool's planners, each run's writer and recording threads, the
/// journal's writer) spreads its allocations over many arenas, and glibc
/// returns an arena's free memory to the system only from its top, so
/// what a mission freed stayed resident: the daemon grew from 66 to
/// 105 MB between its 5th and 30th mission with nothing live to show for
/// it (RELIABILITY.md). Called after each mission and when a live viewer
/// leaves; a no-op with another C library.
pub fn return_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: malloc_trim takes no pointer and only walks the
        // allocator's own free lists (under its locks); glibc documents it
        // as safe to call at any time from any thread.
        #[allow(unsafe_code)]
        unsafe {
            libc::malloc_trim(0);
        }
    }
}

/// Caps glibc's malloc arenas at `arenas` (`mallopt(M_ARENA_MAX)`):
/// by default each thread that allocates may get an arena of its own, up
/// to eight per core, and what a mission freed in one of them is not
/// reused by the next mission's threads. Called once at the daemon's
/// start, before its threads; a no-op with another C library. False when
/// glibc refused.
pub fn limit_allocator_arenas(arenas: u32) -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let arenas = libc::c_int::try_from(arenas).unwrap_or(libc::c_int::MAX);
        // SAFETY: mallopt takes two integers and only sets the allocator's
        // own tunable (under its lock); M_ARENA_MAX is one glibc documents.
        #[allow(unsafe_code)]
        let set = unsafe { libc::mallopt(libc::M_ARENA_MAX, arenas) };
        set == 1
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        let _ = arenas;
        true
    }
}

/// Whether `e` says the disk (or the quota) is full.
pub fn is_out_of_space(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::ENOSPC | libc::EDQUOT))
}

/// Whether `e` says the process (or the system) has no descriptor left.
pub fn is_out_of_fds(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::EMFILE | libc::ENFILE))
}

/// `e` as an operator reads it: running out of descriptors or of space is
/// called what it is, with what to do; anything else as the system says.
pub fn describe_io(e: &io::Error) -> String {
    match e.raw_os_error() {
        Some(libc::EMFILE) => format!(
            "too many open files (EMFILE): this process has reached its limit of {} descriptors; raise LimitNOFILE, or find what holds them",
            fd_soft_limit().map_or("unlimited".to_owned(), |n| n.to_string())
        ),
        Some(libc::ENFILE) => {
            "the system's table of open files is full (ENFILE): too many open files on this machine"
                .to_owned()
        }
        Some(libc::ENOSPC) => "no space left on the device (ENOSPC)".to_owned(),
        Some(libc::EDQUOT) => "the disk quota is exhausted (EDQUOT)".to_owned(),
        _ => e.to_string(),
    }
}

/// Bytes free to an unprivileged writer on the file system of `dir`
/// (`statvfs`: `f_bavail · f_frsize`).
///
/// # Errors
/// As `statvfs(2)`.
pub fn free_bytes(dir: &Path) -> io::Result<u64> {
    let s = rustix::fs::statvfs(dir).map_err(io::Error::from)?;
    Ok(s.f_bavail.saturating_mul(s.f_frsize))
}

/// One log line a burst repeats: the first goes out at once, then at most
/// one per `period`, which says how many were held back meanwhile.
#[derive(Debug)]
pub struct RateLimited {
    period: Duration,
    state: Mutex<LimiterState>,
}

#[derive(Debug, Default)]
struct LimiterState {
    last: Option<tokio::time::Instant>,
    suppressed: u64,
}

impl RateLimited {
    pub const fn new(period: Duration) -> Self {
        Self {
            period,
            state: Mutex::new(LimiterState {
                last: None,
                suppressed: 0,
            }),
        }
    }

    /// `Some(n)` when the line may go out now, `n` the lines held back
    /// since the last one; `None` when this one is held back.
    pub fn check(&self) -> Option<u64> {
        let mut s = self
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let now = tokio::time::Instant::now();
        match s.last {
            Some(last) if now.duration_since(last) < self.period => {
                s.suppressed += 1;
                None
            }
            _ => {
                s.last = Some(now);
                Some(std::mem::take(&mut s.suppressed))
            }
        }
    }
}

/// ` (N more like it in the last S s)` for a line [`RateLimited`] let out.
pub fn suppressed_note(suppressed: u64, period: Duration) -> String {
    if suppressed == 0 {
        String::new()
    } else {
        format!(
            " ({suppressed} more like it in the last {} s)",
            period.as_secs()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn a_burst_logs_its_first_line_then_one_per_period_with_the_count() {
        let limiter = RateLimited::new(Duration::from_secs(10));
        assert_eq!(limiter.check(), Some(0));
        for _ in 0..2318 {
            assert_eq!(limiter.check(), None);
        }
        tokio::time::advance(Duration::from_secs(10)).await;
        assert_eq!(limiter.check(), Some(2318));
        assert_eq!(limiter.check(), None);
    }

    #[test]
    fn emfile_and_enospc_are_called_what_they_are() {
        let emfile = describe_io(&io::Error::from_raw_os_error(libc::EMFILE));
        assert!(
            emfile.contains("EMFILE") && emfile.contains("LimitNOFILE"),
            "{emfile}"
        );
        assert!(
            emfile.contains(&fd_soft_limit().map_or("unlimited".to_owned(), |n| n.to_string()))
        );
        let enospc = describe_io(&io::Error::from_raw_os_error(libc::ENOSPC));
        assert!(enospc.contains("no space left"), "{enospc}");
        assert!(is_out_of_space(&io::Error::from_raw_os_error(libc::EDQUOT)));
        assert!(!is_out_of_space(&io::Error::from_raw_os_error(libc::EIO)));
        assert!(is_out_of_fds(&io::Error::from_raw_os_error(libc::ENFILE)));
    }

    #[test]
    fn free_space_and_descriptors_are_read() {
        let dir = tempfile::tempdir().unwrap();
        assert!(free_bytes(dir.path()).unwrap() > 0);
        // Other tests open files meanwhile: only that ours is counted.
        let f = std::fs::File::open(dir.path()).unwrap();
        assert!(open_fds().unwrap() >= 1);
        drop(f);
        assert!(fd_soft_limit().is_none_or(|n| n > 0));
    }
}
