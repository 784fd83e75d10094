//! ROS bag 2.0, the container of librealsense's recordings: the record
//! layer (bag header, chunks uncompressed, lz4 or bz2, connections,
//! message data, index data, chunk infos), read from any `Read + Seek`.
//!
//! The file is walked record by record from the start. Each chunk is
//! decompressed once while the bag is opened, and again when one of its
//! messages is read later (the last chunk is kept). Every length read from
//! the file is checked against what is left of the file and against a cap
//! before anything is allocated, so no input makes the reader allocate
//! more than a chunk's capped size, and every error names the byte offset
//! of the record at fault.

use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek, SeekFrom};

/// The first 13 bytes of every ROS bag 2.0 file.
pub const MAGIC: &[u8; 13] = b"#ROSBAG V2.0\n";

/// Largest record header (its `name=value` fields).
pub const MAX_HEADER_BYTES: u32 = 1 << 20;
/// Largest record data outside a chunk (connections, index, chunk infos,
/// the bag header's padding).
pub const MAX_RECORD_BYTES: u32 = 16 << 20;
/// Largest chunk, compressed or not.
pub const MAX_CHUNK_BYTES: u32 = 256 << 20;
/// Most messages in one bag (each costs the reader a few dozen bytes).
pub const MAX_MESSAGES: usize = 10_000_000;
/// Most connections in one bag.
pub const MAX_CONNECTIONS: usize = 100_000;

/// A malformed bag: where and what.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatError {
    /// Byte offset in the file of the record (or field) at fault.
    pub offset: u64,
    pub message: String,
}

impl FormatError {
    pub fn new(offset: u64, message: impl Into<String>) -> Self {
        Self {
            offset,
            message: message.into(),
        }
    }
}

/// Why a bag could not be read: its format, or the I/O beneath.
#[derive(Debug)]
pub enum ReadError {
    Format(FormatError),
    Io { offset: u64, source: std::io::Error },
}

impl From<FormatError> for ReadError {
    fn from(e: FormatError) -> Self {
        ReadError::Format(e)
    }
}

type Result<T, E = ReadError> = std::result::Result<T, E>;

/// A ROS time: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct RosTime {
    pub sec: u32,
    pub nsec: u32,
}

impl RosTime {
    pub fn from_le_bytes(b: [u8; 8]) -> Self {
        Self {
            sec: u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            nsec: u32::from_le_bytes([b[4], b[5], b[6], b[7]]),
        }
    }

    /// Nanoseconds since zero.
    pub fn as_nanos(self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nsec)
    }
}

/// A connection record: a topic and its message type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Connection {
    pub id: u32,
    pub topic: String,
    /// `type` from the connection header (`sensor_msgs/Image`).
    pub datatype: String,
    pub md5sum: String,
}

/// How a chunk's records are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    None,
    Lz4,
    Bz2,
}

/// A chunk record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Chunk {
    /// Offset of the chunk record.
    pub offset: u64,
    /// Offset of its (compressed) data.
    pub data_offset: u64,
    pub data_len: u32,
    pub compression: Compression,
    /// Uncompressed size.
    pub size: u32,
}

/// Where a message's data lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageRef {
    pub conn: u32,
    pub time: RosTime,
    /// Index into [`Bag::chunks`].
    pub chunk: u32,
    /// The message record's offset in the uncompressed chunk.
    pub record: u32,
    /// Its data's offset in the uncompressed chunk.
    pub data: u32,
    pub len: u32,
}

/// What a visitor of [`Bag::open`] is handed for each message.
pub struct Visit<'a> {
    pub connection: &'a Connection,
    pub index: usize,
    pub message: MessageRef,
    pub data: &'a [u8],
    /// The chunk the message is in.
    pub chunk: &'a Chunk,
}

impl Visit<'_> {
    /// An error at byte `at` of this message's data.
    pub fn error(&self, at: usize, message: impl Into<String>) -> FormatError {
        // The bag locates it in a compressed chunk itself (see `chunk`).
        let base = if self.chunk.compression == Compression::None {
            self.chunk.data_offset
        } else {
            0
        };
        FormatError::new(base + u64::from(self.message.data) + at as u64, message)
    }
}

