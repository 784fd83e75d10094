//! Whole missions on the simulated carrier, on paused time: the supervisor
//! against the simulated base, arm, gripper and camera and the Tello
//! simulator reached through the real driver over loopback. Each case
//! checks the device commands actually sent, not only the final state.

use std::sync::Arc;

use mavlaunch::config::{self, Carrier, Mission};
use mavlaunch::devices::{self, CarrierDevices};
use mavlaunch::launch::REST_JOINTS;
use mavlaunch::supervisor::context::{Ctx, Status};
use mavlaunch::supervisor::events::{EventKind, Recorder};
use mavlaunch::supervisor::{Custody, Outcome, SafeAction, StateId, run_mission};
use mavlaunch_hal::mav::tello::{ExecutedCommand, TelloSimHandle};
use mavlaunch_hal::sim::{CommandRecord, FaultEffect, FaultSpec};
use mavlaunch_hal::{Device, Pose};

use super::lab_on::lab_devices;

struct Run {
    outcome: Outcome,
    /// Base, arm, gripper and camera commands, in order.
    log: Vec<CommandRecord>,
    /// Where the simulated arm stood at the end.
    arm_joints: [f64; 6],
    /// The gripper in the world when the release began, if it did.
    world_from_gripper_at_release: Option<Pose>,
    /// Where the base stood at the end.
    world_from_base: Pose,
    /// What the simulated Tello executed.
    tello: Vec<ExecutedCommand>,
    events: Vec<mavlaunch::supervisor::events::Event>,
    /// Each status the supervisor showed with the MAV's motors commanded,
    /// and the last status it showed.
    motors_shown: Vec<Status>,
    last_status: Status,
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

    /// Whether the simulated arm stands at its rest configuration.
    fn arm_at_rest(&self) -> bool {
        (0..6).all(|j| (self.arm_joints[j] - REST_JOINTS[j]).abs() < 1e-6)
    }

