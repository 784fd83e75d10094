//! The mobile base behind ROS 2 Nav2: `navigate` is a `NavigateToPose`
//! goal, `pose` the localisation estimate's topic.

use std::sync::{Arc, Mutex, MutexGuard};

use async_trait::async_trait;
use futures::StreamExt;
use nalgebra::{Translation3, UnitQuaternion};
use ros2_client::action::{ActionClient, GoalId, GoalStatusEnum};
use ros2_client::action_msgs::CancelGoalResponseEnum;
use ros2_client::builtin_interfaces;
use ros2_client::{ActionTypeName, MessageTypeName, Name, ServiceMapping};
use tokio::sync::watch;
use tokio::time::Instant;

use crate::device::{MobileBase, Progress};
use crate::{Device, Error, Pose, Result};

use super::config::Nav2Config;
use super::msgs::{NavigateToPoseFeedback, NavigateToPoseGoal, NavigateToPoseResult, error_code};
use super::topics::{BadSample, Latest, Speeds, listen};
use crate::ros2::msgs::{Header, Odometry, PoseStamped, PoseWithCovarianceStamped, RosPose, Time};
use crate::ros2::{RosNode, action_client_qos, start_node};

type NavClient = ActionClient<NavigateToPoseGoal, NavigateToPoseResult, NavigateToPoseFeedback>;

struct Shared {
    client: NavClient,
    /// Goals we sent that have not ended (nor had their cancel
    /// acknowledged), each with whether a cancel was sent for it.
    goals: Mutex<Vec<(GoalId, bool)>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The Nav2 base driver.
///
/// - `navigate` sends a `NavigateToPose` goal in the configured frame
///   (x, y and yaw of the goal; an empty `behavior_tree`), follows the
///   feedback (progress is 1 − `distance_remaining` ÷ the first feedback's
///   distance) and returns the first localisation estimate after
///   `SUCCEEDED`. A refused goal is `Rejected`; `ABORTED` is `Fault` with
///   Nav2's `error_code` and `error_msg` (a goal that another goal
///   preempted ends `ABORTED` with neither, and says so); a goal
///   cancelled by someone else is `Cancelled`; no feedback for
///   `feedback_timeout` is `Timeout`.
/// - `stop` cancels every goal we sent that has not ended and waits for
///   each cancel's acknowledgement; with none active it does nothing.
/// - `pose` is the latest estimate on `pose_topic`, or an error when it
///   is older than `pose_max_age` (or there is none).
/// - `is_moving` is true while a goal of ours is active or the twist on
///   `odom_topic` exceeds `moving_above_m_s` or `moving_above_rad_s`
///   (a base coasting, or driven by another client); with no goal of
///   ours and odometry older than `odom_max_age` it is an error.
pub struct Nav2Base {
    config: Nav2Config,
    shared: Arc<Shared>,
    pose: watch::Receiver<Latest<Pose>>,
    odom: watch::Receiver<Latest<Speeds>>,
    tasks: [tokio::task::JoinHandle<()>; 2],
    /// Last, and shared with the topic tasks: the node (and its DDS
    /// participant) outlives every entity made on it.
    ros: Arc<RosNode>,
}

impl Drop for Nav2Base {
    fn drop(&mut self) {
        for task in &self.tasks {
            task.abort();
        }
    }
}

impl Nav2Base {
    /// Starts a node on the configured domain, creates the action client
    /// and subscribes to the pose and the odometry. Finding the action
    /// server waits for the first `navigate`.
    pub fn connect(config: Nav2Config) -> Result<Self> {
        let mut ros = start_node(config.domain_id, config.loopback_only, "/mavlaunch", "base")
            .map_err(|e| Error::rejected(Device::Base, "connect").with_cause(e))?;
        let action = Name::parse(&config.action).map_err(|e| {
            Error::rejected(
                Device::Base,
                format!("connect: action name {:?}: {e:?}", config.action),
            )
        })?;
        let client = ros
            .node
            .create_action_client(
                ServiceMapping::Enhanced,
                &action,
                &ActionTypeName::new("nav2_msgs", "NavigateToPose"),
                action_client_qos(),
            )
            .map_err(|e| {
                Error::disconnected(Device::Base, format!("connect: the action client: {e:?}"))
            })?;
        let frame = config.frame_id.clone();
        let pose_listener = listen(
            &mut ros,
            &config.pose_topic,
            MessageTypeName::new("geometry_msgs", "PoseWithCovarianceStamped"),
            move |msg: PoseWithCovarianceStamped| {
                if msg.header.frame_id != frame {
                    return Err(BadSample::Frame {
                        got: msg.header.frame_id,
                        want: frame.clone(),
                    });
                }
                Ok(msg.pose.pose.to_pose()?)
            },
        )?;
        let odom_listener = listen(
            &mut ros,
            &config.odom_topic,
            MessageTypeName::new("nav_msgs", "Odometry"),
            |msg: Odometry| {
                let t = msg.twist.twist;
                let speeds = Speeds {
                    linear_m_s: t.linear.norm(),
                    angular_rad_s: t.angular.norm(),
                };
                if speeds.linear_m_s.is_finite() && speeds.angular_rad_s.is_finite() {
                    Ok(speeds)
                } else {
                    Err(BadSample::TwistNotFinite)
                }
            },
        )?;
        let ros = Arc::new(ros);
        let (pose, pose_task) = pose_listener.spawn(ros.clone());
        let (odom, odom_task) = odom_listener.spawn(ros.clone());
        Ok(Self {
            config,
            shared: Arc::new(Shared {
                client,
                goals: Mutex::new(Vec::new()),
            }),
            pose,
            odom,
            tasks: [pose_task, odom_task],
            ros,
        })
    }

