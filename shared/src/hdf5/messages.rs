//! Decoders for the header messages the reader uses.

use super::cursor::Cursor;
use super::error::{Result, unsupported};

/// HDF5 allows at most 32 dimensions.
const MAX_RANK: usize = 32;
/// HDF5 allows at most 32 filters in a pipeline.
const MAX_FILTERS: usize = 32;

/// A dataspace: its shape, or "null" (no elements at all).
#[derive(Clone, Debug)]
pub(crate) struct Dataspace {
    pub shape: Vec<u64>,
    pub null: bool,
}

pub(crate) fn dataspace(c: &mut Cursor<'_>) -> Result<Dataspace> {
    let version = c.u8()?;
    let rank = usize::from(c.u8()?);
    let flags = c.u8()?;
    let null = match version {
        1 => {
            c.skip(5)?;
            false
        }
        2 => match c.u8()? {
            0 | 1 => false,
            2 => true,
            t => return Err(c.corrupt(format!("unknown dataspace type {t}"))),
        },
        v => return Err(c.corrupt(format!("unknown version {v}"))),
    };
    if rank > MAX_RANK {
        return Err(c.corrupt(format!("rank {rank} exceeds the HDF5 maximum of {MAX_RANK}")));
    }
    let shape = (0..rank).map(|_| c.length()).collect::<Result<Vec<_>>>()?;
    // Maximum dimensions (flags bit 0) follow but are not needed to read.
    let _ = flags;
    Ok(Dataspace { shape, null })
}

/// Where a chunked dataset keeps its chunk index.
#[derive(Clone, Debug)]
pub(crate) enum ChunkIndex {
    /// Version 1 B-tree (layout version 3).
    BtreeV1 { addr: Option<u64> },
    /// One chunk holding the whole dataset.
    Single {
        addr: Option<u64>,
        /// Stored size and filter mask when the chunk is filtered.
        filtered: Option<(u64, u32)>,
    },
    /// Chunks laid out one after another, unfiltered.
    Implicit { addr: Option<u64> },
    /// Fixed array of chunk addresses.
    FixedArray { addr: Option<u64> },
    /// Version 2 B-tree of chunk records.
    BtreeV2 { addr: Option<u64> },
    /// An index this reader does not decode; names it.
    Unsupported(&'static str),
}

/// The data layout message, decoded.
#[derive(Clone, Debug)]
pub(crate) enum Layout {
    /// Data stored in the message itself.
    Compact { offset: u64, size: u64 },
    /// Data in one block; `addr` is `None` when never written.
    Contiguous { addr: Option<u64>, size: u64 },
    Chunked {
        index: ChunkIndex,
        /// Chunk dimensions in elements (without the element-size entry).
        dims: Vec<u64>,
        /// Layout v4 flag: partial edge chunks are stored unfiltered.
        unfiltered_edges: bool,
    },
}

pub(crate) fn layout(c: &mut Cursor<'_>) -> Result<Layout> {
    let at = c.start();
    let version = c.u8()?;
    if version == 1 || version == 2 {
        return Err(unsupported(
            c.what(),
            at,
            format!("data layout message version {version}"),
        ));
    }
    // Version 5 (HDF5 2.0) has the same structure as version 4; only the
    // width of filtered chunk sizes inside the index changes, and the index
    // readers take that width from the index's own entry sizes.
    if !(3..=5).contains(&version) {
        return Err(c.corrupt(format!("unknown version {version}")));
    }
    match c.u8()? {
        0 => {
            let size = u64::from(c.u16()?);
            let offset = c.pos();
            c.take_u64(size)?;
            Ok(Layout::Compact { offset, size })
        }
        1 => {
            let addr = c.addr()?;
            let size = c.length()?;
            Ok(Layout::Contiguous { addr, size })
        }
        2 if version == 3 => {
            let dimensionality = usize::from(c.u8()?);
            let addr = c.addr()?;
            let dims = chunk_dims(c, dimensionality, 4)?;
            Ok(Layout::Chunked {
                index: ChunkIndex::BtreeV1 { addr },
                dims,
                unfiltered_edges: false,
            })
        }
        2 => {
            let flags = c.u8()?;
            let dimensionality = usize::from(c.u8()?);
            let enc = usize::from(c.u8()?);
            if !(1..=8).contains(&enc) {
                return Err(c.corrupt(format!("chunk dimension size {enc} is out of range")));
            }
            let dims = chunk_dims(c, dimensionality, enc)?;
            let index_type = c.u8()?;
            let index = match index_type {
                1 => {
                    let filtered = if flags & 0x02 != 0 {
                        Some((c.length()?, c.u32()?))
                    } else {
                        None
                    };
                    ChunkIndex::Single {
                        addr: c.addr()?,
                        filtered,
                    }
                }
                2 => ChunkIndex::Implicit { addr: c.addr()? },
                3 => {
                    c.skip(1)?; // page bits, read again from the array header
                    ChunkIndex::FixedArray { addr: c.addr()? }
                }
                4 => ChunkIndex::Unsupported("the extensible array chunk index"),
                5 => {
                    c.skip(6)?; // node size, split and merge percent
                    ChunkIndex::BtreeV2 { addr: c.addr()? }
                }
                t => return Err(c.corrupt(format!("unknown chunk index type {t}"))),
            };
            Ok(Layout::Chunked {
                index,
                dims,
                unfiltered_edges: flags & 0x01 != 0,
            })
        }
        3 => Err(unsupported(c.what(), at, "virtual dataset layout")),
        class => Err(c.corrupt(format!("unknown layout class {class}"))),
    }
}

/// Reads `dimensionality` chunk dimensions of `enc` bytes each; the last is
/// the element size, which the datatype already gives, so it is dropped.
fn chunk_dims(c: &mut Cursor<'_>, dimensionality: usize, enc: usize) -> Result<Vec<u64>> {
    if !(2..=MAX_RANK + 1).contains(&dimensionality) {
        return Err(c.corrupt(format!("chunk dimensionality {dimensionality} is out of range")));
    }
    let mut dims = (0..dimensionality)
        .map(|_| c.uint(enc))
        .collect::<Result<Vec<_>>>()?;
    dims.pop();
    if dims.contains(&0) {
        return Err(c.corrupt("a chunk dimension is zero"));
    }
    Ok(dims)
}

/// One filter of a pipeline.
#[derive(Clone, Debug)]
pub(crate) struct Filter {
    pub id: u16,
    pub name: String,
    pub client_data: Vec<u32>,
}

pub(crate) fn filter_pipeline(c: &mut Cursor<'_>) -> Result<Vec<Filter>> {
    let version = c.u8()?;
    let count = usize::from(c.u8()?);
    if version != 1 && version != 2 {
        return Err(c.corrupt(format!("unknown version {version}")));
    }
    if count > MAX_FILTERS {
        return Err(c.corrupt(format!(
            "{count} filters exceed the HDF5 maximum of {MAX_FILTERS}"
        )));
    }
    if version == 1 {
        c.skip(6)?;
    }
    let mut filters = Vec::with_capacity(count);
    for _ in 0..count {
        let id = c.u16()?;
        let name_len = if version == 1 || id >= 256 {
            usize::from(c.u16()?)
        } else {
            0
        };
        let _flags = c.u16()?;
        let values = usize::from(c.u16()?);
        let name = c.take(name_len)?;
        if version == 1 {
            c.align(8)?;
        }
        let name = name.split(|&b| b == 0).next().unwrap_or_default();
        let client_data = (0..values).map(|_| c.u32()).collect::<Result<Vec<_>>>()?;
        if version == 1 && values % 2 == 1 {
            c.skip(4)?;
        }
        filters.push(Filter {
            id,
            name: String::from_utf8_lossy(name).into_owned(),
            client_data,
        });
    }
    Ok(filters)
}

/// Where a link points.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum LinkTarget {
    /// Object header address (absolute).
    Hard(u64),
    /// Path, absolute or relative to the group holding the link.
    Soft(String),
    /// File name and path inside that file.
    External(String, String),
}

