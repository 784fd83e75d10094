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

use mavlaunch_hal::ros2::msgs::{
    DiagnosticArray, JointState, PointCloud2, PoseStamped, StringMsg, TriggerRequest,
    TriggerResponse,
};
use mavlaunch_hal::ros2::{NodeError, RosNode, services_qos, start_node};

/// Where the executive's node goes.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutiveNodeConfig {
    /// `ROS_DOMAIN_ID`, 0 to [`mavlaunch_hal::ros2::MAX_DOMAIN_ID`].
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
        send(&self.state, "~/state", StringMsg { data: json })
    }

    pub fn publish_diagnostics(&self, msg: DiagnosticArray) -> Result<(), PublishError> {
        send(&self.diagnostics, "/diagnostics", msg)
    }

    pub fn publish_joint_state(&self, msg: JointState) -> Result<(), PublishError> {
        send(&self.joint_states, "/joint_states", msg)
    }

    pub fn publish_launch_pose(&self, msg: PoseStamped) -> Result<(), PublishError> {
        send(&self.launch_pose, "~/launch_pose", msg)
    }

    pub fn publish_map(&self, msg: PointCloud2) -> Result<(), PublishError> {
        send(&self.map, "~/map", msg)
    }
}

/// Publishes `msg` with `publisher`, on `topic` (as errors name it).
fn send<M: ros2_client::Message + std::fmt::Debug>(
    publisher: &Publisher<M>,
    topic: &'static str,
    msg: M,
) -> Result<(), PublishError> {
    publisher.publish(msg).map_err(|e| PublishError {
        topic,
        message: format!("{e:?}"),
    })
}

#[cfg(test)]
mod tests {
    //! The executive's node over DDS on loopback (each test on its own ROS
    //! domain).

    use std::sync::Arc;
    use std::time::Duration;

    use ros2_client::{Message, Name, ServiceMapping, ServiceTypeName};
    use serde::{Deserialize, Serialize};

    use super::*;

    fn config(domain_id: u16) -> ExecutiveNodeConfig {
        ExecutiveNodeConfig {
            domain_id,
            namespace: "/mavlaunch_test".into(),
            loopback_only: true,
        }
    }

    /// A client of the `std_srvs/Trigger` service `name` whose requests
    /// are `Q`s, whatever they are.
    fn trigger_client<Q: Message + Clone + 'static>(
        ros: &mut RosNode,
        name: &Name,
    ) -> ros2_client::Client<Q, TriggerResponse> {
        ros.node
            .create_client::<Q, TriggerResponse>(
                ServiceMapping::Enhanced,
                name,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                services_qos(),
                services_qos(),
            )
            .expect("client")
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_abort_service_answers_and_a_malformed_request_is_counted_not_fatal() {
        let calls = Arc::new(std::sync::atomic::AtomicU32::new(0));
        let counted = calls.clone();
        let handler: AbortHandler = Arc::new(move |caller: &str| {
            counted.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            TriggerResponse {
                success: false,
                message: format!("refused for {}", !caller.is_empty()),
            }
        });
        let node = ExecutiveNode::start(&config(140), handler).expect("node");

        // A client whose request is no Trigger request: zero bytes.
        #[derive(Debug, Clone, Serialize, Deserialize)]
        struct Nothing;
        impl Message for Nothing {}
        let mut ros = start_node(140, true, "/", "caller").expect("node");
        let name = Name::parse("/mavlaunch_test/abort").expect("name");
        let liar = trigger_client::<Nothing>(&mut ros, &name);
        let client = trigger_client::<TriggerRequest>(&mut ros, &name);
        tokio::time::timeout(Duration::from_secs(10), async {
            liar.wait_for_service(&ros.node).await;
            client.wait_for_service(&ros.node).await;
        })
        .await
        .expect("the service is found");
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        while node.bad_abort_requests() == 0 {
            liar.send_request(Nothing).expect("sent");
            tokio::time::sleep(Duration::from_millis(100)).await;
            assert!(tokio::time::Instant::now() < deadline, "never counted");
        }
        assert_eq!(calls.load(std::sync::atomic::Ordering::SeqCst), 0);
        let reply = tokio::time::timeout(
            Duration::from_secs(10),
            client.async_call_service(TriggerRequest::default()),
        )
        .await
        .expect("in time")
        .expect("answered");
        assert!(!reply.success);
        assert_eq!(reply.message, "refused for true");
        assert_eq!(calls.load(std::sync::atomic::Ordering::SeqCst), 1);
    }

    #[test]
    fn a_domain_id_out_of_range_is_refused_with_its_number() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        let handler: AbortHandler = Arc::new(|_: &str| TriggerResponse::default());
        let e = rt
            .block_on(async { ExecutiveNode::start(&config(233), handler).map(|_| ()) })
            .expect_err("out of range");
        assert_eq!(e.to_string(), "ROS domain id 233 is out of range: 0 to 232");
    }
}
