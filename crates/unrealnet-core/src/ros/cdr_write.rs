//! A small writer for OMG CDR (XCDR1, "classic" CDR), the counterpart of
//! [`cdr`](super::cdr): what it writes, [`CdrReader`](super::cdr::CdrReader)
//! reads back.
//!
//! A payload starts with the 4-byte encapsulation header `00 01 00 00` (CDR
//! little-endian, no options), as rmw_zenoh and zenoh-bridge-ros2dds send it.
//! The body follows; every primitive is aligned to its own size (at most 8)
//! relative to the start of the body, padding bytes are zero. Strings are a
//! `u32` length counting the terminating NUL, the UTF-8 bytes, then the NUL
//! (an empty string is `01 00 00 00 00`); sequences are a `u32` element count
//! followed by the elements; fixed arrays have no count.
//!
//! Primitive writes cannot fail. Writes whose input can be out of range for
//! CDR (a count over `u32::MAX`, a string with a NUL inside, a stamp past
//! `i32::MAX` seconds) return an [`Error::InvalidArgument`] whose field is
//! `<ROS type>.<field>`. The writer only allocates for what it is given.

use super::cdr::HEADER_LEN;
use crate::error::{Error, Result};

/// The encapsulation header written first: representation `00 01` (CDR
/// little-endian), options `00 00`.
pub const ENCAPSULATION_LE: [u8; HEADER_LEN] = [0x00, 0x01, 0x00, 0x00];

/// A growing CDR little-endian payload.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    /// The payload so far, header included.
    buf: Vec<u8>,
    /// The ROS message type, e.g. `nav_msgs/msg/OccupancyGrid`, for errors.
    msg_type: &'static str,
}

impl CdrWriter {
    /// A payload holding only the encapsulation header. `msg_type` is the ROS
    /// type being written; errors name it.
    pub fn new(msg_type: &'static str) -> Self {
        Self::with_capacity(msg_type, 0)
    }

    /// As [`CdrWriter::new`], reserving room for `body_bytes` of body.
    pub fn with_capacity(msg_type: &'static str, body_bytes: usize) -> Self {
        let mut buf = Vec::with_capacity(HEADER_LEN.saturating_add(body_bytes));
        buf.extend_from_slice(&ENCAPSULATION_LE);
        Self { buf, msg_type }
    }

