//! The operator socket's protocol: newline-delimited JSON, a protocol
//! version in every message, one reply per request.
//!
//! Requests: `{"v": 1, "type": "status"}`, `watch`, `start` (with
//! `"mission": "path"`), `abort` (optional `"reason"`), `pause`, `resume`,
//! `confirm`; each may carry an `"id"` echoed in the reply. Replies:
//! `{"v": 1, "ok": true, …}` or `{"v": 1, "ok": false, "error": {"code",
//! "message"}}`. After a `watch` reply, events follow as
//! `{"v": 1, "event": {…}}`; a client too slow to keep up gets
//! `{"v": 1, "dropped": "…"}` and is disconnected.

use serde_json::{Map, Value, json};

/// The protocol version every message carries.
pub const VERSION: u64 = 1;

/// Longest request line, in bytes (the newline excluded).
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// What a peer may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    Observe,
    Operate,
}

/// A parsed request.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    Status,
    Watch,
    Start {
        mission: String,
    },
    Abort {
        reason: String,
    },
    Pause,
    Resume,
    /// Pass the mission's gate, or release the daemon's hold; `what` says
    /// which the operator means (absent: whichever is pending).
    Confirm {
        what: Option<ConfirmWhat>,
    },
}

/// What a `confirm` is meant for, so that one meant for a gate never
/// releases a hold that began meanwhile, nor the reverse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfirmWhat {
    /// The gate a running mission waits at.
    Gate,
    /// The daemon's hold after a mission or a crash: the operator has made
    /// the carrier safe and put the MAV back on its dock.
    Hold,
}

impl ConfirmWhat {
    pub fn name(self) -> &'static str {
        match self {
            ConfirmWhat::Gate => "gate",
            ConfirmWhat::Hold => "hold",
        }
    }
}

impl Request {
    pub fn name(&self) -> &'static str {
        match self {
            Request::Status => "status",
            Request::Watch => "watch",
            Request::Start { .. } => "start",
            Request::Abort { .. } => "abort",
            Request::Pause => "pause",
            Request::Resume => "resume",
            Request::Confirm { .. } => "confirm",
        }
    }

    /// The role a request needs.
    pub fn role(&self) -> Role {
        match self {
            Request::Status | Request::Watch => Role::Observe,
            _ => Role::Operate,
        }
    }
}

/// A request that could not be served, with a stable code.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProtocolError {
    pub code: &'static str,
    pub message: String,
}

