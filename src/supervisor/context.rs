//! What every state works with: the devices, the carrier and mission, the
//! MAV's custody, the event record, the operator's channel, the status
//! others watch, where products go, and what the abort ladder needs to
//! move the arm safely. Device commands go through [`Ctx::call`], which
//! records each and turns its error into a fault once.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;

use mavlaunch_hal::Device;
use mavlaunch_hal::device::{Devices, Progress};
use serde::Serialize;
use serde_json::json;
use tokio::sync::{mpsc, watch};

use super::abort::AbortCause;
use super::custody::Custody;
use super::events::{EventKind, Recorder, SENT};
use super::fault::device_fault_at;
pub use super::fault::{Fault, error_chain, error_kind};
use super::graph::StateId;
use super::motion::PickUpJoints;
use super::products::{Discard, ProductSink};
pub use super::runtime::{
    CancelOnDrop, Heartbeat, HoldClock, compute, lower_current_thread_priority,
};
use crate::config::{Carrier, Mission};
use crate::map::OccupancyMap;
use crate::site::Site;

/// A device command's future, as the device traits return them.
pub type DeviceFuture<'a, T> = Pin<Box<dyn Future<Output = mavlaunch_hal::Result<T>> + Send + 'a>>;

/// An operator's request other than abort (aborts have their own channel
/// so that they overtake anything queued).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Control {
    /// Go on past the gate the supervisor holds at.
    Confirm,
}

/// What the supervisor shows: state, step, custody, what it waits for.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    pub state: StateId,
    pub step: String,
    pub custody: Custody,
    /// The gate or decision it holds for, if any.
    pub holding: Option<String>,
    /// Progress of the current step in [0, 1], when it has one.
    pub progress: Option<f64>,
    pub last_fault: Option<String>,
    /// The MAV's motors were commanded on and not seen stopped: what
    /// [`pause_allowed`] asks besides the state and the custody.
    pub motors_commanded: bool,
}

/// The one rule for when an operator's pause may hold a mission, asked by
/// the supervisor ([`Ctx::may_pause`]) and by the daemon before it accepts
/// a pause: not once the launch is committed. That is while the MAV's
/// motors are commanded, while its custody is anything but on its dock or
/// in the gripper (released, airborne, landed somewhere, or not known),
/// and in the states of the launch itself (release, the hover check and
/// the scout flight), where waiting would leave a spinning drone in the
/// hand or a flying one without its keep-alive.
#[must_use]
pub fn pause_allowed(state: StateId, custody: Custody, motors_commanded: bool) -> bool {
    !motors_commanded
        && matches!(custody, Custody::Docked | Custody::Gripped)
        && !matches!(
            state,
            StateId::Release | StateId::ConfirmHover | StateId::Scout
        )
}

/// [`Ctx::set_custody`] on the context's fields, for a state that holds a
/// device's future meanwhile.
pub fn set_custody_fields(
    custody: &mut Custody,
    recorder: &mut Recorder,
    status: &watch::Sender<Status>,
    path: &str,
    next: Custody,
) {
    let from = *custody;
    if from == next {
        return;
    }
    if !from.may_become(next) {
        tracing::warn!("custody {from} -> {next} is not a flowchart transition");
    }
    tracing::info!(state = %path, "custody {from} -> {next}");
    *custody = next;
    recorder.record(path, EventKind::Custody { from, to: next });
    status.send_modify(|s| s.custody = next);
}

/// Records a device command's future: a gripper command before it goes
/// out too (durably), then its result.
async fn recorded<T>(
    recorder: &mut Recorder,
    path: &str,
    device: Device,
    what: &str,
    command: DeviceFuture<'_, T>,
) -> mavlaunch_hal::Result<T> {
    if device == Device::Gripper {
        recorder.record(
            path,
            EventKind::Command {
                device,
                command: what.to_owned(),
                result: SENT.to_owned(),
            },
        );
    }
    let r = command.await;
    let result = match &r {
        Ok(_) => "ok".to_owned(),
        Err(e) => format!("error: {e}"),
    };
    recorder.record(
        path,
        EventKind::Command {
            device,
            command: what.to_owned(),
            result,
        },
    );
    r
}

