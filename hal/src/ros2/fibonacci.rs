//! `test_msgs/action/Fibonacci` as ROS 2 Jazzy defines it, and a client
//! and a server of it over our action plumbing (ros2-client's), so that
//! the plumbing the Nav2 driver and `nav2-sim` use can be checked against
//! a stock ROS 2 stack (`mavlaunch ros2-peer-check`): goal accepted,
//! feedback, result, cancel and a rejected goal.
//!
//! The rule both sides follow: goal `order` n in 1..=[`MAX_ORDER`] is
//! accepted and computed one term per period, the sequence starting
//! `[0, 1]` and growing to n + 1 terms, each step published as feedback;
//! any other order is rejected.

use std::time::Duration;

use futures::StreamExt;
use ros2_client::action::{ActionClient, AsyncActionServer, GoalEndStatus, GoalStatusEnum};
use ros2_client::action_msgs::CancelGoalResponseEnum;
use ros2_client::{ActionTypeName, Message, Name, ServiceMapping};
use serde::{Deserialize, Serialize};

use crate::ros2::{action_client_qos, action_server_qos, start_node};

/// The largest order accepted (the 47th term overflows an `int32`).
pub const MAX_ORDER: i32 = 45;

/// `test_msgs/action/Fibonacci`'s goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FibonacciGoal {
    pub order: i32,
}

/// Its result.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FibonacciResult {
    pub sequence: Vec<i32>,
}

/// Its feedback.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FibonacciFeedback {
    pub sequence: Vec<i32>,
}

impl Message for FibonacciGoal {}
impl Message for FibonacciResult {}
impl Message for FibonacciFeedback {}

/// The sequence for `order` (the rule above).
pub fn sequence(order: i32) -> Vec<i32> {
    let mut s: Vec<i32> = vec![0, 1];
    for i in 1..order.max(0) as usize {
        let next = s[i].saturating_add(s[i - 1]);
        s.push(next);
    }
    s
}

