//! What the supervisor's loop itself costs: a future adapter that adds up,
//! over every `poll` of the future it wraps, the calling thread's CPU time
//! and the wall time spent inside the poll, and counts the polls. Two
//! clock pairs per poll, nothing else.
//!
//! Only what runs inside the polls is counted: heavy work the supervisor
//! hands to `compute` (a blocking thread), the tasks it spawns (the
//! recording's motion and telemetry followers, the simulators) and the
//! recording, run-folder and ROS 2 threads are not.

use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use serde::Serialize;

/// Totals over a future's polls so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PollTime {
    /// Thread CPU time inside the polls, s; `None` if the thread clock
    /// could not be read.
    pub poll_cpu_s: Option<f64>,
    /// Wall time inside the polls, s.
    pub poll_wall_s: f64,
    /// Times the future was polled.
    pub polls: u64,
}

/// `inner`, timed: resolves to its output and the totals of its polls.
pub struct PollTimed<F> {
    inner: Pin<Box<F>>,
    cpu: Option<Duration>,
    wall: Duration,
    polls: u64,
}

impl<F: Future> PollTimed<F> {
    pub fn new(inner: F) -> Self {
        Self {
            inner: Box::pin(inner),
            cpu: Some(Duration::ZERO),
            wall: Duration::ZERO,
            polls: 0,
        }
    }

    /// The totals so far.
    pub fn totals(&self) -> PollTime {
        PollTime {
            poll_cpu_s: self.cpu.map(|d| d.as_secs_f64()),
            poll_wall_s: self.wall.as_secs_f64(),
            polls: self.polls,
        }
    }
}

impl<F: Future> Future for PollTimed<F> {
    type Output = (F::Output, PollTime);

    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        // Every field is Unpin (the inner future is boxed).
        let this = self.get_mut();
        let (wall_0, cpu_0) = (Instant::now(), crate::cpu_time::thread_cpu());
        let r = this.inner.as_mut().poll(cx);
        let cpu_1 = crate::cpu_time::thread_cpu();
        this.wall += wall_0.elapsed();
        this.polls += 1;
        // A thread clock that fails once spoils the total: say unknown
        // rather than a figure short of some polls.
        this.cpu = match (this.cpu, cpu_0, cpu_1) {
            (Some(total), Some(a), Some(b)) => Some(total + b.saturating_sub(a)),
            _ => None,
        };
        r.map(|output| (output, this.totals()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ready after `n` polls, each burning about `burn` of CPU.
    struct Burner {
        left: u32,
        burn: Duration,
    }

    impl Future for Burner {
        type Output = &'static str;
        fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<&'static str> {
            let until = crate::cpu_time::thread_cpu().expect("clock") + self.burn;
            let mut x = 1u64;
            while crate::cpu_time::thread_cpu().expect("clock") < until {
                x = std::hint::black_box(x.wrapping_mul(3));
            }
            if self.left == 0 {
                return Poll::Ready("done");
            }
            self.left -= 1;
            cx.waker().wake_by_ref();
            Poll::Pending
        }
    }

    #[tokio::test]
    async fn counts_every_poll_and_the_cpu_inside_them() {
        let burn = Duration::from_millis(2);
        let (out, t) = PollTimed::new(Burner { left: 4, burn }).await;
        assert_eq!(out, "done");
        assert_eq!(t.polls, 5);
        let cpu_s = t.poll_cpu_s.expect("the thread clock");
        assert!(cpu_s >= 5.0 * burn.as_secs_f64(), "{t:?}");
        assert!(t.poll_wall_s >= cpu_s * 0.9, "{t:?}");
    }

    #[tokio::test(start_paused = true)]
    async fn time_asleep_between_polls_is_not_counted() {
        let (_, t) = PollTimed::new(async {
            tokio::time::sleep(Duration::from_secs(3600)).await;
            tokio::time::sleep(Duration::from_secs(3600)).await;
        })
        .await;
        assert_eq!(t.polls, 3);
        assert!(t.poll_wall_s < 1.0, "{t:?}");
        assert!(t.poll_cpu_s.expect("the thread clock") < 1.0, "{t:?}");
    }
}
