//! `mavlaunch bench tap RUN_DIR`: what the ROS 2 tap adds to the
//! supervisor's own work, per sample. A run's events (its
//! `events.jsonl`) and a joint sample are handed, as the supervisor hands
//! them, to a tape that feeds a tap only (the recording off, as with
//! `run --no-recording` on a ROS 2 carrier), a thread draining the tap as
//! the bridge would; each pass timed on the sending thread's CPU clock.
//! Without a tap the supervisor skips building the sample altogether, so
//! this is the whole difference.

use super::out::outln;
use std::io::BufRead as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context as _, bail};
use clap::Args;

use mavlaunch::cpu_time::thread_cpu;
use mavlaunch::recording::{Sample, Tap, Tape};
use mavlaunch::supervisor::events::Event;

#[derive(Debug, Args)]
pub struct TapBenchArgs {
    /// A run folder: its `events.jsonl` are the events sent.
    run: PathBuf,
    /// Passes over the events (1 to 100 000; each timed).
    #[arg(long, default_value_t = 2000, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100_000))]
    passes: usize,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &TapBenchArgs) -> anyhow::Result<ExitCode> {
    let path = args.run.join(mavlaunch::run_folder::EVENTS_FILE);
    let file = std::fs::File::open(&path).with_context(|| path.display().to_string())?;
    let mut events = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| path.display().to_string())?;
        let event: Event =
            serde_json::from_str(&line).with_context(|| format!("{}:{}", path.display(), i + 1))?;
        events.push(event);
    }
    if events.is_empty() {
        bail!("{}: no events", path.display());
    }
    let (tap, rx) = Tap::channel(mavlaunch::ros2::TAP_CAPACITY);
    let taken = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let counter = taken.clone();
    let drain = std::thread::spawn(move || {
        for sample in rx {
            drop(sample);
            counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    });
    let tape = Tape::off().with_tap(Some(tap.clone()));
    let joints_rad = [0.1, -1.2, 1.3, -1.6, -1.57, 0.0];
    let (mut event_ns, mut joints_ns, mut wall_ns) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..args.passes {
        let (w0, c0) = (Instant::now(), cpu()?);
        for e in &events {
            // What `Recorder::record` does when the tape is on.
            let _ = tape.send(Sample::Event(e.clone()));
        }
        let c1 = cpu()?;
        wall_ns.push(w0.elapsed().as_nanos() as f64 / events.len() as f64);
        event_ns.push((c1 - c0) / events.len() as f64);
        for _ in 0..events.len() {
            tape.joints(joints_rad);
        }
        joints_ns.push((cpu()? - c1) / events.len() as f64);
        // The drain empties the queue before the next pass, as the bridge
        // keeps up with a mission's few samples a second: no pass meets a
        // full queue (whose drop would be cheaper than a send).
        let sent = (events.len() * 2 * event_ns.len()) as u64;
        while taken.load(std::sync::atomic::Ordering::Relaxed) + tap.dropped() < sent {
            std::thread::yield_now();
        }
    }
    let dropped = tap.dropped();
    drop((tape, tap));
    drain
        .join()
        .map_err(|_| anyhow::anyhow!("the drain thread"))?;
    let received = taken.load(std::sync::atomic::Ordering::Relaxed);
    for v in [&mut event_ns, &mut joints_ns, &mut wall_ns] {
        v.sort_by(f64::total_cmp);
    }
    let q = |v: &[f64], p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    // The supervisor's poll clock itself: two thread-clock and two wall
    // clock reads per poll.
    const READS: u32 = 100_000;
    let c0 = cpu()?;
    for _ in 0..READS {
        std::hint::black_box((Instant::now(), thread_cpu()));
    }
    let poll_clock_ns = 2.0 * (cpu()? - c0) / f64::from(READS);
    let report = serde_json::json!({
        "events": events.len(),
        "passes": args.passes,
        "event_cpu_ns": { "p50": q(&event_ns, 0.5), "p90": q(&event_ns, 0.9), "max": q(&event_ns, 1.0) },
        "event_wall_ns": { "p50": q(&wall_ns, 0.5), "p90": q(&wall_ns, 0.9) },
        "joints_cpu_ns": { "p50": q(&joints_ns, 0.5), "p90": q(&joints_ns, 0.9), "max": q(&joints_ns, 1.0) },
        "received": received,
        "poll_clock_cpu_ns": poll_clock_ns,
        "dropped": dropped,
        "run_events_cpu_s": { "p50": q(&event_ns, 0.5) * events.len() as f64 * 1e-9, "p90": q(&event_ns, 0.9) * events.len() as f64 * 1e-9 },
    });
    if args.json {
        outln!("{report:#}")?;
    } else {
        outln!(
            "{} events x {} passes: {:.0} ns CPU per event (p90 {:.0}), {:.0} ns per joint sample (p90 {:.0}); the run's events {:.1} us; {} received, {} dropped; the poll clock {:.0} ns per poll",
            events.len(),
            args.passes,
            q(&event_ns, 0.5),
            q(&event_ns, 0.9),
            q(&joints_ns, 0.5),
            q(&joints_ns, 0.9),
            q(&event_ns, 0.5) * events.len() as f64 * 1e-3,
            received,
            dropped,
            poll_clock_ns
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The thread's CPU time, ns.
fn cpu() -> anyhow::Result<f64> {
    thread_cpu()
        .map(|d| d.as_nanos() as f64)
        .context("the thread CPU clock")
}
