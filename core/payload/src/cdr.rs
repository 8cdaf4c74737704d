//! A minimal encoder for ROS 2 messages in CDR (the `cdr` MCAP message encoding), a decoder for
//! the camera frames (the LeRobot export reads them back), and the `ros2msg` schema texts of the
//! messages the recorder writes.
//!
//! Encoding: a 4-byte encapsulation header `00 01 00 00` (plain CDR, little-endian), then the
//! fields in order, each primitive aligned to its size (4 or 8 bytes) relative to the first byte
//! *after* the header. A string is a `u32` length that counts a trailing NUL, its bytes and the
//! NUL; a sequence is a `u32` element count followed by the elements.
//!
//! The message structs also derive serde's `Serialize` / `Deserialize` in the field order and
//! shapes of their ROS 2 definitions (fixed arrays as tuples, `uint8[]` as bytes), so a CDR
//! serde codec (RustDDS's, in the ROS 2 robot plugin) puts the same bytes on the wire as
//! these encoders; the plugin's tests check the two agree.

/// `builtin_interfaces/Time`: seconds and nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Time {
    /// Seconds (ROS 2 uses a signed 32-bit count).
    pub sec: i32,
    /// Nanoseconds, `0..1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the epoch (saturating at `i32::MAX` seconds).
    pub fn from_nanos(ns: u64) -> Self {
        let sec = i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX);
        Time { sec, nanosec: (ns % 1_000_000_000) as u32 }
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// Coordinate frame.
    pub frame_id: String,
}

/// `sensor_msgs/JointState`.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities.
    pub velocity: Vec<f64>,
    /// Efforts.
    pub effort: Vec<f64>,
}

/// `geometry_msgs/PoseStamped` (position x, y, z; orientation quaternion x, y, z, w).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Position.
    pub position: [f64; 3],
    /// Orientation quaternion (x, y, z, w).
    pub orientation: [f64; 4],
}

/// `sensor_msgs/Image`: an uncompressed camera frame. `clone_from` reuses the buffers (a policy
/// keeps each camera's latest frame that way, at the camera's rate).
#[derive(Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Image {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `mono8`, …).
    pub encoding: String,
    /// Whether multi-byte pixels are big-endian.
    pub is_bigendian: bool,
    /// Bytes per row.
    pub step: u32,
    /// Pixels, `step * height` bytes.
    #[serde(with = "bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/CompressedImage`: a compressed camera frame (`clone_from` reuses the buffers).
#[derive(Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CompressedImage {
    /// Header.
    pub header: Header,
    /// `jpeg` or `png` (ROS 2 convention).
    pub format: String,
    /// The compressed bytes.
    #[serde(with = "bytes")]
    pub data: Vec<u8>,
}

impl Clone for Image {
    fn clone(&self) -> Self {
        let mut out = Self::default();
        out.clone_from(self);
        out
    }

    fn clone_from(&mut self, source: &Self) {
        // Every field by name: a field added to the struct must be added here.
        let Image { header, height, width, encoding, is_bigendian, step, data } = source;
        self.header.stamp = header.stamp;
        self.header.frame_id.clone_from(&header.frame_id);
        (self.height, self.width, self.is_bigendian, self.step) = (*height, *width, *is_bigendian, *step);
        self.encoding.clone_from(encoding);
        self.data.clone_from(data);
    }
}

impl Clone for CompressedImage {
    fn clone(&self) -> Self {
        let mut out = Self::default();
        out.clone_from(self);
        out
    }

    fn clone_from(&mut self, source: &Self) {
        let CompressedImage { header, format, data } = source;
        self.header.stamp = header.stamp;
        self.header.frame_id.clone_from(&header.frame_id);
        self.format.clone_from(format);
        self.data.clone_from(data);
    }
}

