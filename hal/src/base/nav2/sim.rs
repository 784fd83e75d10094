//! A simulated Nav2: the `NavigateToPose` action server, the pose topic
//! and the odometry over ROS 2, backed by the simulated base, as
//! `mavlaunch nav2-sim` serves it and `run` starts it in-process on
//! loopback.
//!
//! As Nav2's own action server does, a new goal while one executes is
//! accepted and preempts it: the older goal ends `ABORTED` with an empty
//! result and the base drives on to the new one.

use std::sync::Arc;
use std::time::Duration;

use ros2_client::action::{AsyncActionServer, ExecutingGoalHandle, GoalEndStatus, GoalId};
use ros2_client::{ActionTypeName, MessageTypeName, Name, ServiceMapping};
use tokio::sync::{Mutex, Notify, mpsc};
use tokio::time::Instant;

use crate::device::{MobileBase, Progress};
use crate::sim::SimBase;
use crate::{Pose, Result};

use super::config::Nav2Config;
use super::msgs::{NavigateToPoseFeedback, NavigateToPoseGoal, NavigateToPoseResult, error_code};
use crate::ros2::msgs::{
    Header, Odometry, PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped, RosDuration,
    RosPose, Time, Twist, TwistWithCovariance, Vector3,
};
use crate::ros2::{NodeError, RosNode, action_server_qos, start_node, topic_default_qos};

type NavServer =
    AsyncActionServer<NavigateToPoseGoal, NavigateToPoseResult, NavigateToPoseFeedback>;

/// What the simulated Nav2 does wrong, for tests.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Nav2SimFaults {
    /// Each goal ends `ABORTED` this long after it started, with
    /// `abort_error_code` and `abort_error_msg`.
    pub abort_after: Option<Duration>,
    pub abort_error_code: u16,
    pub abort_error_msg: String,
    /// Goals are refused.
    pub refuse_goals: bool,
}

/// The simulated Nav2's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Nav2SimConfig {
    pub domain_id: u16,
    pub action: String,
    pub frame_id: String,
    pub pose_topic: String,
    /// `nav_msgs/Odometry`: frame `odom` (here the same as the map
    /// frame), child `base_link`, the twist from the base's motion.
    pub odom_topic: String,
    /// How often the pose, the odometry and each goal's feedback are
    /// published.
    pub publish_period: Duration,
    pub loopback_only: bool,
    pub faults: Nav2SimFaults,
}

impl Default for Nav2SimConfig {
    /// Nav2's stock names, as the driver's defaults have them.
    fn default() -> Self {
        let driver = Nav2Config::default();
        Self {
            domain_id: driver.domain_id,
            action: driver.action,
            frame_id: driver.frame_id,
            pose_topic: driver.pose_topic,
            odom_topic: driver.odom_topic,
            publish_period: Duration::from_millis(100),
            loopback_only: driver.loopback_only,
            faults: Nav2SimFaults::default(),
        }
    }
}

