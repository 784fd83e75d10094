//! A minimal ROS bag 2.0 writer for tests, laid out as librealsense's
//! recorder lays its files out (static info at 1 ns, then frames), with
//! chunks uncompressed, lz4 or bz2.

use std::io::Write;

use super::bag::{Compression, MAGIC};

fn field(out: &mut Vec<u8>, name: &str, value: &[u8]) {
    out.extend_from_slice(&((name.len() + 1 + value.len()) as u32).to_le_bytes());
    out.extend_from_slice(name.as_bytes());
    out.push(b'=');
    out.extend_from_slice(value);
}

fn record(out: &mut Vec<u8>, fields: &[(&str, &[u8])], data: &[u8]) {
    let mut header = Vec::new();
    for (k, v) in fields {
        field(&mut header, k, v);
    }
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
}

fn time(ns: u64) -> [u8; 8] {
    let mut b = [0u8; 8];
    b[..4].copy_from_slice(&((ns / 1_000_000_000) as u32).to_le_bytes());
    b[4..].copy_from_slice(&((ns % 1_000_000_000) as u32).to_le_bytes());
    b
}

/// ROS 1 serialisation helpers.
pub(crate) struct Ser(pub Vec<u8>);

impl Ser {
    pub fn new() -> Self {
        Ser(Vec::new())
    }
    pub fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
    pub fn u32(mut self, v: u32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f32(mut self, v: f32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f64(mut self, v: f64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn str(mut self, s: &str) -> Self {
        self.0.extend_from_slice(&(s.len() as u32).to_le_bytes());
        self.0.extend_from_slice(s.as_bytes());
        self
    }
    pub fn bytes(mut self, b: &[u8]) -> Self {
        self.0.extend_from_slice(&(b.len() as u32).to_le_bytes());
        self.0.extend_from_slice(b);
        self
    }
    pub fn header(self, seq: u32, stamp_ns: u64) -> Self {
        let t = time(stamp_ns);
        let mut s = self.u32(seq);
        s.0.extend_from_slice(&t);
        s.str("0")
    }
}

/// A bag under construction.
pub(crate) struct TestBag {
    pub compression: Compression,
    /// Messages per chunk.
    pub per_chunk: usize,
    conns: Vec<(String, String)>,
    messages: Vec<(u32, u64, Vec<u8>)>,
}

impl TestBag {
    pub fn new(compression: Compression) -> Self {
        Self {
            compression,
            per_chunk: 4,
            conns: Vec::new(),
            messages: Vec::new(),
        }
    }

    /// Adds a message on `topic` of `datatype` at `time_ns`.
    pub fn message(&mut self, topic: &str, datatype: &str, time_ns: u64, data: Vec<u8>) {
        let conn = match self.conns.iter().position(|(t, _)| t == topic) {
            Some(i) => i,
            None => {
                self.conns.push((topic.to_owned(), datatype.to_owned()));
                self.conns.len() - 1
            }
        } as u32;
        self.messages.push((conn, time_ns, data));
    }

    fn connection(&self, out: &mut Vec<u8>, conn: u32) {
        let (topic, datatype) = &self.conns[conn as usize];
        let mut data = Vec::new();
        field(&mut data, "topic", topic.as_bytes());
        field(&mut data, "type", datatype.as_bytes());
        field(&mut data, "md5sum", b"0123456789abcdef0123456789abcdef");
        field(&mut data, "message_definition", b"# test");
        record(
            out,
            &[
                ("op", &[0x07]),
                ("conn", &conn.to_le_bytes()),
                ("topic", topic.as_bytes()),
            ],
            &data,
        );
    }

    /// The whole file.
    pub fn finish(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        let header_at = out.len();
        let bag_header = |out: &mut Vec<u8>, index_pos: u64, chunks: u32| {
            let mut r = Vec::new();
            record(
                &mut r,
                &[
                    ("op", &[0x03]),
                    ("index_pos", &index_pos.to_le_bytes()),
                    ("conn_count", &(self.conns.len() as u32).to_le_bytes()),
                    ("chunk_count", &chunks.to_le_bytes()),
                ],
                &[],
            );
            // Padded to 4096 bytes with spaces, in its data.
            let pad = 4096 - r.len();
            let mut padded = Vec::new();
            record(
                &mut padded,
                &[
                    ("op", &[0x03]),
                    ("index_pos", &index_pos.to_le_bytes()),
                    ("conn_count", &(self.conns.len() as u32).to_le_bytes()),
                    ("chunk_count", &chunks.to_le_bytes()),
                ],
                &vec![b' '; pad],
            );
            out.extend_from_slice(&padded);
        };
        bag_header(&mut out, 0, 0);
        let mut seen = vec![false; self.conns.len()];
        let mut infos = Vec::new();
        for group in self.messages.chunks(self.per_chunk.max(1)) {
            let mut inner = Vec::new();
            let mut index: Vec<Vec<(u64, u32)>> = vec![Vec::new(); self.conns.len()];
            for (conn, t, data) in group {
                if !seen[*conn as usize] {
                    seen[*conn as usize] = true;
                    self.connection(&mut inner, *conn);
                }
                index[*conn as usize].push((*t, inner.len() as u32));
                record(
                    &mut inner,
                    &[
                        ("op", &[0x02]),
                        ("conn", &conn.to_le_bytes()),
                        ("time", &time(*t)),
                    ],
                    data,
                );
            }
            let (name, packed): (&str, Vec<u8>) = match self.compression {
                Compression::None => ("none", inner.clone()),
                Compression::Lz4 => {
                    let mut e = lz4_flex::frame::FrameEncoder::new(Vec::new());
                    e.write_all(&inner).unwrap();
                    ("lz4", e.finish().unwrap())
                }
                Compression::Bz2 => {
                    let mut e =
                        bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::fast());
                    e.write_all(&inner).unwrap();
                    ("bz2", e.finish().unwrap())
                }
            };
            let chunk_pos = out.len() as u64;
            record(
                &mut out,
                &[
                    ("op", &[0x05]),
                    ("compression", name.as_bytes()),
                    ("size", &(inner.len() as u32).to_le_bytes()),
                ],
                &packed,
            );
            for (conn, entries) in index.iter().enumerate() {
                if entries.is_empty() {
                    continue;
                }
                let mut data = Vec::new();
                for (t, off) in entries {
                    data.extend_from_slice(&time(*t));
                    data.extend_from_slice(&off.to_le_bytes());
                }
                record(
                    &mut out,
                    &[
                        ("op", &[0x04]),
                        ("ver", &1u32.to_le_bytes()),
                        ("conn", &(conn as u32).to_le_bytes()),
                        ("count", &(entries.len() as u32).to_le_bytes()),
                    ],
                    &data,
                );
            }
            let start = group.iter().map(|m| m.1).min().unwrap_or(0);
            let end = group.iter().map(|m| m.1).max().unwrap_or(0);
            infos.push((chunk_pos, start, end, index));
        }
        let index_pos = out.len() as u64;
        for conn in 0..self.conns.len() as u32 {
            self.connection(&mut out, conn);
        }
        for (pos, start, end, index) in &infos {
            let mut data = Vec::new();
            let mut count = 0u32;
            for (conn, entries) in index.iter().enumerate() {
                if !entries.is_empty() {
                    data.extend_from_slice(&(conn as u32).to_le_bytes());
                    data.extend_from_slice(&(entries.len() as u32).to_le_bytes());
                    count += 1;
                }
            }
            record(
                &mut out,
                &[
                    ("op", &[0x06]),
                    ("ver", &1u32.to_le_bytes()),
                    ("chunk_pos", &pos.to_le_bytes()),
                    ("start_time", &time(*start)),
                    ("end_time", &time(*end)),
                    ("count", &count.to_le_bytes()),
                ],
                &data,
            );
        }
        let mut header = Vec::new();
        bag_header(&mut header, index_pos, infos.len() as u32);
        out[header_at..header_at + header.len()].copy_from_slice(&header);
        out
    }
}

/// One depth frame for [`librealsense_bag`].
pub(crate) struct Frame {
    pub number: u32,
    pub stamp_ns: u64,
    pub z16: Vec<u16>,
}

/// What [`librealsense_bag`] writes besides the frames.
pub(crate) struct Layout {
    pub width: u32,
    pub height: u32,
    pub k: [f64; 4],
    pub depth_units: f32,
    pub distortion: &'static str,
    pub with_depth_stream: bool,
    pub with_depth_units: bool,
    pub file_version: Option<u32>,
    pub per_chunk: usize,
}

impl Default for Layout {
    fn default() -> Self {
        Self {
            width: 8,
            height: 6,
            k: [6.5, 3.5, 6.25, 2.5],
            depth_units: 0.00025,
            distortion: "Brown Conrady",
            with_depth_stream: true,
            with_depth_units: true,
            file_version: Some(4),
            per_chunk: 4,
        }
    }
}

/// A recording as librealsense's recorder writes one.
pub(crate) fn librealsense_bag(
    layout: &Layout,
    frames: &[Frame],
    compression: Compression,
) -> Vec<u8> {
    let mut b = TestBag::new(compression);
    b.per_chunk = layout.per_chunk;
    let (w, h) = (layout.width, layout.height);
    if let Some(v) = layout.file_version {
        b.message("/file_version", "std_msgs/UInt32", 1, Ser::new().u32(v).0);
    }
    let d = "/device_0/sensor_0/Depth_0";
    if layout.with_depth_stream {
        b.message(
            &format!("{d}/info"),
            "realsense_msgs/StreamInfo",
            1,
            Ser::new().u32(30).str("mono16").u8(1).0,
        );
        let [fx, ppx, fy, ppy] = layout.k;
        let mut ci = Ser::new()
            .header(0, 0)
            .u32(h)
            .u32(w)
            .str(layout.distortion)
            .u32(5);
        for _ in 0..5 {
            ci = ci.f64(0.0);
        }
        for v in [fx, 0.0, ppx, 0.0, fy, ppy, 0.0, 0.0, 1.0] {
            ci = ci.f64(v);
        }
        for _ in 0..9 + 12 {
            ci = ci.f64(0.0);
        }
        let ci = ci.u32(0).u32(0).u32(0).u32(0).u32(0).u32(0).u8(0);
        b.message(
            &format!("{d}/info/camera_info"),
            "sensor_msgs/CameraInfo",
            1,
            ci.0,
        );
    }
    for (k, v) in [
        ("Name", "Intel RealSense L515"),
        ("Serial Number", "f0000001"),
    ] {
        b.message(
            "/device_0/info",
            "diagnostic_msgs/KeyValue",
            1,
            Ser::new().str(k).str(v).0,
        );
    }
    b.message(
        "/device_0/sensor_0/info",
        "diagnostic_msgs/KeyValue",
        1,
        Ser::new().str("Name").str("L500 Depth Sensor").0,
    );
    if layout.with_depth_units {
        b.message(
            "/device_0/sensor_0/option/Depth_Units/value",
            "std_msgs/Float32",
            1,
            Ser::new().f32(layout.depth_units).0,
        );
    }
    for f in frames {
        let mut pixels = Vec::with_capacity(f.z16.len() * 2);
        for p in &f.z16 {
            pixels.extend_from_slice(&p.to_le_bytes());
        }
        let image = Ser::new()
            .header(f.number, f.stamp_ns)
            .u32(h)
            .u32(w)
            .str("mono16")
            .u8(0)
            .u32(w * 2)
            .bytes(&pixels)
            .f32(0.0);
        let t = f.stamp_ns.saturating_sub(frames[0].stamp_ns) + 5_000;
        b.message(&format!("{d}/image/data"), "sensor_msgs/Image", t, image.0);
        b.message(
            &format!("{d}/image/metadata"),
            "diagnostic_msgs/KeyValue",
            t,
            Ser::new().str("timestamp_domain").str("Hardware Clock").0,
        );
    }
    b.finish()
}