/// `uint8[]` through serde as one byte string (length + bytes in CDR) rather than a sequence of
/// single `u8` elements: same wire bytes, one copy instead of a call per pixel.
mod bytes {
    use serde::de::{Deserializer, SeqAccess, Visitor};
    use serde::ser::Serializer;

    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(v)
    }

    struct BytesVisitor;

    impl<'de> Visitor<'de> for BytesVisitor {
        type Value = Vec<u8>;

        fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
            f.write_str("a byte sequence")
        }

        fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Vec<u8>, E> {
            Ok(v.to_vec())
        }

        fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
            Ok(v)
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
            let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
            while let Some(b) = seq.next_element()? {
                out.push(b);
            }
            Ok(out)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        d.deserialize_byte_buf(BytesVisitor)
    }
}

/// The schema name and `ros2msg` text of `sensor_msgs/msg/Image`.
pub const IMAGE_SCHEMA: (&str, &str) = (
    "sensor_msgs/msg/Image",
    concat!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n\
         uint8[] data\n",
        "================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    ),
);

/// The schema name and `ros2msg` text of `sensor_msgs/msg/CompressedImage`.
pub const COMPRESSED_IMAGE_SCHEMA: (&str, &str) = (
    "sensor_msgs/msg/CompressedImage",
    concat!(
        "std_msgs/Header header\nstring format\nuint8[] data\n",
        "================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    ),
);

/// The schema name and `ros2msg` text of `sensor_msgs/msg/JointState`.
pub const JOINT_STATE_SCHEMA: (&str, &str) = (
    "sensor_msgs/msg/JointState",
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\
================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
);

/// The schema name and `ros2msg` text of `geometry_msgs/msg/PoseStamped`.
pub const POSE_STAMPED_SCHEMA: (&str, &str) = (
    "geometry_msgs/msg/PoseStamped",
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n\
================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n\
================================================================================\n\
MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
================================================================================\n\
MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
================================================================================\n\
MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
);

/// Little-endian CDR writer (appends to a reusable buffer).
#[derive(Debug, Default)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

/// The encapsulation header of plain little-endian CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

impl CdrWriter {
    /// Clears `buf` and starts a message in it.
    pub fn new(mut buf: Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&CDR_LE_HEADER);
        CdrWriter { buf }
    }

    /// The encoded message.
    pub fn into_inner(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - CDR_LE_HEADER.len();
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `uint8` (also `bool`).
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// A `uint8[]`.
    pub fn bytes(&mut self, v: &[u8]) {
        self.len(v.len());
        self.buf.extend_from_slice(v);
    }

    /// A sequence length (saturates at `u32::MAX`; ROS 2 sequences are bounded by it).
    fn len(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }

    /// A `string` (length with the NUL, bytes, NUL).
    pub fn string(&mut self, s: &str) {
        self.len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A `string[]`.
    pub fn strings(&mut self, v: &[String]) {
        self.len(v.len());
        for s in v {
            self.string(s);
        }
    }

    /// A `float64[]`.
    pub fn f64s(&mut self, v: &[f64]) {
        self.len(v.len());
        if !v.is_empty() {
            self.align(8);
        }
        for &x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }

    /// A `std_msgs/Header`.
    pub fn header(&mut self, h: &Header) {
        self.i32(h.stamp.sec);
        self.u32(h.stamp.nanosec);
        self.string(&h.frame_id);
    }
}

/// Why a CDR message could not be decoded: the field, and what is wrong with it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CdrError {
    /// The field being read (`height`, `data`, …; `encapsulation` for the header).
    pub field: &'static str,
    /// What is wrong.
    pub problem: String,
}

impl core::fmt::Display for CdrError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}", self.field, self.problem)
    }
}

impl std::error::Error for CdrError {}

