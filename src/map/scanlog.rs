//! OctoMap's plain-text scan log, the input of its `log2graph` tool.
//!
//! A `NODE x y z roll pitch yaw` line starts a scan at that sensor pose
//! (metres, radians); each following `x y z` line is one point of that scan
//! in the sensor frame. Like OctoMap's reader, empty lines and lines that
//! begin with `#` or a space are skipped, and extra fields on a line are
//! ignored. Unlike it, a malformed line is an error naming its line number
//! (OctoMap silently reads zeros), and the last line counts even without a
//! final newline.

use nalgebra::Point3;

use super::octomath::OctoPose;

/// One scan of a log: the sensor pose and its points in the sensor frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LogScan {
    pub world_from_sensor: OctoPose,
    pub points_in_sensor: Vec<Point3<f32>>,
}

impl LogScan {
    /// The points in the world frame, in OctoMap's float arithmetic.
    pub fn points_in_world(&self) -> Vec<Point3<f32>> {
        self.points_in_sensor
            .iter()
            .map(|p| self.world_from_sensor.transform(*p))
            .collect()
    }

    /// [`LogScan::points_in_world`], turned in place: no second buffer.
    pub fn into_points_in_world(self) -> Vec<Point3<f32>> {
        let mut points = self.points_in_sensor;
        for p in &mut points {
            *p = self.world_from_sensor.transform(*p);
        }
        points
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ScanLogError {
    /// A malformed line; `column` counts characters from 1, where the
    /// offending field starts (or where a missing one was expected).
    #[error("line {line}, column {column}: {message}")]
    Line {
        line: usize,
        column: usize,
        message: String,
    },
    #[error("no NODE line: a scan log must start each scan with \"NODE x y z roll pitch yaw\"")]
    NoScans,
}

/// Where a line of the log is, for errors.
#[derive(Clone, Copy)]
struct LineAt {
    number: usize,
    start: usize,
}

impl LineAt {
    /// An error at byte `offset` of the text (on this line).
    #[cold]
    fn error(self, text: &str, offset: usize, message: String) -> ScanLogError {
        let column = text
            .get(self.start..offset)
            .map_or(offset.saturating_sub(self.start), |s| s.chars().count())
            + 1;
        ScanLogError::Line {
            line: self.number,
            column,
            message,
        }
    }
}

/// The next `N` numbers of the line at `cur`, after skipping `skip` tokens.
#[inline(always)]
fn fields<const N: usize>(
    cur: &mut Cursor,
    skip: usize,
    line: LineAt,
) -> Result<[f32; N], ScanLogError> {
    let mut out = [0f32; N];
    for _ in 0..skip {
        cur.token();
    }
    for (i, slot) in out.iter_mut().enumerate() {
        let Some((text, fast)) = cur.number() else {
            return Err(line.error(
                cur.text,
                cur.pos,
                format!("expected {N} numbers, found {i}"),
            ));
        };
        *slot = match fast {
            Some(v) => v,
            None => match parse_f32(text) {
                Some(v) => v,
                None => {
                    return Err(line.error(
                        cur.text,
                        cur.pos - text.len(),
                        format!("field {}: {text:?} is not a number", i + 1),
                    ));
                }
            },
        };
    }
    Ok(out)
}

/// A position in the log text. Lines end at `\n` (an optional `\r` before
/// it is whitespace to the tokens); tokens are separated by ASCII
/// whitespace, as `str::lines` and `str::split_ascii_whitespace` have them.
struct Cursor<'a> {
    text: &'a str,
    pos: usize,
}

impl<'a> Cursor<'a> {
    /// Skips to the start of the current line's next token; `None` (and
    /// the cursor at the line end) when the line has no more.
    #[inline(always)]
    fn token_start(&mut self) -> Option<usize> {
        let b = self.text.as_bytes();
        let mut i = self.pos;
        while i < b.len() && b[i] != b'\n' && b[i].is_ascii_whitespace() {
            i += 1;
        }
        self.pos = i;
        (i < b.len() && b[i] != b'\n').then_some(i)
    }

    /// The next token of the current line, if any; does not pass the line end.
    #[inline]
    fn token(&mut self) -> Option<&'a str> {
        let start = self.token_start()?;
        let b = self.text.as_bytes();
        let mut i = start;
        while i < b.len() && !b[i].is_ascii_whitespace() {
            i += 1;
        }
        self.pos = i;
        // Whitespace is ASCII and lines start after '\n': char boundaries.
        self.text.get(start..i)
    }

