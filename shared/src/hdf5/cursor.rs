//! Bounds-checked reading of the input slice.
//!
//! Every read in the reader goes through [`FileCtx`] or [`Cursor`], so a
//! corrupt offset or length turns into an error instead of a panic.

use super::error::{Hdf5Error, Result, corrupt};

/// The input plus the sizes and base address from the superblock.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FileCtx<'a> {
    pub data: &'a [u8],
    /// Absolute offset that file addresses are relative to.
    pub base: u64,
    /// Size in bytes of an address ("size of offsets").
    pub offset_size: u8,
    /// Size in bytes of a length ("size of lengths").
    pub length_size: u8,
}

impl<'a> FileCtx<'a> {
    pub fn len(&self) -> u64 {
        self.data.len() as u64
    }

    /// The `len` bytes at absolute `offset`.
    pub fn bytes(&self, offset: u64, len: u64) -> Result<&'a [u8]> {
        let truncated = || Hdf5Error::Truncated {
            offset,
            needed: len,
            available: self.len().saturating_sub(offset),
        };
        let start = usize::try_from(offset).map_err(|_| truncated())?;
        let count = usize::try_from(len).map_err(|_| truncated())?;
        let end = start.checked_add(count).ok_or_else(truncated)?;
        self.data.get(start..end).ok_or_else(truncated)
    }

    /// A cursor over `len` bytes at `offset`; reads past them are errors
    /// that name `what`.
    pub fn region(&self, offset: u64, len: u64, what: &'static str) -> Result<Cursor<'a>> {
        self.bytes(offset, len)?;
        // Both fit in usize: `bytes` just checked them against the slice.
        let start = usize::try_from(offset).map_err(|_| corrupt(what, offset, "bad offset"))?;
        let count = usize::try_from(len).map_err(|_| corrupt(what, offset, "bad length"))?;
        Ok(Cursor {
            ctx: *self,
            start,
            pos: start,
            end: start.saturating_add(count),
            what,
        })
    }

    /// A cursor from `offset` to the end of the input, for structures whose
    /// size is only known once their header has been read.
    pub fn cursor(&self, offset: u64, what: &'static str) -> Result<Cursor<'a>> {
        let len = self.len().checked_sub(offset).ok_or(Hdf5Error::Truncated {
            offset,
            needed: 1,
            available: 0,
        })?;
        self.region(offset, len, what)
    }

    /// The value every bit of which is set in an address: "undefined".
    pub fn undefined_address(&self) -> u64 {
        all_ones(self.offset_size)
    }

    /// Turns a stored address into an absolute offset; `None` when undefined.
    pub fn absolute(&self, raw: u64, at: u64) -> Result<Option<u64>> {
        if raw == self.undefined_address() {
            return Ok(None);
        }
        self.base
            .checked_add(raw)
            .map(Some)
            .ok_or_else(|| corrupt("address", at, format!("address {raw:#x} overflows")))
    }
}

fn all_ones(bytes: u8) -> u64 {
    if bytes >= 8 {
        u64::MAX
    } else {
        (1u64 << (u32::from(bytes) * 8)) - 1
    }
}

/// A read position inside a bounded region of the input.
#[derive(Clone, Debug)]
pub(crate) struct Cursor<'a> {
    ctx: FileCtx<'a>,
    start: usize,
    pos: usize,
    end: usize,
    what: &'static str,
}

impl<'a> Cursor<'a> {
    /// Absolute offset of the next byte.
    pub fn pos(&self) -> u64 {
        self.pos as u64
    }

    /// Absolute offset where the region starts.
    pub fn start(&self) -> u64 {
        self.start as u64
    }

    pub fn remaining(&self) -> usize {
        self.end.saturating_sub(self.pos)
    }

