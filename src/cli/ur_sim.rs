//! `mavlaunch ur-sim`: a simulated UR e-Series controller that speaks the
//! real one's protocols, for trying a UR client without the robot.
//!
//! It serves the dashboard (`--dashboard-port`, 29999), the script ports
//! (`--script-ports`, 30003, 30001 and 30002: each takes a program) and
//! RTDE (`--rtde-port`, 30004, protocol 2, 500 Hz) on `--host`
//! (127.0.0.1), backed by the simulated carrier's arm: the carrier file's
//! model and limits (`--carrier`) in a scene (`--scene`, an empty yard by
//! default). The arm starts at rest, powered off (`--powered`: on, brakes
//! released). It runs our control program; the stock `ur-rtde` client's
//! `rtde_control` script and any other program are refused with a text
//! message on RTDE. Faults: `--local-mode`, `--fieldbus-registers`
//! (input registers 0-23 are IN_USE), `--protective-stop-after-secs` and
//! `--protective-stop-at-distance-deg` (from the start of a set-point
//! stream), `--protective-stop-at-uptime-secs` (from the start, once
//! the arm runs), `--emergency-stop-after-secs`, `--drop-rtde-after-secs`,
//! `--jitter-pct` with `--jitter-max-ms` (late cycles, seeded by
//! `--seed`). It runs until Ctrl-C; `MAVLAUNCH_LOG=debug` shows what it
//! does.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use mavlaunch_hal::Pose;
use mavlaunch_hal::arm::ur::{UrFaults, UrModel, UrSim, UrSimConfig};
use mavlaunch_hal::sim::SimCarrier;

use super::out::errln;
use super::sim_args;

#[derive(Debug, Args)]
pub struct UrSimArgs {
    /// The address every port is served on.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: IpAddr,
    #[arg(long, default_value_t = 29999)]
    pub dashboard_port: u16,
    #[arg(long, default_value_t = 30004)]
    pub rtde_port: u16,
    /// The ports that take programs, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [30003, 30001, 30002])]
    pub script_ports: Vec<u16>,
    /// The carrier file whose arm is simulated (model, limits).
    #[arg(long)]
    pub carrier: Option<PathBuf>,
    /// The scene the carrier stands in (an empty yard without it).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Start powered on with the brakes released.
    #[arg(long)]
    pub powered: bool,
    /// The controller is in local mode: programs are refused.
    #[arg(long)]
    pub local_mode: bool,
    /// A fieldbus owns input registers 0-23.
    #[arg(long)]
    pub fieldbus_registers: bool,
    #[arg(long)]
    pub protective_stop_after_secs: Option<f64>,
    #[arg(long)]
    pub protective_stop_at_distance_deg: Option<f64>,
    /// A protective stop this long after the simulator started (once the
    /// arm runs), whatever program runs.
    #[arg(long)]
    pub protective_stop_at_uptime_secs: Option<f64>,
    /// How long a protective stop refuses to be unlocked.
    #[arg(long, default_value_t = 5.0)]
    pub protective_stop_hold_secs: f64,
    #[arg(long)]
    pub emergency_stop_after_secs: Option<f64>,
    #[arg(long)]
    pub drop_rtde_after_secs: Option<f64>,
    /// Cycles that run late, percent, each by up to `--jitter-max-ms`.
    #[arg(long, default_value_t = 0.0)]
    pub jitter_pct: f64,
    #[arg(long, default_value_t = 0.0)]
    pub jitter_max_ms: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs the simulator until Ctrl-C.
///
/// # Errors
/// A bad carrier or scene file, a bad fault value, a port that cannot be
/// bound.
pub fn run(args: &UrSimArgs) -> anyhow::Result<ExitCode> {
    let carrier = sim_args::carrier(args.carrier.as_deref())?;
    let scene = sim_args::scene(args.scene.as_deref(), "ur-sim", 5.0)?;
    if !(0.0..=100.0).contains(&args.jitter_pct) {
        anyhow::bail!(
            "--jitter-pct: {} is not a percentage in [0, 100]",
            args.jitter_pct
        );
    }
    let faults = UrFaults {
        local_mode: args.local_mode,
        fieldbus_registers: args.fieldbus_registers,
        protective_stop_after: args
            .protective_stop_after_secs
            .map(|s| sim_args::seconds("--protective-stop-after-secs", s))
            .transpose()?,
        protective_stop_at_distance_rad: args.protective_stop_at_distance_deg.map(f64::to_radians),
        protective_stop_at_uptime: args
            .protective_stop_at_uptime_secs
            .map(|s| sim_args::seconds("--protective-stop-at-uptime-secs", s))
            .transpose()?,
        emergency_stop_after: args
            .emergency_stop_after_secs
            .map(|s| sim_args::seconds("--emergency-stop-after-secs", s))
            .transpose()?,
        drop_rtde_after: args
            .drop_rtde_after_secs
            .map(|s| sim_args::seconds("--drop-rtde-after-secs", s))
            .transpose()?,
        jitter_pct: args.jitter_pct,
        jitter_max: sim_args::seconds("--jitter-max-ms", args.jitter_max_ms / 1000.0)?,
    };
    let hold = sim_args::seconds(
        "--protective-stop-hold-secs",
        args.protective_stop_hold_secs,
    )?;
    let at = |port| SocketAddr::new(args.host, port);
    let config = UrSimConfig {
        dashboard: at(args.dashboard_port),
        rtde: at(args.rtde_port),
        script: args.script_ports.iter().map(|p| at(*p)).collect(),
    };
    sim_args::serve_until_ctrl_c(
        sim_args::Threads::Two,
        async {
            let sim = mavlaunch::devices::sim_config(&carrier, scene, Pose::identity(), args.seed);
            let sim =
                SimCarrier::new(sim).map_err(|e| anyhow::anyhow!("the simulated carrier: {e}"))?;
            let model = UrModel::new(&sim.arm, faults, args.seed);
            model.set_protective_stop_hold(hold);
            if args.powered {
                model.power_up();
            }
            let server = UrSim::bind(model, &config)
                .await
                .context("cannot bind the simulator's ports")?;
            let handle = server.spawn().context("cannot start the simulator")?;
            let scripts: Vec<String> = handle.script.iter().map(ToString::to_string).collect();
            errln!(
                "ur-sim: dashboard on {}, RTDE on {}, scripts on {} ({}); Ctrl-C stops",
                handle.dashboard,
                handle.rtde,
                scripts.join(", "),
                if args.powered {
                    "powered, brakes released"
                } else {
                    "powered off"
                }
            );
            Ok(handle)
        },
        async |handle| drop(handle),
    )
}
