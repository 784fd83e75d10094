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
//! - `nav2-client`: our Nav2 base driver (`[base] backend = "nav2"`)
//!   against a NavigateToPose server at `--action` with its pose on
//!   `/amcl_pose` and its odometry on `/odom`: the first pose, a goal
//!   reached (the pose within 1 cm of it) and the odometry still after
//!   it, a goal dropped after its first feedback and the stop that
//!   confirms its cancel, a goal the server refuses (`Rejected`).

use std::process::ExitCode;

use clap::{Args, ValueEnum};

#[cfg(feature = "ros2")]
use super::out::errln;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Role {
    FibonacciClient,
    FibonacciServer,
    Nav2Client,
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
    use mavlaunch_hal::ros2::fibonacci;
    use mavlaunch_hal::ros2::{MAX_DOMAIN_ID, check_ros_name};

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
            Role::Nav2Client => {
                for line in nav2_client(args).await? {
                    println!("ok: {line}");
                }
            }
            Role::FibonacciServer => {
                errln!(
                    "ros2-peer-check: Fibonacci server at {} on ROS domain {}; Ctrl-C stops",
                    args.action,
                    args.domain_id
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

/// The `nav2-client` role's steps.
#[cfg(feature = "ros2")]
async fn nav2_client(args: &Ros2PeerCheckArgs) -> anyhow::Result<Vec<String>> {
    use std::time::Duration;

    use anyhow::Context;
    use mavlaunch_hal::base::nav2::{Nav2Base, Nav2Config};
    use mavlaunch_hal::device::{MobileBase, Progress};
    use mavlaunch_hal::{ErrorKind, pose_from_xyz_rpy};

    let timeout = Duration::from_secs(args.timeout_secs);
    let mut base = Nav2Base::connect(Nav2Config {
        domain_id: args.domain_id,
        action: args.action.clone(),
        loopback_only: args.localhost_only,
        server_timeout: timeout,
        ..Nav2Config::default()
    })
    .context("our Nav2 driver")?;
    let mut report = Vec::new();
    let first = base
        .wait_for_pose(timeout)
        .await
        .context("the first pose")?;
    base.wait_for_odometry(timeout)
        .await
        .context("the first odometry")?;
    report.push(format!(
        "the first pose on /amcl_pose at ({:.2}, {:.2})",
        first.translation.x, first.translation.y
    ));

    let goal = pose_from_xyz_rpy([1.0, 0.5, 0.0], 0.0, 0.0, 0.0);
    let reached = base
        .navigate(&goal, &Progress::none())
        .await
        .context("a goal to (1, 0.5)")?;
    let off_m = (reached.translation.vector - goal.translation.vector).norm();
    anyhow::ensure!(off_m < 0.01, "the goal reached {off_m:.3} m off");
    report.push(format!(
        "a goal accepted, followed and reached ({off_m:.3} m off)"
    ));
    // The server's nav_msgs/Odometry, decoded: still once the goal ended.
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        match base.is_moving().await {
            Ok(false) => break,
            Ok(true) if tokio::time::Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            Ok(true) => anyhow::bail!("the odometry still shows motion after the goal"),
            Err(e) => return Err(e).context("is_moving from the server's /odom"),
        }
    }
    report.push("the odometry on /odom decoded, and still after the goal".into());

    let goal = pose_from_xyz_rpy([-2.0, 1.0, 0.0], 0.0, 0.0, 0.0);
    let (progress, mut rx) = Progress::channel();
    {
        let drive = base.navigate(&goal, &progress);
        tokio::select! {
            r = drive => anyhow::bail!("the goal to be dropped ended first: {r:?}"),
            r = tokio::time::timeout(timeout, rx.wait_for(|p| *p > 0.0)) => {
                r.context("no feedback for the goal to drop")?
                    .context("the progress channel")?;
            }
        }
    }
    tokio::time::timeout(timeout, base.stop())
        .await
        .context("the stop")?
        .context("the stop: the cancel")?;
    anyhow::ensure!(
        base.active_goals() == 0,
        "a goal is still listed after the stop"
    );
    report.push("a goal dropped after its feedback: cancelled, and the stop confirmed it".into());

    let goal = pose_from_xyz_rpy([100.0, 0.0, 0.0], 0.0, 0.0, 0.0);
    match base.navigate(&goal, &Progress::none()).await {
        Err(e) if e.kind() == ErrorKind::Rejected => {
            report.push(format!("a goal the server refuses: {e}"));
        }
        other => anyhow::bail!("a goal to (100, 0) should be refused, got {other:?}"),
    }
    Ok(report)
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
