//! Whole missions with the real Robotiq driver (`robotiq-urcap`,
//! `robotiq-rtu`) against the Robotiq simulator that `devices::start`
//! runs in-process on loopback, backed by the simulated gripper: the
//! mission completes, and the release opens the protocol's fingers at the
//! release delay after the takeoff.

use std::time::Duration;

use mavlaunch::config::{self, Carrier, Endpoint, GripperBackend};
use mavlaunch::supervisor::{Custody, StateId};
use mavlaunch_hal::Device;

use crate::lab_on::lab_mission;

async fn mission_through(backend: GripperBackend) {
    let mut carrier = Carrier::builtin();
    carrier.gripper.backend = backend;
    carrier.gripper.robotiq.endpoint = Endpoint::InProcess;
    let delay_s = config::load_mission("missions/lab-mockup.toml")
        .unwrap()
        .release
        .delay_secs
        .unwrap_or(carrier.mav.thrust_delay_secs);
    let ran = lab_mission(carrier, "Robotiq gripper", None).await;
    let (outcome, sim) = (&ran.outcome, &ran.sim);
    let tello = ran.simulators.tello.as_ref().expect("the Tello simulator");
    assert_eq!(
        outcome.state,
        StateId::Done,
        "{backend}: {:?}",
        outcome.fault
    );
    assert_eq!(outcome.custody, Custody::Landed, "{backend}");
    // What the simulated gripper's registers were written: activation,
    // the open before the approach, the grasp (one close), the release.
    let gripper: Vec<_> = sim.log().of(Device::Gripper);
    let names: Vec<&str> = gripper.iter().map(|r| r.command.as_str()).collect();
    assert_eq!(names.first(), Some(&"activate"), "{backend}: {names:?}");
    assert_eq!(
        names.iter().filter(|n| **n == "close").count(),
        1,
        "{names:?}"
    );
    let release = gripper.last().expect("records");
    assert_eq!(release.command, "open", "{backend}: {names:?}");
    assert!(release.detail.starts_with("rPR 0 "), "{}", release.detail);
    // The release's open reached the gripper at the release delay after
    // the takeoff command reached the drone.
    let takeoff = tello
        .executed()
        .into_iter()
        .find(|c| c.command == "takeoff")
        .expect("takeoff");
    let after = release.at.duration_since(takeoff.at).as_secs_f64();
    assert!(
        after >= delay_s - 0.005 && after <= delay_s + 0.1,
        "{backend}: the fingers opened {after:.3} s after the takeoff, the delay is {delay_s} s"
    );
    ran.finish().await;
}

#[tokio::test(start_paused = true)]
async fn a_mission_through_the_urcap_socket_completes_and_releases_at_the_delay() {
    mission_through(GripperBackend::RobotiqUrcap).await;
}

#[tokio::test(start_paused = true)]
async fn a_mission_through_modbus_rtu_completes_and_releases_at_the_delay() {
    mission_through(GripperBackend::RobotiqRtu).await;
}

#[test]
fn the_protocol_sims_carrier_uses_the_robotiq_driver_in_process() {
    let c = config::load_carrier("missions/carriers/protocol-sims.toml").unwrap();
    assert_eq!(c.gripper.backend, GripperBackend::RobotiqUrcap);
    assert_eq!(c.gripper.robotiq.endpoint, Endpoint::InProcess);
    let _ = Duration::ZERO;
}