impl ProtocolError {
    pub fn new(code: &'static str, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

/// Parses one request line; `id` is the request's id when it had one.
pub fn parse(line: &[u8]) -> (Option<Value>, Result<Request, ProtocolError>) {
    let value: Value = match serde_json::from_slice(line) {
        Ok(v) => v,
        Err(e) => {
            return (
                None,
                Err(ProtocolError::new("bad_json", format!("not JSON: {e}"))),
            );
        }
    };
    let Value::Object(mut object) = value else {
        return (
            None,
            Err(ProtocolError::new(
                "bad_request",
                "a request is a JSON object",
            )),
        );
    };
    let id = object.remove("id");
    (id, request(object))
}

fn request(mut o: Map<String, Value>) -> Result<Request, ProtocolError> {
    match o.remove("v") {
        Some(Value::Number(n)) if n.as_u64() == Some(VERSION) => {}
        Some(other) => {
            return Err(ProtocolError::new(
                "bad_version",
                format!("protocol version {other} is not supported; this daemon speaks {VERSION}"),
            ));
        }
        None => {
            return Err(ProtocolError::new(
                "bad_version",
                format!("every message carries \"v\": {VERSION}"),
            ));
        }
    }
    let kind = match o.remove("type") {
        Some(Value::String(s)) => s,
        Some(_) => return Err(ProtocolError::new("bad_request", "\"type\" is a string")),
        None => return Err(ProtocolError::new("bad_request", "missing \"type\"")),
    };
    let mut string = |key: &str, required: bool| -> Result<Option<String>, ProtocolError> {
        match o.remove(key) {
            Some(Value::String(s)) => Ok(Some(s)),
            Some(_) => Err(ProtocolError::new(
                "bad_request",
                format!("\"{key}\" is a string"),
            )),
            None if required => Err(ProtocolError::new(
                "missing_field",
                format!("`{kind}` needs \"{key}\""),
            )),
            None => Ok(None),
        }
    };
    let request = match kind.as_str() {
        "status" => Request::Status,
        "watch" => Request::Watch,
        "start" => Request::Start {
            mission: string("mission", true)?.unwrap_or_default(),
        },
        "abort" => Request::Abort {
            reason: string("reason", false)?.unwrap_or_else(|| "operator request".into()),
        },
        "pause" => Request::Pause,
        "resume" => Request::Resume,
        "confirm" => Request::Confirm {
            what: match string("what", false)?.as_deref() {
                None => None,
                Some("gate") => Some(ConfirmWhat::Gate),
                Some("hold") => Some(ConfirmWhat::Hold),
                Some(other) => {
                    return Err(ProtocolError::new(
                        "bad_request",
                        format!("`confirm` \"what\" is \"gate\" or \"hold\", not {other:?}"),
                    ));
                }
            },
        },
        other => {
            return Err(ProtocolError::new(
                "unknown_type",
                format!(
                    "unknown request type {other:?}; known: status, watch, start, abort, pause, resume, confirm"
                ),
            ));
        }
    };
    if let Some(key) = o.keys().next() {
        return Err(ProtocolError::new(
            "unknown_field",
            format!("`{}` has no field {key:?}", request.name()),
        ));
    }
    Ok(request)
}

/// `{"v": 1, "ok": true, …fields}`.
pub fn ok(id: Option<&Value>, fields: Value) -> Value {
    let mut reply = json!({ "v": VERSION, "ok": true });
    if let (Some(r), Value::Object(f)) = (reply.as_object_mut(), fields) {
        r.extend(f);
        if let Some(id) = id {
            r.insert("id".into(), id.clone());
        }
    }
    reply
}

/// `{"v": 1, "ok": false, "error": {code, message}}`.
pub fn error(id: Option<&Value>, e: &ProtocolError) -> Value {
    let mut reply =
        json!({ "v": VERSION, "ok": false, "error": { "code": e.code, "message": e.message } });
    if let (Some(r), Some(id)) = (reply.as_object_mut(), id) {
        r.insert("id".into(), id.clone());
    }
    reply
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(text: &str) -> Result<Request, ProtocolError> {
        parse(text.as_bytes()).1
    }

    #[test]
    fn requests_parse_with_their_fields() {
        assert_eq!(req(r#"{"v":1,"type":"status"}"#), Ok(Request::Status));
        assert_eq!(
            req(r#"{"v":1,"type":"start","mission":"m.toml"}"#),
            Ok(Request::Start {
                mission: "m.toml".into()
            })
        );
        assert_eq!(
            req(r#"{"v":1,"type":"abort","reason":"wind"}"#),
            Ok(Request::Abort {
                reason: "wind".into()
            })
        );
        assert_eq!(
            req(r#"{"v":1,"type":"abort"}"#),
            Ok(Request::Abort {
                reason: "operator request".into()
            })
        );
        let (id, r) = parse(br#"{"v":1,"type":"confirm","id":7}"#);
        assert_eq!(
            (id, r),
            (Some(json!(7)), Ok(Request::Confirm { what: None }))
        );
        assert_eq!(
            req(r#"{"v":1,"type":"confirm","what":"hold"}"#),
            Ok(Request::Confirm {
                what: Some(ConfirmWhat::Hold)
            })
        );
        assert_eq!(
            req(r#"{"v":1,"type":"confirm","what":"everything"}"#).map_err(|e| e.code),
            Err("bad_request")
        );
    }

    #[test]
    fn bad_requests_get_codes() {
        let code = |t: &str| req(t).map_err(|e| e.code);
        assert_eq!(code("{"), Err("bad_json"));
        assert_eq!(code("[1]"), Err("bad_request"));
        assert_eq!(code(r#"{"type":"status"}"#), Err("bad_version"));
        assert_eq!(code(r#"{"v":2,"type":"status"}"#), Err("bad_version"));
        assert_eq!(code(r#"{"v":1}"#), Err("bad_request"));
        assert_eq!(code(r#"{"v":1,"type":"fly"}"#), Err("unknown_type"));
        assert_eq!(
            code(r#"{"v":1,"type":"status","verbose":true}"#),
            Err("unknown_field")
        );
        assert_eq!(code(r#"{"v":1,"type":"start"}"#), Err("missing_field"));
        assert_eq!(
            code(r#"{"v":1,"type":"start","mission":3}"#),
            Err("bad_request")
        );
    }

    #[test]
    fn replies_carry_the_version_and_id() {
        let r = ok(Some(&json!("a")), json!({ "state": "Init" }));
        assert_eq!(r, json!({ "v": 1, "ok": true, "state": "Init", "id": "a" }));
        let e = error(None, &ProtocolError::new("forbidden", "no"));
        assert_eq!(
            e,
            json!({ "v": 1, "ok": false, "error": { "code": "forbidden", "message": "no" } })
        );
    }
}
