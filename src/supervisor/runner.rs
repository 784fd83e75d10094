//! The supervisor's loop: each state under its timeout and the operator's
//! abort, one INFO line per transition, then the abort ladder when the
//! mission stops.

use mavlaunch_hal::Device;
use std::future::Future;
use std::time::Duration;

use serde::Serialize;
use serde_json::json;
use tokio::sync::mpsc;
use tokio::time::Instant;
use tracing::Instrument;

use super::abort::{AbortCause, AbortPlan, Motion, SafeAction, abort_plan, escalate};
use super::context::{Ctx, Fault, Heartbeat, HoldClock};
use super::custody::Custody;
use super::events::EventKind;
use super::graph::StateId;
use super::motion::{retract_in_ladder, return_to_dock};
use super::runtime::ComputeCost;
use super::states::{Aborted, Done, HoverReport, Init, Stage};
use crate::config::Timeouts;

/// How long each ladder action may take before the next runs.
const STOP_TIMEOUT: Duration = Duration::from_secs(2);
/// How long the ladder waits for a device's answer to a question (is the
/// base moving?) before assuming the worse.
const ASK_TIMEOUT: Duration = Duration::from_millis(200);
const LAND_TIMEOUT: Duration = Duration::from_secs(25);
const HOVER_TIMEOUT: Duration = Duration::from_secs(10);
/// How often the supervisor loop beats its heartbeat.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(500);
const EMERGENCY_TIMEOUT: Duration = Duration::from_secs(12);

/// The exit statuses of a mission.
pub const EXIT_DONE: u8 = 0;
pub const EXIT_FAULT: u8 = 1;
pub const EXIT_SAFE_ABORT: u8 = 3;

/// How the mission ended.
#[derive(Debug, Serialize)]
pub struct Outcome {
    pub state: StateId,
    pub custody: Custody,
    pub fault: Option<Fault>,
    pub abort: Option<AbortPlan>,
    /// Each state's time, in the order run.
    pub durations_s: Vec<(StateId, f64)>,
    /// What each state's computations cost (CPU and wall time off the
    /// runtime), in the same order: on paused time a computation takes no
    /// clock time, so this is what it really took.
    pub compute: Vec<(StateId, ComputeCost)>,
    /// The repositions the mission made, in order.
    pub repositions: Vec<super::states::RepositionRecord>,
    /// The last looks before the release, and what came of each.
    pub last_looks: Vec<super::states::LastLookRecord>,
    pub hover: Option<HoverReport>,
    /// The launch pose chosen: position (m) and yaw (rad), world frame.
    pub launch_xyz_m: Option<[f64; 3]>,
    pub launch_yaw_rad: Option<f64>,
    pub predicted_dip_m: Option<f64>,
    pub video_frames: Option<u64>,
    pub video_bytes: Option<u64>,
    pub exit_code: u8,
    /// Why the carrier must wait for a person before its next mission, if
    /// it must: a MAV that may be in the hand, an arm that is stopped or
    /// could not come home, a MAV away from its dock.
    pub hold: Option<String>,
}

/// Why a state did not finish.
#[derive(Debug)]
pub enum Interrupt {
    Fault(Fault),
    Timeout,
    Abort(String),
}

/// The state's timeout.
pub fn timeout_for(t: &Timeouts, state: StateId) -> Duration {
    match state {
        StateId::Init => t.init,
        StateId::Navigate => t.navigate,
        StateId::Reconstruct => t.reconstruct,
        StateId::PlanLaunch => t.plan,
        StateId::Reposition => t.reposition,
        StateId::PickUp => t.pick_up,
        StateId::ExecuteLaunch => t.execute,
        StateId::Release => t.release,
        StateId::ConfirmHover => t.confirm_hover,
        StateId::Scout => t.scout,
        StateId::Done | StateId::Aborted => Duration::MAX,
    }
}

