//! What every state works with: the devices, the carrier and mission, the
//! MAV's custody, the event record, the operator's channel and the status
//! others watch.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mavlaunch_hal::device::{Arm, DepthCamera, Gripper, Mav, MobileBase, Progress};
use serde::Serialize;
use serde_json::json;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use super::abort::AbortCause;
use super::custody::Custody;
use super::events::{EventKind, Recorder};
use super::graph::StateId;
use crate::config::{Carrier, Mission};

/// The carrier's devices, behind their traits.
pub struct Devices {
    pub base: Box<dyn MobileBase>,
    pub arm: Box<dyn Arm>,
    pub gripper: Box<dyn Gripper>,
    pub camera: Box<dyn DepthCamera>,
    pub mav: Box<dyn Mav>,
}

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
}

/// A fault with its provenance: where, doing what, which attempt, and the
/// error chain.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fault {
    pub cause: AbortCause,
    pub state_path: String,
    pub action: String,
    pub attempt: u32,
    pub chain: Vec<String>,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.state_path, self.action)?;
        if self.attempt > 1 {
            write!(f, " (attempt {})", self.attempt)?;
        }
        for c in &self.chain {
            write!(f, ": {c}")?;
        }
        Ok(())
    }
}

/// The error chain of `e`, outermost first.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> Vec<String> {
    let mut chain = vec![e.to_string()];
    let mut source = e.source();
    while let Some(s) = source {
        chain.push(s.to_string());
        source = s.source();
    }
    chain
}

/// Time a state spends holding at an operator gate, which its timeout does
/// not count.
#[derive(Debug, Default)]
pub struct HoldClock {
    inner: Mutex<(Duration, Option<Instant>)>,
}

impl HoldClock {
    pub fn start_hold(&self) {
        if let Ok(mut g) = self.inner.lock() {
            g.1.get_or_insert_with(Instant::now);
        }
    }

    pub fn end_hold(&self) {
        if let Ok(mut g) = self.inner.lock()
            && let Some(since) = g.1.take()
        {
            g.0 += since.elapsed();
        }
    }

    /// Time held so far (including a hold in progress); resets nothing.
    pub fn held(&self) -> Duration {
        self.inner.lock().map_or(Duration::ZERO, |g| {
            g.0 + g.1.map_or(Duration::ZERO, |s| s.elapsed())
        })
    }

    pub fn reset(&self) {
        if let Ok(mut g) = self.inner.lock() {
            *g = (Duration::ZERO, None);
        }
    }
}

/// The supervisor loop's pulse: beaten while it runs, read by the daemon's
/// watchdog, so a wedged loop stops the pings and gets restarted.
#[derive(Debug)]
pub struct Heartbeat {
    start: std::time::Instant,
    last_ms: std::sync::atomic::AtomicU64,
}

impl Default for Heartbeat {
    fn default() -> Self {
        Self {
            start: std::time::Instant::now(),
            last_ms: std::sync::atomic::AtomicU64::new(0),
        }
    }
}

impl Heartbeat {
    pub fn beat(&self) {
        let ms = self.start.elapsed().as_millis() as u64;
        self.last_ms.store(ms, Ordering::Relaxed);
    }

    /// Time since the last beat (wall clock).
    pub fn age(&self) -> Duration {
        let now = self.start.elapsed().as_millis() as u64;
        Duration::from_millis(now.saturating_sub(self.last_ms.load(Ordering::Relaxed)))
    }
}

