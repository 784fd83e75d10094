//! `mavlaunch bench bag FILE.bag`: a recording's depth frames read from
//! the file and turned into points (the shared deprojection), each timed,
//! over several passes; the median and p99 per frame.

use super::out::outln;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::bail;
use clap::Args;

use mavlaunch_hal::camera::realsense::{Deprojection, Recording};

#[derive(Debug, Args)]
pub struct BagBenchArgs {
    /// The recording.
    bag: PathBuf,
    /// Times every frame is read (1 to 10 000; every time is kept).
    #[arg(long, default_value_t = 50, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=10_000))]
    passes: usize,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &BagBenchArgs) -> anyhow::Result<ExitCode> {
    let mut r = Recording::open(&args.bag)?;
    if r.frames.is_empty() {
        bail!("{}: no depth frames", args.bag.display());
    }
    let d = Deprojection::new(&r.stream.intrinsics, (0.25, 9.0))
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.bag.display()))?;
    let (mut z16, mut points) = (Vec::new(), Vec::new());
    let mut ms = Vec::with_capacity(args.passes * r.frames.len());
    // The conversion alone, to tell it from reading and decompressing.
    let mut points_ms = Vec::with_capacity(ms.capacity());
    let mut finite = 0usize;
    for _ in 0..args.passes.max(1) {
        // Backwards then forwards would favour the chunk cache: read in
        // playback order, as a camera does.
        for i in 0..r.frames.len() {
            let t = Instant::now();
            let f = r.read_depth(i, &mut z16)?;
            let c = Instant::now();
            d.points_into(&z16, f.depth_scale_m, &mut points);
            points_ms.push(c.elapsed().as_secs_f64() * 1e3);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            finite = points.iter().filter(|p| p.z.is_finite()).count();
        }
    }
    ms.sort_by(f64::total_cmp);
    points_ms.sort_by(f64::total_cmp);
    let at = |p: f64| ms[((ms.len() - 1) as f64 * p).round() as usize];
    let points_median = points_ms[(points_ms.len() - 1) / 2];
    let (w, h) = (r.stream.intrinsics.width_px, r.stream.intrinsics.height_px);
    let (median, p99, max) = (at(0.5), at(0.99), at(1.0));
    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "frames": r.frames.len(), "passes": args.passes, "width": w, "height": h,
                "median_ms": median, "p99_ms": p99, "max_ms": max,
                "points_median_ms": points_median,
                "points_in_last_frame": finite,
            })
        )?;
    } else {
        outln!(
            "frames:  {} × {} passes, {w} × {h}",
            r.frames.len(),
            args.passes
        )?;
        outln!("median:  {median:.3} ms per frame (read + points)")?;
        outln!("p99:     {p99:.3} ms")?;
        outln!("max:     {max:.3} ms")?;
        outln!("points:  {points_median:.3} ms median of the conversion alone")?;
    }
    Ok(ExitCode::SUCCESS)
}