/// Runs `work` until it ends, its time (less time held at gates) runs out,
/// or an abort arrives, whichever is first. Dropping `work` cancels it:
/// devices are left commanded to stop, computations are flagged.
pub async fn guarded<T>(
    work: impl Future<Output = Result<T, Fault>>,
    timeout: Duration,
    clock: &HoldClock,
    aborts: &mut mpsc::UnboundedReceiver<String>,
    heartbeat: &Heartbeat,
) -> Result<T, Interrupt> {
    let started = Instant::now();
    tokio::pin!(work);
    heartbeat.beat();
    let mut pulse = tokio::time::interval(HEARTBEAT_PERIOD);
    // With every abort sender gone, no abort can come: the state runs on.
    let mut open = !aborts.is_closed();
    loop {
        let used = started.elapsed().saturating_sub(clock.held());
        let left = timeout.saturating_sub(used);
        tokio::select! {
            biased;
            reason = aborts.recv(), if open => match reason {
                Some(reason) => return Err(Interrupt::Abort(reason)),
                None => open = false,
            },
            r = &mut work => return r.map_err(Interrupt::Fault),
            _ = pulse.tick() => heartbeat.beat(),
            () = tokio::time::sleep(left.min(HEARTBEAT_PERIOD)) => {
                let used = started.elapsed().saturating_sub(clock.held());
                if used >= timeout {
                    return Err(Interrupt::Timeout);
                }
            }
        }
    }
}

/// The fault an interrupt stands for, recorded.
fn interrupt_fault(ctx: &mut Ctx, interrupt: Interrupt, id: StateId, timeout: Duration) -> Fault {
    let fault = match interrupt {
        Interrupt::Fault(f) => f,
        Interrupt::Timeout => ctx.fault(
            AbortCause::Timeout,
            format!("finish within {:.0} s", timeout.as_secs_f64()),
            1,
            vec![format!("{id} timed out")],
        ),
        Interrupt::Abort(reason) => {
            ctx.record(EventKind::Operator {
                request: format!("abort: {reason}"),
            });
            ctx.fault(AbortCause::Operator, "operator abort", 1, vec![reason])
        }
    };
    ctx.record(EventKind::Fault {
        cause: fault.cause,
        action: fault.action.clone(),
        attempt: fault.attempt,
        error_kind: fault.kind,
        error: fault.chain.join(": "),
    });
    fault
}

/// Holds before a state while the operator has paused the mission (the
/// arm is still between states); an abort still ends the hold.
async fn hold_while_paused(
    ctx: &mut Ctx,
    aborts: &mut mpsc::UnboundedReceiver<String>,
    heartbeat: &Heartbeat,
) -> Result<(), Interrupt> {
    if !*ctx.pause.borrow() || !ctx.may_pause() {
        return Ok(());
    }
    let holding = super::context::PAUSED.to_owned();
    tracing::info!(state = %ctx.state(), "{holding}");
    ctx.status.send_modify(|s| s.holding = Some(holding));
    ctx.record(EventKind::Note {
        message: "paused".into(),
        data: json!({}),
    });
    let mut pause = ctx.pause.clone();
    let clock = HoldClock::default();
    let resumed = async move {
        // A dropped pause sender resumes: nobody can hold the mission any more.
        let _ = pause.wait_for(|paused| !paused).await;
        Ok(())
    };
    let r = guarded(resumed, Duration::MAX, &clock, aborts, heartbeat).await;
    ctx.status.send_modify(|s| s.holding = None);
    if r.is_ok() {
        ctx.record(EventKind::Note {
            message: "resumed".into(),
            data: json!({}),
        });
    }
    r
}