/// Little-endian CDR reader over one message, the [`CdrWriter`]'s inverse. Every length is
/// checked against the bytes that are really there before anything is copied, so any bytes
/// give a value or a [`CdrError`], never a panic or a large allocation.
#[derive(Debug)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    /// Starts reading `msg`, which must begin with the plain little-endian encapsulation header.
    pub fn new(msg: &'a [u8]) -> Result<Self, CdrError> {
        match msg {
            [0x00, 0x01, _, _, body @ ..] => Ok(Self { body, pos: 0 }),
            _ => Err(CdrError {
                field: "encapsulation",
                problem: format!("{:02x?} is not plain little-endian CDR (00 01 ..)", &msg[..msg.len().min(4)]),
            }),
        }
    }

    fn take(&mut self, field: &'static str, n: usize, align: usize) -> Result<&'a [u8], CdrError> {
        let start = self.pos.next_multiple_of(align);
        match start.checked_add(n).filter(|&end| end <= self.body.len()) {
            Some(end) => {
                self.pos = end;
                Ok(&self.body[start..end])
            }
            None => Err(CdrError {
                field,
                problem: format!("needs {n} bytes at offset {start}, the message has {}", self.body.len()),
            }),
        }
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        let b = self.take(field, 4, 4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// An `int32`.
    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        let b = self.take(field, 4, 4)?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A `uint8` (also `bool`).
    pub fn u8(&mut self, field: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(field, 1, 1)?[0])
    }

    /// A `uint8[]`.
    pub fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], CdrError> {
        let n = self.u32(field)? as usize;
        self.take(field, n, 1)
    }

    /// A `string` (its length counts the trailing NUL).
    pub fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let b = self.bytes(field)?;
        let Some((0, text)) = b.split_last() else {
            return Err(CdrError { field, problem: "a string must end with its NUL".into() });
        };
        String::from_utf8(text.to_vec()).map_err(|e| CdrError { field, problem: format!("not UTF-8: {e}") })
    }

    /// A `std_msgs/Header`.
    pub fn header(&mut self) -> Result<Header, CdrError> {
        let sec = self.i32("header.stamp.sec")?;
        let nanosec = self.u32("header.stamp.nanosec")?;
        Ok(Header { stamp: Time { sec, nanosec }, frame_id: self.string("header.frame_id")? })
    }
}

impl JointState {
    /// The CDR encoding, written into `buf` (cleared first).
    pub fn encode(&self, buf: Vec<u8>) -> Vec<u8> {
        let mut w = CdrWriter::new(buf);
        w.header(&self.header);
        w.strings(&self.name);
        w.f64s(&self.position);
        w.f64s(&self.velocity);
        w.f64s(&self.effort);
        w.into_inner()
    }
}

impl Image {
    /// The CDR encoding, written into `buf` (cleared first).
    pub fn encode(&self, buf: Vec<u8>) -> Vec<u8> {
        let mut w = CdrWriter::new(buf);
        w.header(&self.header);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(u8::from(self.is_bigendian));
        w.u32(self.step);
        w.bytes(&self.data);
        w.into_inner()
    }
}

impl Image {
    /// Decodes the CDR message `msg` (as [`Image::encode`] writes it); the pixel data must be
    /// `step * height` bytes.
    pub fn decode(msg: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(msg)?;
        let header = r.header()?;
        let height = r.u32("height")?;
        let width = r.u32("width")?;
        let encoding = r.string("encoding")?;
        let is_bigendian = r.u8("is_bigendian")? != 0;
        let step = r.u32("step")?;
        let data = r.bytes("data")?.to_vec();
        if u64::from(step) * u64::from(height) != data.len() as u64 {
            return Err(CdrError {
                field: "data",
                problem: format!(
                    "{} bytes, step {step} × height {height} needs {}",
                    data.len(),
                    u64::from(step) * u64::from(height)
                ),
            });
        }
        Ok(Self { header, height, width, encoding, is_bigendian, step, data })
    }
}

impl CompressedImage {
    /// Decodes the CDR message `msg` (as [`CompressedImage::encode`] writes it).
    pub fn decode(msg: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(msg)?;
        let header = r.header()?;
        let format = r.string("format")?;
        let data = r.bytes("data")?.to_vec();
        Ok(Self { header, format, data })
    }
}

impl CompressedImage {
    /// The CDR encoding, written into `buf` (cleared first).
    pub fn encode(&self, buf: Vec<u8>) -> Vec<u8> {
        let mut w = CdrWriter::new(buf);
        w.header(&self.header);
        w.string(&self.format);
        w.bytes(&self.data);
        w.into_inner()
    }
}

