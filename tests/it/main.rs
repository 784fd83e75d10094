//! The integration-test binary: one module per area.

// Test helpers outside `#[test]` functions may unwrap: a panic is a failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod bag;
mod config;
mod daemon;
mod daemon_abuse;
mod daemon_replay;
mod determinism;
mod foxglove_layout;
mod fuzz;
mod hostile;
mod journal;
mod kin;
mod lab_on;
mod launch;
mod launch_cli;
mod live_view;
mod map;
mod mission;
#[cfg(feature = "ros2")]
mod nav2;
mod nothing_lost;
mod packaging;
mod parry_oracle;
mod planning;
mod readme;
mod recording;
mod repeat;
mod replay;
mod replay_fixtures;
mod robotiq;
#[cfg(feature = "ros2")]
mod ros2;
mod run_cli;
mod soak;
mod supervisor_motion;
mod systemd;
mod tello_sim_cli;
mod ur;