/// Why the simulated Nav2 did not start.
#[derive(Debug, thiserror::Error)]
pub enum Nav2SimError {
    #[error(transparent)]
    Node(#[from] NodeError),
    #[error("{what}: {message}")]
    Create { what: &'static str, message: String },
}

/// The running simulator: it stops when this is dropped.
pub struct Nav2Sim {
    task: Option<tokio::task::JoinHandle<()>>,
}

impl Nav2Sim {
    /// Starts it over `base`.
    pub fn spawn(base: SimBase, config: Nav2SimConfig) -> Result<Self, Nav2SimError> {
        let create = |what: &'static str| {
            move |e: ros2_client::CreateError| Nav2SimError::Create {
                what,
                message: format!("{e:?}"),
            }
        };
        let name = |what: &'static str, n: &str| {
            Name::parse(n).map_err(|e| Nav2SimError::Create {
                what,
                message: format!("{n:?}: {e:?}"),
            })
        };
        let mut ros = start_node(config.domain_id, config.loopback_only, "/", "bt_navigator")?;
        let server = ros
            .node
            .create_action_server(
                ServiceMapping::Enhanced,
                &name("the action name", &config.action)?,
                &ActionTypeName::new("nav2_msgs", "NavigateToPose"),
                action_server_qos(),
            )
            .map_err(create("the action server"))?;
        // The topics are published reliable (ROS 2's default), so that
        // best-effort and reliable subscribers alike hear them.
        fn publisher<M: ros2_client::Message>(
            ros: &mut RosNode,
            what: &'static str,
            topic: &str,
            type_name: MessageTypeName,
        ) -> Result<ros2_client::Publisher<M>, Nav2SimError> {
            let failed = |e: ros2_client::CreateError| Nav2SimError::Create {
                what,
                message: format!("{topic}: {e:?}"),
            };
            let name = Name::parse(topic).map_err(|e| Nav2SimError::Create {
                what,
                message: format!("{topic:?}: {e:?}"),
            })?;
            let topic = ros
                .node
                .create_topic(&name, type_name, &topic_default_qos())
                .map_err(failed)?;
            ros.node
                .create_publisher::<M>(&topic, Some(topic_default_qos()))
                .map_err(failed)
        }
        let pose_publisher = publisher::<PoseWithCovarianceStamped>(
            &mut ros,
            "the pose publisher",
            &config.pose_topic,
            MessageTypeName::new("geometry_msgs", "PoseWithCovarianceStamped"),
        )?;
        let odom_publisher = publisher::<Odometry>(
            &mut ros,
            "the odometry publisher",
            &config.odom_topic,
            MessageTypeName::new("nav_msgs", "Odometry"),
        )?;
        let server = Arc::new(AsyncActionServer::new(server));
        let read_pose = Arc::new(base.pose_reader());
        let base = Arc::new(Mutex::new(base));
        let task = tokio::spawn(serve(
            Arc::new(ros),
            server,
            Publishers {
                pose: pose_publisher,
                odom: odom_publisher,
            },
            base,
            read_pose,
            config,
        ));
        Ok(Self { task: Some(task) })
    }

    /// The simulator's task, for an owner that aborts it when done (the
    /// simulator then no longer stops when this handle is dropped).
    pub fn into_task(mut self) -> Option<tokio::task::JoinHandle<()>> {
        self.task.take()
    }
}

impl Drop for Nav2Sim {
    fn drop(&mut self) {
        if let Some(task) = &self.task {
            task.abort();
        }
    }
}

type ReadPose = Arc<dyn Fn() -> (Pose, bool) + Send + Sync>;

fn stamped(pose: &Pose, frame: &str) -> PoseStamped {
    PoseStamped {
        header: Header {
            stamp: Time::now(),
            frame_id: frame.to_owned(),
        },
        pose: RosPose::from_pose(pose),
    }
}

struct Publishers {
    pose: ros2_client::Publisher<PoseWithCovarianceStamped>,
    odom: ros2_client::Publisher<Odometry>,
}

/// What tells an executing goal to end.
#[derive(Default)]
struct GoalControl {
    /// A client's cancel: stop the base, end `CANCELED`.
    cancel: Notify,
    /// A newer goal: leave the base to it, end `ABORTED` (empty result).
    preempt: Notify,
}

/// The base's twist in its own frame between two poses `dt_s` apart.
fn twist_between(before: &Pose, after: &Pose, dt_s: f64) -> Twist {
    if dt_s <= 0.0 {
        return Twist::default();
    }
    let world_velocity = (after.translation.vector - before.translation.vector) / dt_s;
    let linear = after.rotation.inverse() * world_velocity;
    let angular = (before.rotation.inverse() * after.rotation).scaled_axis() / dt_s;
    let v = |v: nalgebra::Vector3<f64>| Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    };
    Twist {
        linear: v(linear),
        angular: v(angular),
    }
}

