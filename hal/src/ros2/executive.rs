//! The executive's node on the ROS 2 graph: its publishers and its abort
//! service, and nothing of what they say (the executive decides that).
//!
//! Names: `<namespace>/state`, `<namespace>/launch_pose`,
//! `<namespace>/map` and the service `<namespace>/abort` (the `~/` names
//! of the README: the namespace is the executive's private one), and the
//! global `/diagnostics` and `/joint_states`. The node is
//! `<namespace>/executive`.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use futures::StreamExt;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{MessageTypeName, Name, Publisher, QosProfile, ServiceMapping, ServiceTypeName};

use super::msgs::{
    DiagnosticArray, JointState, PointCloud2, PoseStamped, StringMsg, TriggerRequest,
    TriggerResponse,
};
use crate::nav2::{NodeError, RosNode, services_qos, start_node};

/// Where the executive's node goes.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutiveNodeConfig {
    /// `ROS_DOMAIN_ID`, 0 to [`crate::nav2::MAX_DOMAIN_ID`].
    pub domain_id: u16,
    /// The private namespace (`/mavlaunch`): absolute, a ROS 2 name.
    pub namespace: String,
    /// DDS on 127.0.0.1 only (tests, same-host tools).
    pub loopback_only: bool,
}

/// Why the node or one of its entities could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ExecutiveNodeError {
    #[error(transparent)]
    Node(#[from] NodeError),
    #[error("{what} `{name}`: {message}")]
    Create {
        what: &'static str,
        name: String,
        message: String,
    },
}

/// Why one message was not published.
#[derive(Debug, thiserror::Error)]
#[error("publishing on {topic}: {message}")]
pub struct PublishError {
    pub topic: &'static str,
    pub message: String,
}

/// What answers `~/abort`: given who called (their DDS writer's GID), the
/// reply. It runs on the service's task, so it must not block.
pub type AbortHandler = Arc<dyn Fn(&str) -> TriggerResponse + Send + Sync>;

/// The state topic keeps this many past states for late joiners, so a
/// subscriber that joins mid-mission still reads the path so far.
pub const STATE_HISTORY: usize = 256;

/// `~/state`: reliable, transient-local (latched), the last
/// [`STATE_HISTORY`].
pub fn latched_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(5)),
        })
        .durability(Durability::TransientLocal)
        .history(History::KeepLast {
            depth: STATE_HISTORY,
        })
}

/// Streams: reliable (what ROS 2 tools subscribe with by default),
/// volatile, the last `depth`; a full send window waits at most 5 ms.
pub fn stream_qos(depth: usize) -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(5)),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// The running node. Publishing is synchronous and never waits more than
/// the QoS's 5 ms; drop it to leave the graph.
pub struct ExecutiveNode {
    state: Publisher<StringMsg>,
    diagnostics: Publisher<DiagnosticArray>,
    joint_states: Publisher<JointState>,
    launch_pose: Publisher<PoseStamped>,
    map: Publisher<PointCloud2>,
    abort_task: tokio::task::JoinHandle<()>,
    /// Requests to `~/abort` that did not decode.
    bad_requests: Arc<AtomicU64>,
    namespace: String,
    /// Last: the node outlives every entity made on it.
    _ros: Arc<RosNode>,
}

impl std::fmt::Debug for ExecutiveNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExecutiveNode")
            .field("namespace", &self.namespace)
            .finish()
    }
}

impl Drop for ExecutiveNode {
    fn drop(&mut self) {
        self.abort_task.abort();
    }
}

fn publisher<M: ros2_client::Message>(
    ros: &mut RosNode,
    name: &str,
    package: &str,
    type_name: &str,
    qos: &QosProfile,
) -> Result<Publisher<M>, ExecutiveNodeError> {
    let create = |what: &'static str| {
        let name = name.to_owned();
        move |message: String| ExecutiveNodeError::Create {
            what,
            name,
            message,
        }
    };
    let topic_name = Name::parse(name).map_err(|e| create("the topic name")(format!("{e:?}")))?;
    let topic = ros
        .node
        .create_topic(&topic_name, MessageTypeName::new(package, type_name), qos)
        .map_err(|e| create("the topic")(format!("{e:?}")))?;
    ros.node
        .create_publisher::<M>(&topic, Some(qos.clone()))
        .map_err(|e| create("the publisher")(format!("{e:?}")))
}