    /// The next token of the current line, as [`Cursor::token`], with its
    /// value when the token is a plain decimal that [`parse_f32`]'s fast
    /// path takes (the same value), scanned in the same pass.
    #[inline(always)]
    fn number(&mut self) -> Option<(&'a str, Option<f32>)> {
        const POW10: [f32; 11] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10];
        let start = self.token_start()?;
        let b = self.text.as_bytes();
        let mut i = start;
        let negative = b[i] == b'-';
        if negative || b[i] == b'+' {
            i += 1;
        }
        let digits_start = i;
        let mut w: u64 = 0;
        let mut dot = usize::MAX;
        let mut plain = true;
        while i < b.len() {
            let c = b[i];
            if c.is_ascii_digit() {
                // Cannot overflow before the length check below fails.
                w = w.wrapping_mul(10).wrapping_add(u64::from(c - b'0'));
            } else if c == b'.' && dot == usize::MAX {
                dot = i;
            } else if c.is_ascii_whitespace() {
                break;
            } else {
                plain = false;
            }
            i += 1;
        }
        // Finish a token that is not plain.
        while i < b.len() && !b[i].is_ascii_whitespace() {
            i += 1;
        }
        self.pos = i;
        let text = self.text.get(start..i)?;
        let len = i - digits_start;
        let k = if dot == usize::MAX { 0 } else { i - dot - 1 };
        let n_digits = len - usize::from(dot != usize::MAX);
        if plain && n_digits > 0 && len <= 19 && w <= 1 << 24 && k <= 10 {
            let v = w as f32 / POW10[k];
            return Some((text, Some(if negative { -v } else { v })));
        }
        Some((text, None))
    }

    /// Moves past the end of the current line.
    #[inline]
    fn next_line(&mut self) {
        let b = self.text.as_bytes();
        let mut i = self.pos;
        while i < b.len() && b[i] != b'\n' {
            i += 1;
        }
        self.pos = (i + 1).min(b.len());
    }
}

/// `text.parse::<f32>()`, with a fast path for plain decimals: a sign,
/// digits and a fraction whose digits form an integer `w <= 2^24` with at
/// most 10 fraction digits. Then `w` and `10^k` are exact in f32 and one
/// IEEE division gives the correctly rounded value, as the general parser
/// does. Everything else goes to the general parser.
#[inline]
fn parse_f32(text: &str) -> Option<f32> {
    const POW10: [f32; 11] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10];
    let b = text.as_bytes();
    let (negative, digits) = match b.first() {
        Some(b'-') => (true, &b[1..]),
        Some(b'+') => (false, &b[1..]),
        _ => (false, b),
    };
    let mut w: u64 = 0;
    let mut n_digits = 0usize;
    let mut frac: Option<usize> = None;
    let mut ok = !digits.is_empty() && digits.len() <= 19;
    if ok {
        for (i, &c) in digits.iter().enumerate() {
            if c.is_ascii_digit() {
                w = w * 10 + u64::from(c - b'0');
                n_digits += 1;
            } else if c == b'.' && frac.is_none() {
                frac = Some(i + 1);
            } else {
                ok = false;
                break;
            }
        }
    }
    let k = frac.map_or(0, |f| digits.len() - f);
    if ok && n_digits > 0 && w <= 1 << 24 && k <= 10 {
        let v = w as f32 / POW10[k];
        return Some(if negative { -v } else { v });
    }
    text.parse::<f32>().ok()
}

/// What the parser carries from one region of lines to the next: the
/// line count and the scan being read.
#[derive(Debug, Default)]
struct ParseState {
    lines: usize,
    pose: Option<OctoPose>,
    points: Vec<Point3<f32>>,
    scans: usize,
}

impl ParseState {
    /// The scan being read, if any, taken out.
    fn finish(&mut self) -> Option<LogScan> {
        let pose = self.pose.take()?;
        Some(LogScan {
            world_from_sensor: pose,
            points_in_sensor: std::mem::take(&mut self.points),
        })
    }
}

/// Parses the lines of `text` from its start: every line is complete, but
/// the last may lack its newline. Stops after a NODE line that ends a scan
/// and returns the bytes consumed with the scan it ended; otherwise
/// consumes the whole text.
fn parse_region(text: &str, st: &mut ParseState) -> Result<(usize, Option<LogScan>), ScanLogError> {
    let b = text.as_bytes();
    let mut cur = Cursor { text, pos: 0 };
    while cur.pos < b.len() {
        st.lines += 1;
        let line = LineAt {
            number: st.lines,
            start: cur.pos,
        };
        let rest = &b[cur.pos..];
        // str::lines drops one '\r' right before a '\n' (not at the text's
        // end without one).
        let empty = matches!(rest, [b'\n', ..] | [b'\r', b'\n', ..]);
        if empty || rest[0] == b'#' || rest[0] == b' ' {
            cur.next_line();
            continue;
        }
        if rest.starts_with(b"NODE") {
            let [x, y, z, roll, pitch, yaw] = fields::<6>(&mut cur, 1, line)?;
            if ![x, y, z, roll, pitch, yaw].iter().all(|v| v.is_finite()) {
                return Err(line.error(text, line.start, "the NODE pose must be finite".into()));
            }
            let ended = st.finish();
            st.pose = Some(OctoPose::from_xyz_rpy(x, y, z, roll, pitch, yaw));
            st.scans += 1;
            cur.next_line();
            if ended.is_some() {
                return Ok((cur.pos, ended));
            }
            continue;
        }
        if st.pose.is_none() {
            return Err(line.error(
                text,
                line.start,
                "a point before the first NODE line".into(),
            ));
        }
        let [x, y, z] = fields::<3>(&mut cur, 0, line)?;
        st.points.push(Point3::new(x, y, z));
        cur.next_line();
    }
    Ok((b.len(), None))
}