/// Why a check failed.
#[derive(Debug, thiserror::Error)]
pub enum FibonacciError {
    #[error(transparent)]
    Node(#[from] crate::ros2::NodeError),
    #[error("{0}")]
    Failed(String),
}

fn failed(message: impl Into<String>) -> FibonacciError {
    FibonacciError::Failed(message.into())
}

type FibClient = ActionClient<FibonacciGoal, FibonacciResult, FibonacciFeedback>;

fn action_name(name: &str) -> Result<Name, FibonacciError> {
    Name::parse(name).map_err(|e| failed(format!("{name:?} is not an action name: {e:?}")))
}

fn action_type() -> ActionTypeName {
    ActionTypeName::new("test_msgs", "Fibonacci")
}

/// Our action client against a Fibonacci server at `action`: a goal of
/// order 5 (accepted, feedback, the result checked), a goal of order 40
/// cancelled after its first feedback (the cancel acknowledged, the
/// result `CANCELED`), and a goal of order -1 (rejected). Each step
/// within `timeout`. Returns a line per step.
pub async fn check_client(
    domain_id: u16,
    loopback_only: bool,
    action: &str,
    timeout: Duration,
) -> Result<Vec<String>, FibonacciError> {
    let mut ros = start_node(domain_id, loopback_only, "/", "mavlaunch_fibonacci_client")?;
    let client: FibClient = ros
        .node
        .create_action_client(
            ServiceMapping::Enhanced,
            &action_name(action)?,
            &action_type(),
            action_client_qos(),
        )
        .map_err(|e| failed(format!("the action client: {e:?}")))?;
    let within =
        |what: &'static str| move |_| failed(format!("{what}: nothing within {timeout:?}"));
    tokio::time::timeout(timeout, async {
        client.goal_client().wait_for_service(&ros.node).await;
        client.result_client().wait_for_service(&ros.node).await;
        client.cancel_client().wait_for_service(&ros.node).await;
    })
    .await
    .map_err(within("finding the action server"))?;
    let mut report = Vec::new();

    // 1. Accepted, feedback, result.
    let (goal_id, response) =
        tokio::time::timeout(timeout, client.async_send_goal(FibonacciGoal { order: 5 }))
            .await
            .map_err(within("the goal of order 5"))?
            .map_err(|e| failed(format!("the goal of order 5: {e:?}")))?;
    if !response.accepted {
        return Err(failed("the goal of order 5 was rejected"));
    }
    let result = client.async_request_result(goal_id);
    futures::pin_mut!(result);
    let feedback = client.feedback_stream(goal_id);
    futures::pin_mut!(feedback);
    let mut feedbacks = 0;
    let (status, outcome) = tokio::time::timeout(timeout, async {
        loop {
            tokio::select! {
                r = &mut result => break r,
                Some(f) = feedback.next() => {
                    if f.is_ok() { feedbacks += 1; }
                }
            }
        }
    })
    .await
    .map_err(within("the result of order 5"))?
    .map_err(|e| failed(format!("the result of order 5: {e:?}")))?;
    if status != GoalStatusEnum::Succeeded || outcome.sequence != sequence(5) {
        return Err(failed(format!(
            "order 5 ended {status:?} with {:?}, not SUCCEEDED with {:?}",
            outcome.sequence,
            sequence(5)
        )));
    }
    if feedbacks == 0 {
        return Err(failed("order 5 succeeded without any feedback"));
    }
    report.push(format!(
        "goal accepted, {feedbacks} feedback(s), result {:?}",
        outcome.sequence
    ));

    // 2. Cancelled after its first feedback.
    let (goal_id, response) =
        tokio::time::timeout(timeout, client.async_send_goal(FibonacciGoal { order: 40 }))
            .await
            .map_err(within("the goal of order 40"))?
            .map_err(|e| failed(format!("the goal of order 40: {e:?}")))?;
    if !response.accepted {
        return Err(failed("the goal of order 40 was rejected"));
    }
    let result = client.async_request_result(goal_id);
    futures::pin_mut!(result);
    {
        let feedback = client.feedback_stream(goal_id);
        futures::pin_mut!(feedback);
        tokio::time::timeout(timeout, feedback.next())
            .await
            .map_err(within("the first feedback of order 40"))?;
    }
    let cancel = tokio::time::timeout(
        timeout,
        client.async_cancel_goal(goal_id, ros2_client::builtin_interfaces::Time::ZERO),
    )
    .await
    .map_err(within("the cancel"))?
    .map_err(|e| failed(format!("the cancel: {e:?}")))?;
    if cancel.return_code != CancelGoalResponseEnum::None || cancel.goals_canceling.is_empty() {
        return Err(failed(format!(
            "the cancel was answered {:?} for {} goal(s)",
            cancel.return_code,
            cancel.goals_canceling.len()
        )));
    }
    let (status, partial) = tokio::time::timeout(timeout, &mut result)
        .await
        .map_err(within("the cancelled goal's result"))?
        .map_err(|e| failed(format!("the cancelled goal's result: {e:?}")))?;
    if status != GoalStatusEnum::Canceled {
        return Err(failed(format!("the cancelled goal ended {status:?}")));
    }
    report.push(format!(
        "cancel acknowledged, the goal ended CANCELED after {} term(s)",
        partial.sequence.len()
    ));

    // 3. Rejected.
    let (_, response) =
        tokio::time::timeout(timeout, client.async_send_goal(FibonacciGoal { order: -1 }))
            .await
            .map_err(within("the goal of order -1"))?
            .map_err(|e| failed(format!("the goal of order -1: {e:?}")))?;
    if response.accepted {
        return Err(failed("the goal of order -1 was accepted"));
    }
    report.push("the goal of order -1 rejected".to_owned());
    Ok(report)
}

/// Serves Fibonacci at `action` until the future is dropped: one goal at
/// a time, one term per `period`, feedback each term, cancels honoured.
pub async fn serve(
    domain_id: u16,
    loopback_only: bool,
    action: &str,
    period: Duration,
) -> Result<(), FibonacciError> {
    let mut ros = start_node(domain_id, loopback_only, "/", "mavlaunch_fibonacci_server")?;
    let server = ros
        .node
        .create_action_server::<FibonacciGoal, FibonacciResult, FibonacciFeedback>(
            ServiceMapping::Enhanced,
            &action_name(action)?,
            &action_type(),
            action_server_qos(),
        )
        .map_err(|e| failed(format!("the action server: {e:?}")))?;
    let server = AsyncActionServer::new(server);
    // The server's entities go before the node they were made on.
    let result = serve_goals(&server, period).await;
    drop(server);
    drop(ros);
    result
}

async fn serve_goals(
    server: &AsyncActionServer<FibonacciGoal, FibonacciResult, FibonacciFeedback>,
    period: Duration,
) -> Result<(), FibonacciError> {
    loop {
        let handle = match server.receive_new_goal().await {
            Ok(h) => h,
            Err(e) => {
                tracing::warn!("fibonacci server: a goal that does not decode: {e:?}");
                continue;
            }
        };
        let Some(goal) = server.get_new_goal(handle) else {
            continue;
        };
        if !(1..=MAX_ORDER).contains(&goal.order) {
            tracing::info!("fibonacci server: order {} rejected", goal.order);
            if let Err(e) = server.reject_goal(handle).await {
                tracing::warn!("fibonacci server: rejecting: {e:?}");
            }
            continue;
        }
        let goal_id = handle.goal_id();
        let accepted = server
            .accept_goal(handle)
            .await
            .map_err(|e| failed(format!("accepting a goal: {e:?}")))?;
        let executing = server
            .start_executing_goal(accepted)
            .await
            .map_err(|e| failed(format!("starting a goal: {e:?}")))?;
        let full = sequence(goal.order);
        let mut terms = 2;
        let mut tick = tokio::time::interval(period);
        let end = loop {
            tokio::select! {
                _ = tick.tick() => {
                    let feedback = FibonacciFeedback { sequence: full[..terms].to_vec() };
                    if let Err(e) = server.publish_feedback(executing, feedback).await {
                        tracing::warn!("fibonacci server: feedback: {e:?}");
                    }
                    if terms == full.len() {
                        break GoalEndStatus::Succeeded;
                    }
                    terms += 1;
                }
                cancel = server.receive_cancel_request() => {
                    let Ok(cancel) = cancel else { continue };
                    let ours: Vec<_> = cancel.goals().filter(|g| *g == goal_id).collect();
                    if let Err(e) = server.respond_to_cancel_requests(&cancel, ours.iter().copied()).await {
                        tracing::warn!("fibonacci server: answering a cancel: {e:?}");
                    }
                    if !ours.is_empty() {
                        break GoalEndStatus::Canceled;
                    }
                }
            }
        };
        let done = terms.min(full.len());
        let result = FibonacciResult {
            sequence: full[..done].to_vec(),
        };
        if let Err(e) = server.send_result_response(executing, end, result).await {
            tracing::warn!("fibonacci server: the result: {e:?}");
        }
    }
}