/// What the abort ladder needs to move the arm safely once the state that
/// knew it is gone: the site as the base reached it, the latest map (a
/// partial one while mapping), and the pick-up's configurations. States
/// fill it in as they learn each.
#[derive(Debug, Clone, Default)]
pub struct Recovery {
    pub site: Option<Site>,
    pub map: Option<Arc<OccupancyMap>>,
    pub pick_up: Option<PickUpJoints>,
}

/// How a status's `holding` begins while a gate waits for `confirm`.
pub const WAITING_FOR_CONFIRM: &str = "waiting for the operator to confirm";
/// What the status shows while an operator's pause holds the mission.
pub const PAUSED: &str = "paused by the operator: `resume` goes on";

/// The supervisor's working set.
pub struct Ctx {
    pub devices: Devices,
    pub carrier: Arc<Carrier>,
    pub mission: Arc<Mission>,
    pub custody: Custody,
    pub recorder: Recorder,
    pub control: mpsc::UnboundedReceiver<Control>,
    pub status: watch::Sender<Status>,
    pub hold_clock: Arc<HoldClock>,
    /// Operator gates pass on their own (a simulated carrier run without
    /// an operator); each pass is recorded.
    pub auto_confirm: bool,
    /// Where the mission's products go.
    pub products: Box<dyn ProductSink>,
    /// The base was commanded and has not been seen to stop.
    pub base_moving: bool,
    /// The MAV's motors were commanded on (takeoff) and not seen stopped;
    /// shown in the status ([`Ctx::set_motors_commanded`]).
    motors_commanded: bool,
    /// The interrupt that ended the last state already stopped the arm
    /// (the ladder does not stop it twice).
    pub arm_stopped_by_abort: bool,
    /// How far apart the fingers closed on the MAV, metres (once grasped).
    pub grasp_width_m: Option<f64>,
    pub seed: u64,
    /// What the abort ladder needs to move the arm.
    pub recovery: Recovery,
    /// True while the operator holds the mission (between states).
    pub pause: watch::Receiver<bool>,
    pub heartbeat: Arc<Heartbeat>,
    /// The run's recording (`run.mcap`); off unless the run has one.
    pub tape: crate::supervisor::tape::Tape,
    /// What the current state's computations cost so far (the runner takes
    /// it at each transition).
    pub compute_cost: super::runtime::ComputeCost,
    /// The repositions made so far (the mission allows
    /// `navigate.reposition_attempts`).
    pub repositions: Vec<super::states::RepositionRecord>,
    /// The last looks before the release, in order.
    pub last_looks: Vec<super::states::LastLookRecord>,
    state: StateId,
    step: String,
}

impl Ctx {
    /// A mission's context: its gates wait for an operator and its
    /// products are discarded unless told otherwise
    /// ([`Ctx::confirming_itself`], [`Ctx::with_products`]).
    pub fn new(
        devices: Devices,
        carrier: Arc<Carrier>,
        mission: Arc<Mission>,
        recorder: Recorder,
        control: mpsc::UnboundedReceiver<Control>,
        seed: u64,
    ) -> (Self, watch::Receiver<Status>) {
        let status = Status {
            state: StateId::Init,
            step: String::new(),
            custody: Custody::Docked,
            holding: None,
            progress: None,
            last_fault: None,
            motors_commanded: false,
        };
        let (status, status_rx) = watch::channel(status);
        let ctx = Self {
            devices,
            carrier,
            mission,
            custody: Custody::Docked,
            recorder,
            control,
            status,
            hold_clock: Arc::new(HoldClock::default()),
            auto_confirm: false,
            products: Box::new(Discard),
            base_moving: false,
            motors_commanded: false,
            arm_stopped_by_abort: false,
            grasp_width_m: None,
            seed,
            recovery: Recovery::default(),
            pause: watch::channel(false).1,
            heartbeat: Arc::new(Heartbeat::default()),
            tape: crate::supervisor::tape::Tape::off(),
            compute_cost: Default::default(),
            repositions: Vec::new(),
            last_looks: Vec::new(),
            state: StateId::Init,
            step: String::new(),
        };
        (ctx, status_rx)
    }

    /// Gates pass on their own, each pass recorded (a simulated carrier
    /// run without an operator).
    pub fn confirming_itself(mut self) -> Self {
        self.auto_confirm = true;
        self
    }