impl PoseStamped {
    /// The CDR encoding, written into `buf` (cleared first).
    pub fn encode(&self, buf: Vec<u8>) -> Vec<u8> {
        let mut w = CdrWriter::new(buf);
        w.header(&self.header);
        for &x in self.position.iter().chain(&self.orientation) {
            w.f64(x);
        }
        w.into_inner()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_state_layout() {
        let js = JointState {
            header: Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "ab".into() },
            name: vec!["j".into()],
            position: vec![1.5],
            velocity: vec![],
            effort: vec![-2.0],
        };
        let b = js.encode(Vec::new());
        let mut want = vec![0, 1, 0, 0];
        want.extend_from_slice(&1i32.to_le_bytes()); // sec        @0
        want.extend_from_slice(&2u32.to_le_bytes()); // nanosec    @4
        want.extend_from_slice(&3u32.to_le_bytes()); // "ab\0"     @8
        want.extend_from_slice(b"ab\0");
        want.push(0); // pad to 4                                   @15
        want.extend_from_slice(&1u32.to_le_bytes()); // name count @16
        want.extend_from_slice(&2u32.to_le_bytes()); // "j\0"      @20
        want.extend_from_slice(b"j\0");
        want.extend_from_slice(&[0, 0]); // pad to 4                @26
        want.extend_from_slice(&1u32.to_le_bytes()); // position count @28
        want.extend_from_slice(&1.5f64.to_le_bytes()); // @32 (already 8-aligned)
        want.extend_from_slice(&0u32.to_le_bytes()); // velocity count @40
        want.extend_from_slice(&1u32.to_le_bytes()); // effort count @44
        want.extend_from_slice(&(-2.0f64).to_le_bytes()); // @48
        assert_eq!(b, want);
    }

    #[test]
    fn f64_alignment_is_relative_to_the_payload() {
        let mut w = CdrWriter::new(vec![9; 100]);
        w.u32(7);
        w.f64(1.0);
        let b = w.into_inner();
        // header(4) + u32 @0 + pad 4 + f64 @8
        assert_eq!(b.len(), 4 + 4 + 4 + 8);
        assert_eq!(&b[8..12], &[0, 0, 0, 0]);
    }

    #[test]
    fn an_image_cloned_is_equal_and_clone_from_reuses_its_buffer() {
        let header = Header { stamp: Time { sec: 3, nanosec: 4 }, frame_id: "cam".into() };
        let a = Image {
            header,
            height: 1,
            width: 2,
            encoding: "rgb8".into(),
            is_bigendian: false,
            step: 6,
            data: vec![7; 6],
        };
        let mut b = a.clone();
        assert_eq!(a, b);
        let before = b.data.as_ptr();
        b.clone_from(&Image { data: vec![9; 6], ..a.clone() });
        assert_eq!((b.data.as_ptr(), b.data[0]), (before, 9));
        let c = CompressedImage { header: a.header.clone(), format: "png".into(), data: vec![1, 2] };
        assert_eq!(c.clone(), c);
    }

