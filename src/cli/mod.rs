//! Subcommands. Each module parses its arguments with clap and returns an
//! exit code; errors surface as `anyhow` chains printed once by `main`.

pub mod bench;
pub mod check;
pub mod client;
pub mod daemon;
pub mod journal;
pub mod kin;
pub mod map;
pub mod plan;
pub mod run;
pub mod tello_sim;