async fn serve(
    ros: Arc<RosNode>,
    server: Arc<NavServer>,
    publishers: Publishers,
    base: Arc<Mutex<SimBase>>,
    read_pose: ReadPose,
    config: Nav2SimConfig,
) {
    // Locals drop in reverse order: the goals' tasks (aborted with the
    // set), then the entities, then the node they were made on.
    let ros = ros;
    let server = server;
    let publishers = publishers;
    let mut goals = tokio::task::JoinSet::new();
    let config = Arc::new(config);
    // The goals executing (a preempted one until its task ends), each
    // with what tells it to end.
    let mut executing: Vec<(GoalId, Arc<GoalControl>)> = Vec::new();
    // The pose at the last tick, for the odometry's twist.
    let mut last_tick: Option<(Pose, Instant)> = None;
    let (ended_tx, mut ended_rx) = mpsc::unbounded_channel::<GoalId>();
    let mut tick = tokio::time::interval(config.publish_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            goal = server.receive_new_goal() => {
                let Ok(handle) = goal else {
                    tracing::debug!("nav2-sim: a goal request that does not decode");
                    continue;
                };
                let Some(goal) = server.get_new_goal(handle.clone()) else { continue };
                let refusal = if config.faults.refuse_goals {
                    Some("refusing goals (fault injected)".to_owned())
                } else if goal.pose.header.frame_id != config.frame_id {
                    Some(format!("goal in frame {:?}, not {:?}", goal.pose.header.frame_id, config.frame_id))
                } else if let Err(e) = goal.pose.pose.to_pose() {
                    Some(format!("the goal's pose: {e}"))
                } else {
                    None
                };
                if let Some(why) = refusal {
                    tracing::info!("nav2-sim: goal refused: {why}");
                    if let Err(e) = server.reject_goal(handle).await {
                        tracing::warn!("nav2-sim: rejecting a goal: {e:?}");
                    }
                    continue;
                }
                let goal_id = handle.goal_id();
                let accepted = match server.accept_goal(handle).await {
                    Ok(a) => a,
                    Err(e) => { tracing::warn!("nav2-sim: accepting a goal: {e:?}"); continue; }
                };
                let executing_handle = match server.start_executing_goal(accepted).await {
                    Ok(h) => h,
                    Err(e) => { tracing::warn!("nav2-sim: starting a goal: {e:?}"); continue; }
                };
                // Nav2's way: the newer goal preempts the ones executing.
                for (_, older) in &executing {
                    older.preempt.notify_one();
                }
                let control = Arc::new(GoalControl::default());
                executing.push((goal_id, control.clone()));
                goals.spawn(run_goal(GoalRun {
                    _ros: ros.clone(),
                    server: server.clone(),
                    handle: executing_handle,
                    goal,
                    base: base.clone(),
                    read_pose: read_pose.clone(),
                    config: config.clone(),
                    control,
                    ended: ended_tx.clone(),
                }));
            }
            request = server.receive_cancel_request() => {
                let Ok(request) = request else {
                    tracing::debug!("nav2-sim: a cancel request that does not decode");
                    continue;
                };
                let cancelling: Vec<GoalId> = request
                    .goals()
                    .filter(|g| executing.iter().any(|(e, _)| e == g))
                    .collect();
                if let Err(e) = server.respond_to_cancel_requests(&request, cancelling.iter().copied()).await {
                    tracing::warn!("nav2-sim: answering a cancel: {e:?}");
                }
                for (g, control) in &executing {
                    if cancelling.contains(g) {
                        control.cancel.notify_one();
                    }
                }
            }
            Some(goal_id) = ended_rx.recv() => {
                executing.retain(|(g, _)| *g != goal_id);
            }
            Some(_) = goals.join_next(), if !goals.is_empty() => {}
            _ = tick.tick() => {
                let (pose, moving) = read_pose();
                let now = Instant::now();
                let twist = match last_tick {
                    Some((before, at)) if moving => twist_between(&before, &pose, (now - at).as_secs_f64()),
                    _ => Twist::default(),
                };
                last_tick = Some((pose, now));
                let mut covariance = [[0.0; 6]; 6];
                for (i, row) in covariance.iter_mut().enumerate() {
                    row[i] = 1e-4;
                }
                let stamp = Time::now();
                let msg = PoseWithCovarianceStamped {
                    header: Header { stamp, frame_id: config.frame_id.clone() },
                    pose: PoseWithCovariance { pose: RosPose::from_pose(&pose), covariance },
                };
                if let Err(e) = publishers.pose.publish(msg) {
                    tracing::debug!("nav2-sim: publishing the pose: {e:?}");
                }
                let odom = Odometry {
                    header: Header { stamp, frame_id: "odom".into() },
                    child_frame_id: "base_link".into(),
                    pose: PoseWithCovariance { pose: RosPose::from_pose(&pose), covariance },
                    twist: TwistWithCovariance { twist, covariance },
                };
                if let Err(e) = publishers.odom.publish(odom) {
                    tracing::debug!("nav2-sim: publishing the odometry: {e:?}");
                }
            }
        }
    }
}