/// Sets a flag when dropped: heavy computations on blocking threads poll
/// it, so an abort (which drops the state's future) cancels them.
pub struct CancelOnDrop(pub Arc<AtomicBool>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Lowers the calling thread to the lowest time-sharing priority (nice 19
/// on Linux), so that the supervisor's threads preempt it at once. A
/// failure is logged: the work still runs, only less politely.
pub fn lower_current_thread_priority() {
    if let Err(e) =
        thread_priority::set_current_thread_priority(thread_priority::ThreadPriority::Min)
    {
        tracing::debug!("cannot lower a computation thread's priority: {e:?}");
    }
}

/// Runs `work` on a blocking thread with a cancellation flag; dropping the
/// returned future raises the flag. The supervisor never blocks on it: an
/// abort drops the future and acts at once. The work runs at the lowest
/// priority on a thread of its own (a pooled thread's priority would stay
/// lowered for whatever runs on it next).
pub async fn compute<T, F>(work: F) -> Result<T, tokio::task::JoinError>
where
    T: Send + 'static,
    F: FnOnce(&AtomicBool) -> T + Send + 'static,
{
    let flag = Arc::new(AtomicBool::new(false));
    let _cancel = CancelOnDrop(flag.clone());
    tokio::task::spawn_blocking(move || {
        std::thread::scope(|scope| {
            let worker = scope.spawn(|| {
                lower_current_thread_priority();
                work(&flag)
            });
            match worker.join() {
                Ok(value) => value,
                // The work panicked: carry the panic to the awaiting task,
                // which sees it as a JoinError.
                Err(panic) => std::panic::resume_unwind(panic),
            }
        })
    })
    .await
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
    recorder.record(
        path,
        EventKind::Custody {
            from: from.name().to_owned(),
            to: next.name().to_owned(),
        },
    );
    status.send_modify(|s| s.custody = next);
}

/// What returning a gripped MAV to its dock needs: the map the pick-up was
/// planned in and its joint configurations.
#[derive(Debug, Clone)]
pub struct DockReturn {
    pub world_from_base: mavlaunch_hal::Pose,
    pub map: crate::map::OccupancyMap,
    pub pick_up: super::motion::PickUpJoints,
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
    /// Where the run's files go, if anywhere.
    pub out_dir: Option<std::path::PathBuf>,
    /// The base was commanded and has not been seen to stop.
    pub base_moving: bool,
    /// The MAV's motors were commanded on (takeoff) and not seen stopped.
    pub motors_commanded: bool,
    /// The interrupt that ended the last state already stopped the arm
    /// (the ladder does not stop it twice).
    pub arm_stopped_by_abort: bool,
    /// How far apart the fingers closed on the MAV, metres (once grasped).
    pub grasp_width_m: Option<f64>,
    pub seed: u64,
    /// Set once the pick-up is planned: how to put a gripped MAV back.
    pub dock_return: Option<DockReturn>,
    /// True while the operator holds the mission (between states).
    pub pause: watch::Receiver<bool>,
    /// A grasp ended without a known outcome (an error or a cancelled
    /// close): the MAV may be between the fingers, so an abort holds.
    pub custody_uncertain: bool,
    pub heartbeat: Arc<Heartbeat>,
    state: StateId,
    step: String,
}

impl Ctx {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        devices: Devices,
        carrier: Arc<Carrier>,
        mission: Arc<Mission>,
        recorder: Recorder,
        control: mpsc::UnboundedReceiver<Control>,
        auto_confirm: bool,
        out_dir: Option<std::path::PathBuf>,
        seed: u64,
    ) -> (Self, watch::Receiver<Status>) {
        let status = Status {
            state: StateId::Init,
            step: String::new(),
            custody: Custody::Docked,
            holding: None,
            progress: None,
            last_fault: None,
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
            auto_confirm,
            out_dir,
            base_moving: false,
            motors_commanded: false,
            arm_stopped_by_abort: false,
            grasp_width_m: None,
            seed,
            dock_return: None,
            pause: watch::channel(false).1,
            custody_uncertain: false,
            heartbeat: Arc::new(Heartbeat::default()),
            state: StateId::Init,
            step: String::new(),
        };
        (ctx, status_rx)
    }

    pub fn state(&self) -> StateId {
        self.state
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
        if let Some(e) = self.recorder.sink_error() {
            let e = e.to_owned();
            return Err(self.fault(AbortCause::RecordLost, "record the run", 1, vec![e]));
        }
        self.hold_if_paused().await;
        Ok(())
    }

    /// Whether a pause may hold the mission here: not once the launch is
    /// committed (the MAV's motors commanded, or the MAV released or
    /// flying), where waiting would leave a spinning drone in the hand or
    /// a flying one without its keep-alive.
    pub fn may_pause(&self) -> bool {
        !self.motors_commanded && matches!(self.custody, Custody::Docked | Custody::Gripped)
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
        let (progress, mut rx) = Progress::channel();
        let status = self.status.clone();
        let forward = tokio::spawn(async move {
            while rx.changed().await.is_ok() {
                let p = *rx.borrow_and_update();
                status.send_modify(|s| s.progress = Some(p));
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

    /// Records a device command and its result.
    pub fn command<T, E: std::fmt::Display>(
        &mut self,
        device: &str,
        command: impl Into<String>,
        result: &Result<T, E>,
    ) {
        let result = match result {
            Ok(_) => "ok".to_owned(),
            Err(e) => format!("error: {e}"),
        };
        self.record(EventKind::Command {
            device: device.to_owned(),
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
            chain,
        }
    }

    /// A device error as a fault at the current state path.
    pub fn device_fault(
        &self,
        action: impl Into<String>,
        attempt: u32,
        e: &mavlaunch_hal::Error,
    ) -> Fault {
        let arm_stopped =
            e.device() == mavlaunch_hal::Device::Arm && e.kind() == mavlaunch_hal::ErrorKind::Fault;
        self.fault(
            AbortCause::DeviceFault { arm_stopped },
            action,
            attempt,
            error_chain(e),
        )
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