/// An error at byte `at` of a message's data in `chunk`: at its file
/// offset in an uncompressed chunk; at the chunk's, with the offset in
/// its uncompressed data, in a compressed one.
pub fn locate_in_chunk(chunk: &Chunk, m: &MessageRef, at: usize, message: &str) -> FormatError {
    let inner = u64::from(m.data) + at as u64;
    match chunk.compression {
        Compression::None => FormatError::new(chunk.data_offset + inner, message),
        c => FormatError::new(
            chunk.offset,
            format!("in the {c:?} chunk, at uncompressed offset {inner}: {message}"),
        ),
    }
}

/// An opened bag: its connections, chunks and messages, in file order.
pub struct Bag<R> {
    src: R,
    len: u64,
    pub connections: BTreeMap<u32, Connection>,
    pub chunks: Vec<Chunk>,
    pub messages: Vec<MessageRef>,
    cached: Option<(u32, Vec<u8>)>,
}

/// A header's `name=value` fields.
type Fields = Vec<(Vec<u8>, Vec<u8>)>;

/// A record's header fields and where its data is.
struct Record {
    offset: u64,
    fields: Fields,
    data_offset: u64,
    data_len: u32,
}

impl Record {
    fn end(&self) -> u64 {
        self.data_offset + u64::from(self.data_len)
    }

    fn field(&self, name: &str) -> Option<&[u8]> {
        self.fields
            .iter()
            .find(|(k, _)| k == name.as_bytes())
            .map(|(_, v)| v.as_slice())
    }

    fn op(&self) -> Result<u8, FormatError> {
        match self.field("op") {
            Some([op]) => Ok(*op),
            Some(_) => Err(FormatError::new(self.offset, "`op` must be one byte")),
            None => Err(FormatError::new(self.offset, "record header without `op`")),
        }
    }

    fn u32(&self, name: &str) -> Result<u32, FormatError> {
        match self.field(name) {
            Some(v) if v.len() == 4 => Ok(u32::from_le_bytes([v[0], v[1], v[2], v[3]])),
            Some(v) => Err(FormatError::new(
                self.offset,
                format!("`{name}` must be 4 bytes, got {}", v.len()),
            )),
            None => Err(FormatError::new(
                self.offset,
                format!("record header without `{name}`"),
            )),
        }
    }

    fn u64(&self, name: &str) -> Result<u64, FormatError> {
        match self.field(name) {
            Some(v) if v.len() == 8 => {
                let mut b = [0u8; 8];
                b.copy_from_slice(v);
                Ok(u64::from_le_bytes(b))
            }
            Some(v) => Err(FormatError::new(
                self.offset,
                format!("`{name}` must be 8 bytes, got {}", v.len()),
            )),
            None => Err(FormatError::new(
                self.offset,
                format!("record header without `{name}`"),
            )),
        }
    }

    fn time(&self, name: &str) -> Result<RosTime, FormatError> {
        Ok(RosTime::from_le_bytes(self.u64(name)?.to_le_bytes()))
    }

    fn string(&self, name: &str) -> Result<String, FormatError> {
        let v = self.field(name).ok_or_else(|| {
            FormatError::new(self.offset, format!("record header without `{name}`"))
        })?;
        String::from_utf8(v.to_vec())
            .map_err(|_| FormatError::new(self.offset, format!("`{name}` is not UTF-8")))
    }
}

/// Splits `name=value` fields, each prefixed by its u32 length.
fn parse_fields(bytes: &[u8], offset: u64) -> Result<Fields, FormatError> {
    let mut fields = Vec::new();
    let mut at = 0usize;
    while at < bytes.len() {
        let field_offset = offset + at as u64;
        let Some(len) = bytes.get(at..at + 4) else {
            return Err(FormatError::new(
                field_offset,
                "a header field's length is cut short",
            ));
        };
        let len = u32::from_le_bytes([len[0], len[1], len[2], len[3]]) as usize;
        at += 4;
        let Some(field) = bytes.get(at..at.saturating_add(len)) else {
            return Err(FormatError::new(
                field_offset,
                format!(
                    "a header field of {len} bytes overruns its header ({} bytes left)",
                    bytes.len() - at
                ),
            ));
        };
        at += len;
        let Some(eq) = field.iter().position(|b| *b == b'=') else {
            return Err(FormatError::new(field_offset, "a header field without `=`"));
        };
        fields.push((field[..eq].to_vec(), field[eq + 1..].to_vec()));
    }
    Ok(fields)
}

