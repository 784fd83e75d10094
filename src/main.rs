//! The `mavlaunch` binary: parse the command line, set up logging, dispatch.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory as _, Parser, Subcommand};
use mavlaunch::daemon::protocol::{ConfirmWhat, Request};
use mavlaunch::supervisor::Custody;

mod cli;
mod logging;

/// `mavlaunch --version`: the crate's version and the commit it was built
/// from (`build.rs`; `unknown` when built without git).
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("MAVLAUNCH_COMMIT"),
    ")"
);

#[derive(Debug, Parser)]
#[command(
    name = "mavlaunch",
    version = VERSION,
    about = "Mission executive for launching a MAV from a mobile manipulator"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Validate carrier and mission files (TOML or YAML).
    Check(cli::check::CheckArgs),
    /// Build an occupancy map from an OctoMap scan log and write it as `.bt`.
    Map(cli::map::MapArgs),
    /// The arm's forward and inverse kinematics (JSON out).
    Kin(cli::kin::KinArgs),
    /// Find the launch pose (Algorithm 1) in a map or scene; write the plan
    /// and the launch region's figure.
    Plan(cli::plan::PlanArgs),
    /// Benchmarks (planning queries, peer export).
    Bench(cli::bench::BenchArgs),
    /// Run a whole mission on the carrier file's devices (the built-in
    /// carrier is simulated), leaving a run folder.
    Run(cli::run::RunArgs),
    /// Re-run a run's decisions from its replay record, with no devices,
    /// and check them against the run's events and launch pose.
    Replay(cli::replay::ReplayArgs),
    /// Print the mission flowchart as a Mermaid state diagram.
    Graph,
    /// Run as the carrier's service: the operator socket, one mission at a time.
    Daemon(cli::daemon::DaemonArgs),
    /// The daemon's state: state path, custody, mission, progress, last fault.
    Status(cli::client::ClientArgs),
    /// Stream the daemon's events.
    Watch(cli::client::ClientArgs),
    /// Start a mission on the daemon.
    Start {
        /// The mission file, as the daemon sees it.
        mission: PathBuf,
        #[command(flatten)]
        client: cli::client::ClientArgs,
    },
    /// Abort the running mission through the abort ladder.
    Abort {
        /// Why: journaled with the abort and shown as its last fault.
        #[arg(long, default_value = "operator request")]
        reason: String,
        #[command(flatten)]
        client: cli::client::ClientArgs,
    },
    /// Hold the running mission before its next state.
    Pause(cli::client::ClientArgs),
    /// Go on after a pause.
    Resume(cli::client::ClientArgs),
    /// Confirm the gate the mission waits at; with `--hold`, release the
    /// daemon's hold instead.
    Confirm {
        /// Release the daemon's hold after a mission or a crash: the
        /// carrier is safe and the MAV is back on its dock.
        #[arg(long)]
        hold: bool,
        /// With `--hold`: the MAV's custody as the operator has made sure
        /// of it (only `docked` releases a hold), recorded with the
        /// release; needed where the daemon does not know it.
        #[arg(long, value_parser = parse_custody)]
        custody: Option<Custody>,
        #[command(flatten)]
        client: cli::client::ClientArgs,
    },
    /// A simulated RYZE Tello (SDK 2.0) on UDP, until Ctrl-C.
    TelloSim(cli::tello_sim::TelloSimArgs),
    /// A simulated Robotiq 2F gripper (URCap socket, Modbus RTU on a
    /// serial device, RTU over TCP), until Ctrl-C.
    RobotiqSim(cli::robotiq_sim::RobotiqSimArgs),
    /// A simulated UR e-Series controller (dashboard, script ports, RTDE)
    /// over the simulated arm, until Ctrl-C.
    UrSim(cli::ur_sim::UrSimArgs),
    /// A simulated ROS 2 Nav2 (the NavigateToPose action and the pose
    /// topic) over the simulated base, until Ctrl-C.
    Nav2Sim(cli::nav2_sim::Nav2SimArgs),
    /// Read a run's durable journal (`journal show RUN`).
    Journal(cli::journal::JournalArgs),
    /// The check against librealsense (benches/peers/realsense): export a
    /// mission's simulated frames, dump what our reader reads, compare maps.
    #[command(hide = true)]
    BagPeer(cli::bag_peer::BagPeerArgs),
    /// The check against a stock ROS 2 stack (benches/peers/ros2): our
    /// action client or server on test_msgs/action/Fibonacci.
    #[command(hide = true)]
    Ros2PeerCheck(cli::ros2_peer_check::Ros2PeerCheckArgs),
    /// The man pages and shell completions of this command line, for the
    /// Debian package (packaging/build-deb.sh).
    #[command(hide = true)]
    PackageAssets(cli::package_assets::PackageAssetsArgs),
}

