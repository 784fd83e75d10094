//! The bridge: a thread of its own, at the lowest priority, that reads
//! the run's tap and publishes what [`RunView`] decides; `/joint_states`
//! at [`JOINT_STATE_PERIOD`] while a mission runs, `/diagnostics` at 1 Hz.
//! The supervisor only ever `try_send`s into the tap: a full queue drops
//! the sample (counted), a slow or absent subscriber never reaches it.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::node::{AbortHandler, ExecutiveNode, ExecutiveNodeConfig};
use mavlaunch_hal::ros2::msgs::RosPose;
use mavlaunch_hal::ros2::msgs::{
    DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, PointCloud2, PoseStamped,
    Time, TriggerResponse, level,
};

use super::view::{DeviceHealth, Health, JOINT_NAMES, Out, RunView};
use super::{AbortTarget, NothingToAbort, Ros2Error, TAP_CAPACITY};
use crate::config::Ros2Settings;
use crate::recording::{FRAME_WORLD, Sample, Tap};

/// `/joint_states` every 10 ms (100 Hz) while a mission runs.
pub const JOINT_STATE_PERIOD: Duration = Duration::from_millis(10);
/// `/diagnostics` every second.
pub const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);

/// What the bridge has published, per topic, and what failed.
#[derive(Debug, Default)]
pub struct Counts {
    pub state: AtomicU64,
    pub diagnostics: AtomicU64,
    pub joint_states: AtomicU64,
    pub launch_pose: AtomicU64,
    pub map: AtomicU64,
    pub errors: AtomicU64,
    /// Flushes done (see [`Ros2Link::finish`]).
    pub flushed: AtomicU64,
    /// The bridge thread's CPU time when it ended (Linux), microseconds.
    pub thread_cpu_us: AtomicU64,
}

/// The executive on ROS 2: its node, the bridge thread, and where
/// `~/abort` goes. Dropping it leaves the graph.
pub struct Ros2Link {
    tap: Tap,
    abort: Arc<Mutex<Option<AbortTarget>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    counts: Arc<Counts>,
    node: Arc<ExecutiveNode>,
}

