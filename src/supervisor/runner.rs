//! The supervisor's loop: each state under its timeout and the operator's
//! abort, one INFO line per transition, then the abort ladder when the
//! mission stops.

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
    pub hover: Option<HoverReport>,
    /// The launch pose chosen: position (m) and yaw (rad), world frame.
    pub launch_xyz_m: Option<[f64; 3]>,
    pub launch_yaw_rad: Option<f64>,
    pub predicted_dip_m: Option<f64>,
    pub video_frames: Option<u64>,
    pub video_bytes: Option<u64>,
    pub exit_code: u8,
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
        cause: format!("{:?}", fault.cause),
        action: fault.action.clone(),
        attempt: fault.attempt,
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
        tracing::info!(from = %id, to = %next.id(), duration_s = format!("{duration_s:.3}"), reason = %reason, "transition");
        ctx.record(EventKind::Transition {
            from: id.name().into(),
            to: next.id().name().into(),
            duration_s,
            reason,
        });
        stage = next;
    }
    match stage {
        Stage::Done(done) => done_outcome(ctx, done, durations_s),
        Stage::Aborted(aborted) => {
            ctx.enter_state(StateId::Aborted);
            let plan = run_ladder(ctx, &aborted.fault, &mut aborts).await;
            let exit_code = if aborted.fault.cause.is_fault() {
                EXIT_FAULT
            } else {
                EXIT_SAFE_ABORT
            };
            ctx.status.send_modify(|s| {
                s.last_fault = Some(aborted.fault.to_string());
                s.holding = plan
                    .holds
                    .then(|| "an operator's decision: the mission held after an abort".to_owned());
            });
            Outcome {
                state: StateId::Aborted,
                custody: ctx.custody,
                fault: Some(aborted.fault),
                abort: Some(plan),
                durations_s,
                hover: None,
                launch_xyz_m: None,
                launch_yaw_rad: None,
                predicted_dip_m: None,
                video_frames: None,
                video_bytes: None,
                exit_code,
            }
        }
        // The loop only ends at a terminal stage.
        other => Outcome {
            state: other.id(),
            custody: ctx.custody,
            fault: None,
            abort: None,
            durations_s,
            hover: None,
            launch_xyz_m: None,
            launch_yaw_rad: None,
            predicted_dip_m: None,
            video_frames: None,
            video_bytes: None,
            exit_code: EXIT_FAULT,
        },
    }
}

