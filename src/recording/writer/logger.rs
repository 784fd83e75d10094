//! How a message reaches the SDK, and what that costs.
//!
//! Each message is encoded into one buffer the thread keeps (the SDK's
//! typed log would encode into a fresh 256 KiB stack buffer per message,
//! and copy every message larger than that to the heap), then logged on
//! its channel as bytes: the same bytes in the same records.
//!
//! When asked (`MAVLAUNCH_RECORDING_PROFILE=1` in the environment), it
//! also counts where the thread's CPU goes: per sample kind, the thread
//! CPU of turning it into messages and logging them; per topic, the
//! encoding and, apart, the SDK's log call (the MCAP write and the
//! compression of what it writes); the time between batches (waits,
//! wake-ups, the queue) and the file's close. Off, it costs one branch per
//! message. The figures go to the run's summary (`recording.profile`).

use std::collections::BTreeMap;
use std::time::Duration;

use foxglove::{Encode, PartialMetadata, RawChannel};
use serde_json::{Value, json};

use super::channels::Proto;

/// The environment variable that turns the profile on.
pub(crate) const PROFILE_ENV: &str = "MAVLAUNCH_RECORDING_PROFILE";

/// Whether the environment asks for a profile.
pub(crate) fn profile_wanted() -> bool {
    std::env::var_os(PROFILE_ENV).is_some_and(|v| v == "1")
}

fn now() -> Duration {
    crate::cpu_time::thread_cpu().unwrap_or_default()
}

#[derive(Debug, Default, Clone, Copy)]
struct TopicCost {
    messages: u64,
    bytes: u64,
    encode: Duration,
    log: Duration,
}

#[derive(Debug, Default, Clone, Copy)]
struct KindCost {
    samples: u64,
    cpu: Duration,
}

/// The buffer messages are encoded into, and the profile's counters (all
/// zero when off).
#[derive(Debug, Default)]
pub(super) struct Logger {
    buf: Vec<u8>,
    /// Messages that could not be encoded (none should be).
    pub(super) failed: u64,
    on: bool,
    topics: BTreeMap<&'static str, TopicCost>,
    kinds: BTreeMap<&'static str, KindCost>,
    between: Duration,
    close: Duration,
}

impl Logger {
    pub(super) fn new(profile: bool) -> Self {
        Self {
            on: profile,
            ..Self::default()
        }
    }

    /// Encodes `msg` and logs it on `channel` at `t_ns`.
    pub(super) fn log<T: Encode>(
        &mut self,
        topic: &'static str,
        channel: &Proto<T>,
        msg: &T,
        t_ns: u64,
    ) {
        let c0 = self.start();
        self.buf.clear();
        if let Some(n) = msg.encoded_len() {
            self.buf.reserve(n);
        }
        if msg.encode(&mut self.buf).is_err() {
            self.failed += 1;
            return;
        }
        let encode = Self::since(c0);
        self.send(topic, &channel.raw, t_ns, encode);
    }

    /// Serializes `value` as JSON and logs it on the raw `channel`.
    pub(super) fn log_json(
        &mut self,
        topic: &'static str,
        channel: &RawChannel,
        value: &impl serde::Serialize,
        t_ns: u64,
    ) {
        let c0 = self.start();
        self.buf.clear();
        if serde_json::to_writer(&mut self.buf, value).is_err() {
            self.failed += 1;
            return;
        }
        let encode = Self::since(c0);
        self.send(topic, channel, t_ns, encode);
    }

    fn send(&mut self, topic: &'static str, channel: &RawChannel, t_ns: u64, encode: Duration) {
        let c1 = self.start();
        channel.log_with_meta(&self.buf, PartialMetadata::with_log_time(t_ns));
        if self.on {
            let log = Self::since(c1);
            let c = self.topics.entry(topic).or_default();
            c.messages += 1;
            c.bytes += self.buf.len() as u64;
            c.encode += encode;
            c.log += log;
        }
    }

    /// A clock reading to time a stretch by, when on.
    pub(super) fn start(&self) -> Option<Duration> {
        self.on.then(now)
    }

    /// The thread clock since [`Self::start`]'s reading, when on.
    pub(super) fn since(start: Option<Duration>) -> Duration {
        start.map_or(Duration::ZERO, |s| now().saturating_sub(s))
    }

    /// A sample of `kind` handled in `cpu`.
    pub(super) fn handled(&mut self, kind: &'static str, cpu: Duration) {
        if self.on {
            let k = self.kinds.entry(kind).or_default();
            k.samples += 1;
            k.cpu += cpu;
        }
    }

    /// The file closed in `close`.
    pub(super) fn closed(&mut self, close: Duration) {
        self.close = close;
    }

    /// The time spent waiting and waking: of `total`, everything the
    /// thread did outside handling samples and closing.
    pub(super) fn set_between(&mut self, total: Duration) {
        if self.on {
            let handled: Duration = self.kinds.values().map(|k| k.cpu).sum();
            self.between = total.saturating_sub(handled + self.close);
        }
    }

    /// The summary's `recording.profile`; `None` when off.
    pub(super) fn summary(&self) -> Option<Value> {
        if !self.on {
            return None;
        }
        let topics: serde_json::Map<String, Value> = self
            .topics
            .iter()
            .map(|(t, c)| {
                (
                    (*t).to_owned(),
                    json!({
                        "messages": c.messages,
                        "bytes": c.bytes,
                        "encode_s": c.encode.as_secs_f64(),
                        "log_s": c.log.as_secs_f64(),
                    }),
                )
            })
            .collect();
        let kinds: serde_json::Map<String, Value> = self
            .kinds
            .iter()
            .map(|(k, c)| {
                (
                    (*k).to_owned(),
                    json!({ "samples": c.samples, "cpu_s": c.cpu.as_secs_f64() }),
                )
            })
            .collect();
        Some(json!({
            "samples": kinds,
            "topics": topics,
            "between_batches_s": self.between.as_secs_f64(),
            "close_s": self.close.as_secs_f64(),
        }))
    }
}