    /// The run is recorded on `tape`: the carrier first, then the MAV's
    /// telemetry as it comes (from a task of the tape's own).
    pub fn with_tape(mut self, tape: crate::supervisor::tape::Tape) -> Self {
        if tape.is_on() {
            // False once the recording ended, which its own report says:
            // the run goes on without it.
            let _ = tape.send(crate::supervisor::tape::Sample::Setup {
                carrier: self.carrier.clone(),
                mission: self.mission.name.clone(),
            });
            tape.follow_telemetry(self.devices.mav.telemetry());
        }
        self.tape = tape;
        self
    }

    /// Products go to `products`.
    pub fn with_products(mut self, products: Box<dyn ProductSink>) -> Self {
        self.products = products;
        self
    }

    pub fn state(&self) -> StateId {
        self.state
    }

    /// The step within the current state (empty before its first).
    pub fn step(&self) -> &str {
        &self.step
    }

    /// `State/Step`.
    pub fn state_path(&self) -> String {
        if self.step.is_empty() {
            self.state.name().to_owned()
        } else {
            format!("{}/{}", self.state.name(), self.step)
        }
    }

    pub(super) fn enter_state(&mut self, state: StateId) {
        self.state = state;
        self.step.clear();
        self.status.send_modify(|s| {
            s.state = state;
            s.step.clear();
            s.progress = None;
            s.holding = None;
        });
    }

    /// Enters a step of the current state. A step is where the next
    /// physical action starts, so it is where a lost durable record stops
    /// the mission (what follows could not be recorded) and where an
    /// operator's pause holds: between two motions, the arm stopped.
    pub async fn enter_step(&mut self, step: &str) -> Result<(), Fault> {
        step.clone_into(&mut self.step);
        tracing::debug!(state = %self.state, step, "step");
        self.status.send_modify(|s| {
            step.clone_into(&mut s.step);
            s.progress = None;
        });
        self.record(EventKind::Step {
            step: step.to_owned(),
        });
        if let Some(e) = self.recorder.sink_error() {
            let e = e.to_owned();
            return Err(self.fault(AbortCause::RecordLost, "record the run", 1, vec![e]));
        }
        self.hold_if_paused().await;
        Ok(())
    }

    /// Whether the MAV's motors were commanded on and not seen stopped.
    pub fn motors_commanded(&self) -> bool {
        self.motors_commanded
    }

    /// The MAV's motors commanded on (the takeoff) or seen stopped (a
    /// landing, an emergency stop), in the status the daemon's pause rule
    /// reads as well.
    pub fn set_motors_commanded(&mut self, on: bool) {
        self.motors_commanded = on;
        self.status.send_if_modified(|s| {
            let changed = s.motors_commanded != on;
            s.motors_commanded = on;
            changed
        });
    }

    /// Whether a pause may hold the mission here: [`pause_allowed`] for
    /// this state, custody and the MAV's motors.
    pub fn may_pause(&self) -> bool {
        pause_allowed(self.state, self.custody, self.motors_commanded)
    }

    /// Holds while the operator has paused the mission and a pause may
    /// hold here ([`Ctx::may_pause`]). The held time does not count against
    /// the state's timeout; an abort ends the hold (the state's guard
    /// drops it).
    pub async fn hold_if_paused(&mut self) {
        if !*self.pause.borrow() || !self.may_pause() {
            return;
        }
        tracing::info!(state = %self.state_path(), "{PAUSED}");
        self.status
            .send_modify(|s| s.holding = Some(PAUSED.to_owned()));
        self.record(EventKind::Note {
            message: "paused".into(),
            data: json!({ "at": self.state_path() }),
        });
        self.hold_clock.start_hold();
        let mut pause = self.pause.clone();
        // A dropped pause sender resumes: nobody can hold the mission any more.
        let _ = pause.wait_for(|paused| !paused).await;
        self.hold_clock.end_hold();
        self.status.send_modify(|s| s.holding = None);
        self.record(EventKind::Note {
            message: "resumed".into(),
            data: json!({ "at": self.state_path() }),
        });
    }

    /// A progress sink whose reports show in the status.
    pub fn progress(&self) -> (Progress, tokio::task::JoinHandle<()>) {
        self.progress_along(None)
    }

