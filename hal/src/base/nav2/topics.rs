//! The driver's topics: a subscription whose latest decoded sample goes
//! into a watch, with the samples it could not take counted.

use std::sync::Arc;
use std::time::Duration;

use futures::StreamExt;
use ros2_client::{MessageTypeName, Name};
use tokio::sync::watch;
use tokio::time::Instant;

use crate::ros2::msgs::PoseError;
use crate::ros2::{RosNode, sensor_qos};
use crate::{Device, Error, Result};

/// Why a sample on a topic was ignored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(crate) enum BadSample {
    #[error("a sample that does not decode: {0}")]
    Undecodable(String),
    #[error("a pose in frame {got:?}, not {want:?}")]
    Frame { got: String, want: String },
    #[error(transparent)]
    Pose(#[from] PoseError),
    #[error("a twist that is not finite")]
    TwistNotFinite,
}

/// The latest sample of a topic (decoded) and what went wrong reading it.
#[derive(Debug, Clone)]
pub(crate) struct Latest<T> {
    /// The value and when it arrived (tokio time).
    pub latest: Option<(T, Instant)>,
    /// Samples that did not decode or held no value, and the last reason.
    pub bad_samples: u64,
    pub last_bad: Option<BadSample>,
}

impl<T> Default for Latest<T> {
    fn default() -> Self {
        Self {
            latest: None,
            bad_samples: 0,
            last_bad: None,
        }
    }
}

impl<T: Copy> Latest<T> {
    /// The value if it is at most `max_age` old; else why not, for `op`
    /// (`what`: "pose on /amcl_pose").
    pub(super) fn fresh(&self, op: &str, what: &str, max_age: Duration) -> Result<T> {
        let bad = match (&self.last_bad, self.bad_samples) {
            (Some(why), n) => format!("; {n} bad sample(s) ignored, the last {why}"),
            _ => String::new(),
        };
        match self.latest {
            Some((value, at)) if at.elapsed() <= max_age => Ok(value),
            Some((_, at)) => Err(Error::timeout(
                Device::Base,
                format!(
                    "{op}: the {what} is stale: {:.1} s old, the limit is {:.1} s{bad}",
                    at.elapsed().as_secs_f64(),
                    max_age.as_secs_f64()
                ),
            )),
            None => Err(Error::timeout(
                Device::Base,
                format!("{op}: no {what} yet{bad}"),
            )),
        }
    }
}

/// The base's speeds from an odometry twist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Speeds {
    pub linear_m_s: f64,
    pub angular_rad_s: f64,
}

/// A subscription to `topic` whose latest sample, decoded by `decode`,
/// goes into a watch once spawned.
pub(super) struct Listener<M: ros2_client::Message, T, F> {
    topic: String,
    subscription: ros2_client::Subscription<M>,
    decode: F,
    _value: std::marker::PhantomData<fn() -> T>,
}

/// Subscribes to `topic` (of ROS type `type_name`).
pub(super) fn listen<M, T, F>(
    ros: &mut RosNode,
    topic: &str,
    type_name: MessageTypeName,
    decode: F,
) -> Result<Listener<M, T, F>>
where
    M: ros2_client::Message + Send + Sync + 'static,
    T: Send + Sync + 'static,
    F: Fn(M) -> std::result::Result<T, BadSample> + Send + 'static,
{
    let name = Name::parse(topic)
        .map_err(|e| Error::rejected(Device::Base, format!("connect: topic {topic:?}: {e:?}")))?;
    let ros_topic = ros
        .node
        .create_topic(&name, type_name, &sensor_qos())
        .map_err(|e| Error::disconnected(Device::Base, format!("connect: topic {topic}: {e:?}")))?;
    let subscription = ros
        .node
        .create_subscription::<M>(&ros_topic, Some(sensor_qos()))
        .map_err(|e| {
            Error::disconnected(
                Device::Base,
                format!("connect: the subscription to {topic}: {e:?}"),
            )
        })?;
    Ok(Listener {
        topic: topic.to_owned(),
        subscription,
        decode,
        _value: std::marker::PhantomData,
    })
}

impl<M, T, F> Listener<M, T, F>
where
    M: ros2_client::Message + Send + Sync + 'static,
    T: Send + Sync + 'static,
    F: Fn(M) -> std::result::Result<T, BadSample> + Send + 'static,
{
    /// Reads the topic into the watch returned until the task is
    /// aborted; the task holds the node.
    pub(super) fn spawn(
        self,
        node: Arc<RosNode>,
    ) -> (watch::Receiver<Latest<T>>, tokio::task::JoinHandle<()>) {
        let Self {
            topic,
            subscription,
            decode,
            ..
        } = self;
        let (tx, rx) = watch::channel(Latest::default());
        let task = tokio::spawn(async move {
            // Locals drop in reverse: the subscription before the node.
            let _node = node;
            let subscription = subscription;
            let stream = subscription.async_stream();
            futures::pin_mut!(stream);
            while let Some(sample) = stream.next().await {
                let outcome = match sample {
                    Ok((msg, _info)) => decode(msg),
                    Err(e) => Err(BadSample::Undecodable(format!("{e:?}"))),
                };
                match outcome {
                    Ok(value) => tx.send_modify(|s| s.latest = Some((value, Instant::now()))),
                    Err(why) => {
                        tracing::debug!("nav2 base: ignored on {topic}: {why}");
                        tx.send_modify(|s| {
                            s.bad_samples += 1;
                            s.last_bad = Some(why);
                        });
                    }
                }
            }
        });
        (rx, task)
    }
}