    fn custody_history(&self) -> Vec<String> {
        self.events
            .iter()
            .filter_map(|e| match &e.what {
                EventKind::Custody { to, .. } => Some(to.to_string()),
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
    let CarrierDevices {
        devices,
        sim,
        simulators,
    } = lab_devices(&carrier).await;
    let tello = simulators
        .tello
        .expect("the MAV's sim backend runs the Tello simulator");
    let obstacles = carrier.sim.obstacles.clone();
    let (_control_tx, control_rx) = tokio::sync::mpsc::unbounded_channel();
    // Aborts as the daemon sends an operator's: the arm's stop line first.
    let (abort_line, abort_rx) =
        mavlaunch::supervisor::AbortLine::channel(devices.arm.stop_line().into_iter().collect());
    let (ctx, mut status) = Ctx::new(
        devices,
        Arc::new(carrier),
        Arc::new(mission),
        recorder,
        control_rx,
        7,
    );
    let mut ctx = ctx.confirming_itself();
    let appearing = devices::spawn_obstacles(obstacles, sim.world(), status.clone());
    // Where the arm held the MAV when the release began.
    let at_release = {
        let (mut status, world) = (status.clone(), sim.world());
        tokio::spawn(async move {
            status
                .wait_for(|s| s.state == StateId::Release)
                .await
                .ok()
                .map(|_| world.world_from_gripper())
        })
    };
    let motors_shown = Arc::new(std::sync::Mutex::new(Vec::new()));
    let motors_watch = {
        let (mut status, shown) = (status.clone(), motors_shown.clone());
        tokio::spawn(async move {
            while status.changed().await.is_ok() {
                let s = status.borrow_and_update().clone();
                if s.motors_commanded {
                    shown.lock().unwrap().push(s);
                }
            }
        })
    };
    let aborter = abort_in.map(|(state, step)| {
        tokio::spawn(async move {
            let reached = |s: &Status| s.state == state && (step.is_empty() || s.step == step);
            if status.wait_for(reached).await.is_ok() {
                let _ = abort_line.abort(&format!("test abort in {state}"));
            }
            // Keep the channel open until the mission ends.
            let _ = status.wait_for(|s| s.state.is_terminal()).await;
        })
    });
    let outcome = run_mission(&mut ctx, abort_rx).await;
    if let Some(a) = aborter {
        a.abort();
    }
    at_release.abort();
    if let Some(task) = appearing {
        task.abort();
    }
    let world_from_gripper_at_release = at_release.await.ok().flatten();
    motors_watch.abort();
    let last_status = ctx.status.borrow().clone();
    let run = Run {
        outcome,
        world_from_gripper_at_release,
        world_from_base: sim.world().world_from_base(),
        arm_joints: sim.arm_state().borrow().positions_rad,
        log: sim.log().snapshot(),
        tello: tello.executed(),
        events: ctx.recorder.events().to_vec(),
        motors_shown: std::mem::take(&mut *motors_shown.lock().unwrap()),
        last_status,
    };
    (run, tello)
}

/// A real base stops a few centimetres off its goal. The launch is
/// planned from where the base stopped, so the MAV is released where the
/// plan says in the world; the plan stands on the lattice around the
/// mission's L0, which stays in the world where the mission put it (the
/// nominal site's), unless the mission says L0 moves with the base (then
/// on the lattice of the base as it stopped).
#[tokio::test(start_paused = true)]
async fn an_arrival_error_leaves_the_launch_correct_in_the_world() {
    for moves_with_base in [false, true] {
        let (mut carrier, mut mission) = lab();
        carrier.sim.base.arrival_error_m = 0.03;
        carrier.sim.base.arrival_yaw_error_rad = 2f64.to_radians();
        mission.launch.l0_moves_with_base = moves_with_base;
        let gripper_from_mav = carrier.mav.gripper_from_mav;
        let base_from_l0 = mission.launch.base_from_l0;
        let voxel_m = mission.launch.voxel_m;
        let goal = mavlaunch::site::nominal_world_from_base(&mission);
        let r = run(carrier, mission, None).await;
        assert_eq!(r.outcome.state, StateId::Done, "{:?}", r.outcome.fault);
        // The base did stop 3 cm and 2 degrees off its goal.
        let off = r.world_from_base.translation.vector - goal.translation.vector;
        assert!((off.norm() - 0.03).abs() < 1e-9, "{off:?}");
        let turned = (goal.rotation.inverse() * r.world_from_base.rotation).angle();
        assert!((turned - 2f64.to_radians()).abs() < 1e-9, "{turned}");
        // The MAV in the hand at the release is at the planned launch pose.
        let planned = nalgebra::Vector3::from(r.outcome.launch_xyz_m.unwrap());
        let held = (r.world_from_gripper_at_release.unwrap() * gripper_from_mav)
            .translation
            .vector;
        assert!(
            (held - planned).norm() < 1e-3,
            "released at {held:?}, planned at {planned:?}"
        );
        // The plan is on the lattice around L0 in the frame L0 hangs on.
        let frame = if moves_with_base {
            r.world_from_base
        } else {
            goal
        };
        let on = |frame: &Pose| {
            let offset = frame.inverse_transform_point(&planned.into()).coords
                - base_from_l0.translation.vector;
            offset.iter().all(|v| {
                let cells = v / voxel_m;
                (cells - cells.round()).abs() < 1e-6
            })
        };
        assert!(
            on(&frame),
            "{planned:?} off the lattice ({moves_with_base})"
        );
        // ... and not on the other one, which stands 3 cm off.
        let other = if moves_with_base {
            goal
        } else {
            r.world_from_base
        };
        assert!(!on(&other), "{planned:?} on both lattices");
    }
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
        ["unknown", "gripped", "released", "airborne", "landed"]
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

/// The status shows the MAV's motors from the takeoff command until the
/// landing, for the daemon's pause rule: first in the release, with the
/// MAV in the hand or off it, and off again at the end.
#[tokio::test(start_paused = true)]
async fn the_status_shows_the_motors_from_the_release_to_the_landing() {
    let (carrier, mission) = lab();
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Done, "{:?}", r.outcome.fault);
    let states: Vec<StateId> = r.motors_shown.iter().map(|s| s.state).collect();
    assert_eq!(states.first(), Some(&StateId::Release), "{states:?}");
    assert!(states.contains(&StateId::Scout), "{states:?}");
    for s in &r.motors_shown {
        assert!(
            matches!(
                s.custody,
                Custody::Gripped | Custody::Released | Custody::Airborne
            ),
            "{s:?}"
        );
    }
    assert!(!r.last_status.motors_commanded, "{:?}", r.last_status);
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
    // The gripper is empty and the MAV on its dock: the arm comes home and
    // the carrier is ready for the next mission.
    assert!(r.arm_at_rest(), "the arm stayed at {:?}", r.arm_joints);
    assert_eq!(r.outcome.hold, None);
}

/// An abort while the fingers close: whether they closed on the MAV is not
/// known, so custody is unknown, the gripper stays closed, the arm stays
/// where it is, and the carrier holds for a person to check the gripper.
#[tokio::test(start_paused = true)]
async fn an_abort_during_the_grasp_holds_with_custody_unknown() {
    let (carrier, mission) = lab();
    let r = run(carrier, mission, Some((StateId::PickUp, "Grasp"))).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    assert_eq!(r.outcome.custody, Custody::Unknown);
    let plan = r.outcome.abort.as_ref().unwrap();
    assert_eq!(
        plan.actions,
        [SafeAction::StopArm, SafeAction::KeepGripperClosed]
    );
    assert!(plan.holds);
    let hold = r.outcome.hold.as_deref().unwrap();
    assert!(hold.contains("unknown"), "{hold}");
    assert!(!hold.contains("docked"), "{hold}");
    // The close was journaled before it went out.
    let sent = r.events.iter().any(|e| {
        matches!(&e.what, EventKind::Command { device, command, result }
            if *device == mavlaunch_hal::Device::Gripper && command.starts_with("close") && result == "sent")
    });
    assert!(sent, "the close's 'sent' record");
    assert!(!r.arm_at_rest());
}

/// The MAV slips out of the fingers while the arm carries it: the grip
/// watch stops the arm, custody turns unknown (it fell somewhere), and the
/// carrier holds for a person; nothing opens, nothing takes off.
#[tokio::test(start_paused = true)]
async fn a_slip_while_carrying_stops_the_arm_and_holds() {
    let (mut carrier, mission) = lab();
    carrier.sim.faults.push(FaultSpec {
        device: Device::Gripper,
        call: "grip_status".into(),
        nth: 5,
        effect: FaultEffect::Slip,
    });
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    let fault = r.outcome.fault.as_ref().unwrap();
    assert_eq!(fault.cause, mavlaunch::supervisor::AbortCause::Unexpected);
    assert!(
        fault.chain.iter().any(|c| c.contains("slipped")),
        "{fault:?}"
    );
    assert_eq!(r.outcome.custody, Custody::Unknown);
    assert!(r.outcome.hold.is_some());
    assert!(r.count(Device::Arm, "stop") >= 1);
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
    // Count the arm's executes of a clean run up to the launch path.
    let clean = run(c, m, None).await;
    let executes = clean
        .events
        .iter()
        .filter_map(|e| match &e.what {
            EventKind::Command {
                device, command, ..
            } if *device == mavlaunch_hal::Device::Arm && command.starts_with("execute") => {
                Some(command)
            }
            _ => None,
        })
        .position(|c| c.contains("launch path"))
        .map(|i| i as u32 + 1)
        .unwrap();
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

/// The gripper's `nth` open times out after a second.
fn open_times_out(nth: u32) -> FaultSpec {
    FaultSpec {
        device: Device::Gripper,
        call: "open".into(),
        nth,
        effect: FaultEffect::Timeout { after_s: 1.0 },
    }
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
    carrier.sim.faults.push(open_times_out(opens));
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    let fault = r.outcome.fault.as_ref().unwrap();
    assert!(fault.state_path.starts_with("Release"), "{fault:?}");
    assert_eq!(
        fault.kind,
        Some(mavlaunch_hal::ErrorKind::Timeout),
        "{fault:?}"
    );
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

/// A device's timeout keeps its kind up to the run folder: the fault in
/// `summary.json` and the fault event in `events.jsonl` say `timeout`
/// beside the error's text.
#[tokio::test(start_paused = true)]
async fn a_device_timeout_is_a_fault_of_kind_timeout_in_the_summary() {
    let (mut carrier, mission) = lab();
    // The gripper's second open is the release's.
    carrier.sim.faults.push(open_times_out(2));
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let outcome = mavlaunch::local_run::run_local(carrier, mission, scene, &out, 1, |_, _| {})
        .await
        .unwrap();
    assert_eq!(outcome.state, StateId::Aborted);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let fault = &summary["fault"];
    assert_eq!(fault["kind"], "timeout", "{fault}");
    assert!(
        fault["state_path"].as_str().unwrap().starts_with("Release"),
        "{fault}"
    );
    assert!(
        fault["chain"][0]
            .as_str()
            .unwrap()
            .contains("gripper: timeout"),
        "{fault}"
    );
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    let faults: Vec<serde_json::Value> = events
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["kind"] == "fault")
        .collect();
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0]["error_kind"], "timeout", "{}", faults[0]);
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
        .find(|e| matches!(&e.what, EventKind::Transition { to, .. } if *to == StateId::Scout))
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
        (
            StateId::Init,
            "",
            Custody::Docked,
            &[SafeAction::StopArm, SafeAction::RetractArm],
        ),
        (
            StateId::Navigate,
            "",
            Custody::Docked,
            &[
                SafeAction::StopArm,
                SafeAction::StopBase,
                SafeAction::RetractArm,
            ],
        ),
        (
            StateId::Reconstruct,
            "MoveToView",
            Custody::Docked,
            &[SafeAction::StopArm, SafeAction::RetractArm],
        ),
        (
            StateId::PlanLaunch,
            "",
            Custody::Docked,
            &[SafeAction::StopArm, SafeAction::RetractArm],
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
            &[
                SafeAction::StopArm,
                SafeAction::Land,
                SafeAction::RetractArm,
            ],
        ),
        (
            StateId::Scout,
            "",
            Custody::Landed,
            &[
                SafeAction::StopArm,
                SafeAction::Land,
                SafeAction::RetractArm,
            ],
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
        // The arm came home whenever the gripper was empty: an abort with
        // the MAV docked leaves the carrier ready for its next mission
        // (nothing held); one with the MAV landed away holds only for the
        // MAV.
        match custody {
            Custody::Docked => assert_eq!(r.outcome.hold, None, "{ctx}"),
            Custody::Landed => {
                let hold = r.outcome.hold.as_deref().unwrap_or_default();
                assert!(hold.contains("put it back on the dock"), "{ctx}: {hold}");
            }
            _ => assert!(r.outcome.hold.is_some(), "{ctx}"),
        }
        if actions.contains(&SafeAction::RetractArm) {
            assert!(r.arm_at_rest(), "{ctx}: the arm is not at rest");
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
    mission.release.on_abort_gripped = mavlaunch::config::OnAbortGripped::ReturnToDock;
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
    assert_eq!(r.custody_history(), ["unknown", "gripped", "docked"]);
    // Docked again and home: nothing to hold for.
    assert_eq!(r.outcome.hold, None);
    assert!(r.arm_at_rest());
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
    ) -> Result<(), mavlaunch::supervisor::events::SinkError> {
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

/// A box put into the simulated world as the arm starts carrying the MAV.
fn obstacle_at(center_m: [f64; 3], size_m: [f64; 3]) -> config::SimObstacle {
    config::SimObstacle {
        scene_box: mavlaunch_hal::SceneBox {
            name: "a hand".into(),
            center_m: center_m.into(),
            size_m: size_m.into(),
            yaw_rad: 0.0,
        },
        when: config::ObstacleWhen::State {
            state: StateId::ExecuteLaunch,
            step: Some("Carry".into()),
        },
    }
}

/// Issue 23: something that enters the takeoff volume while the MAV is
/// carried there is seen by the last look; the MAV is not released into
/// it, the launch is planned again from where the arm stands, and the
/// MAV is released there instead.
#[tokio::test(start_paused = true)]
async fn an_obstacle_in_the_takeoff_volume_moves_the_launch() {
    let (carrier, mission) = lab();
    let clear = run(carrier.clone(), mission.clone(), None).await;
    assert_eq!(
        clear.outcome.state,
        StateId::Done,
        "{:?}",
        clear.outcome.fault
    );
    let looks = &clear.outcome.last_looks;
    assert_eq!(looks.len(), 1, "{looks:?}");
    assert!(
        looks[0].free && looks[0].action == "carried_on",
        "{looks:?}"
    );
    assert!(looks[0].coverage > 0.5, "{looks:?}");
    let planned = clear.outcome.launch_xyz_m.unwrap();

    // A hand under the planned launch, where the MAV would dip.
    let mut carrier = carrier;
    let below = [planned[0], planned[1], planned[2] - 0.13];
    carrier.sim.obstacles = vec![obstacle_at(below, [0.1, 0.1, 0.1])];
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Done, "{:?}", r.outcome.fault);
    let looks = &r.outcome.last_looks;
    assert_eq!(looks.len(), 2, "{looks:?}");
    assert!(!looks[0].free && looks[0].hits_in_volume > 0, "{looks:?}");
    assert_eq!(looks[0].action, "replanned");
    assert!(looks[1].free, "{looks:?}");
    let moved = r.outcome.launch_xyz_m.unwrap();
    assert_eq!(looks[0].replanned_launch_xyz_m, Some(moved));
    let apart = nalgebra::Vector3::from(moved) - nalgebra::Vector3::from(planned);
    assert!(apart.norm() >= 0.05, "{planned:?} -> {moved:?}");
    // Released where the new plan says, one takeoff only.
    let held = (r.world_from_gripper_at_release.unwrap() * Carrier::builtin().mav.gripper_from_mav)
        .translation
        .vector;
    assert!((held - nalgebra::Vector3::from(moved)).norm() < 1e-3);
    assert!(r.tello_ran("takeoff"));
}

/// Issue 23: when the last look finds the way blocked and nothing can be
/// planned around it, the MAV is never released: no takeoff, the gripper
/// stays closed, and the mission says why.
#[tokio::test(start_paused = true)]
async fn an_obstacle_that_leaves_no_launch_stops_the_release() {
    let (mut carrier, mission) = lab();
    // A box filling the launch region's lower part ahead of the arm.
    carrier.sim.obstacles = vec![obstacle_at([2.7, 0.0, 0.55], [0.8, 0.6, 0.5])];
    let r = run(carrier, mission, None).await;
    assert_eq!(r.outcome.state, StateId::Aborted);
    let fault = r.outcome.fault.as_ref().unwrap();
    assert_eq!(
        fault.cause,
        mavlaunch::supervisor::AbortCause::NoFeasibleLaunch
    );
    assert!(fault.to_string().contains("the last look"), "{fault}");
    let looks = &r.outcome.last_looks;
    assert!(!looks.is_empty());
    assert!(looks.iter().all(|l| !l.free), "{looks:?}");
    assert_eq!(looks.last().unwrap().action, "aborted");
    assert!(!r.tello_ran("takeoff"), "{:?}", r.tello);
    assert!(!r.custody_history().iter().any(|c| c == "released"));
    // No open after the grasp closed the fingers on the MAV.
    let gripper = r.commands(Device::Gripper);
    let closed = gripper.iter().position(|c| c.starts_with("close")).unwrap();
    assert!(
        !gripper[closed..].iter().any(|c| c.starts_with("open")),
        "{gripper:?}"
    );
}

/// Issue 23: a base that stops 10 cm and 5° off, at a site whose launch
/// lies at the edge of the arm's reach, leaves no launch from where it
/// stopped; the mission repositions the base, completes, and its summary
/// says so (the reason, the poses). Beyond a wall, L0 1.33 m ahead of the
/// site's goal, the search reaching 5 cm either way.
#[tokio::test(start_paused = true)]
async fn a_base_stopped_out_of_reach_repositions_and_says_so() {
    let mut mission = config::load_mission("missions/over-the-wall.toml").unwrap();
    mission.launch.base_from_l0.translation.vector.x = 1.33;
    mission.launch.search = config::SearchRegion::Box {
        half_extents_m: nalgebra::Vector3::new(0.05, 0.25, 0.15),
    };
    let scene = config::load_scene("missions/scenes/over-the-wall.toml").unwrap();
    let mut repositioned = 0;
    for seed in [2, 4] {
        let mut carrier = Carrier::builtin();
        carrier.sim.base.arrival_error_m = 0.10;
        carrier.sim.base.arrival_yaw_error_rad = 5f64.to_radians();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let outcome = mavlaunch::local_run::run_local(
            carrier,
            mission.clone(),
            scene.clone(),
            &out,
            seed,
            |_, _| {},
        )
        .await
        .unwrap();
        assert_eq!(
            outcome.state,
            StateId::Done,
            "seed {seed}: {:?}",
            outcome.fault
        );
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["outcome"], "completed");
        let list = summary["repositions"].as_array().unwrap();
        assert_eq!(list.len(), outcome.repositions.len());
        for r in list {
            assert!(
                r["reason"].as_str().unwrap().contains("no feasible launch")
                    || r["reason"].as_str().unwrap().contains("pick-up"),
                "{r}"
            );
            assert_eq!(r["goal"].as_array().unwrap().len(), 3);
            assert_eq!(r["reached"].as_array().unwrap().len(), 3);
        }
        repositioned += usize::from(!list.is_empty());
    }
    // Both seeds stop the base where nothing is feasible.
    assert_eq!(repositioned, 2, "a seed completed without a reposition");
}