    /// [`Ctx::progress`] for the arm along `trajectory`: the recording
    /// follows the arm's joints as its reports come.
    pub fn progress_along(
        &self,
        trajectory: Option<&mavlaunch_hal::device::JointTrajectory>,
    ) -> (Progress, tokio::task::JoinHandle<()>) {
        let (progress, mut rx) = Progress::channel();
        if let Some(trajectory) = trajectory {
            self.tape.follow_motion(trajectory, rx.clone());
        }
        let (status, tape) = (self.status.clone(), self.tape.clone());
        let forward = tokio::spawn(async move {
            while rx.changed().await.is_ok() {
                let p = *rx.borrow_and_update();
                status.send_modify(|s| s.progress = Some(p));
                tape.progress(p);
            }
        });
        (progress, forward)
    }

    pub fn record(&mut self, what: EventKind) {
        let path = self.state_path();
        self.recorder.record(&path, what);
    }

    pub fn note(&mut self, message: impl Into<String>, data: serde_json::Value) {
        let message = message.into();
        tracing::info!(state = %self.state_path(), "{message}");
        self.record(EventKind::Note { message, data });
    }

    /// Runs one device command: records it and its result (a gripper
    /// command also before it goes out, durably: what the fingers did
    /// decides custody) and turns a device error into a fault, once.
    ///
    /// `command` gets the devices for as long as the context is lent, so
    /// its future may borrow what outlives the call (`|d|
    /// d.arm.execute(&trajectory, &progress)`).
    pub async fn call<'a, T>(
        &'a mut self,
        device: Device,
        what: impl Into<String>,
        command: impl FnOnce(&'a mut Devices) -> DeviceFuture<'a, T>,
    ) -> Result<T, Fault> {
        self.call_attempt(device, what, 1, command).await
    }

    /// [`Ctx::call`] for the `attempt`th try of a command.
    pub async fn call_attempt<'a, T>(
        &'a mut self,
        device: Device,
        what: impl Into<String>,
        attempt: u32,
        command: impl FnOnce(&'a mut Devices) -> DeviceFuture<'a, T>,
    ) -> Result<T, Fault> {
        let what = what.into();
        let path = self.state_path();
        let r = recorded(
            &mut self.recorder,
            &path,
            device,
            &what,
            command(&mut self.devices),
        )
        .await;
        r.map_err(|e| device_fault_at(path, what, attempt, &e))
    }

    /// [`Ctx::call`] whose error the state handles itself: recorded, not
    /// turned into a fault.
    pub async fn ask<'a, T>(
        &'a mut self,
        device: Device,
        what: &str,
        command: impl FnOnce(&'a mut Devices) -> DeviceFuture<'a, T>,
    ) -> mavlaunch_hal::Result<T> {
        let path = self.state_path();
        recorded(
            &mut self.recorder,
            &path,
            device,
            what,
            command(&mut self.devices),
        )
        .await
    }

    /// Runs `work` off the runtime ([`compute`]); a computation that
    /// panicked is an internal fault.
    pub async fn compute<T, F>(&mut self, what: &str, work: F) -> Result<T, Fault>
    where
        T: Send + 'static,
        F: FnOnce(&std::sync::atomic::AtomicBool) -> T + Send + 'static,
    {
        match compute(work).await {
            Ok((value, cost)) => {
                tracing::debug!(
                    what,
                    cpu_ms = cost.cpu_s * 1e3,
                    wall_ms = cost.wall_s * 1e3,
                    "computed"
                );
                self.compute_cost += cost;
                Ok(value)
            }
            Err(e) => Err(self.fail(AbortCause::Internal, what, e.to_string())),
        }
    }

    /// A fault of `cause` at the current state path, with one message.
    pub fn fail(&self, cause: AbortCause, action: &str, message: impl Into<String>) -> Fault {
        self.fault(cause, action, 1, vec![message.into()])
    }

    /// Records a device command and its result.
    pub fn command<T, E: std::fmt::Display>(
        &mut self,
        device: Device,
        command: impl Into<String>,
        result: &Result<T, E>,
    ) {
        let result = match result {
            Ok(_) => "ok".to_owned(),
            Err(e) => format!("error: {e}"),
        };
        self.record(EventKind::Command {
            device,
            command: command.into(),
            result,
        });
    }

    /// Records a custody change (illegal ones are recorded too, loudly:
    /// custody follows what physically happened).
    pub fn set_custody(&mut self, next: Custody) {
        let path = self.state_path();
        set_custody_fields(
            &mut self.custody,
            &mut self.recorder,
            &self.status,
            &path,
            next,
        );
    }

