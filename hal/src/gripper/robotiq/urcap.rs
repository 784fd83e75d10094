//! The Robotiq URCap's ASCII socket (the UR controller's port 63352):
//! `SET VAR value [VAR value …]` answered `ack`, `GET VAR` answered
//! `VAR value`, and `?` for a refused command. Pure parsing and
//! formatting for the driver and the simulator; every input is accepted
//! without a panic.

use std::fmt;

/// The socket's default port on the UR controller.
pub const DEFAULT_PORT: u16 = 63352;
/// The longest line either side accepts, bytes (the longest legal one,
/// every writable variable set at once, is under 50).
pub const MAX_LINE: usize = 128;

/// A URCap variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Var {
    /// rACT / gACT.
    Act,
    /// rGTO / gGTO.
    Gto,
    /// rATR.
    Atr,
    /// Written: rPR; read: gPO.
    Pos,
    /// rSP.
    Spe,
    /// rFR.
    For,
    /// gSTA.
    Sta,
    /// gPR.
    Pre,
    /// gOBJ.
    Obj,
    /// gFLT.
    Flt,
}

impl Var {
    pub const ALL: [Var; 10] = [
        Var::Act,
        Var::Gto,
        Var::Atr,
        Var::Pos,
        Var::Spe,
        Var::For,
        Var::Sta,
        Var::Pre,
        Var::Obj,
        Var::Flt,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Var::Act => "ACT",
            Var::Gto => "GTO",
            Var::Atr => "ATR",
            Var::Pos => "POS",
            Var::Spe => "SPE",
            Var::For => "FOR",
            Var::Sta => "STA",
            Var::Pre => "PRE",
            Var::Obj => "OBJ",
            Var::Flt => "FLT",
        }
    }

    /// The variable of this name (exact, upper case).
    pub fn from_name(name: &str) -> Option<Var> {
        Var::ALL.into_iter().find(|v| v.name() == name)
    }

    /// Whether `SET` may write it (ACT, GTO, ATR, POS, SPE, FOR).
    pub fn writable(self) -> bool {
        matches!(
            self,
            Var::Act | Var::Gto | Var::Atr | Var::Pos | Var::Spe | Var::For
        )
    }
}

impl fmt::Display for Var {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// `SET A a B b …\n`.
pub fn set_line(values: &[(Var, u8)]) -> String {
    let mut line = String::from("SET");
    for (var, value) in values {
        line.push_str(&format!(" {var} {value}"));
    }
    line.push('\n');
    line
}

/// `GET VAR\n`.
pub fn get_line(var: Var) -> String {
    format!("GET {var}\n")
}

/// Why a reply is not the one expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplyError {
    /// `?`: the URCap refused the command.
    #[error("refused (`?`)")]
    Refused,
    /// Not `ack`, `?` or `VAR value`.
    #[error("unparsable reply {0:?}")]
    Unparsable(String),
    /// `VAR value` for another variable.
    #[error("a reply for {got} instead of {expected}")]
    WrongVariable { expected: Var, got: String },
    /// A value outside 0–255.
    #[error("value {0:?} is outside 0-255")]
    OutOfRange(String),
}

fn shown(reply: &[u8]) -> String {
    String::from_utf8_lossy(reply)
        .trim()
        .chars()
        .take(64)
        .collect()
}

/// A `SET` reply: exactly `ack` (surrounding whitespace aside).
pub fn parse_set_reply(reply: &[u8]) -> Result<(), ReplyError> {
    match reply.trim_ascii() {
        b"ack" => Ok(()),
        b"?" => Err(ReplyError::Refused),
        _ => Err(ReplyError::Unparsable(shown(reply))),
    }
}

/// A `GET var` reply: `VAR value` with the same variable and a value in
/// 0–255.
pub fn parse_get_reply(reply: &[u8], var: Var) -> Result<u8, ReplyError> {
    let text = std::str::from_utf8(reply)
        .map_err(|_| ReplyError::Unparsable(shown(reply)))?
        .trim();
    if text == "?" {
        return Err(ReplyError::Refused);
    }
    let mut words = text.split_ascii_whitespace();
    let (Some(name), Some(value), None) = (words.next(), words.next(), words.next()) else {
        return Err(ReplyError::Unparsable(shown(reply)));
    };
    if name != var.name() {
        return Err(ReplyError::WrongVariable {
            expected: var,
            got: name.chars().take(16).collect(),
        });
    }
    if !value.bytes().all(|b| b.is_ascii_digit()) {
        return Err(ReplyError::Unparsable(shown(reply)));
    }
    value
        .parse::<u8>()
        .map_err(|_| ReplyError::OutOfRange(value.chars().take(16).collect()))
}

/// Whether `buf` holds a whole reply, and how many bytes it spans: up to
/// and including a newline, or `ack` / `?` without one (the URCap sends
/// `ack` bare). A `VAR value` without a newline is whole only when no
/// more bytes follow, which the reader decides by a pause.
pub fn reply_len(buf: &[u8]) -> Option<usize> {
    if let Some(i) = buf.iter().position(|&b| b == b'\n') {
        return Some(i + 1);
    }
    match buf.trim_ascii() {
        b"ack" | b"?" => Some(buf.len()),
        _ => None,
    }
}

/// A request the simulator received.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    Set(Vec<(Var, u8)>),
    Get(Var),
}

/// Why a request line is refused (answered `?`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RequestError {
    #[error("empty line")]
    Empty,
    #[error("unknown command {0:?} (SET or GET)")]
    UnknownCommand(String),
    #[error("unknown variable {0:?}")]
    UnknownVariable(String),
    #[error("{0} cannot be written")]
    ReadOnly(Var),
    #[error("{var}: value {value:?} is not an integer in 0-255")]
    BadValue { var: Var, value: String },
    #[error("{0}: no value")]
    MissingValue(Var),
    #[error("GET takes one variable")]
    GetArity,
}

