//! Local heaps (`HEAP`), which hold the member names of old-style groups.

use super::cursor::FileCtx;
use super::error::{Result, corrupt};

const WHAT: &str = "local heap";

/// The data segment of a local heap.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LocalHeap<'a> {
    addr: u64,
    data: &'a [u8],
}

impl<'a> LocalHeap<'a> {
    pub fn read(ctx: &FileCtx<'a>, addr: u64) -> Result<Self> {
        let mut c = ctx.cursor(addr, WHAT)?;
        c.signature(b"HEAP")?;
        let version = c.u8()?;
        if version != 0 {
            return Err(c.corrupt(format!("unknown version {version}")));
        }
        c.skip(3)?;
        let size = c.length()?;
        let _free_list = c.length()?;
        let data_addr = c.required_addr("data segment")?;
        Ok(LocalHeap {
            addr,
            data: ctx.bytes(data_addr, size)?,
        })
    }

    /// The NUL-terminated string at `offset` in the data segment.
    pub fn string(&self, offset: u64) -> Result<&'a [u8]> {
        let rest = usize::try_from(offset)
            .ok()
            .and_then(|o| self.data.get(o..))
            .ok_or_else(|| {
                corrupt(
                    WHAT,
                    self.addr,
                    format!("string offset {offset} is past the data segment"),
                )
            })?;
        let end = rest.iter().position(|&b| b == 0).ok_or_else(|| {
            corrupt(
                WHAT,
                self.addr,
                format!("string at offset {offset} is not terminated"),
            )
        })?;
        Ok(rest.get(..end).unwrap_or_default())
    }
}
