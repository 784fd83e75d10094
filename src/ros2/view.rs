//! What the executive says on ROS 2, decided from the run's samples
//! alone (pure: no DDS, no clock): the state messages in the order the
//! events came, the devices' health, the arm's joints, the launch pose,
//! the map's occupied voxel centres.

use nalgebra::Point3;
use serde_json::{Value, json};

use mavlaunch_hal::{Device, Pose};

use crate::map::{OccupancyMap, VoxelState};
use crate::recording::Sample;
use crate::supervisor::custody::Custody;
use crate::supervisor::events::{Event, EventKind};
use crate::supervisor::graph::StateId;

/// The arm's joints as `ur_description` names them, base to wrist.
pub const JOINT_NAMES: [&str; 6] = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
];

/// The devices `/diagnostics` reports, in its order.
pub const DEVICES: [Device; 5] = [
    Device::Base,
    Device::Arm,
    Device::Gripper,
    Device::Camera,
    Device::Mav,
];

/// Progress is published at most this often (seconds of run time), and
/// whenever a step ends (progress 1).
const PROGRESS_PERIOD_S: f64 = 0.5;

/// A device's health as `/diagnostics` gives it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Health {
    Ok,
    /// A command failed; the mission may go on (a retry, a fallback).
    Warn,
    /// A fault of this device stopped the mission.
    Error,
}

/// One device's line.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceHealth {
    pub device: Device,
    /// Its backend (`sim`, `ur`, `nav2`, …), as the carrier file has it.
    pub backend: String,
    pub health: Health,
    /// The last fault: `command: error`.
    pub last_fault: Option<String>,
}

/// What to publish now.
#[derive(Debug, Clone, PartialEq)]
pub enum Out {
    /// `~/state`: JSON.
    State(String),
    /// `~/launch_pose`, in the world frame.
    LaunchPose(Pose),
    /// `~/map`: occupied voxel centres in the world frame, metres.
    Map(Vec<[f32; 3]>),
}

/// The run as the samples told it so far.
#[derive(Debug, Clone)]
pub struct RunView {
    mission: Option<String>,
    state: StateId,
    step: String,
    custody: Custody,
    progress: Option<f64>,
    last_progress_s: f64,
    last_fault: Option<String>,
    running: bool,
    joints_rad: Option<[f64; 6]>,
    devices: Vec<DeviceHealth>,
    /// The device of the last failed command: a device fault that
    /// follows is its.
    last_failed: Option<Device>,
}

impl Default for RunView {
    fn default() -> Self {
        Self {
            mission: None,
            state: StateId::Init,
            step: String::new(),
            custody: Custody::Docked,
            progress: None,
            last_progress_s: f64::NEG_INFINITY,
            last_fault: None,
            running: false,
            joints_rad: None,
            devices: DEVICES
                .iter()
                .map(|&device| DeviceHealth {
                    device,
                    backend: String::new(),
                    health: Health::Ok,
                    last_fault: None,
                })
                .collect(),
            last_failed: None,
        }
    }
}

impl RunView {
    /// Whether a mission is under way (from its setup to its end).
    pub fn running(&self) -> bool {
        self.running
    }

    /// The arm's latest joints, once known.
    pub fn joints_rad(&self) -> Option<[f64; 6]> {
        self.joints_rad
    }

    pub fn devices(&self) -> &[DeviceHealth] {
        &self.devices
    }

    /// The state message: the fields of the operator socket's `status`
    /// that the run tells (`phase` is `running`, then `ended`).
    pub fn state_json(&self) -> Value {
        let state_path = if self.step.is_empty() {
            self.state.name().to_owned()
        } else {
            format!("{}/{}", self.state.name(), self.step)
        };
        json!({
            "phase": if self.running { "running" } else { "ended" },
            "mission": self.mission,
            "state": self.state,
            "state_path": state_path,
            "custody": self.custody,
            "progress": self.progress,
            "last_fault": self.last_fault,
        })
    }

    fn state_out(&self) -> Out {
        Out::State(self.state_json().to_string())
    }

    /// Takes one sample; returns what to publish because of it.
    pub fn apply(&mut self, sample: Sample) -> Vec<Out> {
        match sample {
            Sample::Setup { carrier, mission } => {
                *self = RunView {
                    mission: Some(mission),
                    running: true,
                    ..RunView::default()
                };
                let backends = [
                    carrier.base.backend.to_string(),
                    carrier.arm.backend.to_string(),
                    carrier.gripper.backend.to_string(),
                    carrier.camera.backend.to_string(),
                    carrier.mav.backend.to_string(),
                ];
                for (d, b) in self.devices.iter_mut().zip(backends) {
                    d.backend = b;
                }
                vec![self.state_out()]
            }
            Sample::Event(event) => self.event(event),
            Sample::Joints { joints_rad, .. } => {
                self.joints_rad = Some(joints_rad);
                vec![]
            }
            Sample::Progress { t_s, fraction } => {
                self.progress = Some(fraction);
                if fraction >= 1.0 || t_s - self.last_progress_s >= PROGRESS_PERIOD_S {
                    self.last_progress_s = t_s;
                    vec![self.state_out()]
                } else {
                    vec![]
                }
            }
            Sample::LaunchPose { world_from_mav, .. } => vec![Out::LaunchPose(world_from_mav)],
            Sample::Map { map, .. } => vec![Out::Map(occupied_centres(&map))],
            Sample::Base { .. }
            | Sample::Scan { .. }
            | Sample::Launch { .. }
            | Sample::Telemetry { .. }
            | Sample::Video { .. }
            | Sample::Finish => vec![],
        }
    }

