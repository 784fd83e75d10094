//! The operator of a recorded run, played back: what an operator did in
//! the run (started it, confirmed its gates, aborted it) is in its events,
//! and a replay does the same at the same points.
//!
//! An operator's input lands where the supervisor takes it: a
//! confirmation or an abort at a gate it holds at, or an abort while the
//! supervisor works (a device call under way, which the record has as
//! dropped, or a computation). So the replay gives the recorded inputs in
//! their order: a confirmation when the supervisor holds at its gate, an
//! abort once the replay has recorded the events the run had before it,
//! at the run clock's time the run took it. A pause is not played back yet: a run
//! that has one is refused, loudly, rather than replayed differently.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use serde_json::Value;
use tokio::sync::{mpsc, watch};

use crate::supervisor::AbortLine;
use crate::supervisor::context::{Control, Status, WAITING_FOR_CONFIRM};
use crate::supervisor::events::{Event, EventSink, SinkError};

/// How long before an abort's first event the stops it commanded may
/// have begun (run-clock nanoseconds).
const OWN_STOP_NS: i64 = 100_000_000;

/// The request of the event that starts a daemon's run.
const START: &str = "start ";

/// One input of the recorded operator.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// `confirm <gate>` at the gate.
    Confirm(String),
    /// `abort: <reason>`, taken at `t_s` on the run clock after the
    /// run's first `after` events.
    Abort {
        reason: String,
        t_s: f64,
        after: usize,
        /// The device calls the run had begun by then ([`Script::count_calls`]).
        calls_before: u64,
    },
}

/// What the recorded run's operator did, read from its events.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Script {
    /// The request that started the run (a daemon's run): its first event.
    pub started_by: Option<String>,
    /// Whether an operator confirmed the gates (else they confirmed
    /// themselves, as `run` has them).
    pub operator_gates: bool,
    pub inputs: Vec<Input>,
}

/// A device command an abort made as it arrived (`stop (abort)`).
fn is_abort_stop(event: &Value) -> bool {
    event.get("kind").and_then(Value::as_str) == Some("command")
        && event
            .get("command")
            .and_then(Value::as_str)
            .is_some_and(|c| c.ends_with("(abort)"))
}

fn operator_request(event: &Value) -> Option<&str> {
    (event.get("kind").and_then(Value::as_str) == Some("operator"))
        .then(|| event.get("request").and_then(Value::as_str))
        .flatten()
}

/// An operator's input in a run that replay cannot play back yet, by its
/// event's place in `events.jsonl` (from 1).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NotReplayable {
    #[error("event {event}: the operator paused the run; replaying a pause is not built yet")]
    Pause { event: usize },
    #[error(
        "event {event}: the operator aborted during the abort ({request}); replaying a second abort is not built yet"
    )]
    SecondAbort { event: usize, request: String },
}

impl Script {
    /// The operator's part of `events` (`events.jsonl`'s records).
    ///
    /// # Errors
    /// The run has what replay cannot yet play back (an operator's pause),
    /// named with its event's place.
    pub fn of(events: &[Value]) -> Result<Self, NotReplayable> {
        let mut script = Script::default();
        for (i, event) in events.iter().enumerate() {
            if event.get("kind").and_then(Value::as_str) == Some("note")
                && event.get("message").and_then(Value::as_str) == Some("paused")
            {
                return Err(NotReplayable::Pause { event: i + 1 });
            }
            let Some(request) = operator_request(event) else {
                continue;
            };
            if i == 0 && request.starts_with(START) {
                script.started_by = Some(request.to_owned());
            } else if let Some(reason) = request.strip_prefix("abort: ") {
                // What the abort did at once comes before its event: the
                // stops it commanded as it arrived.
                let mut first = i;
                while first > 0 && is_abort_stop(&events[first - 1]) {
                    first -= 1;
                }
                script.inputs.push(Input::Abort {
                    reason: reason.to_owned(),
                    t_s: events[first]
                        .get("t_s")
                        .and_then(Value::as_f64)
                        .unwrap_or(0.0),
                    after: first,
                    calls_before: 0,
                });
            } else if let Some(gate) = request.strip_prefix("confirm ") {
                if !gate.ends_with("(automatic: simulated carrier)") {
                    script.operator_gates = true;
                    script.inputs.push(Input::Confirm(gate.to_owned()));
                }
            } else if request.starts_with("abort during ") {
                return Err(NotReplayable::SecondAbort {
                    event: i + 1,
                    request: request.to_owned(),
                });
            }
        }
        Ok(script)
    }
}

