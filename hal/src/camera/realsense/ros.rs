//! ROS 1 message serialisation, as far as librealsense's recordings use
//! it: little-endian scalars, strings and arrays with a u32 length, each
//! length checked against what is left of the message.

use super::bag::RosTime;

/// A cursor over one message's data; errors give the offset in it.
pub(crate) struct Cursor<'a> {
    data: &'a [u8],
    at: usize,
}

/// A decoding error at an offset of the message.
pub(crate) struct DecodeError {
    pub at: usize,
    pub message: String,
}

pub(crate) type Decoded<T> = Result<T, DecodeError>;

impl<'a> Cursor<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Self { data, at: 0 }
    }

    pub fn position(&self) -> usize {
        self.at
    }

    fn take(&mut self, n: usize, what: &str) -> Decoded<&'a [u8]> {
        let left = self.data.len() - self.at;
        if n > left {
            return Err(DecodeError {
                at: self.at,
                message: format!("{what} needs {n} bytes, the message has {left} left"),
            });
        }
        let s = &self.data[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    pub fn u8(&mut self, what: &str) -> Decoded<u8> {
        Ok(self.take(1, what)?[0])
    }

    pub fn u32(&mut self, what: &str) -> Decoded<u32> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub fn f32(&mut self, what: &str) -> Decoded<f32> {
        Ok(f32::from_bits(self.u32(what)?))
    }

    pub fn f64(&mut self, what: &str) -> Decoded<f64> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }

    pub fn time(&mut self, what: &str) -> Decoded<RosTime> {
        Ok(RosTime {
            sec: self.u32(what)?,
            nsec: self.u32(what)?,
        })
    }

    /// A length-prefixed byte array, borrowed.
    pub fn bytes(&mut self, what: &str) -> Decoded<&'a [u8]> {
        let n = self.u32(what)? as usize;
        self.take(n, what)
    }

    pub fn string(&mut self, what: &str) -> Decoded<String> {
        let at = self.at;
        let b = self.bytes(what)?;
        String::from_utf8(b.to_vec()).map_err(|_| DecodeError {
            at,
            message: format!("{what} is not UTF-8"),
        })
    }

    /// A length-prefixed array of f64.
    pub fn f64s(&mut self, what: &str) -> Decoded<Vec<f64>> {
        let at = self.at;
        let n = self.u32(what)? as usize;
        let left = self.data.len() - self.at;
        if n.saturating_mul(8) > left {
            return Err(DecodeError {
                at,
                message: format!("{what}: {n} values need {} bytes, {left} left", n * 8),
            });
        }
        (0..n).map(|_| self.f64(what)).collect()
    }

    /// A fixed-size array of f64.
    pub fn f64_array<const N: usize>(&mut self, what: &str) -> Decoded<[f64; N]> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(what)?;
        }
        Ok(out)
    }

    /// The message must end here.
    pub fn finish(&self, what: &str) -> Decoded<()> {
        if self.at != self.data.len() {
            return Err(DecodeError {
                at: self.at,
                message: format!(
                    "{what}: {} bytes left over after the message",
                    self.data.len() - self.at
                ),
            });
        }
        Ok(())
    }
}

/// `std_msgs/Header`.
pub(crate) struct Header {
    pub seq: u32,
    pub stamp: RosTime,
}

pub(crate) fn header(c: &mut Cursor<'_>) -> Decoded<Header> {
    let seq = c.u32("header.seq")?;
    let stamp = c.time("header.stamp")?;
    c.bytes("header.frame_id")?;
    Ok(Header { seq, stamp })
}

/// `diagnostic_msgs/KeyValue`.
pub(crate) fn key_value(data: &[u8]) -> Decoded<(String, String)> {
    let mut c = Cursor::new(data);
    let key = c.string("key")?;
    let value = c.string("value")?;
    c.finish("KeyValue")?;
    Ok((key, value))
}

/// `realsense_msgs/StreamInfo`.
pub(crate) struct StreamInfo {
    pub fps: u32,
    pub encoding: String,
}

pub(crate) fn stream_info(data: &[u8]) -> Decoded<StreamInfo> {
    let mut c = Cursor::new(data);
    let fps = c.u32("fps")?;
    let encoding = c.string("encoding")?;
    c.u8("is_recommended")?;
    c.finish("StreamInfo")?;
    Ok(StreamInfo { fps, encoding })
}

/// `sensor_msgs/CameraInfo`, the parts librealsense reads.
pub(crate) struct CameraInfo {
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
}

pub(crate) fn camera_info(data: &[u8]) -> Decoded<CameraInfo> {
    let mut c = Cursor::new(data);
    header(&mut c)?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let distortion_model = c.string("distortion_model")?;
    let d = c.f64s("D")?;
    let k = c.f64_array::<9>("K")?;
    c.f64_array::<9>("R")?;
    c.f64_array::<12>("P")?;
    c.u32("binning_x")?;
    c.u32("binning_y")?;
    for what in ["roi.x_offset", "roi.y_offset", "roi.height", "roi.width"] {
        c.u32(what)?;
    }
    c.u8("roi.do_rectify")?;
    c.finish("CameraInfo")?;
    Ok(CameraInfo {
        height,
        width,
        distortion_model,
        d,
        k,
    })
}

/// `sensor_msgs/Image`, with where its pixel data lies in the message.
pub(crate) struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    /// Offset and length of the pixel bytes in the message.
    pub data_at: usize,
    pub data_len: usize,
    /// librealsense's own `Image` appends the frame's depth units (a
    /// `float32` after `data`; 0 when the frame had none).
    pub depth_units: Option<f32>,
}

pub(crate) fn image(data: &[u8]) -> Decoded<Image> {
    let mut c = Cursor::new(data);
    let header = header(&mut c)?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let encoding = c.string("encoding")?;
    let is_bigendian = c.u8("is_bigendian")?;
    let step = c.u32("step")?;
    let pixels = c.bytes("data")?;
    let data_len = pixels.len();
    let data_at = c.position() - data_len;
    let depth_units = if c.position() == data.len() {
        None
    } else {
        Some(c.f32("depth_units")?)
    };
    c.finish("Image")?;
    Ok(Image {
        header,
        height,
        width,
        encoding,
        is_bigendian,
        step,
        data_at,
        data_len,
        depth_units,
    })
}

/// `std_msgs/Float32`.
pub(crate) fn float32(data: &[u8]) -> Decoded<f32> {
    let mut c = Cursor::new(data);
    let v = c.f32("data")?;
    c.finish("Float32")?;
    Ok(v)
}

/// `std_msgs/UInt32`.
pub(crate) fn uint32(data: &[u8]) -> Decoded<u32> {
    let mut c = Cursor::new(data);
    let v = c.u32("data")?;
    c.finish("UInt32")?;
    Ok(v)
}
