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

use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::supervisor::Custody;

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

/// A request: the client serialises it, the daemon parses it, with the
/// same type. On the wire it is a JSON object tagged by `"type"`, with
/// `"v"` and an optional `"id"` beside it ([`Request::to_line`],
/// [`parse`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    Status,
    Watch,
    Start {
        mission: String,
    },
    Abort {
        #[serde(default = "operator_request")]
        reason: String,
    },
    Pause,
    Resume,
    /// Pass the mission's gate, or release the daemon's hold; `what` says
    /// which the operator means (absent: whichever is pending). Releasing
    /// a hold whose custody is not known takes the operator's word for it
    /// (`custody`).
    Confirm {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        what: Option<ConfirmWhat>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        custody: Option<Custody>,
    },
}

fn operator_request() -> String {
    "operator request".into()
}

/// What a `confirm` is meant for, so that one meant for a gate never
/// releases a hold that began meanwhile, nor the reverse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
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

/// Each request type with its required and optional fields: what the
/// daemon's error codes are judged against (a test keeps it in step with
/// the type).
const FIELDS: &[(&str, &[&str], &[&str])] = &[
    ("status", &[], &[]),
    ("watch", &[], &[]),
    ("start", &["mission"], &[]),
    ("abort", &[], &["reason"]),
    ("pause", &[], &[]),
    ("resume", &[], &[]),
    ("confirm", &[], &["what", "custody"]),
];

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

    /// The request as one line of the protocol, newline included.
    pub fn to_line(&self) -> String {
        let mut value = serde_json::to_value(self).unwrap_or(Value::Null);
        if let Some(o) = value.as_object_mut() {
            o.insert("v".into(), VERSION.into());
        }
        let mut line = value.to_string();
        line.push('\n');
        line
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

/// A JSON value that refuses an object with the same key twice: a request
/// must mean one thing (`{"type": "status", "type": "abort"}` is refused,
/// not read as whichever came last).
struct Unique(Value);

impl<'de> Deserialize<'de> for Unique {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(UniqueVisitor).map(Unique)
    }
}

struct UniqueVisitor;

impl<'de> Visitor<'de> for UniqueVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
        Ok(serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::new();
        while let Some(Unique(v)) = seq.next_element()? {
            out.push(v);
        }
        Ok(Value::Array(out))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            let Unique(v) = map.next_value()?;
            if out.insert(key.clone(), v).is_some() {
                return Err(de::Error::custom(format!("the key {key:?} appears twice")));
            }
        }
        Ok(Value::Object(out))
    }
}

/// Parses one request line; `id` is the request's id when it had one.
pub fn parse(line: &[u8]) -> (Option<Value>, Result<Request, ProtocolError>) {
    let value = match serde_json::from_slice::<Unique>(line) {
        Ok(Unique(v)) => v,
        Err(e) => {
            return (
                None,
                Err(ProtocolError::new(
                    "bad_json",
                    format!("not a request: {e}"),
                )),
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
    let kind = match o.get("type") {
        Some(Value::String(s)) => s.clone(),
        Some(_) => return Err(ProtocolError::new("bad_request", "\"type\" is a string")),
        None => return Err(ProtocolError::new("bad_request", "missing \"type\"")),
    };
    let Some((_, required, optional)) = FIELDS.iter().find(|(k, _, _)| *k == kind) else {
        let known: Vec<&str> = FIELDS.iter().map(|(k, _, _)| *k).collect();
        return Err(ProtocolError::new(
            "unknown_type",
            format!("unknown request type {kind:?}; known: {}", known.join(", ")),
        ));
    };
    if let Some(key) = o.keys().find(|k| {
        *k != "type" && !required.contains(&k.as_str()) && !optional.contains(&k.as_str())
    }) {
        return Err(ProtocolError::new(
            "unknown_field",
            format!("`{kind}` has no field {key:?}"),
        ));
    }
    if let Some(key) = required.iter().find(|k| !o.contains_key(**k)) {
        return Err(ProtocolError::new(
            "missing_field",
            format!("`{kind}` needs \"{key}\""),
        ));
    }
    serde_json::from_value(Value::Object(o))
        .map_err(|e| ProtocolError::new("bad_request", format!("`{kind}`: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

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
            (
                Some(json!(7)),
                Ok(Request::Confirm {
                    what: None,
                    custody: None
                })
            )
        );
        assert_eq!(
            req(r#"{"v":1,"type":"confirm","what":"hold","custody":"docked"}"#),
            Ok(Request::Confirm {
                what: Some(ConfirmWhat::Hold),
                custody: Some(Custody::Docked),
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
    fn a_key_given_twice_is_refused_at_any_depth() {
        let code = |t: &str| req(t).map_err(|e| e.code);
        assert_eq!(
            code(r#"{"v":1,"type":"status","type":"abort"}"#),
            Err("bad_json")
        );
        assert_eq!(code(r#"{"v":1,"v":1,"type":"status"}"#), Err("bad_json"));
        assert_eq!(
            code(r#"{"v":1,"type":"start","mission":"a","mission":"b"}"#),
            Err("bad_json")
        );
        assert_eq!(
            code(r#"{"v":1,"type":"status","id":{"a":1,"a":2}}"#),
            Err("bad_json")
        );
        assert_eq!(
            code(r#"{"v":1,"type":"status","id":[{"a":1}]}"#),
            Ok(Request::Status).map_err(|e: ProtocolError| e.code)
        );
    }

    /// The field table the codes come from and the type agree: every
    /// request the client can build parses back to itself.
    #[test]
    fn what_the_client_sends_the_daemon_reads() {
        let all = [
            Request::Status,
            Request::Watch,
            Request::Start {
                mission: "/m.toml".into(),
            },
            Request::Abort {
                reason: "wind".into(),
            },
            Request::Pause,
            Request::Resume,
            Request::Confirm {
                what: Some(ConfirmWhat::Gate),
                custody: None,
            },
            Request::Confirm {
                what: Some(ConfirmWhat::Hold),
                custody: Some(Custody::Unknown),
            },
        ];
        for r in all {
            let line = r.to_line();
            assert!(line.ends_with('\n'));
            assert_eq!(parse(line.trim_end().as_bytes()).1, Ok(r.clone()), "{line}");
            assert!(FIELDS.iter().any(|(k, _, _)| *k == r.name()));
        }
        assert_eq!(FIELDS.len(), 7);
    }
}
