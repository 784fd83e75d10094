//! `mavlaunch robotiq-sim`: a simulated Robotiq 2F gripper that speaks
//! both of the real one's protocols, for trying a gripper client without
//! the gripper.
//!
//! It serves the URCap's ASCII socket (`--socket`, by default
//! 127.0.0.1:63352 when no other flag is given), Modbus RTU framing over
//! TCP (`--rtu-tcp`, the RS-485 URCap's tunnel, usually port 54321) and
//! Modbus RTU on a serial device (`--serial`, for example one end of a
//! pseudo-terminal pair made with `socat`), all from one gripper: the
//! simulated carrier's, with the MAV between its open fingers (a person
//! put it there; `--empty` leaves the hand empty), so a close on it stops
//! with gOBJ 2. Faults: `--crc-error-pct` corrupts Modbus frames,
//! `--slow-reply-ms` with `--slow-reply-pct` holds replies back,
//! `--fault CODE` sets gFLT after `--fault-after-secs`, `--slip-after-secs`
//! lets the MAV slip out that long after each grasp. It runs until
//! Ctrl-C; `MAVLAUNCH_LOG=debug` shows the commands it acts on.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use mavlaunch_hal::Pose;
use mavlaunch_hal::gripper::robotiq::registers::obj;
use mavlaunch_hal::gripper::robotiq::{
    RobotiqModel, RobotiqSim, RobotiqSimConfig, Scale, WireFaults,
};
use mavlaunch_hal::sim::SimCarrier;

use super::out::errln;
use super::sim_args::{self, percent};

#[derive(Debug, Args)]
pub struct RobotiqSimArgs {
    /// Serve the URCap socket here (the default, at 127.0.0.1:63352, when
    /// no other protocol is asked for).
    #[arg(long)]
    pub socket: Option<SocketAddr>,
    /// Serve Modbus RTU framing over TCP here.
    #[arg(long)]
    pub rtu_tcp: Option<SocketAddr>,
    /// Serve Modbus RTU on this serial device.
    #[arg(long)]
    pub serial: Option<PathBuf>,
    /// The serial device's baud rate (8N1).
    #[arg(long, default_value_t = 115_200)]
    pub baud_rate: u32,
    /// The Modbus device id answered.
    #[arg(long, default_value_t = 9, value_parser = clap::value_parser!(u8).range(1..=247))]
    pub device_id: u8,
    /// The carrier file whose gripper (stroke) and MAV are simulated.
    #[arg(long)]
    pub carrier: Option<PathBuf>,
    /// No MAV between the fingers: every close misses.
    #[arg(long)]
    pub empty: bool,
    /// Modbus frames with a corrupted byte, each direction, percent.
    #[arg(long, default_value_t = 0.0, value_parser = percent)]
    pub crc_error_pct: f64,
    /// Replies held back this long, `--slow-reply-pct` of them (at most
    /// 10 minutes).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=600_000))]
    pub slow_reply_ms: u64,
    #[arg(long, default_value_t = 100.0, value_parser = percent)]
    pub slow_reply_pct: f64,
    /// A gFLT code to set (5, 7, 8, 9, 10-15) after `--fault-after-secs`.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=15))]
    pub fault: Option<u8>,
    #[arg(long, default_value_t = 0.0)]
    pub fault_after_secs: f64,
    /// The MAV slips out of the fingers this long after each grasp.
    #[arg(long)]
    pub slip_after_secs: Option<f64>,
    /// Seed of the wire faults.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs the simulator until Ctrl-C.
///
/// # Errors
/// A bad carrier file, an address that cannot be bound, a serial device
/// that cannot be opened.
pub fn run(args: &RobotiqSimArgs) -> anyhow::Result<ExitCode> {
    let carrier = sim_args::carrier(args.carrier.as_deref())?;
    let slow_reply = Duration::from_millis(args.slow_reply_ms);
    let fault_after = sim_args::seconds("--fault-after-secs", args.fault_after_secs)?;
    let slip_after = args
        .slip_after_secs
        .map(|s| sim_args::seconds("--slip-after-secs", s))
        .transpose()?;
    let socket = match (args.socket, &args.rtu_tcp, &args.serial) {
        (None, None, None) => Some(SocketAddr::from(([127, 0, 0, 1], 63352))),
        (s, _, _) => s,
    };
    let config = RobotiqSimConfig {
        socket,
        rtu_tcp: args.rtu_tcp,
        serial: args.serial.clone(),
        baud_rate: args.baud_rate,
        device_id: args.device_id,
    };
    sim_args::serve_until_ctrl_c(
        sim_args::Threads::One,
        async {
            let sim = mavlaunch::devices::sim_config(
                &carrier,
                // The gripper needs no scene, only the carrier.
                sim_args::scene(None, "robotiq-sim", 5.0)?,
                Pose::identity(),
                args.seed,
            );
            let sim =
                SimCarrier::new(sim).map_err(|e| anyhow::anyhow!("the simulated carrier: {e}"))?;
            let world = sim.world();
            if !args.empty {
                let between = world.world_from_gripper() * world.config().gripper_from_mav;
                world.set_world_from_mav(between);
            }
            let model = RobotiqModel::new(sim.gripper, Scale::F2_140, args.seed);
            model.set_wire_faults(WireFaults {
                silent: false,
                crc_error_pct: args.crc_error_pct,
                slow_reply_pct: if slow_reply.is_zero() {
                    0.0
                } else {
                    args.slow_reply_pct
                },
                slow_reply,
            });
            let server = RobotiqSim::bind(model.clone(), &config)
                .await
                .context("cannot start the simulator")?;
            let mut serving = Vec::new();
            if let Some(a) = server.socket_addr() {
                serving.push(format!("the URCap socket on {a}"));
            }
            if let Some(a) = server.rtu_tcp_addr() {
                serving.push(format!("Modbus RTU over TCP on {a}"));
            }
            if let Some(p) = &args.serial {
                serving.push(format!(
                    "Modbus RTU on {} at {} baud",
                    p.display(),
                    args.baud_rate
                ));
            }
            errln!(
                "robotiq-sim: {} (device id {}, the MAV {}); Ctrl-C stops",
                serving.join(", "),
                args.device_id,
                if args.empty {
                    "elsewhere"
                } else {
                    "between the fingers"
                }
            );
            let handle = server.spawn();
            if let Some(code) = args.fault {
                let model = model.clone();
                tokio::spawn(async move {
                    tokio::time::sleep(fault_after).await;
                    model.inject_fault(code);
                });
            }
            if let Some(after) = slip_after {
                let model = model.clone();
                tokio::spawn(async move {
                    let mut since = None;
                    loop {
                        tokio::time::sleep(Duration::from_millis(10)).await;
                        let holding = model.status().obj == obj::CONTACT_CLOSING;
                        match (holding, since) {
                            (true, None) => since = Some(tokio::time::Instant::now()),
                            (true, Some(t)) if t.elapsed() >= after => {
                                model.slip();
                                since = None;
                            }
                            (false, _) => since = None,
                            _ => {}
                        }
                    }
                });
            }
            Ok(handle)
        },
        async |handle| drop(handle),
    )
}
