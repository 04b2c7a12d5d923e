//! The global heap (`GCOL` collections), which holds variable-length data.

use std::collections::HashMap;
use std::collections::hash_map::Entry;

use super::cursor::FileCtx;
use super::error::{Result, corrupt};

const WHAT: &str = "global heap collection";

/// Objects of the collections read so far, by collection address and
/// object index; reading a string array touches each collection once.
#[derive(Default)]
pub(crate) struct GlobalHeap<'a> {
    collections: HashMap<u64, HashMap<u16, &'a [u8]>>,
}

impl<'a> GlobalHeap<'a> {
    /// The bytes of object `index` in the collection at `addr`.
    pub fn object(&mut self, ctx: &FileCtx<'a>, addr: u64, index: u32) -> Result<&'a [u8]> {
        let objects = match self.collections.entry(addr) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => e.insert(read_collection(ctx, addr)?),
        };
        u16::try_from(index)
            .ok()
            .and_then(|i| objects.get(&i))
            .copied()
            .ok_or_else(|| corrupt(WHAT, addr, format!("no object with index {index}")))
    }
}

fn read_collection<'a>(ctx: &FileCtx<'a>, addr: u64) -> Result<HashMap<u16, &'a [u8]>> {
    let mut c = ctx.cursor(addr, WHAT)?;
    c.signature(b"GCOL")?;
    let version = c.u8()?;
    if version != 1 {
        return Err(c.corrupt(format!("unknown version {version}")));
    }
    c.skip(3)?;
    let size = c.length()?;
    // The library rounds the collection header up to a multiple of 8.
    let header_len = (c.pos() - addr).div_ceil(8) * 8;
    if size < header_len {
        return Err(c.corrupt(format!("collection size {size} is smaller than its header")));
    }
    let mut c = ctx.region(addr, size, WHAT)?;
    c.seek(addr + header_len)?;
    // Object headers, like the collection header, are rounded up to a
    // multiple of 8 bytes (16 with 8-byte lengths, 16 with 4-byte ones).
    let object_header = (8 + usize::from(ctx.length_size)).div_ceil(8) * 8;
    let header_pad = object_header - 8 - usize::from(ctx.length_size);
    let mut objects = HashMap::new();
    // Each pass consumes at least one object header, so this ends.
    while c.remaining() >= object_header {
        let index = c.u16()?;
        let _refcount = c.u16()?;
        c.skip(4)?;
        let len = c.length()?;
        c.skip(header_pad)?;
        if index == 0 {
            // Free space runs to the end of the collection.
            break;
        }
        let data = c.take_u64(len)?;
        objects.insert(index, data);
        // Object data is padded to a multiple of 8 too.
        let pad = usize::try_from(len.wrapping_neg() % 8).unwrap_or(0);
        c.skip(pad.min(c.remaining()))?;
    }
    Ok(objects)
}