fn parse_custody(name: &str) -> Result<Custody, String> {
    Custody::named(name).ok_or_else(|| {
        let names: Vec<&str> = Custody::ALL.iter().map(|c| c.name()).collect();
        format!("unknown custody {name:?}; one of {}", names.join(", "))
    })
}

fn main() -> ExitCode {
    logging::init(mavlaunch::daemon::notify::under_systemd());
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Check(args) => cli::check::run(&args),
        Command::Map(args) => cli::map::run(&args),
        Command::Kin(args) => cli::kin::run(&args),
        Command::Plan(args) => cli::plan::run(&args),
        Command::Bench(args) => cli::bench::run(&args),
        Command::Run(args) => cli::run::run(&args),
        Command::Replay(args) => cli::replay::run(&args),
        Command::Daemon(args) => cli::daemon::run(&args),
        Command::Status(c) => cli::client::request(&c, &Request::Status),
        Command::Watch(c) => cli::client::request(&c, &Request::Watch),
        Command::Start { mission, client } => {
            // The daemon resolves the path; make it absolute here.
            let mission = std::path::absolute(&mission).unwrap_or(mission);
            let mission = mission.display().to_string();
            cli::client::request(&client, &Request::Start { mission })
        }
        Command::Abort { reason, client } => {
            cli::client::request(&client, &Request::Abort { reason })
        }
        Command::Pause(c) => cli::client::request(&c, &Request::Pause),
        Command::Resume(c) => cli::client::request(&c, &Request::Resume),
        Command::Confirm {
            hold,
            custody,
            client,
        } => cli::client::request(
            &client,
            &Request::Confirm {
                what: Some(if hold || custody.is_some() {
                    ConfirmWhat::Hold
                } else {
                    ConfirmWhat::Gate
                }),
                custody,
            },
        ),
        Command::Graph => {
            use std::io::Write as _;
            let chart = mavlaunch::supervisor::mermaid(mavlaunch::supervisor::states::TRANSITIONS);
            cli::out::stdout()
                .write_all(chart.as_bytes())
                .map(|()| ExitCode::SUCCESS)
                .map_err(anyhow::Error::from)
        }
        Command::TelloSim(args) => cli::tello_sim::run(&args),
        Command::RobotiqSim(args) => cli::robotiq_sim::run(&args),
        Command::UrSim(args) => cli::ur_sim::run(&args),
        Command::Nav2Sim(args) => cli::nav2_sim::run(&args),
        Command::Journal(args) => cli::journal::run(&args),
        Command::BagPeer(args) => cli::bag_peer::run(&args),
        Command::Ros2PeerCheck(args) => cli::ros2_peer_check::run(&args),
        Command::PackageAssets(args) => cli::package_assets::run(&args, Cli::command(), VERSION),
    };
    match result {
        Ok(code) => code,
        // The reader of stdout has gone (`mavlaunch status | head -1`): it
        // has read what it wanted; a quiet end, as `head`'s writers have.
        Err(err) if cli::out::closed_pipe(&err) => ExitCode::SUCCESS,
        Err(err) => {
            cli::out::err_line(format_args!("mavlaunch: error: {err:#}"));
            ExitCode::FAILURE
        }
    }
}
