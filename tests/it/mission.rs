//! Whole missions on the simulated carrier, on paused time: the supervisor
//! against the simulated base, arm, gripper and camera and the Tello
//! simulator reached through the real driver over loopback. Each case
//! checks the device commands actually sent, not only the final state.

use std::sync::Arc;

use mavlaunch::config::{self, Carrier, Mission};
use mavlaunch::simulated::{self, SimulatedCarrier};
use mavlaunch::supervisor::context::{Ctx, Status};
use mavlaunch::supervisor::events::{EventKind, Recorder};
use mavlaunch::supervisor::{Custody, Outcome, SafeAction, StateId, run_mission};
use mavlaunch_hal::sim::{CommandRecord, FaultEffect, FaultSpec};
use mavlaunch_hal::tello::{ExecutedCommand, TelloSimHandle};
use mavlaunch_hal::{Device, Pose};

struct Run {
    outcome: Outcome,
    /// Base, arm, gripper and camera commands, in order.
    log: Vec<CommandRecord>,
    /// What the simulated Tello executed.
    tello: Vec<ExecutedCommand>,
    events: Vec<mavlaunch::supervisor::events::Event>,
}

impl Run {
    fn commands(&self, device: Device) -> Vec<String> {
        self.log
            .iter()
            .filter(|r| r.device == device)
            .map(|r| {
                if r.detail.is_empty() {
                    r.command.clone()
                } else {
                    format!("{} {}", r.command, r.detail)
                }
            })
            .collect()
    }

    fn count(&self, device: Device, command: &str) -> usize {
        self.log
            .iter()
            .filter(|r| r.device == device && r.command == command)
            .count()
    }

    fn tello_ran(&self, command: &str) -> bool {
        self.tello.iter().any(|c| c.command == command)
    }

    fn custody_history(&self) -> Vec<String> {
        self.events
            .iter()
            .filter_map(|e| match &e.what {
                EventKind::Custody { to, .. } => Some(to.clone()),
                _ => None,
            })
            .collect()
    }
}

fn lab() -> (Carrier, Mission) {
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    (Carrier::builtin(), mission)
}

