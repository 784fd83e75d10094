//! One viewer of the live view as the SDK's context sees it: a sink that
//! takes the channels advertised and the messages of the channels it
//! subscribed to, into a queue bounded in bytes (the oldest dropped and
//! counted) that the viewer's connection empties.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

use foxglove::websocket::ws_protocol::server::{Status, Unadvertise, advertise};
use foxglove::websocket::ws_protocol::{JsonMessage, client};
use foxglove::{ChannelId, Context, Metadata, RawChannel, Sink, SinkId};
use tokio::sync::Notify;
use tokio_tungstenite::tungstenite::{Message, Utf8Bytes};

/// Protocol messages (advertisements, status) waiting for one viewer, at
/// most; beyond them it is cut off.
const CONTROL_BACKLOG: usize = 4096;

/// What goes out to a viewer next.
pub(super) enum Out {
    Text(Utf8Bytes),
    Data {
        subscription: u32,
        log_time: u64,
        payload: Vec<u8>,
    },
}

#[derive(Default)]
pub(super) struct Queue {
    control: VecDeque<Utf8Bytes>,
    pub(super) data: VecDeque<(u32, u64, Vec<u8>)>,
    pub(super) data_bytes: usize,
    dropped: u64,
    /// Cut off: the control backlog overflowed.
    closed: bool,
}

#[derive(Default)]
struct Subscriptions {
    by_channel: HashMap<ChannelId, u32>,
    by_id: HashMap<u32, ChannelId>,
}

/// One viewer as the context's sink: the channels advertised to it, its
/// subscriptions, and its bounded queue.
pub(super) struct Viewer {
    pub(super) sink_id: SinkId,
    pub(super) queue: Mutex<Queue>,
    wake: Notify,
    cap_bytes: usize,
    subs: Mutex<Subscriptions>,
}

pub(super) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Viewer {
    pub(super) fn new(cap_bytes: usize) -> Self {
        Self {
            sink_id: SinkId::next(),
            queue: Mutex::new(Queue::default()),
            wake: Notify::new(),
            cap_bytes,
            subs: Mutex::new(Subscriptions::default()),
        }
    }

    pub(super) fn dropped(&self) -> u64 {
        lock(&self.queue).dropped
    }

    fn control(&self, text: String) {
        let mut q = lock(&self.queue);
        if q.control.len() >= CONTROL_BACKLOG {
            q.closed = true;
        } else {
            q.control.push_back(text.into());
        }
        drop(q);
        self.wake.notify_one();
    }

    pub(super) fn note(&self, status: Status) {
        self.control(JsonMessage::to_string(&status));
    }

    /// A message for subscription `subscription`: queued behind the
    /// others, the oldest dropped (and counted) while the queue would be
    /// over its bytes.
    pub(super) fn push(&self, subscription: u32, log_time: u64, payload: &[u8]) {
        let mut q = lock(&self.queue);
        if payload.len() > self.cap_bytes {
            q.dropped += 1;
            return;
        }
        while q.data_bytes + payload.len() > self.cap_bytes {
            let Some((_, _, old)) = q.data.pop_front() else {
                break;
            };
            q.data_bytes -= old.len();
            q.dropped += 1;
        }
        q.data_bytes += payload.len();
        q.data.push_back((subscription, log_time, payload.to_vec()));
        drop(q);
        self.wake.notify_one();
    }

    /// The next message to send (protocol messages first); `None` once
    /// the viewer is cut off.
    pub(super) async fn next(&self) -> Option<Out> {
        loop {
            let notified = self.wake.notified();
            {
                let mut q = lock(&self.queue);
                if q.closed {
                    return None;
                }
                if let Some(text) = q.control.pop_front() {
                    return Some(Out::Text(text));
                }
                if let Some((subscription, log_time, payload)) = q.data.pop_front() {
                    q.data_bytes -= payload.len();
                    return Some(Out::Data {
                        subscription,
                        log_time,
                        payload,
                    });
                }
            }
            notified.await;
        }
    }

    /// What the viewer sent: subscriptions change; anything else is
    /// ignored (the view is read-only).
    pub(super) fn read(&self, ctx: &Context, message: &Message) {
        let Ok(parsed) = client::ClientMessage::try_from(message) else {
            return;
        };
        match parsed {
            client::ClientMessage::Subscribe(s) => {
                let mut added = Vec::new();
                let mut subs = lock(&self.subs);
                for sub in s.subscriptions {
                    let channel = ChannelId::new(sub.channel_id);
                    if subs.by_id.contains_key(&sub.id) || subs.by_channel.contains_key(&channel) {
                        continue;
                    }
                    subs.by_id.insert(sub.id, channel);
                    subs.by_channel.insert(channel, sub.id);
                    added.push(channel);
                }
                drop(subs);
                ctx.subscribe_channels(self.sink_id, &added);
            }
            client::ClientMessage::Unsubscribe(u) => {
                let mut removed = Vec::new();
                let mut subs = lock(&self.subs);
                for id in u.subscription_ids {
                    if let Some(channel) = subs.by_id.remove(&id) {
                        subs.by_channel.remove(&channel);
                        removed.push(channel);
                    }
                }
                drop(subs);
                ctx.unsubscribe_channels(self.sink_id, &removed);
            }
            _ => {}
        }
    }
}

impl Sink for Viewer {
    fn id(&self) -> SinkId {
        self.sink_id
    }

    fn log(
        &self,
        channel: &RawChannel,
        msg: &[u8],
        metadata: &Metadata,
    ) -> Result<(), foxglove::FoxgloveError> {
        let subscription = lock(&self.subs).by_channel.get(&channel.id()).copied();
        if let Some(subscription) = subscription {
            self.push(subscription, metadata.log_time, msg);
        }
        Ok(())
    }

    fn add_channels(&self, channels: &[&Arc<RawChannel>]) -> Option<Vec<ChannelId>> {
        // Called under the context's lock: only queued here.
        let message = advertise::advertise_channels(channels.iter().copied());
        if !message.channels.is_empty() {
            self.control(JsonMessage::to_string(&message));
        }
        // Viewers subscribe as they choose.
        None
    }

    fn remove_channel(&self, channel: &RawChannel) {
        let id = channel.id();
        let mut subs = lock(&self.subs);
        if let Some(sub) = subs.by_channel.remove(&id) {
            subs.by_id.remove(&sub);
        }
        drop(subs);
        self.control(JsonMessage::to_string(&Unadvertise::new([u64::from(id)])));
    }

    fn auto_subscribe(&self) -> bool {
        false
    }
}