/// Runs the mission from Init to Done or Aborted.
pub async fn run_mission(ctx: &mut Ctx, mut aborts: mpsc::UnboundedReceiver<String>) -> Outcome {
    let mut stage = Stage::Init(Init);
    let mut durations_s = Vec::new();
    let mut compute = Vec::new();
    loop {
        let id = stage.id();
        if id.is_terminal() {
            break;
        }
        ctx.enter_state(id);
        let span = tracing::info_span!("state", name = id.name());
        let timeout = timeout_for(&ctx.mission.timeouts, id);
        let clock = ctx.hold_clock.clone();
        clock.reset();
        let started = Instant::now();
        let heartbeat = ctx.heartbeat.clone();
        let result = match hold_while_paused(ctx, &mut aborts, &heartbeat).await {
            Err(interrupt) => Err(interrupt),
            Ok(()) => {
                guarded(
                    stage.step(ctx).instrument(span),
                    timeout,
                    &clock,
                    &mut aborts,
                    &heartbeat,
                )
                .await
            }
        };
        // A record that could not be made durable stops the mission.
        let result = match (result, ctx.recorder.sink_error().map(str::to_owned)) {
            (Ok(_), Some(e)) => Err(Interrupt::Fault(ctx.fault(
                AbortCause::RecordLost,
                "record the run",
                1,
                vec![e],
            ))),
            (r, _) => r,
        };
        let duration_s = started.elapsed().as_secs_f64();
        durations_s.push((id, duration_s));
        compute.push((id, std::mem::take(&mut ctx.compute_cost)));
        let (next, reason) = match result {
            Ok(next) => {
                let reason = match &next {
                    Stage::Aborted(a) => a.fault.to_string(),
                    _ => "done".to_owned(),
                };
                (next, reason)
            }
            Err(interrupt) => {
                // The arm stops before anything is recorded: an abort's
                // first action never waits on the journal's fsyncs.
                act(ctx, SafeAction::StopArm).await;
                ctx.arm_stopped_by_abort = true;
                let fault = interrupt_fault(ctx, interrupt, id, timeout);
                let reason = fault.to_string();
                (Stage::Aborted(Aborted { fault }), reason)
            }
        };
        tracing::info!(from = %id, to = %next.id(), duration_s = format!("{duration_s:.3}"), reason = %mavlaunch_hal::text::Escaped(&reason), "transition");
        ctx.record(EventKind::Transition {
            from: id,
            to: next.id(),
            duration_s,
            reason,
        });
        stage = next;
    }
    match stage {
        Stage::Done(done) => done_outcome(ctx, done, durations_s, compute),
        Stage::Aborted(aborted) => {
            ctx.enter_state(StateId::Aborted);
            let (plan, ladder_hold) = run_ladder(ctx, &aborted.fault, &mut aborts).await;
            let exit_code = if aborted.fault.cause.is_fault() {
                EXIT_FAULT
            } else {
                EXIT_SAFE_ABORT
            };
            let hold = hold_reason(ctx.custody, ladder_hold, StateId::Aborted);
            ctx.status.send_modify(|s| {
                s.last_fault = Some(aborted.fault.to_string());
                s.holding.clone_from(&hold);
            });
            Outcome {
                fault: Some(aborted.fault),
                abort: Some(plan),
                exit_code,
                hold,
                ..bare_outcome(ctx, StateId::Aborted, durations_s, compute)
            }
        }
        // The loop only ends at a terminal stage.
        other => Outcome {
            hold: Some("the supervisor stopped outside a terminal state".into()),
            ..bare_outcome(ctx, other.id(), durations_s, compute)
        },
    }
}

/// The outcome of a mission that ended in `state` with what the context
/// recorded and nothing else (no fault, no launch, exit [`EXIT_FAULT`]):
/// what each ending fills in.
fn bare_outcome(
    ctx: &Ctx,
    state: StateId,
    durations_s: Vec<(StateId, f64)>,
    compute: Vec<(StateId, ComputeCost)>,
) -> Outcome {
    Outcome {
        state,
        custody: ctx.custody,
        fault: None,
        abort: None,
        durations_s,
        compute,
        repositions: ctx.repositions.clone(),
        last_looks: ctx.last_looks.clone(),
        hover: None,
        launch_xyz_m: None,
        launch_yaw_rad: None,
        predicted_dip_m: None,
        video_frames: None,
        video_bytes: None,
        exit_code: EXIT_FAULT,
        hold: None,
    }
}

/// Why the carrier holds after a mission that ended in `state` with the
/// MAV in `custody`: what the ladder (or the retract) left for a person,
/// else a MAV away from its dock. Idle always means: the MAV docked, the
/// arm at rest.
pub fn hold_reason(custody: Custody, left: Option<String>, state: StateId) -> Option<String> {
    if let Some(why) = left {
        return Some(format!(
            "the mission ended in {state}, the MAV {custody}: {why}"
        ));
    }
    match custody {
        Custody::Docked => None,
        Custody::Unknown => Some(format!(
            "the mission ended in {state} with the MAV's custody unknown: check the gripper (the MAV may be between the fingers), put the MAV on its dock, then confirm"
        )),
        c => Some(format!(
            "the MAV is {c} away from its dock: put it back on the dock, then confirm"
        )),
    }
}

fn done_outcome(
    ctx: &mut Ctx,
    done: Done,
    durations_s: Vec<(StateId, f64)>,
    compute: Vec<(StateId, ComputeCost)>,
) -> Outcome {
    ctx.enter_state(StateId::Done);
    if let Some(why) = &done.hold {
        ctx.status.send_modify(|s| s.holding = Some(why.clone()));
    }
    let launch = done.launch.as_ref();
    let pose = launch.map(|l| l.plan.candidate.world_from_mav);
    Outcome {
        hover: done.hover,
        launch_xyz_m: pose.map(|p| {
            let t = p.translation.vector;
            [t.x, t.y, t.z]
        }),
        launch_yaw_rad: launch.map(|l| l.plan.candidate.yaw_rad),
        predicted_dip_m: launch.map(|l| l.setup.takeoff.dip_m),
        video_frames: done.video.map(|v| v.frames),
        video_bytes: done.video.map(|v| v.bytes),
        exit_code: EXIT_DONE,
        hold: hold_reason(ctx.custody, done.hold, StateId::Done),
        ..bare_outcome(ctx, StateId::Done, durations_s, compute)
    }
}

