//! `mavlaunch tello-sim`: a simulated RYZE Tello (SDK 2.0) on UDP, for
//! trying a Tello client without the drone.
//!
//! It answers commands on `--bind` (default 127.0.0.1:8889) to the sender's
//! address and port, streams the state string to the sender's IP at
//! `--state-port` (8890) at 10 Hz, and after `streamon` an H.264 test clip
//! to `--video-port` (11111). Faults (`--loss-pct`, `--dup-pct`,
//! `--delay-ms`, `--reorder-pct`) are seeded by `--seed`. It runs until
//! Ctrl-C. Every command received and every reply is logged at `info`:
//! run with `MAVLAUNCH_LOG=info` to see them.
//!
//! A client on the same host must not bind its own command socket to the
//! simulator's port. A stock client that binds the Tello's ports on every
//! address (djitellopy) needs the simulator in another network namespace:
//! `benches/peers/tello/stock_client.sh` sets that up.

use std::net::SocketAddr;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use mavlaunch_hal::mav::tello::{FaultConfig, TelloSim, TelloSimConfig, TelloSimHandle};

use super::out::errln;
use super::sim_args::percent;

#[derive(Debug, Args)]
pub struct TelloSimArgs {
    /// The simulated drone's command address.
    #[arg(long, default_value = "127.0.0.1:8889")]
    pub bind: SocketAddr,
    /// The client's port the state string is sent to.
    #[arg(long, default_value_t = 8890)]
    pub state_port: u16,
    /// The client's port the video is sent to.
    #[arg(long, default_value_t = 11111)]
    pub video_port: u16,
    /// Datagrams lost, percent, each direction.
    #[arg(long, default_value_t = 0.0, value_parser = percent)]
    pub loss_pct: f64,
    /// Datagrams duplicated, percent, each direction.
    #[arg(long, default_value_t = 0.0, value_parser = percent)]
    pub dup_pct: f64,
    /// Delay added to every datagram, milliseconds (at most 10 minutes).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=600_000))]
    pub delay_ms: u64,
    /// Datagrams held back behind the next, percent.
    #[arg(long, default_value_t = 0.0, value_parser = percent)]
    pub reorder_pct: f64,
    /// Battery charge at start, percent.
    #[arg(long, default_value_t = 87, value_parser = clap::value_parser!(u8).range(0..=100))]
    pub battery_pct: u8,
    /// Seed of the fault injection.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs the simulator until Ctrl-C.
///
/// # Errors
/// The runtime cannot start, the address cannot be bound, or Ctrl-C
/// cannot be waited for.
pub fn run(args: &TelloSimArgs) -> anyhow::Result<ExitCode> {
    let config = TelloSimConfig {
        bind: args.bind,
        state_port: args.state_port,
        video_port: args.video_port,
        battery_pct: f64::from(args.battery_pct),
        faults: FaultConfig {
            loss_pct: args.loss_pct,
            dup_pct: args.dup_pct,
            delay_s: args.delay_ms as f64 / 1000.0,
            reorder_pct: args.reorder_pct,
            seed: args.seed,
            ..FaultConfig::default()
        },
        ..TelloSimConfig::default()
    };
    super::sim_args::serve_until_ctrl_c(
        super::sim_args::Threads::One,
        async {
            let sim = TelloSim::spawn(config, None)
                .await
                .with_context(|| format!("cannot bind {}", args.bind))?;
            errln!(
                "tello-sim: listening on {} (state to port {}, video to port {}); Ctrl-C stops",
                sim.addr(),
                args.state_port,
                args.video_port
            );
            Ok(sim)
        },
        TelloSimHandle::shutdown,
    )
}
