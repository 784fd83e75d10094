//! What the daemon writes on its sockets, typed: a reply to each request
//! (`ok` with its answer, or an error), and after a `watch` reply the
//! events and the marker that ends a watch. The daemon writes these types
//! and the client reads them back. On the wire each is one JSON object,
//! its keys in sorted order (the order the daemon has always written).

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::protocol::{ProtocolError, VERSION};
use crate::supervisor::Custody;
use crate::supervisor::graph::StateId;

/// One line the daemon writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Reply {
    /// `{"v": 1, "ok": false, "error": {code, message}}`, with the
    /// request's id when it had one.
    Error {
        v: u64,
        ok: bool,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<Value>,
        error: ReplyError,
    },
    /// `{"v": 1, "event": {…}}`: one of the running mission's events.
    Event { v: u64, event: Value },
    /// `{"v": 1, "dropped": "…"}`: the watch ends, and why.
    Dropped { v: u64, dropped: String },
    /// `{"v": 1, "ok": true, …answer}`, with the request's id when it had
    /// one.
    Ok {
        v: u64,
        ok: bool,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<Value>,
        #[serde(flatten)]
        answer: Answer,
    },
}

/// An error reply's body.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReplyError {
    pub code: String,
    pub message: String,
}

/// What a request that was served answers, by request. Read back in this
/// order, each by the field only it has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Answer {
    /// `status`.
    Status(Status),
    /// `start`: the run's id and its folder.
    Started {
        run: String,
        run_dir: Option<String>,
    },
    /// `abort`: the reason sent to the mission.
    Aborting { aborting: String },
    /// `confirm` of a gate: the gate passed.
    Confirmed { confirmed: String },
    /// `confirm --hold`: the hold released, and where the arm is. Out of a
    /// damaged journal's hold, also where that journal was kept and the
    /// run that records the release.
    ReleasedHold {
        released_hold: String,
        arm: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        damaged_journal: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        recorded_in: Option<String>,
    },
    /// `pause` (with when it takes effect) and `resume`.
    Paused {
        paused: bool,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        note: Option<String>,
    },
    /// `watch`: the events follow.
    Watching { watching: bool },
}

/// The `status` reply: what the daemon is doing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// `idle`, `running` or `holding`.
    pub phase: String,
    pub mission: Option<String>,
    pub state: Option<StateId>,
    /// The state and its step, `State/Step`.
    pub state_path: Option<String>,
    pub custody: Option<Custody>,
    /// The gate or decision the mission or the daemon holds for.
    pub holding: Option<String>,
    #[serde(default)]
    pub paused: bool,
    /// Progress of the current step in [0, 1], when it has one.
    pub progress: Option<f64>,
    pub last_fault: Option<String>,
    pub run_dir: Option<String>,
    #[serde(default)]
    pub files_failed: Vec<String>,
    pub disk_full: Option<String>,
}

impl Reply {
    /// The answer to a request served, with its id.
    pub fn ok(id: Option<&Value>, answer: Answer) -> Self {
        Reply::Ok {
            v: VERSION,
            ok: true,
            id: id.cloned(),
            answer,
        }
    }

    /// A request refused, with its id.
    pub fn error(id: Option<&Value>, e: &ProtocolError) -> Self {
        Reply::Error {
            v: VERSION,
            ok: false,
            id: id.cloned(),
            error: ReplyError {
                code: e.code.to_owned(),
                message: e.message.clone(),
            },
        }
    }

    pub fn event(event: Value) -> Self {
        Reply::Event { v: VERSION, event }
    }

    pub fn dropped(why: impl Into<String>) -> Self {
        Reply::Dropped {
            v: VERSION,
            dropped: why.into(),
        }
    }

    /// The line's JSON, its keys sorted as the daemon has always written
    /// them.
    pub fn to_value(&self) -> Value {
        serde_json::to_value(self).unwrap_or(Value::Null)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn replies_carry_the_version_and_id() {
        let r = Reply::ok(
            Some(&json!("a")),
            Answer::Aborting {
                aborting: "wind".into(),
            },
        );
        assert_eq!(
            r.to_value().to_string(),
            r#"{"aborting":"wind","id":"a","ok":true,"v":1}"#
        );
        let e = Reply::error(None, &ProtocolError::new("forbidden", "no"));
        assert_eq!(
            e.to_value(),
            json!({ "v": 1, "ok": false, "error": { "code": "forbidden", "message": "no" } })
        );
    }

    /// Every kind of line reads back as itself.
    #[test]
    fn what_the_daemon_writes_the_client_reads() {
        let status = Status {
            phase: "running".into(),
            mission: Some("lab".into()),
            state: Some(StateId::Navigate),
            state_path: Some("Navigate/Drive".into()),
            custody: Some(Custody::Docked),
            holding: None,
            paused: false,
            progress: Some(0.5),
            last_fault: None,
            run_dir: Some("/var/lib/mavlaunch/runs/0001".into()),
            files_failed: vec![],
            disk_full: None,
        };
        let answers = [
            Answer::Status(status),
            Answer::Started {
                run: "0001".into(),
                run_dir: None,
            },
            Answer::Aborting {
                aborting: "wind".into(),
            },
            Answer::Confirmed {
                confirmed: "gate".into(),
            },
            Answer::ReleasedHold {
                released_hold: "r".into(),
                arm: "at rest".into(),
                damaged_journal: Some("j".into()),
                recorded_in: None,
            },
            Answer::Paused {
                paused: true,
                note: Some("n".into()),
            },
            Answer::Paused {
                paused: false,
                note: None,
            },
            Answer::Watching { watching: true },
        ];
        let mut all: Vec<Reply> = answers
            .into_iter()
            .map(|a| Reply::ok(Some(&json!(3)), a))
            .collect();
        all.push(Reply::error(
            None,
            &ProtocolError::new("idle", "no request"),
        ));
        all.push(Reply::event(json!({ "kind": "note", "t_s": 1.0 })));
        all.push(Reply::dropped("too slow"));
        for r in all {
            let line = r.to_value().to_string();
            assert_eq!(serde_json::from_str::<Reply>(&line).unwrap(), r, "{line}");
        }
    }
}
