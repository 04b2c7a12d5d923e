//! Fractal heaps (`FRHP`, `FHIB`, `FHDB`), which hold the link messages of
//! dense groups. Only what link storage needs is implemented: managed and
//! tiny objects in unfiltered heaps.

use super::checksum::verify;
use super::cursor::FileCtx;
use super::error::{Result, corrupt, unsupported};

const WHAT: &str = "fractal heap";
/// Indirect blocks nest a few levels at most in any real heap.
const MAX_DEPTH: u32 = 16;

/// The parts of a fractal heap header needed to find objects.
#[derive(Clone, Debug)]
pub(crate) struct FractalHeap {
    addr: u64,
    id_len: usize,
    checksummed_blocks: bool,
    width: u64,
    start_block: u64,
    max_direct: u64,
    /// Bytes of the heap-offset field in IDs and block headers.
    offset_bytes: usize,
    /// Bytes of the length field in managed-object IDs.
    length_bytes: usize,
    /// Rows of direct blocks before indirect ones start.
    max_direct_rows: u64,
    root: Option<u64>,
    root_rows: u64,
}

fn log2_exact(v: u64) -> Option<u64> {
    v.is_power_of_two().then(|| u64::from(v.trailing_zeros()))
}

impl FractalHeap {
    pub fn read(ctx: &FileCtx<'_>, addr: u64) -> Result<Self> {
        let mut c = ctx.cursor(addr, WHAT)?;
        c.signature(b"FRHP")?;
        let version = c.u8()?;
        if version != 0 {
            return Err(c.corrupt(format!("unknown version {version}")));
        }
        let id_len = usize::from(c.u16()?);
        let filter_len = c.u16()?;
        let flags = c.u8()?;
        let max_managed = u64::from(c.u32()?);
        let _next_huge_id = c.length()?;
        let _huge_btree = c.raw_offset()?;
        let _free_space = c.length()?;
        let _free_space_manager = c.raw_offset()?;
        for _ in 0..8 {
            // Managed space, allocated space, iterator offset, managed
            // object count, huge size and count, tiny size and count.
            c.length()?;
        }
        let width = u64::from(c.u16()?);
        let start_block = c.length()?;
        let max_direct = c.length()?;
        let max_heap_bits = u64::from(c.u16()?);
        let _start_rows = c.u16()?;
        let root = c.addr()?;
        let root_rows = u64::from(c.u16()?);
        if filter_len != 0 {
            return Err(unsupported(WHAT, addr, "a filtered fractal heap"));
        }
        verify(ctx, WHAT, addr, c.pos() - addr)?;
        let (Some(start_log), Some(max_log)) = (log2_exact(start_block), log2_exact(max_direct)) else {
            return Err(c.corrupt(format!(
                "block sizes {start_block} and {max_direct} are not powers of two"
            )));
        };
        if width == 0 || start_log > max_log || max_heap_bits == 0 || max_heap_bits > 64 || root_rows > 64 {
            return Err(c.corrupt("invalid doubling-table parameters"));
        }
        let offset_bytes = usize::try_from(max_heap_bits.div_ceil(8)).unwrap_or(8);
        let length_bytes = max_log
            .div_ceil(8)
            .min(u64::from(max_managed.max(1).ilog2() / 8 + 1));
        Ok(FractalHeap {
            addr,
            id_len,
            checksummed_blocks: flags & 0x02 != 0,
            width,
            start_block,
            max_direct,
            offset_bytes,
            length_bytes: usize::try_from(length_bytes).unwrap_or(8),
            max_direct_rows: max_log - start_log + 2,
            root,
            root_rows,
        })
    }

    /// Absolute offset and length of the object whose heap ID is stored at
    /// absolute offset `id_at`.
    pub fn object(&self, ctx: &FileCtx<'_>, id_at: u64) -> Result<(u64, u64)> {
        let bad = |detail: String| corrupt(WHAT, self.addr, detail);
        let id = ctx.bytes(id_at, self.id_len as u64)?;
        let first = *id.first().ok_or_else(|| bad("empty heap ID".into()))?;
        if first >> 6 != 0 {
            return Err(bad(format!("unknown heap ID version {}", first >> 6)));
        }
        let field = |from: usize, len: usize| -> Result<u64> {
            let bytes = id
                .get(from..from.saturating_add(len))
                .ok_or_else(|| bad("heap ID is too short".into()))?;
            Ok(bytes.iter().rev().fold(0u64, |acc, &b| (acc << 8) | u64::from(b)))
        };
        match (first >> 4) & 0x03 {
            0 => {
                let offset = field(1, self.offset_bytes)?;
                let len = field(1 + self.offset_bytes, self.length_bytes)?;
                self.managed(ctx, offset, len)
            }
            1 => Err(unsupported(WHAT, self.addr, "huge objects")),
            2 => {
                // Tiny objects are stored inside the ID itself.
                let (start, len) = if self.id_len <= 18 {
                    (1, u64::from(first & 0x0f) + 1)
                } else {
                    (2, ((u64::from(first & 0x0f) << 8) | field(1, 1)?) + 1)
                };
                if start + len > self.id_len as u64 {
                    return Err(bad(format!("tiny object of {len} bytes does not fit its ID")));
                }
                Ok((id_at + start, len))
            }
            t => Err(bad(format!("unknown heap ID type {t}"))),
        }
    }

