//! The calling thread's CPU time, from the kernel's per-thread clock
//! (`CLOCK_THREAD_CPUTIME_ID`, nanosecond resolution): what a piece of work
//! cost regardless of the time it waited for a core on a shared machine.
//! One clock for every reader (the supervisor's polls, the recording and
//! ROS 2 threads' end reports, the planning bench).

use std::time::Duration;

/// CPU time (user and system) the calling thread has used so far; `None`
/// where the clock cannot be read.
pub fn thread_cpu() -> Option<Duration> {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    #[allow(unsafe_code)]
    // SAFETY: clock_gettime writes one timespec into `now`, a valid,
    // exclusively borrowed local, and reads nothing else.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut now) };
    if rc != 0 {
        return None;
    }
    let secs = u64::try_from(now.tv_sec).ok()?;
    let nanos = u32::try_from(now.tv_nsec).ok()?;
    Some(Duration::new(secs, nanos))
}

/// [`thread_cpu`] in seconds.
pub fn thread_cpu_s() -> Option<f64> {
    thread_cpu().map(|d| d.as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_counts_this_threads_work_and_never_goes_back() {
        let before = thread_cpu().expect("the thread clock");
        // Busy for at least a few milliseconds of CPU.
        let mut x = 0u64;
        while thread_cpu().expect("the thread clock") - before < Duration::from_millis(3) {
            x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(7));
        }
        let after = thread_cpu().expect("the thread clock");
        assert!(after >= before + Duration::from_millis(3));
    }

    #[test]
    fn another_threads_sleep_is_not_counted() {
        let cpu = std::thread::spawn(|| {
            let before = thread_cpu().expect("the thread clock");
            std::thread::sleep(Duration::from_millis(50));
            thread_cpu().expect("the thread clock") - before
        })
        .join()
        .expect("the thread");
        assert!(cpu < Duration::from_millis(20), "{cpu:?}");
    }
}
