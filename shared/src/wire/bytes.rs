//! The byte layer both of the link's formats use: little-endian fixed-width integers and
//! ULEB128 lengths, as `zenoh_ext::ZSerializer` writes them (zenoh-ext 1.10.2,
//! `serialization.rs`: numbers as their LE bytes, `bool` as one byte, slices, strings and
//! arrays as a `VarInt` length then the items, `Option` as a bool then the value).

use super::WireError;

/// Appends values to a buffer.
#[derive(Debug, Default, Clone)]
pub struct Writer {
    pub(crate) buf: Vec<u8>,
}

impl Writer {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            buf: Vec::with_capacity(capacity),
        }
    }

    pub fn finish(self) -> Vec<u8> {
        self.buf
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    pub fn u16(&mut self, v: u16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn len(&mut self, mut n: usize) {
        loop {
            let low = (n & 0x7f) as u8;
            n >>= 7;
            if n == 0 {
                self.buf.push(low);
                return;
            }
            self.buf.push(low | 0x80);
        }
    }

    pub fn bytes(&mut self, v: &[u8]) {
        self.len(v.len());
        self.buf.extend_from_slice(v);
    }

    pub fn str(&mut self, v: &str) {
        self.bytes(v.as_bytes());
    }

    /// Bytes with no length in front (the caller wrote it, or it is fixed).
    pub fn raw(&mut self, v: &[u8]) {
        self.buf.extend_from_slice(v);
    }
}

/// Reads values back, refusing to run past the end.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Self { data, at: 0 }
    }

    pub fn position(&self) -> usize {
        self.at
    }

    pub fn remaining(&self) -> usize {
        self.data.len() - self.at
    }

    pub fn is_empty(&self) -> bool {
        self.remaining() == 0
    }

    pub fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], WireError> {
        if self.remaining() < n {
            return Err(WireError::Truncated {
                what,
                at: self.at,
                needed: n,
                left: self.remaining(),
            });
        }
        let s = &self.data[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], WireError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub fn u8(&mut self, what: &'static str) -> Result<u8, WireError> {
        Ok(self.array::<1>(what)?[0])
    }

    pub fn bool(&mut self, what: &'static str) -> Result<bool, WireError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            other => Err(WireError::Invalid {
                what,
                why: format!("{other} is not a bool"),
            }),
        }
    }

    pub fn u16(&mut self, what: &'static str) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }

    pub fn u32(&mut self, what: &'static str) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    pub fn u64(&mut self, what: &'static str) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    pub fn f32(&mut self, what: &'static str) -> Result<f32, WireError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }

    /// A ULEB128 length, at most 10 bytes and within what is left of the input (every item
    /// takes at least `min_item` bytes), so a forged length never makes a reader allocate.
    pub fn len(&mut self, what: &'static str, min_item: usize) -> Result<usize, WireError> {
        let mut n: u64 = 0;
        for shift in (0..64).step_by(7) {
            let b = self.u8(what)?;
            if shift == 63 && b > 1 {
                return Err(WireError::Invalid {
                    what,
                    why: "a length over 64 bits".into(),
                });
            }
            n |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                let n = usize::try_from(n).map_err(|_| WireError::Invalid {
                    what,
                    why: format!("length {n} does not fit this machine"),
                })?;
                if n.saturating_mul(min_item.max(1)) > self.remaining() && min_item > 0 {
                    return Err(WireError::Truncated {
                        what,
                        at: self.at,
                        needed: n.saturating_mul(min_item),
                        left: self.remaining(),
                    });
                }
                return Ok(n);
            }
        }
        Err(WireError::Invalid {
            what,
            why: "a length longer than 10 bytes".into(),
        })
    }

    pub fn bytes(&mut self, what: &'static str) -> Result<&'a [u8], WireError> {
        let n = self.len(what, 1)?;
        self.take(n, what)
    }

    pub fn str(&mut self, what: &'static str) -> Result<&'a str, WireError> {
        let b = self.bytes(what)?;
        std::str::from_utf8(b).map_err(|e| WireError::Invalid {
            what,
            why: format!("not UTF-8: {e}"),
        })
    }

    /// The end: trailing bytes are an error, so a frame that a newer protocol extended is
    /// noticed instead of half-read.
    pub fn end(&self, what: &'static str) -> Result<(), WireError> {
        if self.is_empty() {
            Ok(())
        } else {
            Err(WireError::Invalid {
                what,
                why: format!("{} bytes left over", self.remaining()),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengths_round_trip_at_every_width() {
        for n in [0usize, 1, 127, 128, 300, 16_383, 16_384, 1 << 21, usize::MAX >> 1] {
            let mut w = Writer::new();
            w.len(n);
            let bytes = w.finish();
            let mut r = Reader::new(&bytes);
            assert_eq!(r.len("n", 0).expect("reads"), n);
            assert!(r.is_empty());
        }
    }

    #[test]
    fn a_length_past_the_end_is_refused_before_allocating() {
        let mut w = Writer::new();
        w.len(1_000_000);
        w.raw(&[1, 2, 3]);
        let bytes = w.finish();
        assert!(matches!(
            Reader::new(&bytes).bytes("payload"),
            Err(WireError::Truncated { .. })
        ));
    }

    #[test]
    fn an_endless_length_is_refused() {
        let bytes = [0xff; 12];
        assert!(matches!(
            Reader::new(&bytes).len("n", 0),
            Err(WireError::Invalid { .. })
        ));
    }
}