    /// The ROS message type this writer was made for.
    pub fn msg_type(&self) -> &'static str {
        self.msg_type
    }

    /// Bytes written so far, encapsulation header included (the position the
    /// reader would be at).
    pub fn position(&self) -> usize {
        self.buf.len()
    }

    /// An [`Error::InvalidArgument`] about `field` of this message.
    pub fn error(&self, field: &str, reason: impl Into<String>) -> Error {
        Error::invalid(format!("{}.{field}", self.msg_type), reason)
    }

    /// Pads with zeros to the next multiple of `n` bytes from the start of
    /// the body.
    fn align(&mut self, n: usize) {
        let body = self.buf.len() - HEADER_LEN;
        let pad = (n - body % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// Writes an aligned primitive of `N` bytes.
    fn prim<const N: usize>(&mut self, bytes: [u8; N]) {
        self.align(N);
        self.buf.extend_from_slice(&bytes);
    }

    /// Writes a `uint8` (also `byte`, `char`).
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// Writes an `int8`.
    pub fn i8(&mut self, v: i8) {
        self.buf.push(v as u8);
    }

    /// Writes a `bool` as one byte, 0 or 1.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// Writes a `uint16`.
    pub fn u16(&mut self, v: u16) {
        self.prim(v.to_le_bytes());
    }

    /// Writes a `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.prim(v.to_le_bytes());
    }

    /// Writes an `int32`.
    pub fn i32(&mut self, v: i32) {
        self.prim(v.to_le_bytes());
    }

    /// Writes a `uint64`.
    pub fn u64(&mut self, v: u64) {
        self.prim(v.to_le_bytes());
    }

    /// Writes an `int64`.
    pub fn i64(&mut self, v: i64) {
        self.prim(v.to_le_bytes());
    }

    /// Writes a `float32`.
    pub fn f32(&mut self, v: f32) {
        self.prim(v.to_le_bytes());
    }

    /// Writes a `float64`.
    pub fn f64(&mut self, v: f64) {
        self.prim(v.to_le_bytes());
    }

    /// Writes a fixed array `float64[N]` (no length prefix).
    pub fn f64_array(&mut self, values: &[f64]) {
        for &v in values {
            self.f64(v);
        }
    }

    /// Writes a `string`: `u32` length including the NUL, the UTF-8 bytes,
    /// the NUL. A string with a NUL inside is refused (C and C++ readers
    /// would cut it there), as is one of `u32::MAX` bytes or more.
    pub fn string(&mut self, field: &str, s: &str) -> Result<()> {
        if let Some(at) = s.bytes().position(|b| b == 0) {
            return Err(self.error(
                field,
                format!("a string without NUL bytes, got a NUL at byte {at}"),
            ));
        }
        let Some(len) = u32::try_from(s.len()).ok().and_then(|n| n.checked_add(1)) else {
            return Err(self.error(
                field,
                format!("a string shorter than {} bytes, got {}", u32::MAX, s.len()),
            ));
        };
        self.u32(len);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        Ok(())
    }

    /// Writes the `u32` element count of a sequence; the caller writes the
    /// elements. A count over `u32::MAX` is refused.
    pub fn seq_len(&mut self, field: &str, n: usize) -> Result<()> {
        let n = u32::try_from(n)
            .map_err(|_| self.error(field, format!("at most {} elements, got {n}", u32::MAX)))?;
        self.u32(n);
        Ok(())
    }

    /// Writes a `sequence<uint8>` (`uint8[]`, `byte[]`).
    pub fn bytes(&mut self, field: &str, data: &[u8]) -> Result<()> {
        self.seq_len(field, data.len())?;
        self.buf.extend_from_slice(data);
        Ok(())
    }

    /// Writes a `sequence<int8>` (`int8[]`).
    pub fn i8_seq(&mut self, field: &str, data: &[i8]) -> Result<()> {
        self.seq_len(field, data.len())?;
        self.buf.extend(data.iter().map(|&v| v as u8));
        Ok(())
    }

    /// Writes a `sequence<float32>` (`float32[]`). NaN keeps its bits.
    pub fn f32_seq(&mut self, field: &str, data: &[f32]) -> Result<()> {
        self.seq_len(field, data.len())?;
        self.align(4);
        self.buf.reserve(data.len().saturating_mul(4));
        for &v in data {
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        Ok(())
    }

    /// Writes a `builtin_interfaces/msg/Time` from nanoseconds since the
    /// epoch: `sec` (int32) and `nanosec` (uint32, below 10⁹). A stamp of
    /// `2^31` seconds or more (after 2038-01-19) does not fit and is refused.
    pub fn time(&mut self, field: &str, stamp_ns: u64) -> Result<()> {
        let sec = stamp_ns / 1_000_000_000;
        let nanosec = (stamp_ns % 1_000_000_000) as u32;
        let sec = i32::try_from(sec).map_err(|_| {
            self.error(
                field,
                format!("a stamp below 2^31 s after the epoch (int32 seconds), got {stamp_ns} ns"),
            )
        })?;
        self.i32(sec);
        self.u32(nanosec);
        Ok(())
    }

    /// Writes a `std_msgs/msg/Header`: `stamp` (see [`CdrWriter::time`]) and
    /// `frame_id`.
    pub fn header(&mut self, stamp_ns: u64, frame_id: &str) -> Result<()> {
        self.time("header.stamp", stamp_ns)?;
        self.string("header.frame_id", frame_id)
    }

    /// The payload: encapsulation header and body.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::Header;
    use crate::ros::cdr::CdrReader;

    #[test]
    fn ros_cdr_write_aligns_like_the_reader() {
        let mut w = CdrWriter::new("test/msg/T");
        w.u8(7);
        w.u32(5);
        w.f64(1.5);
        w.bool(true);
        w.string("s", "ab").unwrap();
        w.i32(-3);
        w.bytes("b", &[1, 2, 3]).unwrap();
        let p = w.finish();
        let mut want = vec![0x00, 0x01, 0, 0, 7, 0, 0, 0, 5, 0, 0, 0];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&[1, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0, 0]);
        want.extend_from_slice(&(-3i32).to_le_bytes());
        want.extend_from_slice(&[3, 0, 0, 0, 1, 2, 3]);
        assert_eq!(p, want);
        let mut r = CdrReader::new(&p, "test/msg/T").unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u32("b").unwrap(), 5);
        assert_eq!(r.f64("c").unwrap(), 1.5);
        assert!(r.bool("d").unwrap());
        assert_eq!(r.string("e").unwrap(), "ab");
        assert_eq!(r.i32("f").unwrap(), -3);
        assert_eq!(r.bytes("g").unwrap(), &[1, 2, 3]);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn ros_cdr_write_small_types_and_empty_string() {
        let mut w = CdrWriter::new("t");
        w.i8(-1);
        w.u16(0x0102);
        w.u8(9);
        w.u64(u64::MAX);
        w.string("e", "").unwrap();
        w.f32_seq("f", &[f32::NAN, 2.0]).unwrap();
        w.i64(-2);
        let p = w.finish();
        let mut want = vec![0, 1, 0, 0, 0xff, 0, 2, 1, 9, 0, 0, 0];
        want.extend_from_slice(&[0xff; 8]);
        want.extend_from_slice(&[1, 0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0]);
        want.extend_from_slice(&f32::NAN.to_le_bytes());
        want.extend_from_slice(&2.0f32.to_le_bytes());
        want.extend_from_slice(&[0; 4]);
        want.extend_from_slice(&(-2i64).to_le_bytes());
        assert_eq!(p, want);
    }

    #[test]
    fn ros_cdr_write_header_round_trips_and_refuses_bad_input() {
        let mut w = CdrWriter::new("t");
        w.header(1_700_000_000_123_456_789, "map").unwrap();
        let p = w.finish();
        let mut r = CdrReader::new(&p, "t").unwrap();
        let h = Header::read(&mut r).unwrap();
        assert_eq!(h.stamp_ns, 1_700_000_000_123_456_789);
        assert_eq!(h.frame_id, "map");

        let mut w = CdrWriter::new("nav_msgs/msg/OccupancyGrid");
        let e = w.header(1u64 << 31 << 30, "map").unwrap_err().to_string();
        assert!(e.contains("nav_msgs/msg/OccupancyGrid.header.stamp"), "{e}");
        assert!(e.contains("int32 seconds"), "{e}");
        // The largest stamp that fits.
        let max = i32::MAX as u64 * 1_000_000_000 + 999_999_999;
        assert!(CdrWriter::new("t").header(max, "").is_ok());
        let e = CdrWriter::new("t").string("s", "a\0b").unwrap_err();
        assert!(e.to_string().contains("NUL at byte 1"), "{e}");
    }
}
