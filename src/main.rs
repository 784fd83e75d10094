//! The `mavlaunch` binary: parse the command line, set up logging, dispatch.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cli;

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
    /// A simulated RYZE Tello (SDK 2.0) on UDP, until Ctrl-C.
    TelloSim(cli::tello_sim::TelloSimArgs),
    /// Read a run's durable journal (`journal show RUN`).
    Journal(cli::journal::JournalArgs),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("MAVLAUNCH_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Check(args) => cli::check::run(&args),
        Command::Map(args) => cli::map::run(&args),
        Command::Kin(args) => cli::kin::run(&args),
        Command::Plan(args) => cli::plan::run(&args),
        Command::Bench(args) => cli::bench::run(&args),
        Command::Run(args) => cli::run::run(&args),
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
