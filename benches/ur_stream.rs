//! The UR driver against the UR controller simulator on loopback, real
//! time, with the launch search loading both cores at the lowest priority
//! (as the supervisor runs it):
//! - set-point lateness: from the state package that reported the
//!   previous set point taken to the next set point's arrival at the
//!   controller (under 2 ms makes the next cycle), p50, p99 and max, over
//!   the streamed trajectories;
//! - abort to `stopj`: from dropping `execute` (as the supervisor's abort
//!   does) to the stop command's arrival at the controller, p50, p99, max;
//! - tracking error: the largest joint distance between a set point and
//!   where the simulated arm stood at the end of the cycle that took it.
//!
//! Run: `cargo bench --bench ur_stream`. `-- --test`: the short mode
//! (CI), one trajectory and five aborts, no timing bound.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use mavlaunch::devices::sim_config;
use mavlaunch_hal::Pose;
use mavlaunch_hal::arm::ur::{UrArm, UrConfig, UrFaults, UrModel, UrSim, UrSimConfig};
use mavlaunch_hal::device::{Arm, JointTrajectory, Progress};
use mavlaunch_hal::sim::SimCarrier;

const TRAJECTORIES: usize = 10;
const ABORTS: usize = 200;

/// A smooth swing of every joint by `delta_rad` over `duration_s`.
fn swing(from: [f64; 6], delta_rad: f64, duration_s: f64) -> JointTrajectory {
    let n = (duration_s / 0.002).round() as usize;
    let samples = (0..=n)
        .map(|k| {
            let u = k as f64 / n as f64;
            let s = 0.5 - 0.5 * (std::f64::consts::PI * u).cos();
            std::array::from_fn(|j| from[j] + delta_rad * s * if j % 2 == 0 { 1.0 } else { -1.0 })
        })
        .collect();
    JointTrajectory::new(0.002, samples).unwrap()
}

fn main() {
    let short = std::env::args().any(|a| a == "--test");
    let (trajectories, aborts) = if short {
        (1, 5)
    } else {
        (TRAJECTORIES, ABORTS)
    };
    let common::LabLaunch {
        carrier,
        scene,
        setup,
        ..
    } = common::lab_launch();
    let stop = Arc::new(AtomicBool::new(false));
    let load = common::search_on_both_cores(&setup, &stop);

    let runtime = common::two_worker_runtime();
    let (lateness_us, abort_us, tracking_rad, setpoints, late, failed) = runtime.block_on(async {
        let sim = SimCarrier::new(sim_config(&carrier, scene, Pose::identity(), 1)).expect("sim");
        let model = UrModel::new(&sim.arm, UrFaults::default(), 1);
        let server = UrSim::bind(model, &UrSimConfig::loopback_ephemeral())
            .await
            .expect("bind")
            .spawn()
            .expect("spawn");
        let mut arm = UrArm::connect(UrConfig {
            dashboard_port: server.dashboard.port(),
            rtde_port: server.rtde.port(),
            script_port: server.script[0].port(),
            ..UrConfig::new("127.0.0.1")
        })
        .await
        .expect("connects");
        let mut lateness_us = Vec::new();
        let mut tracking_rad: f64 = 0.0;
        let mut setpoints = 0usize;
        let mut late = 0usize;
        let mut failed = 0usize;
        for i in 0..trajectories {
            let q = arm.state().await.expect("state").positions_rad;
            let delta = if i % 2 == 0 { 0.6 } else { -0.6 };
            let t = swing(q, delta, 3.0);
            let before = server.model.setpoints().len();
            if let Err(e) = arm.execute(&t, &Progress::none()).await {
                // A stall beyond the program's watchdog: counted, reported.
                println!("  trajectory {i}: {e}");
                failed += 1;
                arm.stop().await.expect("stop");
            }
            let taken = server.model.setpoints();
            // The first of each stream counts from the previous stream.
            for (k, r) in taken[before..].iter().enumerate() {
                if k > 0 {
                    lateness_us.push(r.lateness.as_secs_f64() * 1e6);
                    late += usize::from(r.lateness >= Duration::from_millis(2));
                }
                for (actual, wanted) in r.actual_rad.iter().zip(r.joints_rad) {
                    tracking_rad = tracking_rad.max((actual - wanted).abs());
                }
            }
            setpoints += taken.len() - before;
        }
        let mut abort_us = Vec::with_capacity(aborts);
        for i in 0..aborts {
            let q = arm.state().await.expect("state").positions_rad;
            let t = swing(q, if i % 2 == 0 { 0.2 } else { -0.2 }, 1.0);
            let cut_after = Duration::from_micros(50_000 + (i as u64 * 7919) % 100_000);
            let before = server.model.stop_commands_at().len();
            let dropped_at = {
                let progress = Progress::none();
                let motion = arm.execute(&t, &progress);
                tokio::pin!(motion);
                tokio::select! {
                    r = &mut motion => {
                        println!("  abort {i}: the motion ended first: {r:?}");
                        failed += 1;
                        None
                    }
                    _ = tokio::time::sleep(cut_after) => Some(tokio::time::Instant::now()),
                }
            };
            let Some(dropped_at) = dropped_at else {
                arm.stop().await.expect("stop");
                continue;
            };
            let stop_at = loop {
                if let Some(at) = server.model.stop_commands_at().get(before) {
                    break *at;
                }
                tokio::time::sleep(Duration::from_micros(200)).await;
            };
            abort_us.push(stop_at.saturating_duration_since(dropped_at).as_secs_f64() * 1e6);
            arm.stop().await.expect("stop");
        }
        (lateness_us, abort_us, tracking_rad, setpoints, late, failed)
    });
    stop.store(true, Ordering::Relaxed);
    let searches: u64 = load.into_iter().map(|h| h.join().unwrap()).sum();
    println!(
        "UR driver against ur-sim on loopback, {searches} launch searches meanwhile on both cores:"
    );
    report(
        &format!("set-point lateness, {setpoints} set points ({late} missed their cycle)"),
        lateness_us,
    );
    report(
        "abort (execute dropped) to the stop at the controller",
        abort_us,
    );
    println!("  tracking error, max over every set point: {tracking_rad:.3e} rad");
    println!("  motions ended by the program's watchdog (a stall over 20 ms): {failed}");
}

fn report(what: &str, mut us: Vec<f64>) {
    us.sort_by(f64::total_cmp);
    let at = |q: f64| us[((us.len() as f64 - 1.0) * q).round() as usize];
    println!(
        "  {what}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        at(0.5),
        at(0.99),
        us.last().copied().unwrap_or(f64::NAN)
    );
}
