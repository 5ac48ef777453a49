//! Bounds-checked little-endian payload reader and writer helpers (no panics, no
//! allocation beyond what the bounds-checked length allows).

use super::reject::bad_shape;
use super::DecodeError;

/// Bounds-checked little-endian reader over one payload.
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(super) fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }

    pub(super) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    pub(super) fn take(&mut self, field: &'static str, n: usize) -> Result<&'a [u8], DecodeError> {
        if n > self.remaining() {
            return Err(DecodeError::Truncated {
                field,
                need: n,
                have: self.remaining(),
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub(super) fn array<const K: usize>(
        &mut self,
        field: &'static str,
    ) -> Result<[u8; K], DecodeError> {
        let mut a = [0u8; K];
        a.copy_from_slice(self.take(field, K)?);
        Ok(a)
    }

    pub(super) fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        Ok(self.array::<1>(field)?[0])
    }

    pub(super) fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }

    pub(super) fn u64(&mut self, field: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }

    pub(super) fn f32(&mut self, field: &'static str) -> Result<f32, DecodeError> {
        let x = f32::from_le_bytes(self.array(field)?);
        if !x.is_finite() {
            return Err(DecodeError::NonFinite { field, index: 0 });
        }
        Ok(x)
    }

    pub(super) fn f32s(&mut self, field: &'static str, n: usize) -> Result<Vec<f32>, DecodeError> {
        let nbytes = n
            .checked_mul(4)
            .ok_or_else(|| bad_shape(field, "length overflows"))?;
        let b = self.take(field, nbytes)?;
        let v: Vec<f32> = b
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        check_finite(field, &v)?;
        Ok(v)
    }

    pub(super) fn u32s(&mut self, field: &'static str, n: usize) -> Result<Vec<u32>, DecodeError> {
        let nbytes = n
            .checked_mul(4)
            .ok_or_else(|| bad_shape(field, "length overflows"))?;
        let b = self.take(field, nbytes)?;
        Ok(b.chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }

    pub(super) fn rest(&mut self) -> &'a [u8] {
        let s = &self.buf[self.pos..];
        self.pos = self.buf.len();
        s
    }

    pub(super) fn finish(&self, field: &'static str) -> Result<(), DecodeError> {
        match self.remaining() {
            0 => Ok(()),
            extra => Err(DecodeError::TrailingBytes { field, extra }),
        }
    }
}

pub(super) fn check_finite(field: &'static str, xs: &[f32]) -> Result<(), DecodeError> {
    // Fast path: a branch-free fold the compiler vectorizes; locate the index only on failure.
    if xs.iter().fold(true, |ok, x| ok & x.is_finite()) {
        return Ok(());
    }
    let index = xs.iter().position(|x| !x.is_finite()).unwrap_or(0);
    Err(DecodeError::NonFinite { field, index })
}

pub(super) fn put_u32(out: &mut Vec<u8>, x: u32) {
    out.extend_from_slice(&x.to_le_bytes());
}

pub(super) fn put_u64(out: &mut Vec<u8>, x: u64) {
    out.extend_from_slice(&x.to_le_bytes());
}

pub(super) fn put_f32s(out: &mut Vec<u8>, xs: &[f32]) {
    let start = out.len();
    out.resize(start + 4 * xs.len(), 0);
    for (dst, x) in out[start..].chunks_exact_mut(4).zip(xs) {
        dst.copy_from_slice(&x.to_le_bytes());
    }
}

pub(super) fn put_u32s(out: &mut Vec<u8>, xs: &[u32]) {
    let start = out.len();
    out.resize(start + 4 * xs.len(), 0);
    for (dst, x) in out[start..].chunks_exact_mut(4).zip(xs) {
        dst.copy_from_slice(&x.to_le_bytes());
    }
}

pub(super) fn utf8<'a>(field: &'static str, b: &'a [u8]) -> Result<&'a str, DecodeError> {
    std::str::from_utf8(b).map_err(|_| DecodeError::InvalidUtf8 { field })
}