    /// Size of the blocks in doubling-table row `row`.
    fn row_size(&self, row: u64) -> Option<u64> {
        let shift = u32::try_from(row.saturating_sub(1)).ok()?;
        self.start_block.checked_mul(1u64.checked_shl(shift)?)
    }

    fn managed(&self, ctx: &FileCtx<'_>, offset: u64, len: u64) -> Result<(u64, u64)> {
        let Some(root) = self.root else {
            return Err(corrupt(WHAT, self.addr, "object ID in a heap with no blocks"));
        };
        if self.root_rows == 0 {
            return self.direct(ctx, root, 0, self.start_block, offset, len);
        }
        let mut block = (root, self.root_rows, 0u64);
        for _ in 0..MAX_DEPTH {
            let (addr, rows, block_offset) = block;
            let mut c = ctx.cursor(addr, "fractal heap indirect block")?;
            c.signature(b"FHIB")?;
            c.skip(1)?; // version
            c.raw_offset()?; // heap header address
            c.skip(self.offset_bytes)?;
            let entries_at = c.pos();
            // Find the row and column whose block covers `offset`.
            let rel = offset
                .checked_sub(block_offset)
                .ok_or_else(|| c.corrupt(format!("heap offset {offset} is before the block")))?;
            let mut row_start = 0u64;
            let mut found = None;
            for row in 0..rows {
                let size = self
                    .row_size(row)
                    .ok_or_else(|| c.corrupt("block size overflows"))?;
                let span = size
                    .checked_mul(self.width)
                    .ok_or_else(|| c.corrupt("row size overflows"))?;
                if rel < row_start.saturating_add(span) {
                    found = Some((row, (rel - row_start) / size, row_start, size));
                    break;
                }
                row_start = row_start.saturating_add(span);
            }
            let Some((row, col, row_start, size)) = found else {
                return Err(c.corrupt(format!("heap offset {offset} lies past the block")));
            };
            let index = row * self.width + col;
            c.seek(entries_at)?;
            c.skip(
                usize::try_from(index)
                    .unwrap_or(usize::MAX)
                    .saturating_mul(usize::from(ctx.offset_size)),
            )?;
            let child = c
                .addr()?
                .ok_or_else(|| c.corrupt(format!("heap offset {offset} lies in an unallocated block")))?;
            let child_offset = block_offset
                .checked_add(row_start)
                .and_then(|o| o.checked_add(col * size))
                .ok_or_else(|| c.corrupt("block offset overflows"))?;
            if row < self.max_direct_rows {
                return self.direct(ctx, child, child_offset, size, offset, len);
            }
            // An indirect child spanning `size` bytes has as many rows as
            // it takes for the doubling table to reach that span.
            let first_rows = self.start_block.saturating_mul(self.width);
            let child_rows = log2_exact(size / first_rows.max(1))
                .map(|l| l + 1)
                .ok_or_else(|| c.corrupt("indirect block size is not a power of two"))?;
            if child_rows >= rows {
                return Err(c.corrupt("indirect block is not smaller than its parent"));
            }
            block = (child, child_rows, child_offset);
        }
        Err(corrupt(
            WHAT,
            self.addr,
            format!("indirect blocks nest deeper than {MAX_DEPTH}"),
        ))
    }

    fn direct(
        &self,
        ctx: &FileCtx<'_>,
        addr: u64,
        block_offset: u64,
        size: u64,
        offset: u64,
        len: u64,
    ) -> Result<(u64, u64)> {
        const DWHAT: &str = "fractal heap direct block";
        if size > self.max_direct {
            return Err(corrupt(
                DWHAT,
                addr,
                format!("block of {size} bytes exceeds the maximum"),
            ));
        }
        let mut c = ctx.region(addr, size, DWHAT)?;
        c.signature(b"FHDB")?;
        c.skip(1)?;
        c.raw_offset()?;
        c.skip(self.offset_bytes)?;
        if self.checksummed_blocks {
            c.skip(4)?;
        }
        let header_end = c.pos() - addr;
        let rel = offset.saturating_sub(block_offset);
        if offset < block_offset || rel < header_end || rel.saturating_add(len) > size {
            return Err(c.corrupt(format!(
                "object at heap offset {offset} ({len} bytes) lies outside the block"
            )));
        }
        Ok((addr + rel, len))
    }
}
