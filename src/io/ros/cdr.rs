//! ROS 2's CDR encoding (OMG XCDR1, little-endian, as rosbag2 stores
//! messages): a 4-byte encapsulation header `00 01 00 00`, then the fields
//! in order, each primitive aligned to its own size counted from after the
//! header; strings as a u32 length (the NUL included), the bytes and a NUL;
//! sequences as a u32 count then the elements; fixed arrays bare.
//!
//! The reader never trusts a length: every count is checked against the
//! bytes left before anything is allocated.

use crate::error::{Error, Result};

/// Big-endian CDR (`00 00`) and little-endian (`00 01`) encapsulations.
const CDR_BE: [u8; 2] = [0, 0];
const CDR_LE: [u8; 2] = [0, 1];

/// Writes one message.
pub struct Writer {
    buf: Vec<u8>,
}

impl Default for Writer {
    fn default() -> Self {
        Self::new()
    }
}

impl Writer {
    pub fn new() -> Self {
        Writer {
            buf: vec![CDR_LE[0], CDR_LE[1], 0, 0],
        }
    }

    /// The encoded message.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, n: usize) {
        while (self.buf.len() - 4) % n != 0 {
            self.buf.push(0);
        }
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i64(&mut self, v: i64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A `uint8[]` sequence.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
    /// The count of a sequence whose elements follow.
    pub fn len(&mut self, n: usize) {
        self.u32(n as u32);
    }
    pub fn f64s(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
    pub fn f32s(&mut self, v: &[f32]) {
        for &x in v {
            self.f32(x);
        }
    }
}

/// Reads one message; errors name the message type and the field.
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    little: bool,
    what: &'a str,
}

impl<'a> Reader<'a> {
    /// A reader over `buf` (a whole message, its header first); `what`
    /// (the type's name) prefixes every error.
    pub fn new(buf: &'a [u8], what: &'a str) -> Result<Self> {
        let little = match buf.get(..2) {
            Some(h) if h == CDR_LE => true,
            Some(h) if h == CDR_BE => false,
            _ => {
                return Err(Error::Frame(format!(
                    "{what}: not CDR (encapsulation {:02x?})",
                    &buf[..buf.len().min(4)]
                )))
            }
        };
        if buf.len() < 4 {
            return Err(Error::Frame(format!("{what}: {} bytes, no CDR header", buf.len())));
        }
        Ok(Reader {
            buf: &buf[4..],
            pos: 0,
            little,
            what,
        })
    }

    fn err(&self, field: &str, why: &str) -> Error {
        Error::Frame(format!("{}: field {field} at byte {}: {why}", self.what, self.pos + 4))
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        match end {
            Some(e) => {
                let s = &self.buf[self.pos..e];
                self.pos = e;
                Ok(s)
            }
            None => Err(self.err(field, &format!("needs {n} bytes, {} left", self.buf.len() - self.pos))),
        }
    }

    fn align(&mut self, n: usize) {
        let pad = (n - self.pos % n) % n;
        self.pos = (self.pos + pad).min(self.buf.len());
    }

    fn fixed<const N: usize>(&mut self, field: &str) -> Result<[u8; N]> {
        self.align(N);
        let b = self.take(N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(b);
        if !self.little {
            a.reverse();
        }
        Ok(a)
    }

    pub fn u8(&mut self, field: &str) -> Result<u8> {
        Ok(self.take(1, field)?[0])
    }
    pub fn bool(&mut self, field: &str) -> Result<bool> {
        Ok(self.u8(field)? != 0)
    }
    pub fn i32(&mut self, field: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.fixed(field)?))
    }
    pub fn u32(&mut self, field: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.fixed(field)?))
    }
    pub fn f32(&mut self, field: &str) -> Result<f32> {
        Ok(f32::from_le_bytes(self.fixed(field)?))
    }
    pub fn i64(&mut self, field: &str) -> Result<i64> {
        Ok(i64::from_le_bytes(self.fixed(field)?))
    }
    pub fn f64(&mut self, field: &str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.fixed(field)?))
    }

    /// A sequence's count, checked against the bytes left at `min_size`
    /// bytes an element (so a garbled count cannot allocate).
    pub fn len(&mut self, field: &str, min_size: usize) -> Result<usize> {
        let n = self.u32(field)? as usize;
        let left = self.buf.len() - self.pos;
        if n.saturating_mul(min_size.max(1)) > left {
            return Err(self.err(field, &format!("{n} elements, only {left} bytes left")));
        }
        Ok(n)
    }

    pub fn string(&mut self, field: &str) -> Result<String> {
        let n = self.len(field, 1)?;
        let b = self.take(n, field)?;
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(b.to_vec()).map_err(|_| self.err(field, "not UTF-8"))
    }

    /// A `uint8[]` sequence, borrowed.
    pub fn bytes(&mut self, field: &str) -> Result<&'a [u8]> {
        let n = self.len(field, 1)?;
        self.take(n, field)
    }

    pub fn f64s<const N: usize>(&mut self, field: &str) -> Result<[f64; N]> {
        let mut a = [0f64; N];
        for v in &mut a {
            *v = self.f64(field)?;
        }
        Ok(a)
    }

    /// Skip `n` bytes (fields this reader has no use for).
    pub fn skip(&mut self, n: usize, field: &str) -> Result<()> {
        self.take(n, field).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_align_from_after_the_header_and_lengths_are_checked() {
        let mut w = Writer::new();
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        w.u32(9);
        let b = w.finish();
        // u8 at 0, f64 at 8, string length at 16 (3: "ab" and NUL), u32 at 24.
        assert_eq!(b.len(), 4 + 28);
        assert_eq!(&b[4 + 16..4 + 23], &[3, 0, 0, 0, b'a', b'b', 0]);
        let mut r = Reader::new(&b, "T").unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.f64("b").unwrap(), 1.5);
        assert_eq!(r.string("c").unwrap(), "ab");
        assert_eq!(r.u32("d").unwrap(), 9);
        assert!(r.u8("e").unwrap_err().to_string().contains("field e"));
        // A count larger than the message is an error before any allocation.
        let mut w = Writer::new();
        w.u32(u32::MAX);
        let b = w.finish();
        let e = Reader::new(&b, "T").unwrap().bytes("data").unwrap_err().to_string();
        assert!(e.contains("T: field data") && e.contains("4294967295 elements"), "{e}");
        assert!(Reader::new(&[1, 2], "T").is_err());
        assert!(Reader::new(&[0, 1], "T").is_err());
    }

    #[test]
    fn big_endian_messages_read_too() {
        let b = [0u8, 0, 0, 0, 0, 0, 1, 2];
        assert_eq!(Reader::new(&b, "T").unwrap().u32("x").unwrap(), 0x0102);
    }
}
