//! The recording's channels: one per topic of [`super::super::TOPICS`],
//! each with its Foxglove schema (the protobuf ones from the SDK's types,
//! the JSON ones with an open schema). Every one is logged as bytes the
//! writer encoded into its own reused buffer (see [`super::logger`]).

use std::sync::Arc;

use foxglove::messages::{
    CompressedVideo, FrameTransforms, Log, PointCloud, PoseInFrame, SceneUpdate,
};
use foxglove::{Context, Encode, RawChannel};

/// A protobuf channel: made as the SDK makes a typed channel (the same
/// schema, encoding and channel record in the file), logged as bytes.
pub(super) struct Proto<T> {
    pub(super) raw: Arc<RawChannel>,
    message: std::marker::PhantomData<fn(&T)>,
}

impl<T: Encode> Proto<T> {
    fn new(ctx: &Arc<Context>, topic: &str) -> Self {
        Self {
            raw: ctx.channel_builder(topic).build::<T>().into_inner(),
            message: std::marker::PhantomData,
        }
    }
}

/// The channels, made in [`super::TOPICS`]' order.
pub(super) struct Channels {
    pub(super) tf: Proto<FrameTransforms>,
    pub(super) scene_carrier: Proto<SceneUpdate>,
    pub(super) scene_arm: Proto<SceneUpdate>,
    pub(super) occupied: Proto<SceneUpdate>,
    pub(super) unknown: Proto<SceneUpdate>,
    pub(super) scan: Proto<PointCloud>,
    pub(super) candidates: Proto<SceneUpdate>,
    pub(super) choice: Proto<PoseInFrame>,
    pub(super) takeoff_volume: Proto<SceneUpdate>,
    pub(super) trajectory: Proto<SceneUpdate>,
    pub(super) mav_pose: Proto<PoseInFrame>,
    pub(super) mav_state: Arc<RawChannel>,
    pub(super) mav_dip: Arc<RawChannel>,
    pub(super) video: Proto<CompressedVideo>,
    pub(super) events: Proto<Log>,
    pub(super) state: Arc<RawChannel>,
    pub(super) recording: Arc<RawChannel>,
}

/// A channel the recording could not open.
#[derive(Debug, thiserror::Error)]
#[error("the channel {topic}: {source}")]
pub(super) struct ChannelError {
    topic: String,
    #[source]
    source: foxglove::FoxgloveError,
}

fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
) -> Result<Arc<RawChannel>, ChannelError> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(foxglove::Schema::new(
            name,
            "jsonschema",
            br#"{"type":"object"}"#.as_slice(),
        ))
        .build_raw()
        .map_err(|source| ChannelError {
            topic: topic.to_owned(),
            source,
        })
}

impl Channels {
    pub(super) fn new(ctx: &Arc<Context>) -> Result<Self, ChannelError> {
        Ok(Self {
            tf: Proto::new(ctx, "/tf"),
            scene_carrier: Proto::new(ctx, "/scene/carrier"),
            scene_arm: Proto::new(ctx, "/scene/arm"),
            occupied: Proto::new(ctx, "/map/occupied"),
            unknown: Proto::new(ctx, "/map/unknown_in_region"),
            scan: Proto::new(ctx, "/scan"),
            candidates: Proto::new(ctx, "/launch/candidates"),
            choice: Proto::new(ctx, "/launch/choice"),
            takeoff_volume: Proto::new(ctx, "/launch/takeoff_volume"),
            trajectory: Proto::new(ctx, "/launch/trajectory"),
            mav_pose: Proto::new(ctx, "/mav/telemetry"),
            mav_state: json_channel(ctx, "/mav/state", "mavlaunch.MavState")?,
            mav_dip: json_channel(ctx, "/mav/dip", "mavlaunch.Dip")?,
            video: Proto::new(ctx, "/scout/video"),
            events: Proto::new(ctx, "/events"),
            state: json_channel(ctx, "/state", "mavlaunch.State")?,
            recording: json_channel(ctx, "/recording", "mavlaunch.Recording")?,
        })
    }
}
