//! Chunk indexes: where each chunk of a chunked dataset is stored.

use super::btree1::{self, CHUNK_NODE, child_level};
use super::btree2::{self, CHUNK_RECORDS, FILTERED_CHUNK_RECORDS};
use super::checksum::verify;
use super::cursor::{Budget, FileCtx};
use super::error::{Result, corrupt, unsupported};
use super::messages::ChunkIndex;

/// B-trees deeper than this are corrupt.
const MAX_LEVEL: u8 = 32;

/// One stored chunk.
#[derive(Clone, Debug)]
pub(crate) struct ChunkRef {
    pub addr: u64,
    /// Stored (possibly compressed) size in bytes.
    pub size: u64,
    /// Filters skipped for this chunk.
    pub mask: u32,
    /// Element coordinates of the chunk's first element.
    pub offset: Vec<u64>,
}

/// What the index readers need to know about the dataset.
pub(crate) struct Geometry<'s> {
    pub shape: &'s [u64],
    pub chunk: &'s [u64],
    /// Bytes of one unfiltered chunk.
    pub chunk_bytes: u64,
    pub filtered: bool,
}

impl Geometry<'_> {
    /// Chunks along each dimension.
    fn grid(&self) -> Vec<u64> {
        self.shape
            .iter()
            .zip(self.chunk)
            .map(|(&s, &c)| s.div_ceil(c.max(1)))
            .collect()
    }

    /// Element coordinates of chunk number `index` in row-major order.
    fn offset_of(&self, grid: &[u64], mut index: u64) -> Vec<u64> {
        let mut out = vec![0; grid.len()];
        for ((slot, &n), &c) in out.iter_mut().zip(grid).zip(self.chunk).rev() {
            let n = n.max(1);
            *slot = (index % n).saturating_mul(c);
            index /= n;
        }
        out
    }

    fn count(&self, grid: &[u64], what: &'static str, at: u64) -> Result<u64> {
        grid.iter()
            .try_fold(1u64, |acc, &n| acc.checked_mul(n))
            .ok_or_else(|| corrupt(what, at, "chunk count overflows"))
    }
}

/// Lists the stored chunks of a dataset.
pub(crate) fn list(
    ctx: &FileCtx<'_>,
    index: &ChunkIndex,
    geo: &Geometry<'_>,
    at: u64,
) -> Result<Vec<ChunkRef>> {
    let mut budget = Budget::for_file(ctx);
    let mut out = Vec::new();
    match *index {
        ChunkIndex::BtreeV1 { addr: Some(addr) } => btree_v1(ctx, addr, None, geo, &mut budget, &mut out)?,
        ChunkIndex::Single {
            addr: Some(addr),
            filtered,
        } => {
            let (size, mask) = filtered.unwrap_or((geo.chunk_bytes, 0));
            out.push(ChunkRef {
                addr,
                size,
                mask,
                offset: vec![0; geo.shape.len()],
            });
        }
        ChunkIndex::Implicit { addr: Some(addr) } => {
            let grid = geo.grid();
            let count = geo.count(&grid, "implicit chunk index", addr)?;
            // All chunks are allocated up front, so they must all be there.
            let total = count
                .checked_mul(geo.chunk_bytes)
                .ok_or_else(|| corrupt("implicit chunk index", addr, "size overflows"))?;
            ctx.bytes(addr, total)?;
            for i in 0..count {
                out.push(ChunkRef {
                    addr: addr + i * geo.chunk_bytes,
                    size: geo.chunk_bytes,
                    mask: 0,
                    offset: geo.offset_of(&grid, i),
                });
            }
        }
        ChunkIndex::FixedArray { addr: Some(addr) } => fixed_array(ctx, addr, geo, &mut out)?,
        ChunkIndex::BtreeV2 { addr: Some(addr) } => {
            let record_type = if geo.filtered {
                FILTERED_CHUNK_RECORDS
            } else {
                CHUNK_RECORDS
            };
            let (records, record_size) = btree2::records(ctx, addr, record_type, None, &mut budget)?;
            let rank = geo.shape.len() as u64;
            let fixed = u64::from(ctx.offset_size) + 8 * rank + if geo.filtered { 4 } else { 0 };
            let size_len = record_size
                .checked_sub(fixed)
                .filter(|&l| l <= 8 && (geo.filtered || l == 0))
                .ok_or_else(|| {
                    corrupt(
                        "v2 B-tree chunk index",
                        addr,
                        format!("record size {record_size}"),
                    )
                })?;
            for at in records {
                let mut c = ctx.region(at, record_size, "v2 B-tree chunk record")?;
                let chunk_addr = c.addr()?;
                let (size, mask) = if geo.filtered {
                    (c.uint(usize::try_from(size_len).unwrap_or(8))?, c.u32()?)
                } else {
                    (geo.chunk_bytes, 0)
                };
                let mut offset = Vec::with_capacity(geo.chunk.len());
                for &dim in geo.chunk {
                    offset.push(c.u64()?.saturating_mul(dim));
                }
                if let Some(chunk_addr) = chunk_addr {
                    out.push(ChunkRef {
                        addr: chunk_addr,
                        size,
                        mask,
                        offset,
                    });
                }
            }
        }
        ChunkIndex::Unsupported(feature) => {
            return Err(unsupported("data layout message", at, feature));
        }
        // An index with no address: nothing was ever written.
        _ => {}
    }
    Ok(out)
}

