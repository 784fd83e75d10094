//! mavlaunch: the mission executive of a mobile manipulator that launches a
//! micro aerial vehicle from its gripper.
//!
//! This library holds what the carrier *decides*: the carrier and mission
//! files (`config`), the occupancy map of the launch region (`map`), the
//! robot's collision model (`collision`), arm motion planning (`planning`),
//! the carrier at its site (`site`), the launch search (`launch`), the
//! supervisor that runs the paper's Figure 6 (`supervisor`), the run
//! folder (`run_folder`) and the run journal (`journal`), the run's
//! recording (`recording`: `run.mcap` and the live view) and its replay
//! record (`replay`), the executive on ROS 2 (`ros2`), the daemon that
//! runs missions one after another as a service (`daemon`), the one place
//! a mission is put together and run (`mission_run`), a whole run in this
//! process (`local_run`), which driver each device gets (`devices`),
//! and the process's limits (`resources`, `cpu_time`, `state_fs`). Device
//! I/O lives in `mavlaunch_hal`, behind its traits; here the daemon's
//! sockets, the journal, the run folder, the recording, the replay record,
//! the live view and the ROS 2 bridge touch the operating system.

pub mod collision;
pub mod config;
pub mod cpu_time;
pub mod daemon;
pub mod devices;
#[doc(hidden)]
pub mod harness;
pub mod input;
pub mod journal;
pub mod launch;
pub mod local_run;
pub mod map;
pub mod mission_run;
pub mod planning;
pub mod recording;
pub mod replay;
pub mod resources;
pub mod ros2;
pub mod run_folder;
pub mod site;
pub mod state_fs;
pub mod supervisor;