    #[test]
    fn images_decode_to_what_was_encoded_and_bad_bytes_are_errors() {
        let im = Image {
            header: Header { stamp: Time { sec: 3, nanosec: 4 }, frame_id: "cam".into() },
            height: 2,
            width: 3,
            encoding: "rgb8".into(),
            is_bigendian: false,
            step: 9,
            data: (0..18).collect(),
        };
        let b = im.encode(Vec::new());
        assert_eq!(Image::decode(&b), Ok(im.clone()));
        let c = CompressedImage { header: im.header.clone(), format: "png".into(), data: vec![1, 2, 3] };
        assert_eq!(CompressedImage::decode(&c.encode(Vec::new())), Ok(c));
        // Every truncation is an error naming a field, never a panic.
        for n in 0..b.len() {
            assert!(Image::decode(&b[..n]).is_err(), "{n} bytes decoded");
        }
        assert_eq!(Image::decode(&[0, 0, 0, 0]).unwrap_err().field, "encapsulation");
        // A declared length past the end is refused before anything is copied.
        let mut huge = b.clone();
        let data_len_at = b.len() - 18 - 4;
        huge[data_len_at..data_len_at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(Image::decode(&huge).unwrap_err().field, "data");
        let short = Image { data: vec![0; 17], ..im };
        assert_eq!(Image::decode(&short.encode(Vec::new())).unwrap_err().field, "data");
    }

    #[test]
    fn image_layout() {
        let im = Image {
            header: Header { stamp: Time { sec: 0, nanosec: 0 }, frame_id: String::new() },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: false,
            step: 2,
            data: vec![5, 6],
        };
        let b = im.encode(Vec::new());
        let mut want = vec![0, 1, 0, 0];
        want.extend_from_slice(&[0; 8]); // stamp
        want.extend_from_slice(&1u32.to_le_bytes()); // "" = length 1 (the NUL)
        want.push(0); // NUL @12
        want.extend_from_slice(&[0; 3]); // pad
        want.extend_from_slice(&1u32.to_le_bytes()); // height @16
        want.extend_from_slice(&2u32.to_le_bytes()); // width @20
        want.extend_from_slice(&6u32.to_le_bytes()); // "mono8\0" @24
        want.extend_from_slice(b"mono8\0");
        want.push(0); // is_bigendian @34
        want.push(0); // pad
        want.extend_from_slice(&2u32.to_le_bytes()); // step @36
        want.extend_from_slice(&2u32.to_le_bytes()); // data count @40
        want.extend_from_slice(&[5, 6]);
        assert_eq!(b, want);
    }

    #[test]
    fn pose_stamped_layout() {
        let p = PoseStamped {
            header: Header { stamp: Time { sec: 7, nanosec: 500 }, frame_id: "world".into() },
            position: [0.5, -0.25, 1.0],
            orientation: [0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2],
        };
        let b = p.encode(Vec::new());
        let mut want = vec![0, 1, 0, 0];
        want.extend_from_slice(&7i32.to_le_bytes()); // sec @0
        want.extend_from_slice(&500u32.to_le_bytes()); // nanosec @4
        want.extend_from_slice(&6u32.to_le_bytes()); // "world\0" @8
        want.extend_from_slice(b"world\0"); // @12..18
        want.extend_from_slice(&[0; 6]); // pad to 8 @18
        for x in [0.5f64, -0.25, 1.0, 0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2] {
            want.extend_from_slice(&x.to_le_bytes()); // position @24, orientation @48
        }
        assert_eq!(b, want);
        assert_eq!(b.len(), 4 + 24 + 56);
    }

    #[test]
    fn gripper_command_as_joint_state_layout() {
        // The gripper command convention: one joint, the opening width, a force limit.
        let g = JointState {
            header: Header { stamp: Time { sec: 0, nanosec: 1 }, frame_id: String::new() },
            name: vec!["gripper".into()],
            position: vec![0.04],
            velocity: vec![],
            effort: vec![20.0],
        };
        let b = g.encode(Vec::new());
        let mut want = vec![0, 1, 0, 0];
        want.extend_from_slice(&0i32.to_le_bytes()); // sec @0
        want.extend_from_slice(&1u32.to_le_bytes()); // nanosec @4
        want.extend_from_slice(&1u32.to_le_bytes()); // "" @8
        want.push(0); // NUL @12
        want.extend_from_slice(&[0; 3]); // pad to 4 @13
        want.extend_from_slice(&1u32.to_le_bytes()); // name count @16
        want.extend_from_slice(&8u32.to_le_bytes()); // "gripper\0" @20
        want.extend_from_slice(b"gripper\0"); // @24..32
        want.extend_from_slice(&1u32.to_le_bytes()); // position count @32
        want.extend_from_slice(&[0; 4]); // pad to 8 @36
        want.extend_from_slice(&0.04f64.to_le_bytes()); // @40
        want.extend_from_slice(&0u32.to_le_bytes()); // velocity count @48
        want.extend_from_slice(&1u32.to_le_bytes()); // effort count @52
        want.extend_from_slice(&20.0f64.to_le_bytes()); // @56 (aligned)
        assert_eq!(b, want);
    }

    #[test]
    fn time_from_nanos() {
        assert_eq!(Time::from_nanos(3_000_000_007), Time { sec: 3, nanosec: 7 });
        assert_eq!(Time::from_nanos(u64::MAX).sec, i32::MAX);
    }
}