fn done_outcome(ctx: &mut Ctx, done: Done, durations_s: Vec<(StateId, f64)>) -> Outcome {
    ctx.enter_state(StateId::Done);
    let launch = done.launch.as_ref();
    let pose = launch.map(|l| l.plan.candidate.world_from_mav);
    Outcome {
        state: StateId::Done,
        custody: ctx.custody,
        fault: None,
        abort: None,
        durations_s,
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
    let motors_spinning = ctx.motors_commanded || telemetry.is_some_and(|t| t.motors_running);
    Motion {
        base_moving,
        motors_spinning,
    }
}

/// Runs the abort ladder for `fault`, escalating if a more severe abort
/// arrives meanwhile. Every action is recorded with its result; a failing
/// action does not stop the ones after it.
async fn run_ladder(
    ctx: &mut Ctx,
    fault: &Fault,
    aborts: &mut mpsc::UnboundedReceiver<String>,
) -> AbortPlan {
    let state = StateId::ALL
        .iter()
        .copied()
        .find(|s| fault.state_path.split('/').next() == Some(s.name()))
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
        severity: format!("{:?}", plan.severity),
        holds: plan.holds,
    });
    let mut queue: std::collections::VecDeque<SafeAction> = plan
        .actions
        .iter()
        .copied()
        .filter(|a| !done.contains(a))
        .collect();
    let heartbeat = ctx.heartbeat.clone();
    while let Some(action) = queue.pop_front() {
        if action == SafeAction::ReturnToDock {
            // The return is a motion: another abort stops it and holds.
            let interrupted = {
                let ret = beating(return_to_dock(ctx), &heartbeat);
                tokio::pin!(ret);
                tokio::select! {
                    r = &mut ret => Err(r),
                    Some(reason) = aborts.recv() => Ok(reason),
                }
            };
            match interrupted {
                Ok(reason) => {
                    ctx.record(EventKind::Operator {
                        request: format!("abort during the return to the dock: {reason}"),
                    });
                    let r = tokio::time::timeout(STOP_TIMEOUT, ctx.devices.arm.stop()).await;
                    record_action(ctx, "arm", "stop", r);
                    ctx.note(
                        "the return to the dock was aborted: holding the MAV",
                        json!({}),
                    );
                }
                Err(Ok(())) => {}
                Err(Err(why)) => {
                    tracing::error!("return to the dock failed: {why}; holding the MAV");
                    let r = tokio::time::timeout(STOP_TIMEOUT, ctx.devices.arm.stop()).await;
                    record_action(ctx, "arm", "stop", r);
                    ctx.note(
                        format!("return to the dock failed: {why}; holding the MAV"),
                        json!({}),
                    );
                }
            }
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
    // A MAV still in the hand (a return that failed), or one whose grasp
    // ended unknown, waits for an operator.
    if ctx.custody == Custody::Gripped || ctx.custody_uncertain {
        plan.holds = true;
    }
    plan
}

async fn act(ctx: &mut Ctx, action: SafeAction) {
    match action {
        SafeAction::StopArm => {
            let r = tokio::time::timeout(STOP_TIMEOUT, ctx.devices.arm.stop()).await;
            record_action(ctx, "arm", "stop", r);
        }
        SafeAction::StopBase => {
            let r = tokio::time::timeout(STOP_TIMEOUT, ctx.devices.base.stop()).await;
            if matches!(r, Ok(Ok(()))) {
                ctx.base_moving = false;
            }
            record_action(ctx, "base", "stop", r);
        }
        SafeAction::KeepGripperClosed => {
            ctx.note("the gripper stays closed around the MAV", json!({}));
        }
        SafeAction::Emergency => {
            let r = tokio::time::timeout(EMERGENCY_TIMEOUT, ctx.devices.mav.emergency()).await;
            if matches!(r, Ok(Ok(()))) {
                ctx.motors_commanded = false;
            }
            record_action(ctx, "mav", "emergency", r);
        }
        SafeAction::Land => {
            // A move in progress ignores `land`: hover first.
            let r = tokio::time::timeout(HOVER_TIMEOUT, ctx.devices.mav.hover()).await;
            record_action(ctx, "mav", "hover", r);
            let r = tokio::time::timeout(LAND_TIMEOUT, ctx.devices.mav.land()).await;
            let landed = matches!(r, Ok(Ok(())));
            record_action(ctx, "mav", "land", r);
            if landed {
                ctx.motors_commanded = false;
                ctx.set_custody(Custody::Landed);
            } else {
                ctx.note(
                    "the land command failed: the MAV lands by itself 15 s after its last command",
                    json!({}),
                );
            }
        }
        // Run by the ladder itself, abortable (see `run_ladder`).
        SafeAction::ReturnToDock => {}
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

/// Carries the gripped MAV back along a planned path to above its dock,
/// down into it, opens, backs out: the mission's `return_to_dock`.
async fn return_to_dock(ctx: &mut Ctx) -> Result<(), String> {
    use super::motion;
    let Some(ret) = ctx.dock_return.clone() else {
        return Err("no pick-up was planned, so no way back is known".into());
    };
    let carrier = ctx.carrier.clone();
    let mission = ctx.mission.clone();
    let unknown = motion::unknown_policy(&carrier, &mission, &ret.world_from_base);
    let attached = motion::checker_in_background(
        &carrier,
        &ret.world_from_base,
        &ret.map,
        unknown,
        &motion::closed_with_mav(&carrier),
        true,
    )
    .await
    .map_err(|e| e.to_string())?;
    let q = ctx
        .devices
        .arm
        .state()
        .await
        .map_err(|e| e.to_string())?
        .positions_rad;
    let j = ret.pick_up;
    let params = super::states::planner_params(ctx);
    let path = super::context::compute(move |cancel| {
        crate::planning::plan(&attached, &q, &[j.lift], &params, Some(cancel))
    })
    .await
    .map_err(|e| e.to_string())?
    .map_err(|e| format!("no path back above the dock: {e}"))?;
    let back = motion::to_hal(&path.trajectory).map_err(|e| e.to_string())?;
    super::states::execute(ctx, &back, "carry the MAV back above its dock")
        .await
        .map_err(|f| f.to_string())?;
    let down = motion::straight(&carrier, &[j.lift, j.grasp]).map_err(|e| e.to_string())?;
    super::states::execute(ctx, &down, "set the MAV on its dock")
        .await
        .map_err(|f| f.to_string())?;
    let r = ctx.devices.gripper.open().await;
    ctx.command("gripper", "open (at the dock)", &r);
    r.map_err(|e| e.to_string())?;
    ctx.set_custody(Custody::Docked);
    let out = motion::straight(&carrier, &[j.grasp, j.pregrasp]).map_err(|e| e.to_string())?;
    super::states::execute(ctx, &out, "back out of the dock")
        .await
        .map_err(|f| f.to_string())?;
    Ok(())
}

fn record_action(
    ctx: &mut Ctx,
    device: &str,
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