/// A named link in a group.
#[derive(Clone, Debug)]
pub(crate) struct Link {
    pub name: String,
    pub target: LinkTarget,
}

pub(crate) fn utf8(c: &Cursor<'_>, bytes: &[u8], field: &str) -> Result<String> {
    String::from_utf8(bytes.to_vec()).map_err(|_| c.corrupt(format!("{field} is not valid UTF-8")))
}

pub(crate) fn link(c: &mut Cursor<'_>) -> Result<Link> {
    let version = c.u8()?;
    if version != 1 {
        return Err(c.corrupt(format!("unknown version {version}")));
    }
    let flags = c.u8()?;
    let link_type = if flags & 0x08 != 0 { c.u8()? } else { 0 };
    if flags & 0x04 != 0 {
        c.skip(8)?; // creation order
    }
    if flags & 0x10 != 0 {
        c.skip(1)?; // character set
    }
    let name_len = c.uint(1 << (flags & 0x03))?;
    let name_bytes = c.take_u64(name_len)?;
    let name = utf8(c, name_bytes, "link name")?;
    if name.is_empty() || name.contains('/') {
        return Err(c.corrupt(format!("invalid link name {name:?}")));
    }
    let target = match link_type {
        0 => LinkTarget::Hard(c.required_addr("hard link")?),
        1 => {
            let len = usize::from(c.u16()?);
            let bytes = c.take(len)?;
            LinkTarget::Soft(utf8(c, bytes, "soft link value")?)
        }
        64 => {
            let len = usize::from(c.u16()?);
            let bytes = c.take(len)?;
            // A version/flags byte, then two NUL-terminated strings.
            let mut parts = bytes.get(1..).unwrap_or_default().split(|&b| b == 0);
            let file = String::from_utf8_lossy(parts.next().unwrap_or_default()).into_owned();
            let path = String::from_utf8_lossy(parts.next().unwrap_or_default()).into_owned();
            LinkTarget::External(file, path)
        }
        t => {
            return Err(unsupported(
                c.what(),
                c.start(),
                format!("user-defined link type {t}"),
            ));
        }
    };
    Ok(Link { name, target })
}

/// The link info message: where dense link storage lives, if anywhere.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LinkInfo {
    pub heap: Option<u64>,
    pub name_index: Option<u64>,
}

pub(crate) fn link_info(c: &mut Cursor<'_>) -> Result<LinkInfo> {
    let version = c.u8()?;
    if version != 0 {
        return Err(c.corrupt(format!("unknown version {version}")));
    }
    let flags = c.u8()?;
    if flags & 0x01 != 0 {
        c.skip(8)?; // maximum creation index
    }
    Ok(LinkInfo {
        heap: c.addr()?,
        name_index: c.addr()?,
    })
}

/// The symbol table message of an old-style group.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SymbolTable {
    pub btree: u64,
    pub heap: u64,
}

pub(crate) fn symbol_table(c: &mut Cursor<'_>) -> Result<SymbolTable> {
    Ok(SymbolTable {
        btree: c.required_addr("group B-tree")?,
        heap: c.required_addr("group local heap")?,
    })
}
