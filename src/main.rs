//! The `mavlaunch` binary: parse the command line, set up logging, dispatch.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cli;
mod logging;

#[derive(Debug, Parser)]
#[command(
    name = "mavlaunch",
    version,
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
    /// Run a whole mission on the simulated carrier, leaving a run folder.
    Run(cli::run::RunArgs),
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
        #[command(flatten)]
        client: cli::client::ClientArgs,
    },
    /// A simulated RYZE Tello (SDK 2.0) on UDP, until Ctrl-C.
    TelloSim(cli::tello_sim::TelloSimArgs),
    /// Read a run's durable journal (`journal show RUN`).
    Journal(cli::journal::JournalArgs),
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
        Command::Daemon(args) => cli::daemon::run(&args),
        Command::Status(c) => {
            cli::client::request(&c, cli::client::message("status", serde_json::json!({})))
        }
        Command::Watch(c) => {
            cli::client::request(&c, cli::client::message("watch", serde_json::json!({})))
        }
        Command::Start { mission, client } => {
            // The daemon resolves the path; make it absolute here.
            let mission = std::path::absolute(&mission).unwrap_or(mission);
            cli::client::request(
                &client,
                cli::client::message("start", serde_json::json!({ "mission": mission })),
            )
        }
        Command::Abort { reason, client } => cli::client::request(
            &client,
            cli::client::message("abort", serde_json::json!({ "reason": reason })),
        ),
        Command::Pause(c) => {
            cli::client::request(&c, cli::client::message("pause", serde_json::json!({})))
        }
        Command::Resume(c) => {
            cli::client::request(&c, cli::client::message("resume", serde_json::json!({})))
        }
        Command::Confirm { hold, client } => cli::client::request(
            &client,
            cli::client::message(
                "confirm",
                serde_json::json!({ "what": if hold { "hold" } else { "gate" } }),
            ),
        ),
        Command::Graph => {
            print!(
                "{}",
                mavlaunch::supervisor::mermaid(mavlaunch::supervisor::states::TRANSITIONS)
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::TelloSim(args) => cli::tello_sim::run(&args),
        Command::Journal(args) => cli::journal::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("mavlaunch: error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