/// Parses one request line (without its newline).
pub fn parse_request(line: &str) -> Result<Request, RequestError> {
    let clip = |s: &str| s.chars().take(16).collect::<String>();
    let mut words = line.split_ascii_whitespace();
    let command = words.next().ok_or(RequestError::Empty)?;
    let var =
        |name: &str| Var::from_name(name).ok_or_else(|| RequestError::UnknownVariable(clip(name)));
    match command {
        "GET" => {
            let v = var(words.next().ok_or(RequestError::GetArity)?)?;
            if words.next().is_some() {
                return Err(RequestError::GetArity);
            }
            Ok(Request::Get(v))
        }
        "SET" => {
            let mut values = Vec::new();
            while let Some(name) = words.next() {
                let v = var(name)?;
                if !v.writable() {
                    return Err(RequestError::ReadOnly(v));
                }
                let value = words.next().ok_or(RequestError::MissingValue(v))?;
                let parsed = value
                    .bytes()
                    .all(|b| b.is_ascii_digit())
                    .then(|| value.parse::<u8>().ok())
                    .flatten()
                    .ok_or_else(|| RequestError::BadValue {
                        var: v,
                        value: clip(value),
                    })?;
                values.push((v, parsed));
            }
            if values.is_empty() {
                return Err(RequestError::MissingValue(Var::Act));
            }
            Ok(Request::Set(values))
        }
        other => Err(RequestError::UnknownCommand(clip(other))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn lines_and_replies() {
        assert_eq!(
            set_line(&[(Var::Pos, 255), (Var::Spe, 40), (Var::Gto, 1)]),
            "SET POS 255 SPE 40 GTO 1\n"
        );
        assert_eq!(get_line(Var::Obj), "GET OBJ\n");
        assert_eq!(parse_set_reply(b"ack"), Ok(()));
        assert_eq!(parse_set_reply(b"ack\n"), Ok(()));
        assert_eq!(parse_set_reply(b"?"), Err(ReplyError::Refused));
        assert!(matches!(
            parse_set_reply(b"ACK"),
            Err(ReplyError::Unparsable(_))
        ));
        assert_eq!(parse_get_reply(b"POS 128\n", Var::Pos), Ok(128));
        assert_eq!(parse_get_reply(b"?\n", Var::Pos), Err(ReplyError::Refused));
        assert!(matches!(
            parse_get_reply(b"OBJ 3\n", Var::Pos),
            Err(ReplyError::WrongVariable { .. })
        ));
        assert!(matches!(
            parse_get_reply(b"POS 256", Var::Pos),
            Err(ReplyError::OutOfRange(_))
        ));
        assert!(matches!(
            parse_get_reply(b"POS -1", Var::Pos),
            Err(ReplyError::Unparsable(_))
        ));
        assert!(matches!(
            parse_get_reply(b"POS 1 2", Var::Pos),
            Err(ReplyError::Unparsable(_))
        ));
        assert_eq!(reply_len(b"ack"), Some(3));
        assert_eq!(reply_len(b"POS 12\nOBJ"), Some(7));
        assert_eq!(reply_len(b"POS 12"), None);
    }

    #[test]
    fn requests_refuse_unknown_variables_and_bad_values() {
        assert_eq!(
            parse_request("SET POS 255 SPE 40 FOR 0 GTO 1"),
            Ok(Request::Set(vec![
                (Var::Pos, 255),
                (Var::Spe, 40),
                (Var::For, 0),
                (Var::Gto, 1)
            ]))
        );
        assert_eq!(parse_request("GET FLT"), Ok(Request::Get(Var::Flt)));
        assert_eq!(
            parse_request("GET XYZ"),
            Err(RequestError::UnknownVariable("XYZ".into()))
        );
        assert_eq!(
            parse_request("SET POS 256"),
            Err(RequestError::BadValue {
                var: Var::Pos,
                value: "256".into()
            })
        );
        assert_eq!(
            parse_request("SET POS -3"),
            Err(RequestError::BadValue {
                var: Var::Pos,
                value: "-3".into()
            })
        );
        assert_eq!(
            parse_request("SET OBJ 1"),
            Err(RequestError::ReadOnly(Var::Obj))
        );
        assert_eq!(
            parse_request("SET POS"),
            Err(RequestError::MissingValue(Var::Pos))
        );
        assert_eq!(parse_request(""), Err(RequestError::Empty));
        assert_eq!(
            parse_request("MOVE 3"),
            Err(RequestError::UnknownCommand("MOVE".into()))
        );
    }

    proptest! {
        #[test]
        fn reply_parsers_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
            let _ = parse_set_reply(&bytes);
            for var in Var::ALL {
                if let Ok(v) = parse_get_reply(&bytes, var) {
                    // Only a well-formed reply for that variable yields a value.
                    let text = String::from_utf8_lossy(&bytes);
                    prop_assert_eq!(text.trim(), format!("{var} {}", text.trim().split_ascii_whitespace().nth(1).unwrap_or("")));
                    prop_assert_eq!(text.trim().split_ascii_whitespace().nth(1).map(|s| s.parse::<u8>().ok()), Some(Some(v)));
                }
            }
            let _ = reply_len(&bytes);
        }

        #[test]
        fn request_parser_never_panics(line in "\\PC{0,80}") {
            let _ = parse_request(&line);
        }

        #[test]
        fn well_formed_replies_parse(var_index in 0usize..10, value: u8) {
            let var = Var::ALL[var_index];
            let reply = format!("{var} {value}\n");
            prop_assert_eq!(parse_get_reply(reply.as_bytes(), var), Ok(value));
        }
    }
}
