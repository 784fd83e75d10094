//! Whole missions with the Nav2 base (`[base] backend = "nav2"`) against
//! the simulated Nav2 that `devices::start` runs in-process, over DDS on
//! loopback only: the mission completes, an abort in Navigate cancels the
//! goal, and a goal that Nav2 aborts stops the mission with Nav2's code
//! and text. DDS runs on its own threads and real time, so these run on
//! real time (a paused clock would race ahead of the network).

use mavlaunch::config::{self, BaseBackend, Carrier, Endpoint};
use mavlaunch::supervisor::{Custody, Outcome, StateId};
use mavlaunch_hal::Device;
use mavlaunch_hal::sim::{CommandRecord, FaultEffect, FaultSpec};

use crate::lab_on::{AbortIn, lab_mission};

fn nav2_carrier() -> Carrier {
    let mut carrier = Carrier::builtin();
    carrier.base.backend = BaseBackend::Nav2;
    carrier.base.nav2.endpoint = Endpoint::InProcess;
    carrier
}

struct Run {
    outcome: Outcome,
    log: Vec<CommandRecord>,
    base_moving: bool,
}

/// The lab mission through Nav2; an abort in `abort_in` once the base is
/// under way.
async fn run(carrier: Carrier, abort_in: Option<StateId>) -> Run {
    let abort = abort_in.map(|state| AbortIn {
        state,
        when: |world| world.base_moving(),
    });
    let ran = lab_mission(carrier, "Nav2", abort).await;
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let base_moving = ran.sim.world().base_moving();
    let log = ran.sim.log().snapshot();
    let outcome = ran.finish().await;
    Run {
        outcome,
        log,
        base_moving,
    }
}

fn base_commands(log: &[CommandRecord]) -> Vec<&str> {
    log.iter()
        .filter(|r| r.device == Device::Base)
        .map(|r| r.command.as_str())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_lab_mission_completes_through_nav2() {
    let r = run(nav2_carrier(), None).await;
    assert_eq!(r.outcome.state, StateId::Done, "{:?}", r.outcome.fault);
    assert_eq!(r.outcome.custody, Custody::Landed);
    // The simulated base drove the goal Nav2 was sent.
    assert!(base_commands(&r.log).contains(&"navigate"), "{:?}", r.log);
    assert!(!r.base_moving);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_abort_in_navigate_cancels_the_nav2_goal() {
    let r = run(nav2_carrier(), Some(StateId::Navigate)).await;
    assert_eq!(r.outcome.state, StateId::Aborted, "{:?}", r.outcome.fault);
    assert_eq!(r.outcome.custody, Custody::Docked);
    let base = base_commands(&r.log);
    // The goal's cancel reached the navigator, which stopped the base.
    assert!(base.contains(&"stop"), "{base:?}");
    assert!(!r.base_moving, "the base still moves");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_nav2_aborts_stops_the_mission_with_its_code_and_text() {
    let mut carrier = nav2_carrier();
    carrier.sim.faults.push(FaultSpec {
        device: Device::Base,
        call: "navigate".into(),
        nth: 1,
        effect: FaultEffect::Disconnect,
    });
    let r = run(carrier, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted, "{:?}", r.outcome.fault);
    let fault = r.outcome.fault.expect("a fault");
    let text = format!("{fault} {}", fault.chain.join(": "));
    assert!(text.contains("Nav2 aborted the goal: error 9000"), "{text}");
    assert_eq!(r.outcome.custody, Custody::Docked);
}

#[test]
fn the_nav2_carrier_file_drives_the_base_through_the_simulated_nav2() {
    let c = config::load_carrier("missions/carriers/nav2.toml").unwrap();
    assert_eq!(c.base.backend, BaseBackend::Nav2);
    assert_eq!(c.base.nav2.endpoint, Endpoint::InProcess);
    assert_eq!(c.base.nav2.driver.action, "/navigate_to_pose");
    assert_eq!(c.base.nav2.driver.pose_topic, "/amcl_pose");
}

#[test]
fn the_protocol_sims_carrier_drives_the_base_through_nav2_in_process() {
    let c = config::load_carrier("missions/carriers/protocol-sims.toml").unwrap();
    assert_eq!(c.base.backend, BaseBackend::Nav2);
    assert_eq!(c.base.nav2.endpoint, Endpoint::InProcess);
}