fn btree_v1(
    ctx: &FileCtx<'_>,
    addr: u64,
    level: Option<u8>,
    geo: &Geometry<'_>,
    budget: &mut Budget,
    out: &mut Vec<ChunkRef>,
) -> Result<()> {
    let node = btree1::node(ctx, addr, CHUNK_NODE, level, budget)?;
    let mut c = node.cursor;
    if node.level > MAX_LEVEL {
        return Err(c.corrupt(format!("B-tree level {} exceeds {MAX_LEVEL}", node.level)));
    }
    let rank = geo.shape.len();
    for _ in 0..node.entries {
        budget.spend("v1 B-tree node", addr)?;
        // The key before a child describes the chunk it points to.
        let size = u64::from(c.u32()?);
        let mask = c.u32()?;
        let mut offset = Vec::with_capacity(rank);
        for _ in 0..rank {
            offset.push(c.u64()?);
        }
        c.u64()?; // offset in the element-size dimension, always 0
        let child = c.required_addr("B-tree child")?;
        match child_level(node.level) {
            None => out.push(ChunkRef {
                addr: child,
                size,
                mask,
                offset,
            }),
            Some(l) => btree_v1(ctx, child, Some(l), geo, budget, out)?,
        }
    }
    Ok(())
}

fn fixed_array(ctx: &FileCtx<'_>, addr: u64, geo: &Geometry<'_>, out: &mut Vec<ChunkRef>) -> Result<()> {
    const WHAT: &str = "fixed array header";
    let mut c = ctx.cursor(addr, WHAT)?;
    c.signature(b"FAHD")?;
    let version = c.u8()?;
    if version != 0 {
        return Err(c.corrupt(format!("unknown version {version}")));
    }
    let client = c.u8()?;
    let entry_size = u64::from(c.u8()?);
    let page_bits = c.u8()?;
    let entries = c.length()?;
    let block = c.addr()?;
    verify(ctx, WHAT, addr, c.pos() - addr)?;
    let filtered = client == 1;
    let addr_len = u64::from(ctx.offset_size);
    let size_len = if filtered {
        entry_size
            .checked_sub(addr_len + 4)
            .filter(|&l| (1..=8).contains(&l))
            .ok_or_else(|| c.corrupt(format!("entry size {entry_size} for filtered chunks")))?
    } else if entry_size == addr_len {
        0
    } else {
        return Err(c.corrupt(format!("entry size {entry_size} for unfiltered chunks")));
    };
    if filtered != geo.filtered || client > 1 {
        return Err(c.corrupt(format!("client ID {client} does not match the dataset's filters")));
    }
    let grid = geo.grid();
    if entries < geo.count(&grid, WHAT, addr)? {
        return Err(c.corrupt(format!("{entries} entries for more chunks than that")));
    }
    let Some(block) = block else { return Ok(()) };

    const DWHAT: &str = "fixed array data block";
    let mut d = ctx.cursor(block, DWHAT)?;
    d.signature(b"FADB")?;
    d.skip(2)?; // version and client ID
    d.raw_offset()?; // header address
    // Entries are checked against the file as they are read, so a corrupt
    // count cannot make this loop allocate or spin beyond the input.
    let mut entry = |c: &mut super::cursor::Cursor<'_>, i: u64| -> Result<()> {
        let chunk_addr = c.addr()?;
        let (size, mask) = if filtered {
            (c.uint(usize::try_from(size_len).unwrap_or(8))?, c.u32()?)
        } else {
            (geo.chunk_bytes, 0)
        };
        if let Some(chunk_addr) = chunk_addr {
            out.push(ChunkRef {
                addr: chunk_addr,
                size,
                mask,
                offset: geo.offset_of(&grid, i),
            });
        }
        Ok(())
    };
    let page_len = 1u64.checked_shl(u32::from(page_bits)).unwrap_or(u64::MAX);
    if entries <= page_len {
        let stored = entries;
        for i in 0..stored {
            entry(&mut d, i)?;
        }
        verify(ctx, DWHAT, block, d.pos() - block)?;
        return Ok(());
    }
    // Paged: a bitmap of initialised pages, a checksum, then the pages, each
    // followed by its own checksum.
    let pages = entries.div_ceil(page_len);
    let bitmap = d.take_u64(pages.div_ceil(8))?;
    verify(ctx, DWHAT, block, d.pos() - block)?;
    d.skip(4)?;
    let mut page_at = d.pos();
    for p in 0..pages {
        let first = p * page_len;
        let n = page_len.min(entries - first);
        let page_bytes = n
            .checked_mul(entry_size)
            .ok_or_else(|| corrupt(DWHAT, block, "page size overflows"))?;
        let byte = bitmap
            .get(usize::try_from(p / 8).unwrap_or(usize::MAX))
            .copied()
            .unwrap_or(0);
        if byte & (0x80 >> (p % 8)) != 0 {
            let mut pc = ctx.region(page_at, page_bytes, "fixed array data block page")?;
            for i in 0..n {
                entry(&mut pc, first + i)?;
            }
            verify(ctx, "fixed array data block page", page_at, page_bytes)?;
        }
        page_at = page_at
            .checked_add(page_bytes)
            .and_then(|o| o.checked_add(4))
            .ok_or_else(|| corrupt(DWHAT, block, "page offset overflows"))?;
    }
    Ok(())
}
