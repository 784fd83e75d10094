//! What the supervisor runs on besides its devices: the clock of time held
//! at operator gates, the heartbeat the daemon's watchdog reads, and
//! `compute`, which runs heavy work off the runtime, cancellable.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::time::Instant;

/// Time a state spends holding at an operator gate, which its timeout does
/// not count.
#[derive(Debug, Default)]
pub struct HoldClock {
    inner: Mutex<(Duration, Option<Instant>)>,
}

impl HoldClock {
    pub fn start_hold(&self) {
        if let Ok(mut g) = self.inner.lock() {
            g.1.get_or_insert_with(Instant::now);
        }
    }

    pub fn end_hold(&self) {
        if let Ok(mut g) = self.inner.lock()
            && let Some(since) = g.1.take()
        {
            g.0 += since.elapsed();
        }
    }

    /// Time held so far (including a hold in progress); resets nothing.
    pub fn held(&self) -> Duration {
        self.inner.lock().map_or(Duration::ZERO, |g| {
            g.0 + g.1.map_or(Duration::ZERO, |s| s.elapsed())
        })
    }

    pub fn reset(&self) {
        if let Ok(mut g) = self.inner.lock() {
            *g = (Duration::ZERO, None);
        }
    }
}

/// The supervisor loop's pulse: beaten while it runs, read by the daemon's
/// watchdog, so a wedged loop stops the pings and gets restarted.
#[derive(Debug)]
pub struct Heartbeat {
    start: std::time::Instant,
    last_ms: std::sync::atomic::AtomicU64,
}

impl Default for Heartbeat {
    fn default() -> Self {
        Self {
            start: std::time::Instant::now(),
            last_ms: std::sync::atomic::AtomicU64::new(0),
        }
    }
}

impl Heartbeat {
    pub fn beat(&self) {
        let ms = self.start.elapsed().as_millis() as u64;
        self.last_ms.store(ms, Ordering::Relaxed);
    }

    /// Time since the last beat (wall clock).
    pub fn age(&self) -> Duration {
        let now = self.start.elapsed().as_millis() as u64;
        Duration::from_millis(now.saturating_sub(self.last_ms.load(Ordering::Relaxed)))
    }
}

/// What computations cost: the CPU time of the threads they ran on (the
/// computation's own thread; threads it starts itself are not counted)
/// and their wall time, whatever the tokio clock says (on paused time a
/// computation takes none of it).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ComputeCost {
    pub cpu_s: f64,
    pub wall_s: f64,
    pub calls: u32,
}

impl std::ops::AddAssign for ComputeCost {
    fn add_assign(&mut self, other: Self) {
        self.cpu_s += other.cpu_s;
        self.wall_s += other.wall_s;
        self.calls += other.calls;
    }
}

/// Sets a flag when dropped: heavy computations on blocking threads poll
/// it, so an abort (which drops the state's future) cancels them.
pub struct CancelOnDrop(pub Arc<AtomicBool>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Lowers the calling thread to the lowest time-sharing priority (nice 19
/// on Linux), so that the supervisor's threads preempt it at once. A
/// failure is logged: the work still runs, only less politely.
pub fn lower_current_thread_priority() {
    if let Err(e) =
        thread_priority::set_current_thread_priority(thread_priority::ThreadPriority::Min)
    {
        tracing::debug!("cannot lower a computation thread's priority: {e:?}");
    }
}

/// Runs `work` on a blocking thread with a cancellation flag; dropping the
/// returned future raises the flag. The supervisor never blocks on it: an
/// abort drops the future and acts at once. The work runs at the lowest
/// priority on a thread of its own (a pooled thread's priority would stay
/// lowered for whatever runs on it next).
pub async fn compute<T, F>(work: F) -> Result<(T, ComputeCost), tokio::task::JoinError>
where
    T: Send + 'static,
    F: FnOnce(&AtomicBool) -> T + Send + 'static,
{
    let flag = Arc::new(AtomicBool::new(false));
    let _cancel = CancelOnDrop(flag.clone());
    tokio::task::spawn_blocking(move || {
        std::thread::scope(|scope| {
            let worker = scope.spawn(|| {
                lower_current_thread_priority();
                let (cpu0, wall0) = (crate::cpu_time::thread_cpu(), std::time::Instant::now());
                let value = work(&flag);
                let cpu_s = match (cpu0, crate::cpu_time::thread_cpu()) {
                    (Some(a), Some(b)) => b.saturating_sub(a).as_secs_f64(),
                    _ => 0.0,
                };
                let cost = ComputeCost {
                    cpu_s,
                    wall_s: wall0.elapsed().as_secs_f64(),
                    calls: 1,
                };
                (value, cost)
            });
            match worker.join() {
                Ok(value) => value,
                // The work panicked: carry the panic to the awaiting task,
                // which sees it as a JoinError.
                Err(panic) => std::panic::resume_unwind(panic),
            }
        })
    })
    .await
}
