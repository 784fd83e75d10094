//! The call table: for each device trait, every method the record keeps,
//! with its arguments, the [`Call`] it is recorded as and the type of its
//! answer. The capturing wrappers (`capture`) and the replay backends
//! (`serve`) are both generated from these tables, so a method is spelled
//! once; how each answer becomes a [`Reply`] and back is [`Answer`].
//!
//! A table is a macro that hands its rows to a generator:
//! `base_calls!(generator! { Type { extra items } })` expands to
//! `generator! { { Type { extra items } } MobileBase, Device::Base; rows }`.
//! A row reads `fn name(arg: Type, …) [with progress] -> Answer = Call;`,
//! `with progress` marking a motion, which takes a `&Progress` last. The
//! extra items are the trait's methods the record does not keep as calls
//! (or keeps in a shape of their own), written by hand on each side.

use mavlaunch_hal::Pose;
use mavlaunch_hal::device::{ArmState, GraspOutcome, GripStatus, GripperFault, VideoStats};

use super::record::{ArmStateRecord, Clock, PoseRecord, Reply};

/// Why a recorded reply does not answer a call.
#[derive(Debug)]
pub enum Unfit {
    /// The reply is of another kind than the call's answer.
    Kind(Reply),
    /// The reply is of the right kind but holds a value the answer has not.
    Value(String),
}

/// A method's answer as the record keeps it.
pub trait Answer: Sized {
    /// The reply recorded for this answer.
    fn reply(&self, clock: &Clock) -> Reply;

    /// The answer a recorded reply gives.
    ///
    /// # Errors
    /// The reply does not fit this answer.
    fn answer(reply: Reply, clock: &Clock) -> Result<Self, Unfit>;
}

impl Answer for () {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::Unit
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Unit => Ok(()),
            r => Err(Unfit::Kind(r)),
        }
    }
}

impl Answer for Pose {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::Pose(PoseRecord::of(self))
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Pose(p) => Ok(p.pose()),
            r => Err(Unfit::Kind(r)),
        }
    }
}

impl Answer for bool {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::Bool { value: *self }
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Bool { value } => Ok(value),
            r => Err(Unfit::Kind(r)),
        }
    }
}

/// A length in metres (the gripper's position).
impl Answer for f64 {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::Meters { value: *self }
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Meters { value } => Ok(value),
            r => Err(Unfit::Kind(r)),
        }
    }
}

/// A battery level in percent (the MAV's).
impl Answer for u8 {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::Battery { pct: *self }
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Battery { pct } => Ok(pct),
            r => Err(Unfit::Kind(r)),
        }
    }
}

impl Answer for ArmState {
    fn reply(&self, clock: &Clock) -> Reply {
        Reply::ArmState(ArmStateRecord::of(self, clock))
    }

    fn answer(reply: Reply, clock: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::ArmState(s) => Ok(s.state(clock)),
            r => Err(Unfit::Kind(r)),
        }
    }
}

impl Answer for GraspOutcome {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::grasp(*self)
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Grasped { width_m } => Ok(GraspOutcome::Grasped { width_m }),
            Reply::Missed => Ok(GraspOutcome::Missed),
            r => Err(Unfit::Kind(r)),
        }
    }
}

impl Answer for Option<GripperFault> {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::fault(self)
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Fault { fault } => {
                Ok(fault.map(|(code, description)| GripperFault { code, description }))
            }
            r => Err(Unfit::Kind(r)),
        }
    }
}

impl Answer for GripStatus {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::grip(*self)
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Grip { status, width_m } => match status.as_str() {
                "moving" => Ok(GripStatus::Moving { width_m }),
                "holding" => Ok(GripStatus::Holding { width_m }),
                "empty" => Ok(GripStatus::Empty { width_m }),
                _ => Err(Unfit::Value(format!(
                    "a grip status {status:?} in the record"
                ))),
            },
            r => Err(Unfit::Kind(r)),
        }
    }
}

impl Answer for VideoStats {
    fn reply(&self, _: &Clock) -> Reply {
        Reply::video(*self)
    }

    fn answer(reply: Reply, _: &Clock) -> Result<Self, Unfit> {
        match reply {
            Reply::Video {
                bytes,
                frames,
                datagrams,
            } => Ok(VideoStats {
                bytes,
                frames,
                datagrams,
            }),
            r => Err(Unfit::Kind(r)),
        }
    }
}

/// The base's calls.
macro_rules! base_calls {
    ($generator:ident! $head:tt) => {
        $generator! { $head MobileBase, Device::Base;
            fn navigate(world_from_goal: &Pose) with progress -> Pose = Call::Navigate {
                goal: PoseRecord::of(world_from_goal),
            };
            fn stop() -> () = Call::Stop;
            fn pose() -> Pose = Call::Pose;
            fn is_moving() -> bool = Call::IsMoving;
        }
    };
}

/// The arm's calls (its stop line and named configurations are not
/// calls: the stop line is the real arm's, the configurations are in the
/// record's header).
macro_rules! arm_calls {
    ($generator:ident! $head:tt) => {
        $generator! { $head Arm, Device::Arm;
            fn state() -> ArmState = Call::State;
            fn execute(trajectory: &JointTrajectory) with progress -> () = Call::Execute {
                trajectory: TrajectoryDigest::of(trajectory),
            };
            fn stop() -> () = Call::Stop;
            fn clear_protective_stop() -> () = Call::ClearProtectiveStop;
            fn move_to_named(name: &str) with progress -> () = Call::MoveToNamed {
                name: name.to_owned(),
            };
        }
    };
}

/// The gripper's calls.
macro_rules! gripper_calls {
    ($generator:ident! $head:tt) => {
        $generator! { $head Gripper, Device::Gripper;
            fn activate() -> () = Call::Activate;
            fn open() -> () = Call::Open;
            fn close(force_n: f64, speed_m_s: f64) -> GraspOutcome =
                Call::Close { force_n, speed_m_s };
            fn position_m() -> f64 = Call::PositionM;
            fn fault() -> Option<GripperFault> = Call::Fault;
            fn grip_status() -> GripStatus = Call::GripStatus;
        }
    };
}

/// The MAV's calls (its telemetry is not a call but a stream of its own
/// in the record; its video's calls hand a sink over, which each side
/// does in its own way).
macro_rules! mav_calls {
    ($generator:ident! $head:tt) => {
        $generator! { $head Mav, Device::Mav;
            fn connect() -> () = Call::Connect;
            fn battery_pct() -> u8 = Call::BatteryPct;
            fn takeoff() -> () = Call::Takeoff;
            fn land() -> () = Call::Land;
            fn emergency() -> () = Call::Emergency;
            fn move_by(offset_m: Vector3<f64>, speed_m_s: f64) -> () = Call::MoveBy {
                offset_m: [offset_m.x, offset_m.y, offset_m.z],
                speed_m_s,
            };
            fn rotate(yaw_rad: f64) -> () = Call::Rotate { yaw_rad };
            fn hover() -> () = Call::Hover;
            fn rc(command: RcCommand) -> () = Call::Rc {
                roll: command.roll,
                pitch: command.pitch,
                throttle: command.throttle,
                yaw: command.yaw,
            };
            fn keep_alive() -> () = Call::KeepAlive;
        }
    };
}

pub(super) use {arm_calls, base_calls, gripper_calls, mav_calls};
