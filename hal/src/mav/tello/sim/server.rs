//! The simulated Tello's UDP side: the command socket (SDK mode, reads,
//! controls, a command ignored while a motion runs), the state stream and
//! the video to the client's ports, and the link's faults (loss,
//! duplication, delay, reordering, link loss) on the command link and the
//! state stream. What the controls mean is the drone's (`model.rs`).

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand_chacha::ChaCha8Rng;
use rand_core::Rng;
use tokio::net::UdpSocket;
use tokio::sync::oneshot;
use tokio::time::Instant;

use super::model::{Activity, Control, Drone, parse_arg};
use super::{
    ExecutedCommand, REORDER_HOLD, Shared, TICK, TelloSimConfig, VIDEO_CLIP, VIDEO_CLIP_FPS,
    VIDEO_CLIP_FRAMES, VIDEO_DATAGRAM_LEN, lock,
};
use crate::text::Escaped;

pub(super) struct Datagram {
    due: Instant,
    payload: Vec<u8>,
    peer: SocketAddr,
}

pub(super) struct Held {
    datagram: Datagram,
    since: Instant,
}

pub(super) struct Video {
    to: SocketAddr,
    offset: usize,
    loops: u32,
    next: Instant,
}

pub(super) struct Sim {
    pub(super) config: TelloSimConfig,
    pub(super) rng: ChaCha8Rng,
    pub(super) socket: UdpSocket,
    pub(super) shared: Arc<Mutex<Shared>>,
    pub(super) started: Instant,
    pub(super) sdk_mode: bool,
    pub(super) client: Option<SocketAddr>,
    pub(super) drone: Drone,
    pub(super) inbound: VecDeque<Datagram>,
    pub(super) outbound: VecDeque<Datagram>,
    pub(super) held_in: Option<Held>,
    pub(super) held_out: Option<Held>,
    pub(super) next_state: Instant,
    pub(super) video: Option<Video>,
}

