//! Subcommands. Each module parses its arguments with clap and returns an
//! exit code; errors surface as `anyhow` chains printed once by `main`.

pub mod bag_peer;
pub mod bench;
pub mod bench_bag;
pub mod bench_missions;
pub mod bench_soak;
pub mod bench_tap;
pub mod check;
pub mod client;
pub mod daemon;
pub mod journal;
pub mod journal_list;
pub mod kin;
pub mod map;
pub mod map_bag;
pub mod nav2_sim;
pub mod out;
pub mod package_assets;
pub mod plan;
pub mod replay;
pub mod robotiq_sim;
pub mod ros2_peer_check;
pub mod run;
pub mod sim_args;
pub mod tello_sim;
pub mod ur_sim;