impl std::fmt::Debug for Ros2Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Link")
            .field("namespace", &self.node.namespace())
            .finish()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Ros2Link {
    /// Starts the node (on the current tokio runtime) and the bridge.
    /// `loopback_only` forces DDS onto 127.0.0.1 whatever the file says
    /// (tests).
    pub fn start(settings: &Ros2Settings, loopback_only: bool) -> Result<Self, Ros2Error> {
        let abort: Arc<Mutex<Option<AbortTarget>>> = Arc::new(Mutex::new(None));
        let (slot, allow, service) = (
            abort.clone(),
            settings.allow_abort,
            format!("{}/abort", settings.namespace.trim_end_matches('/')),
        );
        let handler: AbortHandler = Arc::new(move |caller: &str| {
            if !allow {
                tracing::warn!(
                    "{service}: an abort from {caller} refused: [ros2] allow_abort is false"
                );
                return TriggerResponse {
                    success: false,
                    message: "refused: this carrier's [ros2] allow_abort is false; abort through the operator socket".into(),
                };
            }
            let target = lock(&slot).clone();
            let answer = match target {
                Some(target) => target(caller),
                None => Err(NothingToAbort::no_mission()),
            };
            match answer {
                Ok(message) => TriggerResponse {
                    success: true,
                    message,
                },
                Err(nothing) => TriggerResponse {
                    success: false,
                    message: nothing.why,
                },
            }
        });
        let config = ExecutiveNodeConfig {
            domain_id: settings.domain_id,
            namespace: settings.namespace.clone(),
            loopback_only: loopback_only || settings.localhost_only,
        };
        let node = Arc::new(ExecutiveNode::start(&config, handler).map_err(Ros2Error::Node)?);
        let (tap, rx) = Tap::channel(TAP_CAPACITY);
        let stop = Arc::new(AtomicBool::new(false));
        let counts = Arc::new(Counts::default());
        let (n, s, c) = (node.clone(), stop.clone(), counts.clone());
        let thread = std::thread::Builder::new()
            .name("ros2-bridge".into())
            .spawn(move || {
                crate::supervisor::runtime::lower_current_thread_priority();
                run(&n, &rx, &s, &c);
                let cpu_s = crate::cpu_time::thread_cpu_s();
                c.thread_cpu_us
                    .store(cpu_s.map_or(0, |s| (s * 1e6) as u64), Ordering::Relaxed);
            })
            .map_err(Ros2Error::Thread)?;
        Ok(Self {
            tap,
            abort,
            stop,
            thread: Some(thread),
            counts,
            node,
        })
    }

    /// The tap each run's tape feeds.
    pub fn tap(&self) -> Tap {
        self.tap.clone()
    }

    /// Where an allowed `~/abort` goes from now on.
    pub fn set_abort(&self, target: AbortTarget) {
        *lock(&self.abort) = Some(target);
    }

    /// What has been published.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// Requests to `~/abort` that did not decode.
    pub fn bad_abort_requests(&self) -> u64 {
        self.node.bad_abort_requests()
    }

    /// Publishes everything queued, then lingers [`LINGER`] so that
    /// reliable subscribers can have what they missed resent, and leaves
    /// the graph (`run`'s end; the daemon's link lives with it).
    pub async fn finish(self) {
        let tap = self.tap.clone();
        let flushed = self.counts.flushed.load(Ordering::Relaxed);
        let counts = self.counts.clone();
        let _ = tokio::task::spawn_blocking(move || tap.flush()).await;
        let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
        while counts.flushed.load(Ordering::Relaxed) == flushed
            && tokio::time::Instant::now() < deadline
        {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        tokio::time::sleep(LINGER).await;
        let mut link = self;
        link.stop.store(true, Ordering::Relaxed);
        if let Some(t) = link.thread.take() {
            let _ = tokio::task::spawn_blocking(move || t.join()).await;
        }
        let c = &link.counts;
        let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
        tracing::info!(
            "ROS 2: published {} state, {} diagnostics, {} joint states, {} launch pose, {} map; {} errors, {} samples dropped; the bridge thread used {:.3} s of CPU",
            n(&c.state),
            n(&c.diagnostics),
            n(&c.joint_states),
            n(&c.launch_pose),
            n(&c.map),
            n(&c.errors),
            link.tap.dropped(),
            n(&c.thread_cpu_us) as f64 * 1e-6
        );
    }
}

/// How long `run` stays on the graph after its last message.
pub const LINGER: Duration = Duration::from_millis(500);

impl Drop for Ros2Link {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn header(frame_id: &str) -> Header {
    Header {
        stamp: Time::now(),
        frame_id: frame_id.to_owned(),
    }
}

fn count(r: Result<(), super::node::PublishError>, ok: &AtomicU64, counts: &Counts) {
    match r {
        Ok(()) => {
            ok.fetch_add(1, Ordering::Relaxed);
        }
        Err(e) => {
            if counts.errors.fetch_add(1, Ordering::Relaxed) < 5 {
                tracing::warn!("ROS 2: {e}");
            }
        }
    }
}

fn diagnostics(devices: &[DeviceHealth]) -> DiagnosticArray {
    DiagnosticArray {
        header: header(""),
        status: devices
            .iter()
            .map(|d| {
                let (lvl, message) = match d.health {
                    Health::Ok => (level::OK, "ok".to_owned()),
                    Health::Warn => (level::WARN, "a command failed".to_owned()),
                    Health::Error => (level::ERROR, "a fault stopped the mission".to_owned()),
                };
                DiagnosticStatus {
                    level: lvl,
                    name: format!("mavlaunch: {}", d.device),
                    message,
                    hardware_id: d.backend.clone(),
                    values: d
                        .last_fault
                        .iter()
                        .map(|f| KeyValue {
                            key: "last_fault".into(),
                            value: f.clone(),
                        })
                        .collect(),
                }
            })
            .collect(),
    }
}

fn run(node: &ExecutiveNode, rx: &Receiver<Sample>, stop: &AtomicBool, counts: &Counts) {
    let mut view = RunView::default();
    let mut next_joints = Instant::now();
    let mut next_diagnostics = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        let next = if view.running() {
            next_joints.min(next_diagnostics)
        } else {
            next_diagnostics
        };
        // At most 100 ms between looks at the stop flag.
        let wait = next
            .saturating_duration_since(now)
            .min(Duration::from_millis(100));
        match rx.recv_timeout(wait) {
            Ok(Sample::Finish) => {
                counts.flushed.fetch_add(1, Ordering::Relaxed);
            }
            Ok(sample) => {
                for out in view.apply(sample) {
                    publish(node, out, counts);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        let now = Instant::now();
        if view.running() && now >= next_joints {
            if let Some(q) = view.joints_rad() {
                let msg = JointState {
                    header: header(""),
                    name: JOINT_NAMES.iter().map(|n| (*n).to_owned()).collect(),
                    position: q.to_vec(),
                    velocity: vec![],
                    effort: vec![],
                };
                count(node.publish_joint_state(msg), &counts.joint_states, counts);
            }
            next_joints = (next_joints + JOINT_STATE_PERIOD).max(now);
        }
        if now >= next_diagnostics {
            count(
                node.publish_diagnostics(diagnostics(view.devices())),
                &counts.diagnostics,
                counts,
            );
            next_diagnostics = (next_diagnostics + DIAGNOSTICS_PERIOD).max(now);
        }
    }
}

fn publish(node: &ExecutiveNode, out: Out, counts: &Counts) {
    match out {
        Out::State(json) => count(node.publish_state(json), &counts.state, counts),
        Out::LaunchPose(world_from_mav) => count(
            node.publish_launch_pose(PoseStamped {
                header: header(FRAME_WORLD),
                pose: RosPose::from_pose(&world_from_mav),
            }),
            &counts.launch_pose,
            counts,
        ),
        Out::Map(points_m) => count(
            node.publish_map(PointCloud2::xyz(header(FRAME_WORLD), &points_m)),
            &counts.map,
            counts,
        ),
    }
}
