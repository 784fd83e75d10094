//! `mavlaunch ros2-peer-check` (hidden): a check tool, the Rust side of
//! `benches/peers/ros2/stock_peer.sh`. It puts our action plumbing (the
//! one the Nav2 driver and `nav2-sim` use) against a stock ROS 2 stack on
//! `test_msgs/action/Fibonacci`:
//!
//! - `fibonacci-client`: our action client against a Fibonacci server at
//!   `--action`: a goal of order 5 (accepted, feedback, the result
//!   checked), a goal of order 40 cancelled after its first feedback, a
//!   goal of order -1 (rejected). Exit 0 when every step passed.
//! - `fibonacci-server`: our action server at `--action` until Ctrl-C:
//!   orders 1 to 45 accepted (one term per `--period-ms`, feedback each),
//!   others rejected, cancels honoured.

use std::process::ExitCode;

use clap::{Args, ValueEnum};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Role {
    FibonacciClient,
    FibonacciServer,
}

#[derive(Debug, Args)]
pub struct Ros2PeerCheckArgs {
    pub role: Role,
    /// The ROS domain (ROS_DOMAIN_ID), 0 to 232.
    #[arg(long, default_value_t = 0)]
    pub domain_id: u16,
    /// DDS on 127.0.0.1 only.
    #[arg(long)]
    pub localhost_only: bool,
    #[arg(long, default_value = "/fibonacci")]
    pub action: String,
    /// Each step's time limit (the client).
    #[arg(long, default_value_t = 30)]
    pub timeout_secs: u64,
    /// Time per term (the server).
    #[arg(long, default_value_t = 100)]
    pub period_ms: u64,
}

/// Runs the check.
///
/// # Errors
/// A bad name or domain, a DDS participant that cannot start, a step
/// that failed.
#[cfg(feature = "ros2")]
pub fn run(args: &Ros2PeerCheckArgs) -> anyhow::Result<ExitCode> {
    use std::time::Duration;

    use anyhow::Context;
    use mavlaunch_hal::nav2::{MAX_DOMAIN_ID, check_ros_name};
    use mavlaunch_hal::ros2::fibonacci;

    if args.domain_id > MAX_DOMAIN_ID {
        anyhow::bail!(
            "--domain-id: {} is out of range: 0 to {MAX_DOMAIN_ID}",
            args.domain_id
        );
    }
    check_ros_name(&args.action).map_err(|why| {
        anyhow::anyhow!("--action: {:?} is not a ROS 2 name: it {why}", args.action)
    })?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(async {
        match args.role {
            Role::FibonacciClient => {
                let report = fibonacci::check_client(
                    args.domain_id,
                    args.localhost_only,
                    &args.action,
                    Duration::from_secs(args.timeout_secs),
                )
                .await
                .context("our Fibonacci action client")?;
                for line in report {
                    println!("ok: {line}");
                }
            }
            Role::FibonacciServer => {
                eprintln!(
                    "ros2-peer-check: Fibonacci server at {} on ROS domain {}; Ctrl-C stops",
                    args.action, args.domain_id
                );
                tokio::select! {
                    r = fibonacci::serve(
                        args.domain_id,
                        args.localhost_only,
                        &args.action,
                        Duration::from_millis(args.period_ms),
                    ) => r.context("our Fibonacci action server")?,
                    r = tokio::signal::ctrl_c() => r.context("cannot wait for Ctrl-C")?,
                }
            }
        }
        anyhow::Ok(())
    })?;
    Ok(ExitCode::SUCCESS)
}

/// Without the `ros2` feature there is nothing to check.
///
/// # Errors
/// Always: this build has no ROS 2.
#[cfg(not(feature = "ros2"))]
pub fn run(_args: &Ros2PeerCheckArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!(
        "ros2-peer-check: this build has no ROS 2; build with the `ros2` feature (on by default)"
    )
}
