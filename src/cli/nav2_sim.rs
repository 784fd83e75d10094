//! `mavlaunch nav2-sim`: a simulated ROS 2 Nav2, for trying a Nav2 client
//! (ours, or any ROS 2 tool) without a robot or a ROS installation.
//!
//! It serves `nav2_msgs/action/NavigateToPose` (`--action`,
//! `/navigate_to_pose`) and publishes the localisation estimate as
//! `geometry_msgs/PoseWithCovarianceStamped` (`--pose-topic`,
//! `/amcl_pose`, 10 Hz) in `--frame-id` (`map`) and the odometry as
//! `nav_msgs/Odometry` (`--odom-topic`, `/odom`, 10 Hz, frame `odom`,
//! child `base_link`, the twist from the base's motion) on ROS domain
//! `--domain-id` (0), backed by the simulated carrier's base: the carrier
//! file's base (`--carrier`) in a scene (`--scene`, an empty yard by
//! default), starting at `--start-x`/`--start-y`. Goals whose footprint
//! is in an obstacle or outside the scene end `ABORTED`. The base stops
//! `--arrival-error-m` off each goal (a seeded direction, `--seed`). A
//! goal sent while another executes preempts it, as Nav2's does: the
//! older ends `ABORTED` with an empty result.
//! Faults: `--refuse-goals`, `--abort-after-secs` with
//! `--abort-error-code` and `--abort-error-msg`. `--localhost-only` keeps
//! DDS on 127.0.0.1. It runs until Ctrl-C; `MAVLAUNCH_LOG=debug` shows
//! what it does.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

#[derive(Debug, Args)]
pub struct Nav2SimArgs {
    /// The ROS domain (ROS_DOMAIN_ID), 0 to 232.
    #[arg(long, default_value_t = 0)]
    pub domain_id: u16,
    /// Use only the loopback interface (127.0.0.1).
    #[arg(long)]
    pub localhost_only: bool,
    #[arg(long, default_value = "/navigate_to_pose")]
    pub action: String,
    #[arg(long, default_value = "/amcl_pose")]
    pub pose_topic: String,
    #[arg(long, default_value = "/odom")]
    pub odom_topic: String,
    #[arg(long, default_value = "map")]
    pub frame_id: String,
    /// The carrier file whose simulated base drives (`[sim] base`).
    #[arg(long)]
    pub carrier: Option<PathBuf>,
    /// The scene the base drives in (an empty yard without it).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    #[arg(long, default_value_t = 0.0)]
    pub start_x: f64,
    #[arg(long, default_value_t = 0.0)]
    pub start_y: f64,
    /// How far from each goal the base stops.
    #[arg(long)]
    pub arrival_error_m: Option<f64>,
    /// Goals are refused.
    #[arg(long)]
    pub refuse_goals: bool,
    /// Each goal ends ABORTED this long after it started.
    #[arg(long)]
    pub abort_after_secs: Option<f64>,
    #[arg(long, default_value_t = 9000)]
    pub abort_error_code: u16,
    #[arg(long, default_value = "simulated failure")]
    pub abort_error_msg: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs the simulator until Ctrl-C.
///
/// # Errors
/// A bad carrier or scene file, a bad name or value, a DDS participant
/// that cannot start.
#[cfg(feature = "ros2")]
pub fn run(args: &Nav2SimArgs) -> anyhow::Result<ExitCode> {
    use anyhow::Context;

    use mavlaunch_hal::Pose;
    use mavlaunch_hal::base::nav2::{Nav2Sim, Nav2SimConfig, Nav2SimFaults};
    use mavlaunch_hal::ros2::{MAX_DOMAIN_ID, check_frame_id, check_ros_name};
    use mavlaunch_hal::sim::SimCarrier;

    use super::out::errln;

    let carrier = super::sim_args::carrier(args.carrier.as_deref())?;
    let scene = super::sim_args::scene(args.scene.as_deref(), "nav2-sim", 10.0)?;
    if args.domain_id > MAX_DOMAIN_ID {
        anyhow::bail!(
            "--domain-id: {} is out of range: 0 to {MAX_DOMAIN_ID}",
            args.domain_id
        );
    }
    for (flag, name) in [
        ("--action", &args.action),
        ("--pose-topic", &args.pose_topic),
        ("--odom-topic", &args.odom_topic),
    ] {
        check_ros_name(name)
            .map_err(|why| anyhow::anyhow!("{flag}: {name:?} is not a ROS 2 name: it {why}"))?;
    }
    check_frame_id(&args.frame_id)
        .map_err(|why| anyhow::anyhow!("--frame-id: {:?} {why}", args.frame_id))?;
    let abort_after = args
        .abort_after_secs
        .map(|s| super::sim_args::seconds("--abort-after-secs", s))
        .transpose()?;
    let mut carrier = carrier;
    if let Some(e) = args.arrival_error_m {
        if !(e.is_finite() && (0.0..=1.0).contains(&e)) {
            anyhow::bail!("--arrival-error-m: {e} is not in [0, 1]");
        }
        carrier.sim.base.arrival_error_m = e;
    }
    super::sim_args::serve_until_ctrl_c(
        super::sim_args::Threads::Two,
        async {
            let start = Pose::translation(args.start_x, args.start_y, 0.0);
            let sim = mavlaunch::devices::sim_config(&carrier, scene, start, args.seed);
            let sim =
                SimCarrier::new(sim).map_err(|e| anyhow::anyhow!("the simulated carrier: {e}"))?;
            let config = Nav2SimConfig {
                domain_id: args.domain_id,
                action: args.action.clone(),
                frame_id: args.frame_id.clone(),
                pose_topic: args.pose_topic.clone(),
                odom_topic: args.odom_topic.clone(),
                loopback_only: args.localhost_only,
                faults: Nav2SimFaults {
                    abort_after,
                    abort_error_code: args.abort_error_code,
                    abort_error_msg: args.abort_error_msg.clone(),
                    refuse_goals: args.refuse_goals,
                },
                ..Nav2SimConfig::default()
            };
            let server =
                Nav2Sim::spawn(sim.base, config).context("cannot start the simulated Nav2")?;
            errln!(
                "nav2-sim: {} (nav2_msgs/action/NavigateToPose), {} in frame {:?} and {} on ROS domain {}{}; Ctrl-C stops",
                args.action,
                args.pose_topic,
                args.frame_id,
                args.odom_topic,
                args.domain_id,
                if args.localhost_only {
                    ", loopback only"
                } else {
                    ""
                }
            );
            Ok(server)
        },
        async |server| drop(server),
    )
}

/// Without the `ros2` feature there is no DDS to serve on.
///
/// # Errors
/// Always: this build has no ROS 2.
#[cfg(not(feature = "ros2"))]
pub fn run(_args: &Nav2SimArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!(
        "nav2-sim: this build has no ROS 2; build with the `ros2` feature (on by default)"
    )
}
