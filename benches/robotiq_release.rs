//! The release's latency at the gripper: from the release command (the
//! `open` call on the real Robotiq driver) to its register write reaching
//! the gripper (the simulator's model acting on the `SET` line or the
//! FC16 frame it read off loopback), over the URCap socket and over
//! Modbus RTU framing on TCP. 1,000 opens each; p50, p99 and max.
//!
//! Run: `cargo bench --bench robotiq_release`. Each open follows a close
//! that was started and dropped 20 ms before, so the fingers are moving
//! and the link is idle (the dropped close's last read has finished).
//!
//! `cargo bench --bench robotiq_release -- --test`: the short mode (CI),
//! 10 opens each, waiting up to 1 s for each write instead of 15 ms.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::net::SocketAddr;
use std::time::Duration;

use mavlaunch::config::Carrier;
use mavlaunch::devices::sim_config;
use mavlaunch_hal::device::Gripper;
use mavlaunch_hal::gripper::robotiq::{
    RobotiqConfig, RobotiqGripper, RobotiqModel, RobotiqSim, RobotiqSimConfig, Scale, Transport,
};
use mavlaunch_hal::sim::SimCarrier;
use mavlaunch_hal::{Device, Pose};

const OPENS: usize = 1000;
const SHORT_OPENS: usize = 10;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i]
}

/// How many opens, and how long each may take to reach the gripper.
#[derive(Clone, Copy)]
struct Mode {
    opens: usize,
    open_wait: Duration,
}

async fn measure(urcap: bool, mode: Mode) -> Vec<f64> {
    let carrier = Carrier::builtin();
    let scene = mavlaunch::config::load_scene("missions/scenes/lab-mockup.toml").expect("scene");
    let sim = SimCarrier::new(sim_config(&carrier, scene, Pose::identity(), 1)).expect("sim");
    let log = sim.log();
    let model = RobotiqModel::new(sim.gripper, Scale::F2_140, 1)
        .with_activation_time(Duration::from_millis(100));
    let loopback = Some(SocketAddr::from(([127, 0, 0, 1], 0)));
    let config = RobotiqSimConfig {
        socket: if urcap { loopback } else { None },
        rtu_tcp: if urcap { None } else { loopback },
        ..RobotiqSimConfig::default()
    };
    let handle = RobotiqSim::bind(model, &config)
        .await
        .expect("bind")
        .spawn();
    let transport = if urcap {
        Transport::Urcap(handle.socket.expect("socket"))
    } else {
        Transport::RtuTcp(handle.rtu_tcp.expect("rtu"))
    };
    let mut gripper = RobotiqGripper::connect(RobotiqConfig::new(transport))
        .await
        .expect("connect");
    gripper.activate().await.expect("activate");
    let mut latencies = Vec::with_capacity(mode.opens);
    for _ in 0..mode.opens {
        let _ = tokio::time::timeout(Duration::from_millis(20), gripper.close(40.0, 0.25)).await;
        tokio::time::sleep(Duration::from_millis(5)).await;
        let opens_before = log.count(Device::Gripper, "open");
        let t0 = tokio::time::Instant::now();
        let _ = tokio::time::timeout(mode.open_wait, gripper.open()).await;
        let records = log.of(Device::Gripper);
        let open = records
            .iter()
            .filter(|r| r.command == "open")
            .nth(opens_before)
            .expect("the open reached the gripper in time");
        latencies.push(open.at.duration_since(t0).as_secs_f64() * 1e6);
    }
    drop(handle);
    latencies
}

fn main() {
    let mode = if std::env::args().any(|a| a == "--test") {
        Mode {
            opens: SHORT_OPENS,
            open_wait: Duration::from_secs(1),
        }
    } else {
        Mode {
            opens: OPENS,
            open_wait: Duration::from_millis(15),
        }
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    for (name, urcap) in [
        ("URCap socket (SET line)", true),
        ("Modbus RTU over TCP (FC16)", false),
    ] {
        let mut us = runtime.block_on(measure(urcap, mode));
        us.sort_by(f64::total_cmp);
        println!(
            "release open -> register write, {name}: {} opens, p50 {:.0} us, p99 {:.0} us, max {:.0} us",
            us.len(),
            percentile(&us, 0.5),
            percentile(&us, 0.99),
            us[us.len() - 1]
        );
    }
}