/// Parses a whole scan log held in memory. Non-finite values in a point
/// are kept (the map skips and counts them); a non-finite pose is an error.
pub fn read_scan_log(text: &str) -> Result<Vec<LogScan>, ScanLogError> {
    let mut scans = Vec::new();
    let mut st = ParseState::default();
    let mut at = 0;
    while at < text.len() {
        let rest = text.get(at..).unwrap_or_default();
        let (used, ended) = parse_region(rest, &mut st)?;
        at += used;
        scans.extend(ended);
    }
    scans.extend(st.finish());
    if scans.is_empty() {
        return Err(ScanLogError::NoScans);
    }
    Ok(scans)
}

/// The longest line a streamed log may have (a point's line is under 100
/// bytes; a longer one is not a scan log).
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Bytes read from the source at a time.
const CHUNK_BYTES: usize = 1 << 20;

/// A scan log read scan by scan from a byte stream, so that only one
/// scan's points and a chunk of text are held at a time. Gives the same
/// scans and the same errors, at the same lines and columns, as
/// [`read_scan_log`] on the whole text, and also refuses text that is not
/// UTF-8 and lines longer than [`MAX_LINE_BYTES`].
#[derive(Debug)]
pub struct ScanLogReader<R> {
    source: R,
    buf: Vec<u8>,
    /// Unparsed bytes are `buf[start..]`.
    start: usize,
    eof: bool,
    st: ParseState,
}

impl<R: std::io::Read> ScanLogReader<R> {
    pub fn new(source: R) -> Self {
        ScanLogReader {
            source,
            buf: Vec::with_capacity(CHUNK_BYTES),
            start: 0,
            eof: false,
            st: ParseState::default(),
        }
    }

    /// Scans started so far (NODE lines read).
    pub fn scans_started(&self) -> usize {
        self.st.scans
    }

    /// The next scan, `None` after the last.
    ///
    /// # Errors
    /// A malformed line, text that is not UTF-8, a line too long, a log
    /// with no scan at all, or the source's read error.
    pub fn next_scan(&mut self) -> Result<Option<LogScan>, ScanLogReadError> {
        loop {
            // The complete lines held (all of the rest at the end).
            let held = &self.buf[self.start..];
            let complete = if self.eof {
                held.len()
            } else {
                held.iter().rposition(|&c| c == b'\n').map_or(0, |i| i + 1)
            };
            if complete > 0 {
                let region = &held[..complete];
                let text = match std::str::from_utf8(region) {
                    Ok(text) => text,
                    Err(e) => {
                        let valid = e.valid_up_to();
                        let line = self.st.lines
                            + 1
                            + region[..valid].iter().filter(|&&c| c == b'\n').count();
                        return Err(ScanLogReadError::NotUtf8 { line });
                    }
                };
                let (used, ended) = parse_region(text, &mut self.st)?;
                self.start += used;
                if ended.is_some() {
                    return Ok(ended);
                }
                continue;
            }
            if self.eof {
                if let Some(scan) = self.st.finish() {
                    return Ok(Some(scan));
                }
                if self.st.scans == 0 {
                    return Err(ScanLogError::NoScans.into());
                }
                return Ok(None);
            }
            if held.len() >= MAX_LINE_BYTES {
                return Err(ScanLogReadError::LineTooLong {
                    line: self.st.lines + 1,
                });
            }
            self.fill()?;
        }
    }

    /// Moves the unparsed bytes to the front and reads a chunk after them.
    fn fill(&mut self) -> Result<(), ScanLogReadError> {
        self.buf.drain(..self.start);
        self.start = 0;
        let have = self.buf.len();
        self.buf.resize(have + CHUNK_BYTES, 0);
        let n = loop {
            match self.source.read(&mut self.buf[have..]) {
                Ok(n) => break n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    self.buf.truncate(have);
                    return Err(ScanLogReadError::Io(e));
                }
            }
        };
        self.buf.truncate(have + n);
        self.eof = n == 0;
        Ok(())
    }
}

/// Why a streamed scan log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScanLogReadError {
    #[error(transparent)]
    Log(#[from] ScanLogError),
    #[error("line {line}: not UTF-8 text")]
    NotUtf8 { line: usize },
    #[error("line {line}: longer than {} bytes", MAX_LINE_BYTES)]
    LineTooLong { line: usize },
    #[error("cannot read: {0}")]
    Io(std::io::Error),
}

#[cfg(test)]
mod tests;