/// Reads one record's header at `at` of `bytes` (a chunk's data).
fn record_in(bytes: &[u8], at: usize, base: u64) -> Result<(Record, usize), FormatError> {
    let offset = base + at as u64;
    let len_at = |i: usize| -> Option<u32> {
        bytes
            .get(i..i.checked_add(4)?)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let header_len = len_at(at)
        .ok_or_else(|| FormatError::new(offset, "a record's header length is cut short"))?
        as usize;
    let header_start = at + 4;
    let header = bytes
        .get(header_start..header_start.saturating_add(header_len))
        .ok_or_else(|| {
            FormatError::new(
                offset,
                format!("a record header of {header_len} bytes overruns its chunk"),
            )
        })?;
    let fields = parse_fields(header, base + header_start as u64)?;
    let data_len_at = header_start + header_len;
    let data_len = len_at(data_len_at)
        .ok_or_else(|| FormatError::new(offset, "a record's data length is cut short"))?;
    let data_start = data_len_at + 4;
    let end = data_start.saturating_add(data_len as usize);
    if end > bytes.len() {
        return Err(FormatError::new(
            offset,
            format!(
                "a record's data of {data_len} bytes overruns its chunk ({} bytes left)",
                bytes.len().saturating_sub(data_start)
            ),
        ));
    }
    Ok((
        Record {
            offset,
            fields,
            data_offset: base + data_start as u64,
            data_len,
        },
        end,
    ))
}

/// The fields of a connection header (in a connection record's data).
fn connection(record: &Record, data: &[u8]) -> Result<Connection, FormatError> {
    let id = record.u32("conn")?;
    let topic = record.string("topic")?;
    let fields = parse_fields(data, record.data_offset)?;
    let get = |name: &str| {
        fields
            .iter()
            .find(|(k, _)| k == name.as_bytes())
            .map(|(_, v)| String::from_utf8_lossy(v).into_owned())
    };
    let datatype = get("type").ok_or_else(|| {
        FormatError::new(
            record.offset,
            format!("connection {id} ({topic}) has no `type`"),
        )
    })?;
    Ok(Connection {
        id,
        topic,
        datatype,
        md5sum: get("md5sum").unwrap_or_default(),
    })
}

const OP_MESSAGE: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_INDEX: u8 = 0x04;
const OP_CHUNK: u8 = 0x05;
const OP_CHUNK_INFO: u8 = 0x06;
const OP_CONNECTION: u8 = 0x07;

impl<R: Read + Seek> Bag<R> {
    /// Opens a bag: checks the magic and the bag header, then walks every
    /// record, decompressing each chunk, checking each index record
    /// against its chunk's messages, and hands `visit` each message while
    /// its chunk is in memory. A visitor's error stops the walk at that
    /// message's chunk.
    ///
    /// # Errors
    /// The first malformed record, with its offset; an I/O error.
    pub fn open(
        mut src: R,
        visit: &mut dyn FnMut(Visit<'_>) -> Result<(), FormatError>,
    ) -> Result<Self> {
        let len = src
            .seek(SeekFrom::End(0))
            .map_err(|source| ReadError::Io { offset: 0, source })?;
        let mut magic = [0u8; 13];
        if len < 13 {
            return Err(FormatError::new(
                0,
                format!("not a ROS bag: {len} bytes, shorter than the 13-byte `#ROSBAG V2.0` line"),
            )
            .into());
        }
        read_at(&mut src, 0, &mut magic)?;
        if &magic != MAGIC {
            let shown = String::from_utf8_lossy(&magic).escape_debug().to_string();
            let what = if magic.starts_with(b"#ROSBAG V") {
                "a ROS bag of another version (only 2.0 is read)"
            } else {
                "not a ROS bag 2.0 file"
            };
            return Err(FormatError::new(0, format!("{what}: it starts with \"{shown}\"")).into());
        }
        let mut bag = Bag {
            src,
            len,
            connections: BTreeMap::new(),
            chunks: Vec::new(),
            messages: Vec::new(),
            cached: None,
        };
        let header = bag.read_record(13)?;
        if header.op()? != OP_BAG_HEADER {
            return Err(FormatError::new(13, "the first record is not the bag header").into());
        }
        let index_pos = header.u64("index_pos")?;
        let conn_count = header.u32("conn_count")?;
        let chunk_count = header.u32("chunk_count")?;
        if index_pos == 0 {
            return Err(FormatError::new(
                13,
                "the bag is unindexed (index_pos = 0): its recording was not closed",
            )
            .into());
        }
        if index_pos > len {
            return Err(FormatError::new(
                13,
                format!(
                    "truncated: the index is at byte {index_pos}, beyond the file's end ({len} bytes)"
                ),
            )
            .into());
        }
        check_len(&header, MAX_RECORD_BYTES, "bag header padding")?;
        let mut at = header.end();
        // The messages of the last chunk not yet matched by index records:
        // record offset in the chunk → (connection, time).
        let mut unindexed: HashMap<u32, (u32, RosTime)> = HashMap::new();
        let mut chunk_infos = 0u32;
        while at < len {
            let record = bag.read_record(at)?;
            match record.op()? {
                OP_CHUNK => {
                    ensure_indexed(&unindexed, bag.chunks.last())?;
                    unindexed.clear();
                    bag.chunk(&record, &mut unindexed, visit)?;
                }
                OP_INDEX => bag.index(&record, &mut unindexed)?,
                OP_CONNECTION => {
                    if record.offset < index_pos {
                        return Err(FormatError::new(
                            record.offset,
                            "a connection record outside a chunk before the index",
                        )
                        .into());
                    }
                    check_len(&record, MAX_RECORD_BYTES, "connection record")?;
                    let data = bag.read_data(&record)?;
                    let c = connection(&record, &data)?;
                    match bag.connections.get(&c.id) {
                        Some(seen) if seen.topic == c.topic && seen.datatype == c.datatype => {}
                        Some(seen) => {
                            return Err(FormatError::new(
                                record.offset,
                                format!(
                                    "connection {} is {} ({}) here but {} ({}) in its chunk",
                                    c.id, c.topic, c.datatype, seen.topic, seen.datatype
                                ),
                            )
                            .into());
                        }
                        None => {
                            return Err(FormatError::new(
                                record.offset,
                                format!(
                                    "the index lists connection {} ({}) that no chunk has",
                                    c.id, c.topic
                                ),
                            )
                            .into());
                        }
                    }
                }
                OP_CHUNK_INFO => {
                    bag.chunk_info(&record)?;
                    chunk_infos += 1;
                }
                OP_MESSAGE => {
                    return Err(FormatError::new(
                        record.offset,
                        "a message record outside a chunk",
                    )
                    .into());
                }
                OP_BAG_HEADER => {
                    return Err(FormatError::new(record.offset, "a second bag header").into());
                }
                op => {
                    return Err(FormatError::new(
                        record.offset,
                        format!("unknown record op 0x{op:02x}"),
                    )
                    .into());
                }
            }
            at = record.end();
        }
        ensure_indexed(&unindexed, bag.chunks.last())?;
        if bag.chunks.len() != chunk_count as usize || chunk_infos != chunk_count {
            return Err(FormatError::new(
                13,
                format!(
                    "the bag header counts {chunk_count} chunks; the file has {} chunks and {chunk_infos} chunk infos",
                    bag.chunks.len()
                ),
            )
            .into());
        }
        if bag.connections.len() != conn_count as usize {
            return Err(FormatError::new(
                13,
                format!(
                    "the bag header counts {conn_count} connections; the chunks have {}",
                    bag.connections.len()
                ),
            )
            .into());
        }
        Ok(bag)
    }

    /// The data of message `index` (in file order).
    ///
    /// # Errors
    /// An index out of range, I/O, or a chunk that no longer decompresses.
    pub fn message_data(&mut self, index: usize) -> Result<&[u8]> {
        let m = *self.messages.get(index).ok_or_else(|| {
            FormatError::new(
                0,
                format!("no message {index} ({} in the bag)", self.messages.len()),
            )
        })?;
        let cached = matches!(&self.cached, Some((c, _)) if *c == m.chunk);
        if !cached {
            let chunk = self.chunks[m.chunk as usize].clone();
            let bytes = self.decompress(&chunk)?;
            self.cached = Some((m.chunk, bytes));
        }
        let bytes = self.cached.as_ref().map_or(&[][..], |(_, b)| b.as_slice());
        let start = m.data as usize;
        bytes.get(start..start + m.len as usize).ok_or_else(|| {
            FormatError::new(
                self.chunks[m.chunk as usize].offset,
                "the chunk changed since the bag was opened",
            )
            .into()
        })
    }

    fn read_record(&mut self, offset: u64) -> Result<Record> {
        let left = self.len - offset;
        if left < 4 {
            return Err(FormatError::new(
                offset,
                format!("truncated: a record's header length needs 4 bytes, {left} left"),
            )
            .into());
        }
        let header_len = self.read_u32(offset)?;
        if header_len > MAX_HEADER_BYTES {
            return Err(FormatError::new(
                offset,
                format!("a record header of {header_len} bytes (at most {MAX_HEADER_BYTES})"),
            )
            .into());
        }
        if u64::from(header_len) + 8 > left {
            return Err(FormatError::new(
                offset,
                format!(
                    "truncated: a record of at least {} bytes, {left} left",
                    u64::from(header_len) + 8
                ),
            )
            .into());
        }
        let mut header = vec![0u8; header_len as usize];
        read_at(&mut self.src, offset + 4, &mut header)?;
        let fields = parse_fields(&header, offset + 4)?;
        let data_len_at = offset + 4 + u64::from(header_len);
        let data_len = self.read_u32(data_len_at)?;
        let data_offset = data_len_at + 4;
        if data_offset + u64::from(data_len) > self.len {
            return Err(FormatError::new(
                offset,
                format!(
                    "truncated: the record's data of {data_len} bytes runs past the file's end ({} bytes left)",
                    self.len - data_offset
                ),
            )
            .into());
        }
        Ok(Record {
            offset,
            fields,
            data_offset,
            data_len,
        })
    }

    fn read_u32(&mut self, offset: u64) -> Result<u32> {
        let mut b = [0u8; 4];
        read_at(&mut self.src, offset, &mut b)?;
        Ok(u32::from_le_bytes(b))
    }

    fn read_data(&mut self, record: &Record) -> Result<Vec<u8>> {
        let mut data = vec![0u8; record.data_len as usize];
        read_at(&mut self.src, record.data_offset, &mut data)?;
        Ok(data)
    }

    fn decompress(&mut self, chunk: &Chunk) -> Result<Vec<u8>> {
        let mut raw = vec![0u8; chunk.data_len as usize];
        read_at(&mut self.src, chunk.data_offset, &mut raw)?;
        let size = chunk.size as usize;
        let bad = |what: String| FormatError::new(chunk.offset, what);
        let out = match chunk.compression {
            Compression::None => raw,
            Compression::Lz4 => inflate(lz4_flex::frame::FrameDecoder::new(raw.as_slice()), size)
                .map_err(|e| bad(format!("a corrupted lz4 chunk: {e}")))?,
            Compression::Bz2 => inflate(bzip2::read::BzDecoder::new(raw.as_slice()), size)
                .map_err(|e| bad(format!("a corrupted bz2 chunk: {e}")))?,
        };
        if out.len() != size {
            return Err(bad(format!(
                "a chunk that should hold {size} bytes holds {}",
                out.len()
            ))
            .into());
        }
        Ok(out)
    }

    fn chunk(
        &mut self,
        record: &Record,
        unindexed: &mut HashMap<u32, (u32, RosTime)>,
        visit: &mut dyn FnMut(Visit<'_>) -> Result<(), FormatError>,
    ) -> Result<()> {
        check_len(record, MAX_CHUNK_BYTES, "chunk")?;
        let compression = match record.string("compression")?.as_str() {
            "none" => Compression::None,
            "lz4" => Compression::Lz4,
            "bz2" => Compression::Bz2,
            other => {
                return Err(FormatError::new(
                    record.offset,
                    format!("a chunk compressed with {other:?} (none, lz4 and bz2 are read)"),
                )
                .into());
            }
        };
        let size = record.u32("size")?;
        if size > MAX_CHUNK_BYTES {
            return Err(FormatError::new(
                record.offset,
                format!("a chunk of {size} bytes uncompressed (at most {MAX_CHUNK_BYTES})"),
            )
            .into());
        }
        if compression == Compression::None && size != record.data_len {
            return Err(FormatError::new(
                record.offset,
                format!(
                    "an uncompressed chunk of {} bytes says it holds {size}",
                    record.data_len
                ),
            )
            .into());
        }
        let chunk = Chunk {
            offset: record.offset,
            data_offset: record.data_offset,
            data_len: record.data_len,
            compression,
            size,
        };
        let bytes = self.decompress(&chunk)?;
        // Offsets inside an uncompressed chunk are file offsets; inside a
        // compressed one, errors name the chunk record.
        let base = if compression == Compression::None {
            chunk.data_offset
        } else {
            0
        };
        let locate = |e: FormatError| {
            if compression == Compression::None {
                e
            } else {
                FormatError::new(
                    chunk.offset,
                    format!(
                        "in the {compression:?} chunk, at uncompressed offset {}: {}",
                        e.offset, e.message
                    ),
                )
            }
        };
        let chunk_index = self.chunks.len() as u32;
        self.chunks.push(chunk.clone());
        let mut at = 0usize;
        while at < bytes.len() {
            let (inner, end) = record_in(&bytes, at, base).map_err(locate)?;
            let data_start = (inner.data_offset - base) as usize;
            let data = &bytes[data_start..end];
            match inner.op().map_err(locate)? {
                OP_CONNECTION => {
                    let c = connection(&inner, data).map_err(locate)?;
                    if let Some(seen) = self.connections.get(&c.id) {
                        if seen.topic != c.topic || seen.datatype != c.datatype {
                            return Err(locate(FormatError::new(
                                inner.offset,
                                format!("connection {} is redefined as {}", c.id, c.topic),
                            ))
                            .into());
                        }
                    } else {
                        if self.connections.len() >= MAX_CONNECTIONS {
                            return Err(locate(FormatError::new(
                                inner.offset,
                                format!("more than {MAX_CONNECTIONS} connections"),
                            ))
                            .into());
                        }
                        self.connections.insert(c.id, c);
                    }
                }
                OP_MESSAGE => {
                    let conn = inner.u32("conn").map_err(locate)?;
                    let time = inner.time("time").map_err(locate)?;
                    let Some(connection) = self.connections.get(&conn) else {
                        return Err(locate(FormatError::new(
                            inner.offset,
                            format!("a message on connection {conn}, defined nowhere before it"),
                        ))
                        .into());
                    };
                    if self.messages.len() >= MAX_MESSAGES {
                        return Err(locate(FormatError::new(
                            inner.offset,
                            format!("more than {MAX_MESSAGES} messages"),
                        ))
                        .into());
                    }
                    let message = MessageRef {
                        conn,
                        time,
                        chunk: chunk_index,
                        record: at as u32,
                        data: data_start as u32,
                        len: inner.data_len,
                    };
                    unindexed.insert(at as u32, (conn, time));
                    let index = self.messages.len();
                    self.messages.push(message);
                    visit(Visit {
                        connection,
                        index,
                        message,
                        data,
                        chunk: &chunk,
                    })
                    .map_err(locate)?;
                }
                op => {
                    return Err(locate(FormatError::new(
                        inner.offset,
                        format!("a record of op 0x{op:02x} inside a chunk"),
                    ))
                    .into());
                }
            }
            at = end;
        }
        self.cached = Some((chunk_index, bytes));
        Ok(())
    }

    /// An index data record: each entry must name a message of its
    /// connection, at its time, in the chunk just read.
    fn index(
        &mut self,
        record: &Record,
        unindexed: &mut HashMap<u32, (u32, RosTime)>,
    ) -> Result<()> {
        let ver = record.u32("ver")?;
        if ver != 1 {
            return Err(FormatError::new(
                record.offset,
                format!("index data version {ver} (only 1 is read)"),
            )
            .into());
        }
        let conn = record.u32("conn")?;
        let count = record.u32("count")?;
        if u64::from(count) * 12 != u64::from(record.data_len) {
            return Err(FormatError::new(
                record.offset,
                format!(
                    "an index of {count} entries needs {} bytes, has {}",
                    u64::from(count) * 12,
                    record.data_len
                ),
            )
            .into());
        }
        if self.chunks.is_empty() {
            return Err(FormatError::new(record.offset, "an index record before any chunk").into());
        }
        check_len(record, MAX_RECORD_BYTES, "index record")?;
        let data = self.read_data(record)?;
        for (i, entry) in data.chunks_exact(12).enumerate() {
            let mut t = [0u8; 8];
            t.copy_from_slice(&entry[..8]);
            let time = RosTime::from_le_bytes(t);
            let offset = u32::from_le_bytes([entry[8], entry[9], entry[10], entry[11]]);
            match unindexed.remove(&offset) {
                Some((c, t)) if c == conn && t == time => {}
                _ => {
                    return Err(FormatError::new(
                        record.data_offset + i as u64 * 12,
                        format!(
                            "index entry {i} of connection {conn} names no message of it at offset {offset} (time {}.{:09}) of the chunk before",
                            time.sec, time.nsec
                        ),
                    )
                    .into());
                }
            }
        }
        Ok(())
    }

    fn chunk_info(&mut self, record: &Record) -> Result<()> {
        let ver = record.u32("ver")?;
        if ver != 1 {
            return Err(FormatError::new(
                record.offset,
                format!("chunk info version {ver} (only 1 is read)"),
            )
            .into());
        }
        let pos = record.u64("chunk_pos")?;
        if !self.chunks.iter().any(|c| c.offset == pos) {
            return Err(FormatError::new(
                record.offset,
                format!("a chunk info for a chunk at byte {pos}, where there is none"),
            )
            .into());
        }
        Ok(())
    }
}

fn ensure_indexed(
    unindexed: &HashMap<u32, (u32, RosTime)>,
    chunk: Option<&Chunk>,
) -> Result<(), FormatError> {
    match (chunk, unindexed.len()) {
        (_, 0) | (None, _) => Ok(()),
        (Some(c), n) => Err(FormatError::new(
            c.offset,
            format!("{n} messages of this chunk are in no index record"),
        )),
    }
}

fn check_len(record: &Record, max: u32, what: &str) -> Result<(), FormatError> {
    if record.data_len > max {
        return Err(FormatError::new(
            record.offset,
            format!("a {what} of {} bytes (at most {max})", record.data_len),
        ));
    }
    Ok(())
}

fn read_at<R: Read + Seek>(src: &mut R, offset: u64, buf: &mut [u8]) -> Result<()> {
    src.seek(SeekFrom::Start(offset))
        .and_then(|_| src.read_exact(buf))
        .map_err(|source| ReadError::Io { offset, source })
}

/// Decompresses at most `size + 1` bytes, so a stream that inflates
/// beyond its declared size is caught without holding more.
fn inflate(reader: impl Read, size: usize) -> std::io::Result<Vec<u8>> {
    let mut out = Vec::with_capacity(size);
    reader.take(size as u64 + 1).read_to_end(&mut out)?;
    Ok(out)
}