impl Script {
    /// Counts, for each abort, the device calls the record has begun
    /// before the abort's time: the replay gives the abort once it has
    /// asked as many, so that a call the abort cut short is under way.
    pub fn count_calls(&mut self, entries: &[super::record::ReadEntry]) {
        for input in &mut self.inputs {
            if let Input::Abort {
                t_s, calls_before, ..
            } = input
            {
                let t_ns = (*t_s * 1e9) as i64;
                // The stops the abort itself commanded as it arrived begin
                // just before its first event: not calls to wait for.
                let own_stop = |c: &super::record::CallRecord| {
                    c.call == super::record::Call::Stop && c.t_start_ns > t_ns - OWN_STOP_NS
                };
                *calls_before = entries
                    .iter()
                    .filter(|e| {
                        matches!(&e.entry, super::record::Entry::Call(c)
                            if c.t_start_ns < t_ns && !own_stop(c))
                    })
                    .count() as u64;
            }
        }
    }
}

/// The recorded operator at work in a replay.
pub struct Operator {
    inputs: Mutex<VecDeque<Input>>,
    control: mpsc::UnboundedSender<Control>,
    /// The count of device calls the replay has asked.
    asked: Mutex<Option<Box<dyn Fn() -> u64 + Send + Sync>>>,
    abort: Mutex<Option<AbortLine>>,
    divergence: Mutex<Option<String>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Operator {
    /// The operator of `script`, confirming down `control`.
    pub fn new(script: &Script, control: mpsc::UnboundedSender<Control>) -> Arc<Self> {
        Arc::new(Self {
            inputs: Mutex::new(script.inputs.iter().cloned().collect()),
            control,
            asked: Mutex::new(None),
            abort: Mutex::new(None),
            divergence: Mutex::new(None),
        })
    }

    /// How many device calls the replay has asked so far.
    pub fn set_asked(&self, asked: Box<dyn Fn() -> u64 + Send + Sync>) {
        *lock(&self.asked) = Some(asked);
    }

    fn asked(&self) -> u64 {
        lock(&self.asked).as_ref().map_or(u64::MAX, |f| f())
    }

    /// The mission's abort line, once the mission exists.
    pub fn set_abort_line(&self, line: AbortLine) {
        *lock(&self.abort) = Some(line);
    }

    /// Where the replay first asked for an input the record does not have
    /// there.
    pub fn divergence(&self) -> Option<String> {
        lock(&self.divergence).clone()
    }

    fn diverged(&self, what: String) {
        lock(&self.divergence).get_or_insert(what);
    }

    fn abort(&self, reason: &str) {
        if let Some(line) = &*lock(&self.abort) {
            line.abort(reason);
        }
    }

    /// The supervisor holds at `gate`: the next input, which must be its
    /// confirmation or an abort.
    pub fn at_gate(&self, gate: &str) {
        let next = lock(&self.inputs).pop_front();
        match next {
            Some(Input::Confirm(g)) if g == gate => {
                // The mission has ended when nobody takes it: nothing to do.
                let _ = self.control.send(Control::Confirm);
            }
            Some(Input::Abort { reason, .. }) => self.abort(&reason),
            other => {
                let what = format!(
                    "the replay holds at the gate `{gate}`, where the record's operator gave {}",
                    other.map_or("nothing more".into(), |i| format!("{i:?}"))
                );
                self.diverged(what.clone());
                self.abort(&format!("replay: {what}"));
            }
        }
    }

    /// The replay has recorded `events` events: when the next input is an
    /// abort the run took after as many, it is given as soon as the replay
    /// has asked the device calls the run had begun by then (at once
    /// during a computation; during a motion, once that motion is under
    /// way, as in the run).
    fn at_event(self: &Arc<Self>, events: usize) {
        let due = match lock(&self.inputs).front() {
            Some(Input::Abort {
                after,
                calls_before,
                ..
            }) if *after == events => (*after, *calls_before),
            _ => return,
        };
        let Ok(runtime) = tokio::runtime::Handle::try_current() else {
            return;
        };
        let me = self.clone();
        runtime.spawn(async move {
            let (after, calls_before) = due;
            while me.asked() < calls_before {
                tokio::time::sleep(std::time::Duration::from_millis(1)).await;
            }
            let mut inputs = lock(&me.inputs);
            let reason = match inputs.front() {
                Some(Input::Abort {
                    after: a, reason, ..
                }) if *a == after => reason.clone(),
                // Taken at a gate meanwhile.
                _ => return,
            };
            inputs.pop_front();
            drop(inputs);
            tracing::info!("replay: the run's operator aborted here: {reason}");
            me.abort(&reason);
        });
    }

    /// An event sink that tells this operator how far the replay's events
    /// have come.
    pub fn sink(self: &Arc<Self>) -> Box<dyn EventSink> {
        Box::new(Counter {
            operator: self.clone(),
            events: 0,
        })
    }

    /// Watches the mission's status and answers each gate it holds at.
    pub fn follow(
        self: &Arc<Self>,
        mut status: watch::Receiver<Status>,
    ) -> tokio::task::JoinHandle<()> {
        let me = self.clone();
        tokio::spawn(async move {
            let mut held: Option<String> = None;
            loop {
                let holding = status.borrow_and_update().holding.clone();
                let gate = holding
                    .as_deref()
                    .and_then(|h| h.strip_prefix(WAITING_FOR_CONFIRM))
                    .map(|g| g.trim_start().to_owned());
                if gate.is_some()
                    && gate != held
                    && let Some(g) = &gate
                {
                    me.at_gate(g);
                }
                held = gate;
                if status.changed().await.is_err() {
                    return;
                }
            }
        })
    }
}

/// Counts the replay's events for its [`Operator`].
struct Counter {
    operator: Arc<Operator>,
    events: usize,
}

impl EventSink for Counter {
    fn write(&mut self, _event: &Event, _durable: bool) -> Result<(), SinkError> {
        self.events += 1;
        self.operator.at_event(self.events);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_daemons_run_has_its_start_its_confirmations_and_its_abort() {
        let events = vec![
            json!({"kind": "operator", "request": "start m.toml from uid 1"}),
            json!({"kind": "transition", "from": "Init", "to": "Navigate"}),
            json!({"kind": "operator", "request": "confirm takeoff"}),
            json!({"kind": "command", "command": "stop (abort)", "t_s": 3.4}),
            json!({"kind": "operator", "request": "abort: SIGTERM", "t_s": 3.5}),
        ];
        let s = Script::of(&events).unwrap();
        assert_eq!(s.started_by.as_deref(), Some("start m.toml from uid 1"));
        assert!(s.operator_gates);
        assert_eq!(
            s.inputs,
            vec![
                Input::Confirm("takeoff".into()),
                Input::Abort {
                    reason: "SIGTERM".into(),
                    t_s: 3.4,
                    after: 3,
                    calls_before: 0
                }
            ]
        );
    }

    #[test]
    fn a_local_run_confirms_itself_and_a_pause_is_refused() {
        let events = vec![
            json!({"kind": "operator", "request": "confirm takeoff (automatic: simulated carrier)"}),
        ];
        let s = Script::of(&events).unwrap();
        assert_eq!(s, Script::default());
        let paused = vec![
            json!({"kind": "transition"}),
            json!({"kind": "note", "message": "paused", "data": {}}),
        ];
        let e = Script::of(&paused).unwrap_err();
        assert_eq!(e, NotReplayable::Pause { event: 2 });
        assert!(e.to_string().starts_with("event 2:"), "{e}");
    }

    #[tokio::test]
    async fn a_gate_gets_its_recorded_answer_and_a_wrong_one_diverges() {
        let script = Script {
            started_by: None,
            operator_gates: true,
            inputs: vec![Input::Confirm("takeoff".into())],
        };
        let (tx, mut rx) = mpsc::unbounded_channel();
        let op = Operator::new(&script, tx);
        op.at_gate("takeoff");
        assert!(matches!(rx.try_recv(), Ok(Control::Confirm)));
        assert_eq!(op.divergence(), None);
        op.at_gate("release");
        assert!(rx.try_recv().is_err());
        assert!(op.divergence().unwrap().contains("`release`"));
    }

    #[tokio::test(start_paused = true)]
    async fn an_abort_comes_after_its_events_at_its_time() {
        let script = Script {
            started_by: None,
            operator_gates: false,
            inputs: vec![Input::Abort {
                reason: "SIGINT".into(),
                t_s: 2.0,
                after: 2,
                calls_before: 3,
            }],
        };
        let op = Operator::new(&script, mpsc::unbounded_channel().0);
        let asked = Arc::new(std::sync::atomic::AtomicU64::new(2));
        let count = asked.clone();
        op.set_asked(Box::new(move || {
            count.load(std::sync::atomic::Ordering::Relaxed)
        }));
        let (line, mut aborts) = AbortLine::channel(Vec::new());
        op.set_abort_line(line);
        op.at_event(1);
        tokio::time::sleep(std::time::Duration::from_secs(5)).await;
        assert!(aborts.try_recv().is_err(), "not after one event");
        op.at_event(2);
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        assert!(aborts.try_recv().is_err(), "not before the third call");
        asked.store(3, std::sync::atomic::Ordering::Relaxed);
        tokio::time::sleep(std::time::Duration::from_millis(2)).await;
        assert_eq!(aborts.try_recv().unwrap(), "SIGINT");
        assert_eq!(op.divergence(), None);
    }
}