    /// The pose on the topic if it is fresh.
    fn fresh_pose(&self, op: &str) -> Result<Pose> {
        self.pose.borrow().fresh(
            op,
            &format!("pose on {}", self.config.pose_topic),
            self.config.pose_max_age,
        )
    }

    /// Waits until the action server's goal, result and cancel services
    /// are matched.
    async fn find_server(&self) -> Result<()> {
        let client = &self.shared.client;
        let node = &self.ros.node;
        let found = tokio::time::timeout(self.config.server_timeout, async {
            client.goal_client().wait_for_service(node).await;
            client.result_client().wait_for_service(node).await;
            client.cancel_client().wait_for_service(node).await;
        })
        .await;
        found.map_err(|_| {
            Error::timeout(
                Device::Base,
                format!(
                    "navigate: no `{}` action server found on ROS domain {} within {:.1} s",
                    self.config.action,
                    self.config.domain_id,
                    self.config.server_timeout.as_secs_f64()
                ),
            )
        })
    }

    /// Waits up to `within` for the first pose (discovery takes a moment):
    /// a base without localisation cannot start a mission.
    pub async fn wait_for_pose(&self, within: std::time::Duration) -> Result<Pose> {
        let mut pose = self.pose.clone();
        let first = tokio::time::timeout(within, pose.wait_for(|s| s.latest.is_some())).await;
        match first {
            Ok(Ok(state)) => state
                .latest
                .map(|(p, _)| p)
                .ok_or_else(|| Error::fault(Device::Base, "connect: the pose vanished")),
            _ => Err(self
                .fresh_pose(&format!("connect: within {:.1} s", within.as_secs_f64()))
                .err()
                .unwrap_or_else(|| Error::timeout(Device::Base, "connect: no pose"))),
        }
    }

    /// Waits up to `within` for the first odometry: without it, whether
    /// the base moves is not known.
    pub async fn wait_for_odometry(&self, within: std::time::Duration) -> Result<()> {
        let mut odom = self.odom.clone();
        let first = tokio::time::timeout(within, odom.wait_for(|s| s.latest.is_some())).await;
        match first {
            Ok(Ok(_)) => Ok(()),
            _ => Err(self
                .odom
                .borrow()
                .fresh(
                    &format!("connect: within {:.1} s", within.as_secs_f64()),
                    &format!("odometry on {}", self.config.odom_topic),
                    self.config.odom_max_age,
                )
                .err()
                .unwrap_or_else(|| Error::timeout(Device::Base, "connect: no odometry"))),
        }
    }