impl Sim {
    fn unit(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn chance_pct(&mut self, pct: f64) -> bool {
        pct > 0.0 && self.unit() * 100.0 < pct
    }
    fn link_lost(&self, now: Instant) -> bool {
        self.config
            .faults
            .link_loss_after_s
            .is_some_and(|after| now.duration_since(self.started).as_secs_f64() >= after)
    }
    fn delay(&mut self) -> Duration {
        let f = &self.config.faults;
        let (fixed, jitter) = (f.delay_s.max(0.0), f.jitter_s.max(0.0));
        let extra = if jitter > 0.0 {
            self.unit() * jitter
        } else {
            0.0
        };
        Duration::from_secs_f64((fixed + extra).min(3600.0))
    }
    pub(super) async fn run(mut self, mut stop: oneshot::Receiver<()>) {
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut buf = vec![0u8; 2048];
        let mut last = Instant::now();
        loop {
            tokio::select! {
                _ = &mut stop => break,
                received = self.socket.recv_from(&mut buf) => {
                    match received {
                        Ok((len, from)) => {
                            let payload = buf[..len].to_vec();
                            self.inbound_datagram(payload, from).await;
                        }
                        Err(e) => tracing::debug!("tello sim: receive: {e}"),
                    }
                }
                _ = tick.tick() => {
                    let now = Instant::now();
                    let dt = now.duration_since(last).as_secs_f64();
                    last = now;
                    self.step(now, dt).await;
                }
            }
        }
    }
    /// A datagram from a client: faults, then execution (now or later).
    async fn inbound_datagram(&mut self, payload: Vec<u8>, from: SocketAddr) {
        let now = Instant::now();
        if self.link_lost(now) {
            return;
        }
        lock(&self.shared).counters.received += 1;
        let loss = self.config.faults.loss_pct;
        if self.chance_pct(loss) {
            return;
        }
        let dup = self.config.faults.dup_pct;
        let copies = if self.chance_pct(dup) { 2 } else { 1 };
        let due = now + self.delay();
        let reorder = self.config.faults.reorder_pct;
        let reordered = self.chance_pct(reorder);
        let mut batch = Vec::new();
        for _ in 0..copies {
            batch.push(Datagram {
                due,
                payload: payload.clone(),
                peer: from,
            });
        }
        if reordered && self.held_in.is_none() {
            let mut batch = batch.into_iter();
            if let Some(first) = batch.next() {
                self.held_in = Some(Held {
                    datagram: first,
                    since: now,
                });
            }
            self.inbound.extend(batch);
        } else {
            self.inbound.extend(batch);
            if let Some(held) = self.held_in.take() {
                let mut d = held.datagram;
                d.due = d.due.max(due);
                self.inbound.push_back(d);
            }
        }
        self.drain_inbound(now).await;
    }
    async fn drain_inbound(&mut self, now: Instant) {
        if self
            .held_in
            .as_ref()
            .is_some_and(|h| now.duration_since(h.since) >= REORDER_HOLD)
            && let Some(held) = self.held_in.take()
        {
            self.inbound.push_back(held.datagram);
        }
        // Execute in arrival order whatever is due.
        let mut pending = VecDeque::new();
        while let Some(d) = self.inbound.pop_front() {
            if d.due <= now {
                self.execute(&d.payload, d.peer, now).await;
            } else {
                pending.push_back(d);
            }
        }
        self.inbound = pending;
    }
    /// Sends with faults (the command link and the state stream).
    async fn send_faulty(&mut self, payload: Vec<u8>, to: SocketAddr) {
        let now = Instant::now();
        if self.link_lost(now) {
            return;
        }
        let loss = self.config.faults.loss_pct;
        if self.chance_pct(loss) {
            return;
        }
        let dup = self.config.faults.dup_pct;
        let copies = if self.chance_pct(dup) { 2 } else { 1 };
        let reorder = self.config.faults.reorder_pct;
        let reordered = self.chance_pct(reorder);
        for i in 0..copies {
            let due = now + self.delay();
            let d = Datagram {
                due,
                payload: payload.clone(),
                peer: to,
            };
            if i == 0 && reordered && self.held_out.is_none() {
                self.held_out = Some(Held {
                    datagram: d,
                    since: now,
                });
            } else {
                self.outbound.push_back(d);
            }
        }
        if !reordered && let Some(held) = self.held_out.take() {
            self.outbound.push_back(held.datagram);
        }
        self.drain_outbound(now).await;
    }
    async fn drain_outbound(&mut self, now: Instant) {
        if self
            .held_out
            .as_ref()
            .is_some_and(|h| now.duration_since(h.since) >= REORDER_HOLD)
            && let Some(held) = self.held_out.take()
        {
            self.outbound.push_back(held.datagram);
        }
        let mut pending = VecDeque::new();
        while let Some(d) = self.outbound.pop_front() {
            if d.due <= now {
                if self.link_lost(now) {
                    continue;
                }
                if let Err(e) = self.socket.send_to(&d.payload, d.peer).await {
                    tracing::debug!("tello sim: send to {}: {e}", d.peer);
                }
            } else {
                pending.push_back(d);
            }
        }
        self.outbound = pending;
    }
    async fn reply(&mut self, to: SocketAddr, text: &str) {
        tracing::info!("tello sim: reply to {to}: {}", Escaped(text));
        self.send_faulty(text.as_bytes().to_vec(), to).await;
    }
    fn log_executed(&mut self, at: Instant, command: &str) {
        lock(&self.shared).executed.push(ExecutedCommand {
            at,
            command: command.to_owned(),
        });
    }
    async fn execute(&mut self, payload: &[u8], from: SocketAddr, now: Instant) {
        let Ok(text) = std::str::from_utf8(payload) else {
            return;
        };
        let text = text.trim();
        // A datagram's text is anyone's: a newline in it must not forge a
        // line of this log.
        tracing::info!("tello sim: received from {from}: {}", Escaped(text));
        if self.client.is_none() {
            self.client = Some(from);
        }
        let mut words = text.split_whitespace();
        let Some(word) = words.next() else {
            return;
        };
        let args: Vec<&str> = words.collect();
        if !self.sdk_mode {
            if word == "command" {
                self.sdk_mode = true;
                self.client = Some(from);
                self.log_executed(now, text);
                self.reply(from, "ok").await;
            }
            return;
        }
        self.client = Some(from);
        self.drone.last_command = now;
        if word.ends_with('?') {
            match self.drone.read_reply(word) {
                Some(value) => {
                    self.log_executed(now, text);
                    self.reply(from, &value).await;
                }
                None => self.reply(from, &format!("unknown command: {word}")).await,
            }
            return;
        }
        match word {
            "emergency" => {
                self.drone.stop_motors();
                self.log_executed(now, text);
                let p = self.config.faults.emergency_reply_prob;
                if self.unit() < p {
                    self.reply(from, "ok").await;
                }
                return;
            }
            "stop" => {
                // SDK 2.0: hover in place, at any time, also during a move
                // (the interrupted move is never answered).
                if matches!(self.drone.activity, Activity::Linear { landing: false, .. }) {
                    self.drone.activity = Activity::Idle;
                }
                self.drone.phys.rc = [0; 4];
                self.log_executed(now, text);
                let reply = if self.drone.phys.flying {
                    "ok"
                } else {
                    "error Motor stop"
                };
                self.reply(from, reply).await;
                return;
            }
            "rc" => {
                let values: Vec<Option<i32>> =
                    args.iter().map(|a| parse_arg(Some(a), -100, 100)).collect();
                if let [Some(a), Some(b), Some(c), Some(d)] = values.as_slice() {
                    if self.drone.phys.flying && !self.drone.busy() {
                        self.drone.phys.rc = [*a, *b, *c, *d];
                    }
                    self.log_executed(now, text);
                }
                return;
            }
            _ => {}
        }
        if self.drone.busy() {
            lock(&self.shared).counters.ignored_busy += 1;
            tracing::info!("tello sim: ignored while busy: {}", Escaped(text));
            return;
        }
        if let ("streamon" | "streamoff", []) = (word, args.as_slice()) {
            self.video = (word == "streamon").then(|| Video {
                to: SocketAddr::new(from.ip(), self.config.video_port),
                offset: 0,
                loops: 0,
                next: now,
            });
            self.log_executed(now, text);
            self.reply(from, "ok").await;
            return;
        }
        let reply = self.drone.control(word, &args, from, now);
        match reply {
            Control::Started => self.log_executed(now, text),
            Control::Done(ok) => {
                self.log_executed(now, text);
                self.reply(from, ok).await;
            }
            Control::Refused(message) => {
                let message = format!("error {message}");
                self.reply(from, &message).await;
            }
        }
    }
    /// One physics step, the state stream, video and queued datagrams.
    async fn step(&mut self, now: Instant, dt: f64) {
        let held = self.drone.held_now();
        let answers = self.drone.step(now, dt, held);
        let (done_reply, fail_reply) = (answers.done, answers.failed);
        self.publish(held);
        if let Some(to) = done_reply {
            self.reply(to, "ok").await;
        }
        if let Some(to) = fail_reply {
            self.reply(to, "error Motor stop").await;
        }
        // The state stream.
        if let Some(client) = self.client
            && now >= self.next_state
        {
            self.next_state = now + Duration::from_secs_f64(self.config.state_period_s.max(0.01));
            let line = self.drone.tello_state().to_string();
            let to = SocketAddr::new(client.ip(), self.config.state_port);
            lock(&self.shared).counters.state_sent += 1;
            self.send_faulty(line.into_bytes(), to).await;
        }
        self.send_video(now).await;
        self.drain_inbound(now).await;
        self.drain_outbound(now).await;
    }
    async fn send_video(&mut self, now: Instant) {
        let period = Duration::from_secs_f64(
            VIDEO_CLIP_FRAMES as f64 / VIDEO_CLIP_FPS * VIDEO_DATAGRAM_LEN as f64
                / VIDEO_CLIP.len() as f64,
        );
        let lost = self.link_lost(now);
        let Some(video) = &mut self.video else {
            return;
        };
        let mut sent = 0;
        while video.next <= now {
            if self.config.video_loops.is_some_and(|n| video.loops >= n) {
                break;
            }
            let end = (video.offset + VIDEO_DATAGRAM_LEN).min(VIDEO_CLIP.len());
            let chunk = &VIDEO_CLIP[video.offset..end];
            if !lost {
                if let Err(e) = self.socket.send_to(chunk, video.to).await {
                    tracing::debug!("tello sim: video to {}: {e}", video.to);
                }
                sent += 1;
            }
            video.offset = end;
            if video.offset >= VIDEO_CLIP.len() {
                video.offset = 0;
                video.loops += 1;
            }
            video.next += period;
        }
        lock(&self.shared).counters.video_datagrams_sent += sent;
    }
    fn publish(&self, held: bool) {
        let state = self.drone.sim_state(held);
        lock(&self.shared).state = state;
    }
}