struct GoalRun {
    /// Dropped last: the node outlives the server's entities.
    _ros: Arc<RosNode>,
    server: Arc<NavServer>,
    handle: ExecutingGoalHandle<NavigateToPoseGoal>,
    goal: NavigateToPoseGoal,
    base: Arc<Mutex<SimBase>>,
    read_pose: ReadPose,
    config: Arc<Nav2SimConfig>,
    control: Arc<GoalControl>,
    ended: mpsc::UnboundedSender<GoalId>,
}

/// How a goal's drive ended.
enum End {
    Reached,
    Failed(String),
    Aborted,
    Cancelled,
    Preempted,
}

async fn run_goal(run: GoalRun) {
    let GoalRun {
        _ros,
        server,
        handle,
        goal,
        base,
        read_pose,
        config,
        control,
        ended,
    } = run;
    let goal_id = handle.goal_id();
    let Ok(world_from_goal) = goal.pose.pose.to_pose() else {
        return;
    };
    let started = Instant::now();
    let mut base = base.lock().await;
    let end = {
        let (progress, _rx) = Progress::channel();
        let drive = base.navigate(&world_from_goal, &progress);
        futures::pin_mut!(drive);
        let mut tick = tokio::time::interval(config.publish_period);
        let abort_at = config.faults.abort_after.map(|d| started + d);
        loop {
            tokio::select! {
                r = &mut drive => break match r {
                    Ok(_) => End::Reached,
                    Err(e) => End::Failed(e.message().to_owned()),
                },
                () = control.cancel.notified() => break End::Cancelled,
                () = control.preempt.notified() => break End::Preempted,
                () = sleep_until_opt(abort_at) => break End::Aborted,
                _ = tick.tick() => {
                    let (pose, _) = read_pose();
                    let d = pose.translation.vector.xy() - world_from_goal.translation.vector.xy();
                    let feedback = NavigateToPoseFeedback {
                        current_pose: stamped(&pose, &config.frame_id),
                        navigation_time: RosDuration::from_secs_f64(started.elapsed().as_secs_f64()),
                        estimated_time_remaining: RosDuration::from_secs_f64(d.norm() / 0.5),
                        number_of_recoveries: 0,
                        distance_remaining: d.norm() as f32,
                    };
                    if let Err(e) = server.publish_feedback(handle.clone(), feedback).await {
                        tracing::debug!("nav2-sim: feedback: {e:?}");
                    }
                }
            }
        }
    };
    // A preempted goal leaves the base to the newer goal.
    if !matches!(end, End::Reached | End::Preempted)
        && let Err(e) = base.stop().await
    {
        tracing::warn!("nav2-sim: stopping the base: {e}");
    }
    drop(base);
    let (status, result) = match end {
        End::Reached => (GoalEndStatus::Succeeded, NavigateToPoseResult::default()),
        End::Cancelled => (GoalEndStatus::Canceled, NavigateToPoseResult::default()),
        End::Preempted => (GoalEndStatus::Aborted, NavigateToPoseResult::default()),
        End::Failed(why) => (
            GoalEndStatus::Aborted,
            NavigateToPoseResult {
                error_code: error_code::UNKNOWN,
                error_msg: why,
            },
        ),
        End::Aborted => (
            GoalEndStatus::Aborted,
            NavigateToPoseResult {
                error_code: config.faults.abort_error_code,
                error_msg: config.faults.abort_error_msg.clone(),
            },
        ),
    };
    let _ = ended.send(goal_id);
    if let Err(e) = server.send_result_response(handle, status, result).await {
        tracing::warn!("nav2-sim: sending a result: {e:?}");
    }
}

async fn sleep_until_opt(at: Option<Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}