impl ExecutiveNode {
    /// Starts the node, its publishers and the abort service (a task on
    /// the current tokio runtime, which answers with `on_abort`).
    pub fn start(
        config: &ExecutiveNodeConfig,
        on_abort: AbortHandler,
    ) -> Result<Self, ExecutiveNodeError> {
        let ns = config.namespace.trim_end_matches('/').to_owned();
        let node_ns = if ns.is_empty() { "/" } else { &ns };
        let mut ros = start_node(config.domain_id, config.loopback_only, node_ns, "executive")?;
        let state = publisher(
            &mut ros,
            &format!("{ns}/state"),
            "std_msgs",
            "String",
            &latched_qos(),
        )?;
        let diagnostics = publisher(
            &mut ros,
            "/diagnostics",
            "diagnostic_msgs",
            "DiagnosticArray",
            &stream_qos(10),
        )?;
        let joint_states = publisher(
            &mut ros,
            "/joint_states",
            "sensor_msgs",
            "JointState",
            &stream_qos(10),
        )?;
        let launch_pose = publisher(
            &mut ros,
            &format!("{ns}/launch_pose"),
            "geometry_msgs",
            "PoseStamped",
            &latched_qos().history(History::KeepLast { depth: 1 }),
        )?;
        let map = publisher(
            &mut ros,
            &format!("{ns}/map"),
            "sensor_msgs",
            "PointCloud2",
            &latched_qos().history(History::KeepLast { depth: 1 }),
        )?;
        let abort_name = format!("{ns}/abort");
        let service_name = Name::parse(&abort_name).map_err(|e| ExecutiveNodeError::Create {
            what: "the service name",
            name: abort_name.clone(),
            message: format!("{e:?}"),
        })?;
        let server = ros
            .node
            .create_server::<TriggerRequest, TriggerResponse>(
                ServiceMapping::Enhanced,
                &service_name,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                services_qos(),
                services_qos(),
            )
            .map_err(|e| ExecutiveNodeError::Create {
                what: "the service",
                name: abort_name.clone(),
                message: format!("{e:?}"),
            })?;
        let ros = Arc::new(ros);
        let bad_requests = Arc::new(AtomicU64::new(0));
        let (node, bad) = (ros.clone(), bad_requests.clone());
        let abort_task = tokio::spawn(async move {
            // Locals drop in reverse: the server before the node.
            let _node = node;
            let server = server;
            let requests = server.receive_request_stream();
            futures::pin_mut!(requests);
            while let Some(request) = requests.next().await {
                match request {
                    Ok((id, _request)) => {
                        let caller = format!("{:?}", id.writer_gid);
                        let reply = on_abort(&caller);
                        if let Err(e) = server.async_send_response(id, reply).await {
                            tracing::warn!("~/abort: answering {caller}: {e:?}");
                        }
                    }
                    Err(e) => {
                        bad.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!("~/abort: a request that does not decode: {e:?}");
                    }
                }
            }
        });
        Ok(Self {
            state,
            diagnostics,
            joint_states,
            launch_pose,
            map,
            abort_task,
            bad_requests,
            namespace: ns,
            _ros: ros,
        })
    }

    /// The private namespace (`/mavlaunch`; empty for `/`).
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// Requests to `~/abort` that did not decode (ignored, unanswered).
    pub fn bad_abort_requests(&self) -> u64 {
        self.bad_requests.load(Ordering::Relaxed)
    }

    pub fn publish_state(&self, json: String) -> Result<(), PublishError> {
        self.state
            .publish(StringMsg { data: json })
            .map_err(|e| err("~/state", e))
    }

    pub fn publish_diagnostics(&self, msg: DiagnosticArray) -> Result<(), PublishError> {
        self.diagnostics
            .publish(msg)
            .map_err(|e| err("/diagnostics", e))
    }

    pub fn publish_joint_state(&self, msg: JointState) -> Result<(), PublishError> {
        self.joint_states
            .publish(msg)
            .map_err(|e| err("/joint_states", e))
    }

    pub fn publish_launch_pose(&self, msg: PoseStamped) -> Result<(), PublishError> {
        self.launch_pose
            .publish(msg)
            .map_err(|e| err("~/launch_pose", e))
    }

    pub fn publish_map(&self, msg: PointCloud2) -> Result<(), PublishError> {
        self.map.publish(msg).map_err(|e| err("~/map", e))
    }
}

fn err<E: std::fmt::Debug>(topic: &'static str, e: E) -> PublishError {
    PublishError {
        topic,
        message: format!("{e:?}"),
    }
}
