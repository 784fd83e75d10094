//! A ROS 2 node over our own DDS participant: the domain checked, and on
//! request confined to the loopback interface.

use std::net::Ipv4Addr;
use std::time::Duration;

use ros2_client::action::{ActionClientQosPolicies, ActionServerQosPolicies};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{Context, Node, NodeName, NodeOptions, QosProfile};

use super::names::MAX_DOMAIN_ID;

/// Why a node did not start.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error("ROS domain id {0} is out of range: 0 to {MAX_DOMAIN_ID}")]
    DomainId(u16),
    #[error("the DDS participant on domain {domain_id}: {message}")]
    Participant { domain_id: u16, message: String },
    #[error("the ROS 2 node `{name}`: {message}")]
    Node { name: String, message: String },
}

/// A running node: its spinner (discovery, graph events) is a tokio
/// task that the node tells to stop when it is dropped.
pub struct RosNode {
    pub node: Node,
}

/// Starts node `namespace`/`name` on `domain_id`. With `loopback_only`,
/// multicast and the advertised unicast locators are limited to
/// 127.0.0.1, and discovery reaches same-host peers by unicast to
/// 127.0.0.1: no datagram leaves the machine.
pub fn start_node(
    domain_id: u16,
    loopback_only: bool,
    namespace: &str,
    name: &str,
) -> Result<RosNode, NodeError> {
    if domain_id > MAX_DOMAIN_ID {
        return Err(NodeError::DomainId(domain_id));
    }
    let mut builder = DomainParticipantBuilder::new(domain_id);
    if loopback_only {
        builder = builder
            .with_only_networks([Ipv4Addr::LOCALHOST])
            .same_host_loopback(true);
    }
    let participant = builder.build().map_err(|e| NodeError::Participant {
        domain_id,
        message: format!("{e:?}"),
    })?;
    let context =
        Context::from_domain_participant(participant).map_err(|e| NodeError::Participant {
            domain_id,
            message: format!("{e:?}"),
        })?;
    let node_error = |message: String| NodeError::Node {
        name: format!("{namespace}/{name}"),
        message,
    };
    let node_name = NodeName::new(namespace, name).map_err(|e| node_error(format!("{e:?}")))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| node_error(format!("{e:?}")))?;
    let spinner = node.spinner().map_err(|e| node_error(format!("{e:?}")))?;
    tokio::spawn(async move {
        if let Err(e) = spinner.spin().await {
            tracing::warn!("ROS 2 spinner ended: {e:?}");
        }
    });
    Ok(RosNode { node })
}

/// ROS 2's default profile for topics (rclpy's and rclcpp's
/// `create_publisher(…, 10)`): reliable, volatile, the last 10. A
/// publisher with it serves reliable and best-effort subscribers alike.
pub fn topic_default_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(100)),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// ROS 2's default profile for services (and actions' services): the
/// topics' default.
pub fn services_qos() -> QosProfile {
    topic_default_qos()
}

/// An action's status topic: reliable, transient-local, the last 1.
pub fn status_qos() -> QosProfile {
    services_qos()
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

/// An action client's profiles: its services and feedback
/// [`services_qos`], its status [`status_qos`].
pub fn action_client_qos() -> ActionClientQosPolicies {
    ActionClientQosPolicies {
        goal_service: services_qos(),
        result_service: services_qos(),
        cancel_service: services_qos(),
        feedback_subscription: services_qos(),
        status_subscription: status_qos(),
    }
}

/// An action server's profiles, the client's counterparts
/// ([`action_client_qos`]).
pub fn action_server_qos() -> ActionServerQosPolicies {
    ActionServerQosPolicies {
        goal_service: services_qos(),
        result_service: services_qos(),
        cancel_service: services_qos(),
        feedback_publisher: services_qos(),
        status_publisher: status_qos(),
    }
}

/// A sensor-style stream: best effort, the last 5. A subscriber with it
/// hears best-effort and reliable publishers alike (AMCL's pose is
/// reliable and transient-local).
pub fn sensor_qos() -> QosProfile {
    QosProfile::subscription_default().history(History::KeepLast { depth: 5 })
}