    /// Number of goals we sent that have not ended.
    pub fn active_goals(&self) -> usize {
        lock(&self.shared.goals).len()
    }
}

/// Cancels its goal when dropped armed (the navigate future dropped, or
/// ended without a result). The goal stays on the list for `stop` to
/// confirm.
struct GoalGuard {
    shared: Arc<Shared>,
    goal_id: GoalId,
    armed: bool,
}

impl GoalGuard {
    /// The goal ended: off the list.
    fn ended(mut self) {
        self.armed = false;
        lock(&self.shared.goals).retain(|(g, _)| *g != self.goal_id);
    }
}

impl Drop for GoalGuard {
    fn drop(&mut self) {
        if self.armed {
            if let Err(e) = self.shared.client.cancel_goal(self.goal_id) {
                tracing::warn!("nav2 base: cancelling a dropped goal: {e:?}");
            }
            for (g, cancel_sent) in lock(&self.shared.goals).iter_mut() {
                if *g == self.goal_id {
                    *cancel_sent = true;
                }
            }
            tracing::debug!("nav2 base: cancel sent for a dropped goal");
        }
    }
}

/// The goal on the ground plane: x, y and yaw of `world_from_goal`.
fn ground_goal(world_from_goal: &Pose) -> Pose {
    let t = world_from_goal.translation.vector;
    let yaw = world_from_goal.rotation.euler_angles().2;
    Pose::from_parts(
        Translation3::new(t.x, t.y, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

#[async_trait]
impl MobileBase for Nav2Base {
    /// Cancel safety: dropping the future sends `CancelGoal` for the goal
    /// (without waiting); `stop` then confirms it.
    async fn navigate(&mut self, world_from_goal: &Pose, progress: &Progress) -> Result<Pose> {
        let t = world_from_goal.translation.vector;
        if !(t.x.is_finite() && t.y.is_finite() && world_from_goal.rotation.w.is_finite()) {
            return Err(Error::rejected(
                Device::Base,
                "navigate: the goal is not finite",
            ));
        }
        self.find_server().await?;
        let goal = NavigateToPoseGoal {
            pose: PoseStamped {
                header: Header {
                    stamp: Time::now(),
                    frame_id: self.config.frame_id.clone(),
                },
                pose: RosPose::from_pose(&ground_goal(world_from_goal)),
            },
            behavior_tree: String::new(),
        };
        let shared = self.shared.clone();
        let client = &shared.client;
        let (request, goal_id) = client.send_goal(goal).map_err(|e| {
            Error::disconnected(Device::Base, format!("navigate: sending the goal: {e:?}"))
        })?;
        lock(&shared.goals).push((goal_id, false));
        let guard = GoalGuard {
            shared: shared.clone(),
            goal_id,
            armed: true,
        };
        let server_timeout = self.config.server_timeout;
        let response = tokio::time::timeout(
            server_timeout,
            client.goal_client().async_receive_response(request),
        )
        .await;
        let response = match response {
            Err(_) => {
                return Err(Error::timeout(
                    Device::Base,
                    format!(
                        "navigate: the action server did not answer the goal within {:.1} s",
                        server_timeout.as_secs_f64()
                    ),
                ));
            }
            Ok(Err(e)) => {
                return Err(Error::disconnected(
                    Device::Base,
                    format!("navigate: the goal's answer: {e:?}"),
                ));
            }
            Ok(Ok(response)) => response,
        };
        if !response.accepted {
            guard.ended();
            return Err(Error::rejected(
                Device::Base,
                "navigate: the action server refused the goal",
            ));
        }
        tracing::debug!("nav2 base: goal accepted");
        progress.report(0.0);
        let result = client.async_request_result(goal_id);
        futures::pin_mut!(result);
        let feedback = client.feedback_stream(goal_id);
        futures::pin_mut!(feedback);
        let feedback_timeout = self.config.feedback_timeout;
        let mut deadline = Instant::now() + feedback_timeout;
        let mut initial_distance_m: Option<f64> = None;
        let mut feedback_samples = 0u64;
        let (status, outcome) = loop {
            tokio::select! {
                r = &mut result => match r {
                    Ok(pair) => break pair,
                    Err(e) => {
                        return Err(Error::disconnected(
                            Device::Base,
                            format!("navigate: the goal's result: {e:?}"),
                        ));
                    }
                },
                f = feedback.next() => match f {
                    Some(Ok(f)) => {
                        feedback_samples += 1;
                        deadline = Instant::now() + feedback_timeout;
                        let d = f64::from(f.distance_remaining);
                        if d.is_finite() && d >= 0.0 {
                            let d0 = *initial_distance_m.get_or_insert(d);
                            if d0 > 0.0 {
                                progress.report(1.0 - d / d0);
                            }
                        }
                    }
                    Some(Err(e)) => tracing::debug!("nav2 base: a feedback sample that does not decode: {e:?}"),
                    None => {}
                },
                () = tokio::time::sleep_until(deadline) => {
                    return Err(Error::timeout(
                        Device::Base,
                        format!(
                            "navigate: no feedback from the `{}` action server for {:.1} s ({} received); the goal is cancelled",
                            self.config.action,
                            feedback_timeout.as_secs_f64(),
                            feedback_samples
                        ),
                    ));
                }
            }
        };
        guard.ended();
        match status {
            GoalStatusEnum::Succeeded => {
                progress.report(1.0);
                // The pose reached: the first estimate after the result.
                let ended = Instant::now();
                let mut pose = self.pose.clone();
                let fresh = tokio::time::timeout(
                    self.config.pose_max_age,
                    pose.wait_for(|s| s.latest.is_some_and(|(_, at)| at >= ended)),
                )
                .await;
                match fresh {
                    Ok(Ok(state)) => state
                        .latest
                        .map(|(p, _)| p)
                        .ok_or_else(|| Error::fault(Device::Base, "navigate: the pose vanished")),
                    _ => self.fresh_pose("navigate: succeeded, but the pose reached"),
                }
            }
            // Nav2's action server ends a goal that a newer goal
            // preempted `ABORTED` with an empty result.
            GoalStatusEnum::Aborted
                if outcome.error_code == error_code::NONE && outcome.error_msg.is_empty() =>
            {
                Err(Error::fault(
                    Device::Base,
                    "navigate: Nav2 aborted the goal with no error code: another goal sent to \
                     the navigator preempted it (or the navigator was deactivated)",
                ))
            }
            GoalStatusEnum::Aborted => Err(Error::fault(
                Device::Base,
                format!(
                    "navigate: Nav2 aborted the goal: error {}: {}",
                    outcome.error_code,
                    if outcome.error_msg.is_empty() {
                        "(no message)"
                    } else {
                        &outcome.error_msg
                    }
                ),
            )),
            GoalStatusEnum::Canceled => Err(Error::cancelled(
                Device::Base,
                "navigate: the goal was cancelled by another client of the action server",
            )),
            other => Err(Error::fault(
                Device::Base,
                format!("navigate: the goal's result has status {other:?}, not an end state"),
            )),
        }
    }

    /// Cancel safety: a dropped stop leaves the goals not yet
    /// acknowledged on the list for the next `stop`.
    async fn stop(&mut self) -> Result<()> {
        let goals: Vec<(GoalId, bool)> = lock(&self.shared.goals).clone();
        let client = &self.shared.client;
        let timeout = self.config.cancel_timeout;
        for (goal_id, cancel_sent) in goals {
            let answer = tokio::time::timeout(
                timeout,
                client.async_cancel_goal(goal_id, builtin_interfaces::Time::ZERO),
            )
            .await;
            match answer {
                Err(_) => {
                    return Err(Error::timeout(
                        Device::Base,
                        format!(
                            "stop: the action server did not acknowledge the cancel within {:.1} s",
                            timeout.as_secs_f64()
                        ),
                    ));
                }
                Ok(Err(e)) => {
                    return Err(Error::disconnected(
                        Device::Base,
                        format!("stop: cancelling a goal: {e:?}"),
                    ));
                }
                Ok(Ok(response)) => match response.return_code {
                    // Cancelling, or nothing left to cancel. A second
                    // cancel of a goal whose cancel we sent already is
                    // refused by servers that answer `REJECTED` for a
                    // goal no longer active (rather than
                    // `GOAL_TERMINATED`): the goal is not running either way.
                    CancelGoalResponseEnum::None
                    | CancelGoalResponseEnum::UnknownGoal
                    | CancelGoalResponseEnum::GoalTerminated => {
                        lock(&self.shared.goals).retain(|(g, _)| *g != goal_id);
                    }
                    CancelGoalResponseEnum::Rejected if cancel_sent => {
                        lock(&self.shared.goals).retain(|(g, _)| *g != goal_id);
                    }
                    CancelGoalResponseEnum::Rejected => {
                        return Err(Error::fault(
                            Device::Base,
                            "stop: the action server refused to cancel our goal",
                        ));
                    }
                },
            }
        }
        Ok(())
    }

    async fn pose(&mut self) -> Result<Pose> {
        self.fresh_pose("pose")
    }

    async fn is_moving(&mut self) -> Result<bool> {
        if self.active_goals() > 0 {
            return Ok(true);
        }
        let speeds = self.odom.borrow().fresh(
            "is_moving",
            &format!("odometry on {}", self.config.odom_topic),
            self.config.odom_max_age,
        )?;
        Ok(speeds.linear_m_s > self.config.moving_above_m_s
            || speeds.angular_rad_s > self.config.moving_above_rad_s)
    }
}