/// What is moving now, from the devices where they can tell.
/// A base that does not answer within [`ASK_TIMEOUT`] counts as moving
/// (stopping a still base is harmless).
async fn motion_now(ctx: &mut Ctx) -> Motion {
    let base_moving = match tokio::time::timeout(ASK_TIMEOUT, ctx.devices.base.is_moving()).await {
        Ok(Ok(moving)) => moving || ctx.base_moving,
        Ok(Err(_)) | Err(_) => true,
    };
    let telemetry = *ctx.devices.mav.telemetry().borrow();
    let motors_spinning = ctx.motors_commanded() || telemetry.is_some_and(|t| t.motors_running);
    Motion {
        base_moving,
        motors_spinning,
    }
}

/// Runs the abort ladder for `fault`, escalating if a more severe abort
/// arrives meanwhile. Every action is recorded with its result; a failing
/// action does not stop the ones after it. Returns the plan as run and
/// what it leaves for a person, if anything.
async fn run_ladder(
    ctx: &mut Ctx,
    fault: &Fault,
    aborts: &mut mpsc::UnboundedReceiver<String>,
) -> (AbortPlan, Option<String>) {
    let state = fault
        .state_path
        .split('/')
        .next()
        .and_then(StateId::named)
        .unwrap_or(StateId::Init);
    // 1. The arm first, before asking the devices anything (unless the
    // interrupt already stopped it).
    if !ctx.arm_stopped_by_abort {
        let heartbeat = ctx.heartbeat.clone();
        beating(act(ctx, SafeAction::StopArm), &heartbeat).await;
    }
    let mut done = vec![SafeAction::StopArm];
    let motion = motion_now(ctx).await;
    let policy = ctx.mission.release.on_abort_gripped;
    let mut plan = abort_plan(state, ctx.custody, motion, fault.cause, policy);
    tracing::warn!(
        "abort ({}): {}",
        fault,
        plan.actions
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(", then ")
    );
    ctx.record(EventKind::Abort {
        actions: plan.actions.iter().map(ToString::to_string).collect(),
        severity: plan.severity,
        holds: plan.holds,
    });
    let mut queue: std::collections::VecDeque<SafeAction> = plan
        .actions
        .iter()
        .copied()
        .filter(|a| !done.contains(a))
        .collect();
    let heartbeat = ctx.heartbeat.clone();
    let mut left: Option<String> = None;
    while let Some(action) = queue.pop_front() {
        if matches!(action, SafeAction::ReturnToDock | SafeAction::RetractArm) {
            // A motion: another abort stops it and holds.
            if let Some(why) = ladder_motion(ctx, action, aborts, &heartbeat).await {
                left.get_or_insert(why);
            }
            done.push(action);
            continue;
        }
        beating(act(ctx, action), &heartbeat).await;
        done.push(action);
        // A second abort: harmless unless the situation got worse.
        while let Ok(reason) = aborts.try_recv() {
            ctx.record(EventKind::Operator {
                request: format!("abort during the abort: {reason}"),
            });
            let again = abort_plan(
                state,
                ctx.custody,
                motion_now(ctx).await,
                AbortCause::Operator,
                policy,
            );
            if let Some(worse) = escalate(&plan, again, &done) {
                queue = worse.actions.iter().copied().collect();
                plan = worse;
            }
        }
    }
    // A MAV that may still be in the hand (a return that failed, a grasp
    // cut off) waits for an operator.
    if ctx.custody.in_hand() {
        plan.holds = true;
    }
    if plan.holds {
        left.get_or_insert_with(|| match fault.cause {
            AbortCause::DeviceFault { arm_stopped: true } => "the arm's safety system stopped it: clear the cause and the stop, check the carrier, then confirm".to_owned(),
            _ if ctx.custody.in_hand() => "the gripper stays closed on the MAV: take it out of the hand and put it on its dock, then confirm".to_owned(),
            _ => "an operator's decision is needed before anything moves".to_owned(),
        });
    }
    if left.is_some() {
        plan.holds = true;
    }
    (plan, left)
}