    pub fn what(&self) -> &'static str {
        self.what
    }

    fn short(&self, needed: usize) -> Hdf5Error {
        let available = self.remaining() as u64;
        if self.end >= self.ctx.data.len() {
            Hdf5Error::Truncated {
                offset: self.pos(),
                needed: needed as u64,
                available,
            }
        } else {
            corrupt(
                self.what,
                self.start(),
                format!("needs {needed} bytes at offset {:#x}, has {available}", self.pos),
            )
        }
    }

    /// A corruption error about the structure this cursor reads.
    pub fn corrupt(&self, detail: impl Into<String>) -> Hdf5Error {
        corrupt(self.what, self.start(), detail)
    }

    pub fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if n > self.remaining() {
            return Err(self.short(n));
        }
        let end = self.pos + n;
        let out = self.ctx.data.get(self.pos..end).ok_or_else(|| self.short(n))?;
        self.pos = end;
        Ok(out)
    }

    /// Like [`Cursor::take`] with a length read from the file.
    pub fn take_u64(&mut self, n: u64) -> Result<&'a [u8]> {
        let n = usize::try_from(n).map_err(|_| self.short(usize::MAX))?;
        self.take(n)
    }

    pub fn skip(&mut self, n: usize) -> Result<()> {
        self.take(n).map(|_| ())
    }

    /// Moves to an absolute offset inside the region.
    pub fn seek(&mut self, offset: u64) -> Result<()> {
        match usize::try_from(offset) {
            Ok(p) if p >= self.start && p <= self.end => {
                self.pos = p;
                Ok(())
            }
            _ => Err(self.corrupt(format!("offset {offset:#x} lies outside the structure"))),
        }
    }

    /// Skips to the next multiple of `align` counted from the region start.
    pub fn align(&mut self, align: usize) -> Result<()> {
        let used = self.pos - self.start;
        let rem = used % align.max(1);
        if rem != 0 { self.skip(align - rem) } else { Ok(()) }
    }

    pub fn u8(&mut self) -> Result<u8> {
        Ok(self.array::<1>()?[0])
    }

    pub fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    pub fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    pub fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array()?))
    }

    pub fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        let bytes = self.take(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// A little-endian unsigned integer of `n` bytes (1 to 8).
    pub fn uint(&mut self, n: usize) -> Result<u64> {
        if n > 8 {
            return Err(self.corrupt(format!("{n}-byte integer field is too wide")));
        }
        let bytes = self.take(n)?;
        Ok(bytes.iter().rev().fold(0u64, |acc, &b| (acc << 8) | u64::from(b)))
    }

    /// A stored address, not yet made absolute.
    pub fn raw_offset(&mut self) -> Result<u64> {
        self.uint(usize::from(self.ctx.offset_size))
    }

    /// A "size of lengths" field.
    pub fn length(&mut self) -> Result<u64> {
        self.uint(usize::from(self.ctx.length_size))
    }

    /// An address, made absolute; `None` when undefined.
    pub fn addr(&mut self) -> Result<Option<u64>> {
        let at = self.pos();
        let raw = self.raw_offset()?;
        self.ctx.absolute(raw, at)
    }

    /// An address that must be defined.
    pub fn required_addr(&mut self, field: &str) -> Result<u64> {
        let at = self.pos();
        self.addr()?
            .ok_or_else(|| self.corrupt(format!("{field} address at {at:#x} is undefined")))
    }

    /// Checks a four-byte signature such as `TREE`.
    pub fn signature(&mut self, expected: &[u8; 4]) -> Result<()> {
        let found = self.array::<4>()?;
        if &found == expected {
            Ok(())
        } else {
            Err(self.corrupt(format!(
                "expected signature {:?}, found {:?}",
                String::from_utf8_lossy(expected),
                String::from_utf8_lossy(&found)
            )))
        }
    }
}

/// Converts a count or size from the file into `usize`.
pub(crate) fn to_usize(v: u64, what: &'static str, offset: u64) -> Result<usize> {
    usize::try_from(v).map_err(|_| corrupt(what, offset, format!("size {v} does not fit in memory")))
}

/// Caps the index nodes and entries one operation may visit, so that a
/// corrupt B-tree whose nodes share children cannot make the walk
/// exponential. Every real node and entry occupies at least 16 distinct
/// bytes of the file, so a budget of one unit per 8 bytes never stops a
/// valid walk.
#[derive(Debug)]
pub(crate) struct Budget {
    left: u64,
}

impl Budget {
    pub fn for_file(ctx: &FileCtx<'_>) -> Self {
        Budget {
            left: ctx.len() / 8 + 1024,
        }
    }

    /// Accounts for one node or entry.
    pub fn spend(&mut self, what: &'static str, offset: u64) -> Result<()> {
        if self.left == 0 {
            return Err(super::error::limit(
                what,
                offset,
                "too many index nodes visited; the structure is probably corrupt",
            ));
        }
        self.left -= 1;
        Ok(())
    }
}
