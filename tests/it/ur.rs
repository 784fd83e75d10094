//! Whole missions with the real UR driver (`[arm] backend = "ur"`)
//! against the UR controller simulator that `devices::start` runs
//! in-process on loopback, backed by the simulated arm: the mission
//! completes with every motion streamed through RTDE into our program,
//! and an abort in ExecuteLaunch stops the arm with the program's `stopj`.

use mavlaunch::config::{self, ArmBackend, Carrier, Endpoint};
use mavlaunch::launch::REST_JOINTS;
use mavlaunch::supervisor::{Custody, Outcome, StateId};
use mavlaunch_hal::Device;
use mavlaunch_hal::sim::CommandRecord;

use crate::lab_on::{AbortIn, lab_mission};

fn ur_carrier() -> Carrier {
    let mut carrier = Carrier::builtin();
    carrier.arm.backend = ArmBackend::Ur;
    carrier.arm.ur.endpoint = Endpoint::InProcess;
    carrier
}

async fn run(
    carrier: Carrier,
    abort_in: Option<StateId>,
) -> (Outcome, Vec<CommandRecord>, [f64; 6]) {
    let ran = lab_mission(carrier, "UR controller", abort_in.map(AbortIn::entering)).await;
    let joints = ran.sim.world().joints_rad();
    let log = ran.sim.log().snapshot();
    let outcome = ran.finish().await;
    (outcome, log, joints)
}

fn arm_commands(log: &[CommandRecord]) -> Vec<&str> {
    log.iter()
        .filter(|r| r.device == Device::Arm)
        .map(|r| r.command.as_str())
        .collect()
}

#[tokio::test(start_paused = true)]
async fn the_lab_mission_completes_through_the_ur_driver() {
    let (outcome, log, joints) = run(ur_carrier(), None).await;
    assert_eq!(outcome.state, StateId::Done, "{:?}", outcome.fault);
    assert_eq!(outcome.custody, Custody::Landed);
    let arm = arm_commands(&log);
    // Our program ran on the controller, and nothing stopped it.
    assert!(arm.contains(&"program"), "{arm:?}");
    assert!(!arm.contains(&"protective stop"), "{arm:?}");
    assert!(
        !arm.contains(&"stopj"),
        "no watchdog or abort stop: {arm:?}"
    );
    // The arm came home (within the driver's goal tolerance).
    for (j, (q, rest)) in joints.iter().zip(REST_JOINTS).enumerate() {
        assert!((q - rest).abs() < 1e-3, "joint {j}: {q} vs {rest}");
    }
}

#[tokio::test(start_paused = true)]
async fn an_abort_in_execute_launch_stops_the_arm_through_the_protocol() {
    let (outcome, log, _) = run(ur_carrier(), Some(StateId::ExecuteLaunch)).await;
    assert_eq!(outcome.state, StateId::Aborted, "{:?}", outcome.fault);
    assert_eq!(outcome.custody, Custody::Gripped);
    let arm = arm_commands(&log);
    // The controller executed our program's stopj.
    assert!(arm.contains(&"stopj"), "{arm:?}");
}

#[test]
fn the_protocol_sims_carrier_drives_the_arm_through_the_ur_driver_in_process() {
    let c = config::load_carrier("missions/carriers/protocol-sims.toml").unwrap();
    assert_eq!(c.arm.backend, ArmBackend::Ur);
    assert_eq!(c.arm.ur.endpoint, Endpoint::InProcess);
    let c = config::load_carrier("missions/carriers/ur-arm.toml").unwrap();
    assert_eq!(c.arm.backend, ArmBackend::Ur);
}
