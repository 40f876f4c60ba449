//! CDR (XCDR1) encoding as ROS 2 uses it: a 4-byte encapsulation header, then the message with
//! primitives aligned to their size relative to the start of the payload after the header.

use crate::Error;

const HEADER_LEN: usize = 4;

/// Reads one CDR-encoded message. Every read checks the remaining length, so a truncated or
/// corrupt payload gives an error naming the field, never a panic.
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    pub fn new(payload: &'a [u8]) -> Result<Self, Error> {
        if payload.len() < HEADER_LEN {
            return Err(Error::cdr(
                "encapsulation header",
                "payload shorter than 4 bytes",
            ));
        }
        // Representation identifier: 0x0000 CDR_BE, 0x0001 CDR_LE (XCDR1); 0x0002/0x0003 PL_CDR.
        let little = match (payload[0], payload[1]) {
            (0x00, 0x00) => false,
            (0x00, 0x01) => true,
            (a, b) => {
                return Err(Error::cdr(
                    "encapsulation header",
                    format!("unsupported representation 0x{a:02x}{b:02x} (only plain CDR)"),
                ))
            }
        };
        Ok(Self {
            body: &payload[HEADER_LEN..],
            pos: 0,
            little,
        })
    }

    fn align(&mut self, n: usize) {
        let rem = self.pos % n;
        if rem != 0 {
            self.pos += n - rem;
        }
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], Error> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.body.len())
            .ok_or_else(|| {
                Error::cdr(
                    field,
                    format!(
                        "needs {n} bytes at offset {}, payload has {}",
                        self.pos,
                        self.body.len()
                    ),
                )
            })?;
        let s = &self.body[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn fixed<const N: usize>(&mut self, field: &str) -> Result<[u8; N], Error> {
        self.align(N);
        let mut b = [0u8; N];
        b.copy_from_slice(self.take(N, field)?);
        if !self.little {
            b.reverse();
        }
        Ok(b)
    }

    pub fn u8(&mut self, field: &str) -> Result<u8, Error> {
        Ok(self.take(1, field)?[0])
    }
    pub fn bool(&mut self, field: &str) -> Result<bool, Error> {
        Ok(self.u8(field)? != 0)
    }
    pub fn i8(&mut self, field: &str) -> Result<i8, Error> {
        Ok(self.u8(field)? as i8)
    }
    pub fn u16(&mut self, field: &str) -> Result<u16, Error> {
        Ok(u16::from_le_bytes(self.fixed(field)?))
    }
    pub fn u32(&mut self, field: &str) -> Result<u32, Error> {
        Ok(u32::from_le_bytes(self.fixed(field)?))
    }
    pub fn i32(&mut self, field: &str) -> Result<i32, Error> {
        Ok(i32::from_le_bytes(self.fixed(field)?))
    }
    pub fn f64(&mut self, field: &str) -> Result<f64, Error> {
        Ok(f64::from_le_bytes(self.fixed(field)?))
    }

    /// Length of a sequence whose elements take at least `min_elem` bytes each.
    pub fn count(&mut self, field: &str, min_elem: usize) -> Result<usize, Error> {
        self.len(field, min_elem)
    }

    /// Sequence length, checked against what is left so a corrupt length cannot allocate wildly.
    fn len(&mut self, field: &str, elem: usize) -> Result<usize, Error> {
        let n = self.u32(field)? as usize;
        let left = self.body.len().saturating_sub(self.pos);
        if n.saturating_mul(elem) > left {
            return Err(Error::cdr(
                field,
                format!("sequence of {n} elements exceeds the {left} bytes left"),
            ));
        }
        Ok(n)
    }

    pub fn string(&mut self, field: &str) -> Result<String, Error> {
        let n = self.len(field, 1)?;
        let raw = self.take(n, field)?;
        // The length counts the terminating NUL.
        let raw = raw.strip_suffix(&[0]).unwrap_or(raw);
        String::from_utf8(raw.to_vec()).map_err(|_| Error::cdr(field, "string is not UTF-8"))
    }

    pub fn bytes(&mut self, field: &str) -> Result<Vec<u8>, Error> {
        let n = self.len(field, 1)?;
        Ok(self.take(n, field)?.to_vec())
    }

    pub fn strings(&mut self, field: &str) -> Result<Vec<String>, Error> {
        let n = self.len(field, 4)?;
        (0..n).map(|_| self.string(field)).collect()
    }

    pub fn f64s(&mut self, field: &str) -> Result<Vec<f64>, Error> {
        let n = self.len(field, 8)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    pub fn f64_array<const N: usize>(&mut self, field: &str) -> Result<[f64; N], Error> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }

    pub fn u8_array<const N: usize>(&mut self, field: &str) -> Result<[u8; N], Error> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N, field)?);
        Ok(out)
    }

    /// A sequence of structs, each read by `f`; `min_elem` bounds the count by what is left.
    pub fn seq<T>(
        &mut self,
        field: &str,
        min_elem: usize,
        mut f: impl FnMut(&mut Self) -> Result<T, Error>,
    ) -> Result<Vec<T>, Error> {
        let n = self.len(field, min_elem.max(1))?;
        (0..n).map(|_| f(self)).collect()
    }
}

/// Writes little-endian CDR with the encapsulation header (for recordings and tests).
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    pub fn new() -> Self {
        Self {
            buf: vec![0x00, 0x01, 0x00, 0x00],
        }
    }
    fn align(&mut self, n: usize) {
        while (self.buf.len() - HEADER_LEN) % n != 0 {
            self.buf.push(0);
        }
    }
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
    pub fn i8(&mut self, v: i8) {
        self.buf.push(v as u8);
    }
    pub fn u16(&mut self, v: u16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn raw(&mut self, b: &[u8]) {
        self.buf.extend_from_slice(b);
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.align(4);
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
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
    pub fn strings(&mut self, v: &[String]) {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s);
        }
    }
    pub fn f64s(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for &x in v {
            self.f64(x);
        }
    }
    pub fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}