    fn event(&mut self, event: Event) -> Vec<Out> {
        match event.what {
            EventKind::Transition { to, .. } => {
                self.state = to;
                self.step.clear();
                self.progress = None;
                if to.is_terminal() {
                    self.running = false;
                }
                vec![self.state_out()]
            }
            EventKind::Step { step } => {
                self.step = step;
                self.progress = None;
                vec![self.state_out()]
            }
            EventKind::Custody { to, .. } => {
                self.custody = to;
                vec![self.state_out()]
            }
            EventKind::Command {
                device,
                command,
                result,
            } => {
                let d = device;
                let Some(line) = self.devices.iter_mut().find(|line| line.device == d) else {
                    return vec![];
                };
                if let Some(error) = result.strip_prefix("error") {
                    let error = error.trim_start_matches(':').trim();
                    line.health = Health::Warn;
                    line.last_fault = Some(format!("{command}: {error}"));
                    self.last_failed = Some(d);
                } else if result == "ok" && line.health == Health::Warn {
                    line.health = Health::Ok;
                }
                vec![]
            }
            EventKind::Fault {
                cause,
                action,
                error,
                ..
            } => {
                self.last_fault = Some(format!("{action}: {error}"));
                if matches!(
                    cause,
                    crate::supervisor::abort::AbortCause::DeviceFault { .. }
                ) && let Some(d) = self.last_failed
                    && let Some(line) = self.devices.iter_mut().find(|l| l.device == d)
                {
                    line.health = Health::Error;
                }
                vec![self.state_out()]
            }
            EventKind::Operator { .. } | EventKind::Abort { .. } | EventKind::Note { .. } => {
                vec![]
            }
        }
    }
}

/// The occupied voxels' centres, in a fixed order (the map's blocks are
/// hashed).
pub fn occupied_centres(map: &OccupancyMap) -> Vec<[f32; 3]> {
    let mut keys: Vec<_> = map
        .iter_known()
        .filter(|(k, _)| map.state(*k) == VoxelState::Occupied)
        .map(|(k, _)| k)
        .collect();
    keys.sort_unstable();
    keys.iter()
        .map(|k| {
            let c: Point3<f64> = map.center_of(*k);
            [c.x as f32, c.y as f32, c.z as f32]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::abort::AbortCause;

    fn event(what: EventKind) -> Sample {
        Sample::Event(Event {
            t_s: 0.0,
            state: String::new(),
            what,
        })
    }

    fn setup() -> Sample {
        Sample::Setup {
            carrier: std::sync::Arc::new(crate::config::Carrier::builtin()),
            mission: "m".into(),
        }
    }

    fn states(out: &[Out]) -> Vec<Value> {
        out.iter()
            .filter_map(|o| match o {
                Out::State(s) => serde_json::from_str(s).ok(),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn transitions_steps_and_custody_each_publish_the_state_in_order() {
        let mut v = RunView::default();
        let first = states(&v.apply(setup()));
        assert_eq!(first[0]["phase"], "running");
        assert_eq!(first[0]["mission"], "m");
        let out = v.apply(event(EventKind::Transition {
            from: StateId::Init,
            to: StateId::Navigate,
            duration_s: 0.1,
            reason: String::new(),
        }));
        assert_eq!(states(&out)[0]["state"], "navigate");
        let out = v.apply(event(EventKind::Step {
            step: "Drive".into(),
        }));
        assert_eq!(states(&out)[0]["state_path"], "Navigate/Drive");
        assert!(
            v.apply(Sample::Progress {
                t_s: 1.0,
                fraction: 0.3
            })
            .len()
                == 1
        );
        // Throttled, then the step's end always.
        assert!(
            v.apply(Sample::Progress {
                t_s: 1.1,
                fraction: 0.4
            })
            .is_empty()
        );
        let out = v.apply(Sample::Progress {
            t_s: 1.2,
            fraction: 1.0,
        });
        assert_eq!(states(&out)[0]["progress"], 1.0);
        let out = v.apply(event(EventKind::Custody {
            from: Custody::Docked,
            to: Custody::Gripped,
        }));
        assert_eq!(states(&out)[0]["custody"], "gripped");
        let out = v.apply(event(EventKind::Transition {
            from: StateId::Navigate,
            to: StateId::Done,
            duration_s: 0.1,
            reason: String::new(),
        }));
        assert_eq!(states(&out)[0]["phase"], "ended");
        assert!(!v.running());
    }

    #[test]
    fn a_failed_command_warns_and_the_fault_it_causes_is_an_error_of_that_device() {
        let mut v = RunView::default();
        v.apply(setup());
        v.apply(event(EventKind::Command {
            device: Device::Gripper,
            command: "grasp".into(),
            result: "error: timeout: no object".into(),
        }));
        let g = &v.devices()[2];
        assert_eq!((g.device, &g.health), (Device::Gripper, &Health::Warn));
        assert_eq!(g.last_fault.as_deref(), Some("grasp: timeout: no object"));
        assert_eq!(g.backend, "sim");
        let out = v.apply(event(EventKind::Fault {
            cause: AbortCause::DeviceFault { arm_stopped: false },
            action: "grasp".into(),
            attempt: 1,
            error_kind: None,
            error: "timeout".into(),
        }));
        assert_eq!(v.devices()[2].health, Health::Error);
        assert_eq!(v.devices()[1].health, Health::Ok);
        assert_eq!(states(&out)[0]["last_fault"], "grasp: timeout");
    }
}