/// Runs `mission` with `carrier` on the simulated carrier; `abort_in`
/// requests an operator abort as soon as the supervisor enters that state
/// (and, if given, that step).
async fn run(carrier: Carrier, mission: Mission, abort_in: Option<(StateId, &'static str)>) -> Run {
    run_with(carrier, mission, abort_in, Recorder::in_memory()).await
}

async fn run_with(
    carrier: Carrier,
    mission: Mission,
    abort_in: Option<(StateId, &'static str)>,
    recorder: Recorder,
) -> Run {
    let (run, tello) = run_keeping_tello(carrier, mission, abort_in, recorder).await;
    tello.shutdown().await;
    run
}

/// As [`run_with`], the Tello simulator kept running after the mission,
/// to see what the drone does next.
async fn run_keeping_tello(
    carrier: Carrier,
    mission: Mission,
    abort_in: Option<(StateId, &'static str)>,
    recorder: Recorder,
) -> (Run, TelloSimHandle) {
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    let SimulatedCarrier {
        devices,
        sim,
        tello,
    } = simulated::start(&carrier, scene, Pose::identity(), 7)
        .await
        .unwrap();
    let (_control_tx, control_rx) = tokio::sync::mpsc::unbounded_channel();
    let (abort_tx, abort_rx) = tokio::sync::mpsc::unbounded_channel();
    let (mut ctx, mut status) = Ctx::new(
        devices,
        Arc::new(carrier),
        Arc::new(mission),
        recorder,
        control_rx,
        true,
        None,
        7,
    );
    let aborter = abort_in.map(|(state, step)| {
        tokio::spawn(async move {
            let reached = |s: &Status| s.state == state && (step.is_empty() || s.step == step);
            if status.wait_for(reached).await.is_ok() {
                let _ = abort_tx.send(format!("test abort in {state}"));
            }
            // Keep the channel open until the mission ends.
            let _ = status.wait_for(|s| s.state.is_terminal()).await;
        })
    });
    let outcome = run_mission(&mut ctx, abort_rx).await;
    if let Some(a) = aborter {
        a.abort();
    }
    let run = Run {
        outcome,
        log: sim.log().snapshot(),
        tello: tello.executed(),
        events: ctx.recorder.events().to_vec(),
    };
    (run, tello)
}

#[tokio::test(start_paused = true)]
async fn the_lab_mission_completes() {
    let (carrier, mission) = lab();
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Done, "{:?}", r.outcome.fault);
    assert_eq!(r.outcome.exit_code, 0);
    assert_eq!(r.outcome.custody, Custody::Landed);
    assert_eq!(
        r.custody_history(),
        ["gripped", "released", "airborne", "landed"]
    );
    // The devices saw the flowchart: drive, map, pick up, carry, release.
    assert_eq!(
        r.commands(Device::Base)
            .first()
            .map(|c| c.starts_with("navigate")),
        Some(true)
    );
    assert!(r.count(Device::Camera, "capture") >= 2);
    let gripper = r.commands(Device::Gripper);
    assert_eq!(
        gripper.iter().filter(|c| c.starts_with("close")).count(),
        1,
        "{gripper:?}"
    );
    assert!(
        gripper.last().is_some_and(|c| c.starts_with("open")),
        "{gripper:?}"
    );
    assert_eq!(r.count(Device::Arm, "stop"), 0, "no stop in a clean run");
    for c in ["command", "takeoff", "land"] {
        assert!(r.tello_ran(c), "the Tello ran {c}: {:?}", r.tello);
    }
    assert!(!r.tello_ran("emergency"));
    let hover = r.outcome.hover.expect("the hover was confirmed");
    assert!(
        (hover.observed_dip_m - hover.predicted_dip_m).abs() < 0.1,
        "{hover:?}"
    );
}

#[tokio::test(start_paused = true)]
async fn the_same_seed_gives_the_same_run() {
    let (carrier, mission) = lab();
    let a = run(carrier.clone(), mission.clone(), None).await;
    let b = run(carrier, mission, None).await;
    let lines = |r: &Run| {
        r.log
            .iter()
            .map(|c| format!("{:?} {} {}", c.device, c.command, c.detail))
            .collect::<Vec<_>>()
    };
    assert_eq!(lines(&a), lines(&b));
    assert_eq!(a.outcome.launch_xyz_m, b.outcome.launch_xyz_m);
}

#[tokio::test(start_paused = true)]
async fn no_feasible_launch_leaves_the_mav_docked() {
    let (carrier, mut mission) = lab();
    // Only the pocket's back wall to search, at the one yaw that cannot fly.
    mission.launch.search = config::SearchRegion::Ball { radius_m: 0.01 };
    mission.launch.base_from_l0 = mavlaunch_hal::pose_from_xyz_rpy([0.85, 0.0, 0.5], 0.0, 0.0, 0.0);
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    assert_eq!(r.outcome.exit_code, 3, "{:?}", r.outcome.fault);
    assert_eq!(r.outcome.custody, Custody::Docked);
    assert!(r.custody_history().is_empty());
    assert_eq!(r.count(Device::Gripper, "close"), 0);
    assert!(!r.tello_ran("takeoff"));
}

#[tokio::test(start_paused = true)]
async fn a_low_battery_is_refused_at_init() {
    let (mut carrier, mission) = lab();
    carrier.sim.tello.battery_pct = 20.0;
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    assert_eq!(r.outcome.exit_code, 3);
    let fault = r.outcome.fault.as_ref().unwrap();
    assert!(fault.state_path.starts_with("Init"), "{fault:?}");
    assert!(fault.chain.join(" ").contains("battery"), "{fault:?}");
    assert_eq!(r.count(Device::Base, "navigate"), 0, "nothing moved");
    assert!(!r.tello_ran("takeoff"));
}

#[tokio::test(start_paused = true)]
async fn a_grasp_miss_is_retried_once_then_aborts() {
    let (mut carrier, mission) = lab();
    for nth in 1..=2 {
        carrier.sim.faults.push(FaultSpec {
            device: Device::Gripper,
            call: "close".into(),
            nth,
            effect: FaultEffect::GraspMiss,
        });
    }
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    assert_eq!(r.outcome.exit_code, 1);
    assert_eq!(
        r.count(Device::Gripper, "close"),
        2,
        "{:?}",
        r.commands(Device::Gripper)
    );
    assert_eq!(r.outcome.custody, Custody::Docked);
    assert!(!r.tello_ran("takeoff"));
}

#[tokio::test(start_paused = true)]
async fn one_grasp_miss_is_recovered() {
    let (mut carrier, mission) = lab();
    carrier.sim.faults.push(FaultSpec {
        device: Device::Gripper,
        call: "close".into(),
        nth: 1,
        effect: FaultEffect::GraspMiss,
    });
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Done, "{:?}", r.outcome.fault);
    assert_eq!(r.count(Device::Gripper, "close"), 2);
}

#[tokio::test(start_paused = true)]
async fn a_protective_stop_while_carrying_holds_the_mav() {
    let (mut carrier, mission) = lab();
    let (c, m) = (carrier.clone(), mission.clone());
    // Count the arm's executes of a clean run up to ExecuteLaunch: the
    // launch path is the last execute before the release.
    let clean = run(c, m, None).await;
    let executes = clean.count(Device::Arm, "execute") as u32;
    carrier.sim.faults.push(FaultSpec {
        device: Device::Arm,
        call: "execute".into(),
        nth: executes,
        effect: FaultEffect::ProtectiveStop { at_fraction: 0.5 },
    });
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    let fault = r.outcome.fault.as_ref().unwrap();
    assert!(fault.state_path.starts_with("ExecuteLaunch"), "{fault:?}");
    assert_eq!(r.outcome.custody, Custody::Gripped);
    let plan = r.outcome.abort.as_ref().unwrap();
    assert_eq!(
        plan.actions,
        [SafeAction::StopArm, SafeAction::KeepGripperClosed]
    );
    assert!(plan.holds);
    assert!(r.count(Device::Arm, "stop") >= 1);
    assert_eq!(
        r.count(Device::Gripper, "open"),
        clean.count(Device::Gripper, "open") - 1,
        "the gripper never opened again"
    );
    assert!(!r.tello_ran("takeoff"));
}

/// The gripper's open at the release fails and the fingers stay round the
/// MAV, its motors already spinning: it is gripped, so the abort cuts the
/// motors (and never lands a drone that is still in the hand).
#[tokio::test(start_paused = true)]
async fn a_failed_open_at_the_release_cuts_the_motors() {
    let (mut carrier, mission) = lab();
    let (c, m) = (carrier.clone(), mission.clone());
    // The release's open is the last open of a clean run.
    let clean = run(c, m, None).await;
    let opens = clean.count(Device::Gripper, "open") as u32;
    carrier.sim.faults.push(FaultSpec {
        device: Device::Gripper,
        call: "open".into(),
        nth: opens,
        effect: FaultEffect::Timeout { after_s: 1.0 },
    });
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    let fault = r.outcome.fault.as_ref().unwrap();
    assert!(fault.state_path.starts_with("Release"), "{fault:?}");
    let history = r.custody_history();
    assert_eq!(
        history[history.len() - 2..],
        ["released", "gripped"],
        "{history:?}"
    );
    assert_eq!(r.outcome.custody, Custody::Gripped);
    let plan = r.outcome.abort.as_ref().unwrap();
    assert_eq!(
        plan.actions,
        [
            SafeAction::StopArm,
            SafeAction::KeepGripperClosed,
            SafeAction::Emergency
        ]
    );
    assert!(r.tello_ran("takeoff"));
    assert!(r.tello_ran("emergency"), "{:?}", r.tello);
    assert!(!r.tello_ran("land"), "{:?}", r.tello);
}

#[tokio::test(start_paused = true)]
async fn dropped_frames_are_retried() {
    let (mut carrier, mission) = lab();
    carrier.sim.faults.push(FaultSpec {
        device: Device::Camera,
        call: "capture".into(),
        nth: 2,
        effect: FaultEffect::DropFrame,
    });
    let r = run(carrier.clone(), mission.clone(), None).await;
    assert_eq!(r.outcome.state, StateId::Done, "{:?}", r.outcome.fault);
    let captures = r.count(Device::Camera, "capture");
    // A viewpoint whose frames all drop is skipped and the mission goes on.
    carrier.sim.faults = (2..=4)
        .map(|nth| FaultSpec {
            device: Device::Camera,
            call: "capture".into(),
            nth,
            effect: FaultEffect::DropFrame,
        })
        .collect();
    let s = run(carrier, mission, None).await;
    // The clean run captures one frame fewer than the first one here.
    assert_eq!(s.count(Device::Camera, "capture"), captures + 1);
    let skipped = s.events.iter().any(
        |e| matches!(&e.what, EventKind::Note { message, .. } if message.starts_with("skipped")),
    );
    assert!(skipped);
}

#[tokio::test(start_paused = true)]
async fn mav_link_loss_in_scout_lands() {
    let (mut carrier, mission) = lab();
    let clean = run(carrier.clone(), mission.clone(), None).await;
    let scout_at = clean
        .events
        .iter()
        .find(|e| matches!(&e.what, EventKind::Transition { to, .. } if to == "Scout"))
        .map(|e| e.t_s)
        .unwrap();
    carrier.sim.tello.link_loss_after_secs = Some(scout_at + 1.0);
    let (r, tello) = run_keeping_tello(carrier, mission, None, Recorder::in_memory()).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    let fault = r.outcome.fault.as_ref().unwrap();
    assert!(fault.state_path.starts_with("Scout"), "{fault:?}");
    assert!(
        r.outcome
            .abort
            .as_ref()
            .unwrap()
            .actions
            .contains(&SafeAction::Land)
    );
    let attempted = r.events.iter().any(
        |e| matches!(&e.what, EventKind::Command { command, .. } if command == "land (abort)"),
    );
    assert!(attempted);
    // It took off, and the abort's land never reached it.
    assert!(r.tello_ran("takeoff"), "{:?}", r.tello);
    assert!(!r.tello_ran("land"), "{:?}", r.tello);
    // The landing was never confirmed: the supervisor still counts it
    // airborne.
    assert_eq!(r.outcome.custody, Custody::Airborne);
    // The drone lands by itself 15 s after the last command it heard.
    tokio::time::sleep(std::time::Duration::from_secs(20)).await;
    let s = tello.state();
    assert!(
        !s.motors_on && !s.flying && s.ground_clearance_m.abs() < 1e-9,
        "{s:?}"
    );
    tello.shutdown().await;
}

/// An abort requested in each state: the ladder's actions and the final
/// custody.
#[tokio::test(start_paused = true)]
async fn an_abort_in_every_state() {
    let cases: [(StateId, &str, Custody, &[SafeAction]); 9] = [
        (StateId::Init, "", Custody::Docked, &[SafeAction::StopArm]),
        (
            StateId::Navigate,
            "",
            Custody::Docked,
            &[SafeAction::StopArm, SafeAction::StopBase],
        ),
        (
            StateId::Reconstruct,
            "",
            Custody::Docked,
            &[SafeAction::StopArm],
        ),
        (
            StateId::PlanLaunch,
            "",
            Custody::Docked,
            &[SafeAction::StopArm],
        ),
        (
            StateId::PickUp,
            "Lift",
            Custody::Gripped,
            &[SafeAction::StopArm, SafeAction::KeepGripperClosed],
        ),
        (
            StateId::ExecuteLaunch,
            "",
            Custody::Gripped,
            &[SafeAction::StopArm, SafeAction::KeepGripperClosed],
        ),
        (
            StateId::Release,
            "Takeoff",
            Custody::Gripped,
            &[
                SafeAction::StopArm,
                SafeAction::KeepGripperClosed,
                SafeAction::Emergency,
            ],
        ),
        (
            StateId::ConfirmHover,
            "",
            Custody::Landed,
            &[SafeAction::StopArm, SafeAction::Land],
        ),
        (
            StateId::Scout,
            "",
            Custody::Landed,
            &[SafeAction::StopArm, SafeAction::Land],
        ),
    ];
    for (state, step, custody, actions) in cases {
        let (carrier, mission) = lab();
        let r = run(carrier, mission, Some((state, step))).await;
        let ctx = format!("abort in {state}/{step}: {:?}", r.outcome.fault);
        assert_eq!(r.outcome.state, StateId::Aborted, "{ctx}");
        assert_eq!(r.outcome.exit_code, 3, "{ctx}");
        let fault = r.outcome.fault.as_ref().unwrap();
        assert!(fault.state_path.starts_with(state.name()), "{ctx}");
        assert_eq!(r.outcome.abort.as_ref().unwrap().actions, actions, "{ctx}");
        assert_eq!(r.outcome.custody, custody, "{ctx}");
        // The arm's stop reached the HAL.
        assert!(r.count(Device::Arm, "stop") >= 1, "{ctx}");
        if actions.contains(&SafeAction::StopBase) {
            assert!(r.count(Device::Base, "stop") >= 1, "{ctx}");
        }
        if actions.contains(&SafeAction::Emergency) {
            assert!(r.tello_ran("emergency"), "{ctx}");
        }
        if actions.contains(&SafeAction::Land) {
            assert!(r.tello_ran("land"), "{ctx}");
        }
        if custody == Custody::Gripped {
            // Never opened around the MAV once it was gripped.
            let opens_after_grip = r
                .log
                .iter()
                .skip_while(|c| !(c.device == Device::Gripper && c.command == "close"))
                .filter(|c| c.device == Device::Gripper && c.command == "open")
                .count();
            assert_eq!(opens_after_grip, 0, "{ctx}");
        }
    }
}

#[tokio::test(start_paused = true)]
async fn return_to_dock_puts_a_gripped_mav_back() {
    let (carrier, mut mission) = lab();
    mission.release.on_abort_gripped = mavlaunch::supervisor::OnAbortGripped::ReturnToDock;
    let r = run(carrier, mission, Some((StateId::ExecuteLaunch, ""))).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    let plan = r.outcome.abort.as_ref().unwrap();
    assert_eq!(
        plan.actions,
        [
            SafeAction::StopArm,
            SafeAction::KeepGripperClosed,
            SafeAction::ReturnToDock
        ]
    );
    assert_eq!(
        r.outcome.custody,
        Custody::Docked,
        "{:?}",
        r.events.iter().rev().take(5).collect::<Vec<_>>()
    );
    assert!(!plan.holds);
    assert_eq!(r.custody_history(), ["gripped", "docked"]);
    // Opened once more, at the dock, after the grasp; never took off.
    let after_grasp: Vec<_> = r
        .log
        .iter()
        .skip_while(|c| !(c.device == Device::Gripper && c.command == "close"))
        .filter(|c| c.device == Device::Gripper)
        .map(|c| c.command.clone())
        .collect();
    assert_eq!(after_grasp, ["close", "open"]);
    assert!(!r.tello_ran("takeoff"));
}

/// A durable record that stops working partway (a failed fsync).
struct FailingSink {
    durable_left: usize,
}

impl mavlaunch::supervisor::events::EventSink for FailingSink {
    fn write(
        &mut self,
        _event: &mavlaunch::supervisor::events::Event,
        durable: bool,
    ) -> Result<(), String> {
        if !durable {
            return Ok(());
        }
        if self.durable_left == 0 {
            return Err("fsync: input/output error".into());
        }
        self.durable_left -= 1;
        Ok(())
    }
}

#[tokio::test(start_paused = true)]
async fn a_lost_durable_record_stops_the_mission_at_its_next_step() {
    let (carrier, mission) = lab();
    // The record fails after the first few durable records (Init's).
    let recorder = Recorder::in_memory().with_sink(Box::new(FailingSink { durable_left: 2 }));
    let r = run_with(carrier, mission, None, recorder).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    assert_eq!(r.outcome.exit_code, 1);
    let fault = r.outcome.fault.as_ref().unwrap();
    assert_eq!(
        fault.cause,
        mavlaunch::supervisor::AbortCause::RecordLost,
        "{fault:?}"
    );
    assert!(fault.chain.join(" ").contains("fsync"), "{fault:?}");
    // Nothing was picked up, nothing took off.
    assert_eq!(r.count(Device::Gripper, "close"), 0);
    assert!(!r.tello_ran("takeoff"));
    assert_eq!(r.outcome.custody, Custody::Docked);
}
