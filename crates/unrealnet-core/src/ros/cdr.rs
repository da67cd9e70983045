//! A small reader for OMG CDR (XCDR1, "classic" CDR), the encoding ROS 2
//! messages travel in over DDS, rmw_zenoh and zenoh-bridge-ros2dds.
//!
//! A payload starts with a 4-byte encapsulation header: two bytes of
//! representation identifier (`00 01` CDR little-endian, `00 00` CDR
//! big-endian; anything else, e.g. parameter lists or XCDR2, is refused) and
//! two option bytes, which are ignored. The body follows; every primitive is
//! aligned to its own size (at most 8) relative to the start of the body.
//! Strings are a `u32` length counting the terminating NUL, the bytes, then
//! the NUL; sequences are a `u32` element count followed by the elements;
//! fixed arrays have no count.
//!
//! Every read is bounds-checked and fails with an [`Error::Format`] whose path
//! is the ROS message type, whose place names the field being read and whose
//! byte offsets count from the start of the payload (header included). No
//! input makes the reader panic or allocate more than the payload's size.

use crate::error::{Error, Result};

/// Length of the encapsulation header before the CDR body.
pub const HEADER_LEN: usize = 4;

/// A cursor over one CDR payload.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    /// The whole payload, header included.
    payload: &'a [u8],
    /// Read position in `payload`.
    pos: usize,
    big_endian: bool,
    /// The ROS message type, e.g. `sensor_msgs/msg/PointCloud2`, for errors.
    msg_type: &'static str,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header of `payload` and returns a reader
    /// positioned at the start of the body. `msg_type` is the ROS type name
    /// the payload should hold; errors name it.
    pub fn new(payload: &'a [u8], msg_type: &'static str) -> Result<Self> {
        let Some(head) = payload.get(..HEADER_LEN) else {
            return Err(Error::format(
                msg_type,
                "encapsulation header (byte 0)",
                format!(
                    "4 bytes of CDR encapsulation header, message has {}",
                    payload.len()
                ),
            ));
        };
        let big_endian = match (head[0], head[1]) {
            (0x00, 0x01) => false,
            (0x00, 0x00) => true,
            (a, b) => {
                return Err(Error::format(
                    msg_type,
                    "encapsulation header (byte 0)",
                    format!(
                        "representation 0x00 0x01 (CDR little-endian) or 0x00 0x00 \
                         (CDR big-endian), got 0x{a:02x} 0x{b:02x} ({})",
                        representation_name(a, b)
                    ),
                ));
            }
        };
        Ok(Self {
            payload,
            pos: HEADER_LEN,
            big_endian,
            msg_type,
        })
    }

    /// True when the body is big-endian CDR.
    pub fn is_big_endian(&self) -> bool {
        self.big_endian
    }

    /// Read position in bytes from the start of the payload (header included).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Bytes left after the read position.
    pub fn remaining(&self) -> usize {
        self.payload.len().saturating_sub(self.pos)
    }

    /// The ROS message type this reader was made for.
    pub fn msg_type(&self) -> &'static str {
        self.msg_type
    }

    /// An [`Error::Format`] about `field` at the current position.
    pub fn error(&self, field: &str, expected: impl Into<String>) -> Error {
        Error::format(
            self.msg_type,
            format!("{field} (byte {})", self.pos),
            expected,
        )
    }

    /// An [`Error::Format`] about `field`, with no byte position (for checks
    /// on decoded values).
    pub fn value_error(&self, field: &str, expected: impl Into<String>) -> Error {
        Error::format(self.msg_type, field, expected)
    }

    /// Moves to the next multiple of `n` bytes from the start of the body.
    /// Padding past the end is caught by the next read.
    fn align(&mut self, n: usize) {
        let body = self.pos - HEADER_LEN;
        let pad = (n - body % n) % n;
        self.pos = self.pos.saturating_add(pad);
    }

    /// Takes `n` raw bytes (no alignment).
    fn take(&mut self, field: &str, n: usize) -> Result<&'a [u8]> {
        let end = self.pos.checked_add(n);
        match end.and_then(|end| self.payload.get(self.pos..end)) {
            Some(bytes) => {
                self.pos += n;
                Ok(bytes)
            }
            None => Err(Error::format(
                self.msg_type,
                field,
                format!(
                    "{n} bytes at offset {}, message has {}",
                    self.pos,
                    self.payload.len()
                ),
            )),
        }
    }

    /// Takes an aligned primitive of `N` bytes.
    fn prim<const N: usize>(&mut self, field: &str) -> Result<[u8; N]> {
        self.align(N);
        let bytes = self.take(field, N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// Reads a `uint8` (also `byte`, `char`).
    pub fn u8(&mut self, field: &str) -> Result<u8> {
        Ok(self.prim::<1>(field)?[0])
    }

    /// Reads a `bool`: one byte, 0 or 1.
    pub fn bool(&mut self, field: &str) -> Result<bool> {
        let at = self.pos;
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(Error::format(
                self.msg_type,
                format!("{field} (byte {at})"),
                format!("a bool (0 or 1), got {v}"),
            )),
        }
    }

    /// Reads a `uint32`.
    pub fn u32(&mut self, field: &str) -> Result<u32> {
        let b = self.prim::<4>(field)?;
        Ok(if self.big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    /// Reads an `int32`.
    pub fn i32(&mut self, field: &str) -> Result<i32> {
        let b = self.prim::<4>(field)?;
        Ok(if self.big_endian {
            i32::from_be_bytes(b)
        } else {
            i32::from_le_bytes(b)
        })
    }

    /// Reads a `float64`.
    pub fn f64(&mut self, field: &str) -> Result<f64> {
        let b = self.prim::<8>(field)?;
        Ok(if self.big_endian {
            f64::from_be_bytes(b)
        } else {
            f64::from_le_bytes(b)
        })
    }

    /// Reads a fixed array `float64[N]` (no length prefix).
    pub fn f64_array<const N: usize>(&mut self, field: &str) -> Result<[f64; N]> {
        let mut out = [0.0; N];
        for (i, v) in out.iter_mut().enumerate() {
            *v = self.f64(&format!("{field}[{i}]"))?;
        }
        Ok(out)
    }

    /// Reads a `string`: `u32` length including the NUL, the UTF-8 bytes, the
    /// NUL. A length of 0 is read as the empty string.
    pub fn string(&mut self, field: &str) -> Result<String> {
        let len = self.u32(&format!("{field} length"))? as usize;
        if len == 0 {
            return Ok(String::new());
        }
        let at = self.pos;
        let bytes = self.take(field, len)?;
        let (text, nul) = bytes.split_at(len - 1);
        if nul != [0] {
            return Err(Error::format(
                self.msg_type,
                format!("{field} (byte {at})"),
                format!(
                    "a string of {len} bytes ending in NUL, last byte is 0x{:02x}",
                    nul[0]
                ),
            ));
        }
        String::from_utf8(text.to_vec()).map_err(|e| {
            Error::format(
                self.msg_type,
                format!("{field} (byte {at})"),
                format!(
                    "UTF-8 text, invalid at byte {}",
                    e.utf8_error().valid_up_to()
                ),
            )
        })
    }

    /// Reads a `sequence<uint8>` and borrows its bytes.
    pub fn bytes(&mut self, field: &str) -> Result<&'a [u8]> {
        let len = self.u32(&format!("{field} length"))? as usize;
        self.take(field, len)
    }

    /// Reads the element count of a sequence whose elements take at least
    /// `min_elem_bytes` each, refusing a count the rest of the message cannot
    /// hold (so callers may allocate for it).
    pub fn seq_len(&mut self, field: &str, min_elem_bytes: usize) -> Result<usize> {
        let at = self.pos;
        let n = self.u32(&format!("{field} length"))? as usize;
        let need = n.saturating_mul(min_elem_bytes.max(1));
        if need > self.remaining() {
            return Err(Error::format(
                self.msg_type,
                format!("{field} length (byte {at})"),
                format!(
                    "a count the message can hold: {n} elements need at least {need} bytes \
                     after offset {}, message has {}",
                    self.pos,
                    self.payload.len()
                ),
            ));
        }
        Ok(n)
    }
}

/// A name for an encapsulation representation identifier, for errors.
fn representation_name(a: u8, b: u8) -> &'static str {
    match (a, b) {
        (0x00, 0x02) => "PL_CDR big-endian",
        (0x00, 0x03) => "PL_CDR little-endian",
        (0x00, 0x06) => "XCDR2 big-endian",
        (0x00, 0x07) => "XCDR2 little-endian",
        (0x00, 0x08) => "XCDR2 delimited big-endian",
        (0x00, 0x09) => "XCDR2 delimited little-endian",
        (0x00, 0x0a) => "PL_XCDR2 big-endian",
        (0x00, 0x0b) => "PL_XCDR2 little-endian",
        _ => "not a CDR encapsulation",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_cdr_reads_aligned_primitives() {
        // header, u8 at body 0, pad to 4, u32, pad to 8, f64
        let mut p = vec![0x00, 0x01, 0, 0, 7, 0xff, 0xff, 0xff, 5, 0, 0, 0];
        p.extend_from_slice(&1.5f64.to_le_bytes());
        let mut r = CdrReader::new(&p, "test/msg/T").unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u32("b").unwrap(), 5);
        assert_eq!(r.f64("c").unwrap(), 1.5);
        assert_eq!(r.remaining(), 0);
        let e = r.u8("d").unwrap_err().to_string();
        assert!(
            e.contains("at d: expected 1 bytes at offset 20, message has 20"),
            "{e}"
        );
    }

    #[test]
    fn ros_cdr_refuses_unknown_encapsulation() {
        let e = CdrReader::new(&[0x00, 0x07, 0, 0], "test/msg/T").unwrap_err();
        assert!(e.to_string().contains("XCDR2 little-endian"), "{e}");
        assert!(CdrReader::new(&[0x00], "test/msg/T").is_err());
    }

    #[test]
    fn ros_cdr_string_needs_nul_and_bounds() {
        let p = [0x00, 0x01, 0, 0, 3, 0, 0, 0, b'a', b'b', b'c'];
        let e = CdrReader::new(&p, "t").unwrap().string("s").unwrap_err();
        assert!(e.to_string().contains("ending in NUL"), "{e}");
        let p = [0x00, 0x01, 0, 0, 0xff, 0xff, 0xff, 0xff];
        let e = CdrReader::new(&p, "t").unwrap().string("s").unwrap_err();
        assert!(
            e.to_string()
                .contains("expected 4294967295 bytes at offset 8"),
            "{e}"
        );
        let p = [0x00, 0x01, 0, 0, 0xff, 0xff, 0xff, 0xff];
        assert!(CdrReader::new(&p, "t").unwrap().seq_len("q", 1).is_err());
    }
}