    /// A fault at the current state path.
    pub fn fault(
        &self,
        cause: AbortCause,
        action: impl Into<String>,
        attempt: u32,
        chain: Vec<String>,
    ) -> Fault {
        Fault {
            cause,
            state_path: self.state_path(),
            action: action.into(),
            attempt,
            kind: None,
            chain,
        }
    }

    /// A fault of `cause` at the current state path for the error `e`: its
    /// chain, and the kind of the device error in it, if one is.
    pub fn error_fault(
        &self,
        cause: AbortCause,
        action: impl Into<String>,
        e: &(dyn std::error::Error + 'static),
    ) -> Fault {
        Fault {
            kind: error_kind(e),
            ..self.fault(cause, action, 1, error_chain(e))
        }
    }

    /// A device error as a fault at the current state path.
    pub fn device_fault(
        &self,
        action: impl Into<String>,
        attempt: u32,
        e: &mavlaunch_hal::Error,
    ) -> Fault {
        device_fault_at(self.state_path(), action.into(), attempt, e)
    }

    /// Holds until the operator confirms `what` (or passes at once, recorded,
    /// when gates confirm themselves). Time held does not count against the
    /// state's timeout.
    pub async fn gate(&mut self, what: &str) -> Result<(), Fault> {
        if self.auto_confirm {
            tracing::warn!("gate `{what}` confirmed without an operator (simulated carrier)");
            self.record(EventKind::Operator {
                request: format!("confirm {what} (automatic: simulated carrier)"),
            });
            return Ok(());
        }
        // A confirmation sent before this gate was reached is not for it.
        while let Ok(stale) = self.control.try_recv() {
            tracing::warn!("discarded {stale:?}: sent before the gate `{what}` was reached");
        }
        let holding = format!("{WAITING_FOR_CONFIRM} {what}");
        tracing::info!(state = %self.state_path(), "{holding}");
        self.status
            .send_modify(|s| s.holding = Some(holding.clone()));
        self.hold_clock.start_hold();
        let got = self.control.recv().await;
        self.hold_clock.end_hold();
        self.status.send_modify(|s| s.holding = None);
        match got {
            Some(Control::Confirm) => {
                self.record(EventKind::Operator {
                    request: format!("confirm {what}"),
                });
                Ok(())
            }
            None => Err(self.fault(
                AbortCause::Operator,
                format!("confirm {what}"),
                1,
                vec!["the operator channel closed".into()],
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pause_holds_before_the_launch_with_the_mav_docked_or_gripped() {
        for state in [StateId::Navigate, StateId::PickUp, StateId::ExecuteLaunch] {
            assert!(pause_allowed(state, Custody::Docked, false), "{state:?}");
            assert!(pause_allowed(state, Custody::Gripped, false), "{state:?}");
        }
    }

    /// The supervisor's old rule allowed these; the daemon's refused them.
    #[test]
    fn no_pause_in_the_launch_states_even_with_the_mav_in_the_gripper() {
        for state in [StateId::Release, StateId::ConfirmHover, StateId::Scout] {
            assert!(!pause_allowed(state, Custody::Gripped, false), "{state:?}");
            assert!(!pause_allowed(state, Custody::Docked, false), "{state:?}");
        }
    }

    /// The daemon's old rule allowed these; the supervisor's refused them.
    #[test]
    fn no_pause_with_the_mav_landed_or_its_custody_unknown() {
        for custody in [Custody::Landed, Custody::Unknown] {
            assert!(!pause_allowed(StateId::PickUp, custody, false), "{custody}");
        }
    }

    /// Only the supervisor knows the motors; it refuses whatever the state.
    #[test]
    fn no_pause_once_the_motors_are_commanded() {
        assert!(!pause_allowed(
            StateId::ExecuteLaunch,
            Custody::Gripped,
            true
        ));
        assert!(!pause_allowed(StateId::PickUp, Custody::Docked, true));
    }

    #[test]
    fn no_pause_with_the_mav_released_or_flying() {
        for custody in [Custody::Released, Custody::Airborne] {
            assert!(
                !pause_allowed(StateId::Navigate, custody, false),
                "{custody}"
            );
        }
    }
}
