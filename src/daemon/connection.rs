//! One client's connection: newline-delimited lines in, bounded in length,
//! and whole JSON lines out, each within a time. Both sockets (control and
//! abort) frame through it.

use std::time::Duration;

use futures::{SinkExt, StreamExt};
use serde::Serialize;
use tokio::net::UnixStream;
use tokio_util::bytes::BytesMut;
use tokio_util::codec::{Decoder, Encoder, Framed, LinesCodec, LinesCodecError};

/// What a client sent: one line (its newline, and a carriage return
/// before it, taken off), or what stood in for one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    Line(String),
    /// A line that is not UTF-8 (so not JSON either); it was consumed.
    NotUtf8,
    /// More bytes than the line limit without a newline.
    TooLong,
}

/// What the end of the stream does to an unfinished line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AtEof {
    /// It is dropped: a request counts only with its newline.
    Drop,
    /// It is the last line: a one-shot client may close instead of ending
    /// its line.
    EndsLine,
}

/// [`LinesCodec`] with a maximum length, whose over-long and non-UTF-8
/// lines are items rather than errors: the stream goes on after them (a
/// bad line is answered, not the end of the client), and the caller says
/// what each means.
struct RequestLines {
    lines: LinesCodec,
    at_eof: AtEof,
}

impl RequestLines {
    fn item(got: Result<Option<String>, LinesCodecError>) -> std::io::Result<Option<Incoming>> {
        match got {
            Ok(line) => Ok(line.map(Incoming::Line)),
            Err(LinesCodecError::MaxLineLengthExceeded) => Ok(Some(Incoming::TooLong)),
            Err(LinesCodecError::Io(e)) if e.kind() == std::io::ErrorKind::InvalidData => {
                Ok(Some(Incoming::NotUtf8))
            }
            Err(LinesCodecError::Io(e)) => Err(e),
        }
    }
}

impl Decoder for RequestLines {
    type Item = Incoming;
    type Error = std::io::Error;

    fn decode(&mut self, buf: &mut BytesMut) -> std::io::Result<Option<Incoming>> {
        Self::item(self.lines.decode(buf))
    }

    fn decode_eof(&mut self, buf: &mut BytesMut) -> std::io::Result<Option<Incoming>> {
        match self.at_eof {
            AtEof::EndsLine => Self::item(self.lines.decode_eof(buf)),
            AtEof::Drop => {
                let whole = self.decode(buf)?;
                if whole.is_none() {
                    buf.clear();
                }
                Ok(whole)
            }
        }
    }
}

impl Encoder<String> for RequestLines {
    type Error = std::io::Error;

    fn encode(&mut self, line: String, buf: &mut BytesMut) -> std::io::Result<()> {
        self.lines.encode(line, buf).map_err(|e| match e {
            LinesCodecError::Io(e) => e,
            LinesCodecError::MaxLineLengthExceeded => std::io::Error::other(e),
        })
    }
}

/// Why a message was not written.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    #[error("the client took nothing for {} ms", .0.as_millis())]
    TimedOut(Duration),
    #[error("writing to the client: {0}")]
    Io(#[from] std::io::Error),
}

/// A client's socket, framed in lines of at most `max_line_bytes` (the
/// newline excluded).
pub struct Connection {
    framed: Framed<UnixStream, RequestLines>,
}

impl Connection {
    pub fn new(stream: UnixStream, max_line_bytes: usize, at_eof: AtEof) -> Self {
        let codec = RequestLines {
            lines: LinesCodec::new_with_max_length(max_line_bytes),
            at_eof,
        };
        Self {
            framed: Framed::new(stream, codec),
        }
    }

    /// The next line; `None` at the end of the stream or when it broke.
    /// Cancel-safe: what was read stays buffered for the next call.
    pub async fn next(&mut self) -> Option<Incoming> {
        match self.framed.next().await {
            Some(Ok(incoming)) => Some(incoming),
            Some(Err(_)) | None => None,
        }
    }

    /// Writes `message` as one JSON line within `timeout`, its keys sorted
    /// (through a JSON value), as the daemon has always written them.
    pub async fn send(
        &mut self,
        message: &impl Serialize,
        timeout: Duration,
    ) -> Result<(), SendError> {
        let line = serde_json::to_value(message)
            .map_err(std::io::Error::other)?
            .to_string();
        match tokio::time::timeout(timeout, self.framed.send(line)).await {
            Ok(sent) => sent.map_err(SendError::Io),
            Err(_) => Err(SendError::TimedOut(timeout)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    async fn lines_of(bytes: &[u8], max: usize, at_eof: AtEof) -> Vec<Incoming> {
        let (ours, mut theirs) = UnixStream::pair().unwrap();
        theirs.write_all(bytes).await.unwrap();
        theirs.shutdown().await.unwrap();
        let mut connection = Connection::new(ours, max, at_eof);
        let mut got = Vec::new();
        while let Some(incoming) = connection.next().await {
            let too_long = incoming == Incoming::TooLong;
            got.push(incoming);
            if too_long {
                break;
            }
        }
        got
    }

    fn line(s: &str) -> Incoming {
        Incoming::Line(s.to_owned())
    }

    #[tokio::test]
    async fn lines_are_cut_at_newlines_and_bounded() {
        assert_eq!(
            lines_of(b"a\r\nb\n\nc", 8, AtEof::Drop).await,
            [line("a"), line("b"), line("")]
        );
        assert_eq!(
            lines_of(b"a\nc", 8, AtEof::EndsLine).await,
            [line("a"), line("c")]
        );
        // The limit is exact: eight bytes are a line, nine are not.
        assert_eq!(
            lines_of(b"12345678\n", 8, AtEof::Drop).await,
            [line("12345678")]
        );
        assert_eq!(
            lines_of(b"123456789\n", 8, AtEof::Drop).await,
            [Incoming::TooLong]
        );
        assert_eq!(
            lines_of(b"123456789", 8, AtEof::EndsLine).await,
            [Incoming::TooLong]
        );
        // A line that is not UTF-8 is consumed, and the next one read.
        assert_eq!(
            lines_of(b"\xff\xfe\nok\n", 8, AtEof::Drop).await,
            [Incoming::NotUtf8, line("ok")]
        );
    }

    #[tokio::test]
    async fn messages_go_out_as_json_lines() {
        let (ours, mut theirs) = UnixStream::pair().unwrap();
        let mut connection = Connection::new(ours, 8, AtEof::Drop);
        connection
            .send(&serde_json::json!({ "v": 1 }), Duration::from_secs(1))
            .await
            .unwrap();
        drop(connection);
        let mut text = String::new();
        theirs.read_to_string(&mut text).await.unwrap();
        assert_eq!(text, "{\"v\":1}\n");
    }
}
