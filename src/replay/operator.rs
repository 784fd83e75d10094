//! The operator of a recorded run, played back: what an operator did in
//! the run (started it, confirmed its gates, aborted it) is in its events,
//! and a replay does the same at the same points.
//!
//! An operator's input lands where the supervisor takes it: a
//! confirmation or an abort at a gate it holds at, or an abort while a
//! device call is under way (the record has that call as dropped). So the
//! replay gives the recorded inputs in their order, each where the
//! supervisor next holds for one. A pause is not played back yet: a run
//! that has one is refused, loudly, rather than replayed differently.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use serde_json::Value;
use tokio::sync::{mpsc, watch};

use crate::supervisor::AbortLine;
use crate::supervisor::context::{Control, Status, WAITING_FOR_CONFIRM};

/// The longest the supervisor takes from an abort that drops a call to
/// the abort's event (seconds on the run clock).
const ABORT_AFTER_DROP_S: f64 = 0.25;

/// The request of the event that starts a daemon's run.
const START: &str = "start ";

/// One input of the recorded operator.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// `confirm <gate>` at the gate.
    Confirm(String),
    /// `abort: <reason>`, taken at `t_s` on the run clock.
    Abort { reason: String, t_s: f64 },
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

fn operator_request(event: &Value) -> Option<&str> {
    (event.get("kind").and_then(Value::as_str) == Some("operator"))
        .then(|| event.get("request").and_then(Value::as_str))
        .flatten()
}

impl Script {
    /// The operator's part of `events` (`events.jsonl`'s records).
    ///
    /// # Errors
    /// The run has what replay cannot yet play back (an operator's pause),
    /// named with its event's place.
    pub fn of(events: &[Value]) -> Result<Self, String> {
        let mut script = Script::default();
        for (i, event) in events.iter().enumerate() {
            if event.get("kind").and_then(Value::as_str) == Some("note")
                && event.get("message").and_then(Value::as_str) == Some("paused")
            {
                return Err(format!(
                    "event {}: the operator paused the run; replaying a pause is not built yet",
                    i + 1
                ));
            }
            let Some(request) = operator_request(event) else {
                continue;
            };
            if i == 0 && request.starts_with(START) {
                script.started_by = Some(request.to_owned());
            } else if let Some(reason) = request.strip_prefix("abort: ") {
                script.inputs.push(Input::Abort {
                    reason: reason.to_owned(),
                    t_s: event.get("t_s").and_then(Value::as_f64).unwrap_or(f64::NAN),
                });
            } else if let Some(gate) = request.strip_prefix("confirm ") {
                if !gate.ends_with("(automatic: simulated carrier)") {
                    script.operator_gates = true;
                    script.inputs.push(Input::Confirm(gate.to_owned()));
                }
            } else if request.starts_with("abort during ") {
                return Err(format!(
                    "event {}: the operator aborted during the abort ({request}); replaying a second abort is not built yet",
                    i + 1
                ));
            }
        }
        Ok(script)
    }
}

/// The recorded operator at work in a replay.
pub struct Operator {
    inputs: Mutex<VecDeque<Input>>,
    control: mpsc::UnboundedSender<Control>,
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
            abort: Mutex::new(None),
            divergence: Mutex::new(None),
        })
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

    /// A device call the record has as dropped at `t_ns`, still wanted by
    /// the replay: when the next input is an abort the run's supervisor
    /// took then (within [`ABORT_AFTER_DROP_S`]), it was that abort, and
    /// the replay aborts alike. Otherwise something the replay recomputes
    /// will drop it, as in the run.
    pub fn at_dropped_call(&self, call: &str, t_ns: i64) {
        let dropped_s = t_ns as f64 * 1e-9;
        let mut inputs = lock(&self.inputs);
        let reason = match inputs.front() {
            Some(Input::Abort { reason, t_s })
                if (dropped_s - 0.001..=dropped_s + ABORT_AFTER_DROP_S).contains(t_s) =>
            {
                reason.clone()
            }
            _ => return,
        };
        inputs.pop_front();
        drop(inputs);
        tracing::info!("replay: the run's operator aborted {call}: {reason}");
        self.abort(&reason);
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
                    t_s: 3.5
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
        assert!(e.starts_with("event 2:"), "{e}");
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

    #[test]
    fn a_dropped_call_is_the_operators_abort_only_when_the_abort_came_then() {
        let script = Script {
            started_by: None,
            operator_gates: false,
            inputs: vec![Input::Abort {
                reason: "SIGINT".into(),
                t_s: 2.0,
            }],
        };
        let op = Operator::new(&script, mpsc::unbounded_channel().0);
        let (line, mut aborts) = AbortLine::channel(Vec::new());
        op.set_abort_line(line);
        // Dropped a second earlier: a timeout of the run's own.
        op.at_dropped_call("navigate", 1_000_000_000);
        assert!(aborts.try_recv().is_err());
        op.at_dropped_call("navigate", 1_990_000_000);
        assert_eq!(aborts.try_recv().unwrap(), "SIGINT");
        assert_eq!(op.divergence(), None);
    }
}