/// A ladder action that moves the arm (the return to the dock, the
/// retract), which a further abort interrupts: the arm stops and the
/// ladder holds. What it leaves for a person, if anything.
async fn ladder_motion(
    ctx: &mut Ctx,
    action: SafeAction,
    aborts: &mut mpsc::UnboundedReceiver<String>,
    heartbeat: &Heartbeat,
) -> Option<String> {
    let interrupted = {
        let work = async {
            match action {
                SafeAction::ReturnToDock => return_to_dock(ctx).await.err().map(|e| e.to_string()),
                _ => retract_in_ladder(ctx).await,
            }
        };
        let work = beating(work, heartbeat);
        tokio::pin!(work);
        tokio::select! {
            r = &mut work => Err(r),
            Some(reason) = aborts.recv() => Ok(reason),
        }
    };
    let what = action.to_string();
    match interrupted {
        Ok(reason) => {
            ctx.record(EventKind::Operator {
                request: format!("abort during the ladder's {what}: {reason}"),
            });
            let r = tokio::time::timeout(STOP_TIMEOUT, ctx.devices.arm.stop()).await;
            record_action(ctx, Device::Arm, "stop", r);
            let why = format!("the ladder's {what} was aborted: the arm stopped where it was");
            ctx.note(why.clone(), json!({}));
            Some(why)
        }
        Err(None) => None,
        Err(Some(why)) => {
            tracing::error!("abort ladder: {what}: {why}");
            let r = tokio::time::timeout(STOP_TIMEOUT, ctx.devices.arm.stop()).await;
            record_action(ctx, Device::Arm, "stop", r);
            ctx.note(format!("{what} failed: {why}"), json!({}));
            Some(format!("{what} failed: {why}"))
        }
    }
}

async fn act(ctx: &mut Ctx, action: SafeAction) {
    match action {
        SafeAction::StopArm => {
            let r = tokio::time::timeout(STOP_TIMEOUT, ctx.devices.arm.stop()).await;
            record_action(ctx, Device::Arm, "stop", r);
        }
        SafeAction::StopBase => {
            let r = tokio::time::timeout(STOP_TIMEOUT, ctx.devices.base.stop()).await;
            if matches!(r, Ok(Ok(()))) {
                ctx.base_moving = false;
            }
            record_action(ctx, Device::Base, "stop", r);
        }
        SafeAction::KeepGripperClosed => {
            ctx.note("the gripper stays closed around the MAV", json!({}));
        }
        SafeAction::Emergency => {
            let r = tokio::time::timeout(EMERGENCY_TIMEOUT, ctx.devices.mav.emergency()).await;
            if matches!(r, Ok(Ok(()))) {
                ctx.set_motors_commanded(false);
            }
            record_action(ctx, Device::Mav, "emergency", r);
        }
        SafeAction::Land => {
            // A move in progress ignores `land`: hover first.
            let r = tokio::time::timeout(HOVER_TIMEOUT, ctx.devices.mav.hover()).await;
            record_action(ctx, Device::Mav, "hover", r);
            let r = tokio::time::timeout(LAND_TIMEOUT, ctx.devices.mav.land()).await;
            let landed = matches!(r, Ok(Ok(())));
            record_action(ctx, Device::Mav, "land", r);
            if landed {
                ctx.set_motors_commanded(false);
                ctx.set_custody(Custody::Landed);
            } else {
                ctx.note(
                    "the land command failed: the MAV lands by itself 15 s after its last command",
                    json!({}),
                );
            }
        }
        // Run by the ladder itself, abortable (see `ladder_motion`).
        SafeAction::ReturnToDock | SafeAction::RetractArm => {}
    }
}

/// Runs `work` while beating the heartbeat, so a long ladder action (a
/// landing, a return to the dock) does not look like a wedged loop.
async fn beating<T>(work: impl Future<Output = T>, heartbeat: &Heartbeat) -> T {
    tokio::pin!(work);
    let mut pulse = tokio::time::interval(HEARTBEAT_PERIOD);
    loop {
        tokio::select! {
            r = &mut work => return r,
            _ = pulse.tick() => heartbeat.beat(),
        }
    }
}

fn record_action(
    ctx: &mut Ctx,
    device: Device,
    command: &str,
    r: Result<Result<(), mavlaunch_hal::Error>, tokio::time::error::Elapsed>,
) {
    let r = match r {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(_) => Err("no answer in time".to_owned()),
    };
    if let Err(e) = &r {
        tracing::error!("abort: {device} {command}: {e}");
    }
    ctx.command(device, format!("{command} (abort)"), &r);
}
