//! Datasets: reading their elements and converting them.

use std::collections::HashSet;

use super::chunks::{self, Geometry};
use super::cursor::{FileCtx, to_usize};
use super::datatype::{ByteOrder, DataType, StringPadding};
use super::error::{Hdf5Error, Result, corrupt, limit};
use super::filters;
use super::global_heap::GlobalHeap;
use super::messages::{self, Filter, Layout};
use super::object_header::{MSG_DATASPACE, MSG_DATATYPE, MSG_FILTERS, MSG_LAYOUT, ObjectHeader};

/// Data not stored byte for byte in the file (chunked, or never written) may
/// decode to at most this many times the input size, plus [`EXTRA_BYTES`].
/// Deflate cannot expand by more than about 1032:1, so only datasets that
/// are mostly never-written chunks are refused.
pub const MAX_EXPANSION: u64 = 1032;
/// Slack added to the expansion limit for small files.
pub const EXTRA_BYTES: u64 = 1 << 20;

/// A dataset's metadata; its elements are read on demand.
#[derive(Clone, Debug)]
pub struct Dataset<'a> {
    /// The path it was opened by.
    pub path: String,
    /// Dimensions; empty for a scalar.
    pub shape: Vec<u64>,
    /// Element type.
    pub dtype: DataType,
    ctx: FileCtx<'a>,
    null_space: bool,
    layout: Layout,
    filters: Vec<Filter>,
    header_addr: u64,
    elem_size: usize,
}

impl<'a> Dataset<'a> {
    pub(crate) fn open(ctx: FileCtx<'a>, path: &str, header: &ObjectHeader) -> Result<Self> {
        let need = |kind: u16, name: &str| {
            header.find(kind).ok_or_else(|| {
                corrupt(
                    "object header",
                    header.addr,
                    format!("dataset has no {name} message"),
                )
            })
        };
        let space =
            messages::dataspace(&mut need(MSG_DATASPACE, "dataspace")?.body(&ctx, "dataspace message")?)?;
        let mut c = need(MSG_DATATYPE, "datatype")?.body(&ctx, "datatype message")?;
        let dtype = super::datatype::parse(&mut c, ctx.offset_size)?;
        let layout =
            messages::layout(&mut need(MSG_LAYOUT, "data layout")?.body(&ctx, "data layout message")?)?;
        let filters = match header.find(MSG_FILTERS) {
            Some(m) => messages::filter_pipeline(&mut m.body(&ctx, "filter pipeline message")?)?,
            None => Vec::new(),
        };
        if let Layout::Chunked { dims, .. } = &layout
            && dims.len() != space.shape.len()
        {
            return Err(corrupt(
                "data layout message",
                header.addr,
                format!(
                    "chunks have rank {}, the dataspace {}",
                    dims.len(),
                    space.shape.len()
                ),
            ));
        }
        Ok(Dataset {
            path: path.to_owned(),
            shape: space.shape,
            elem_size: dtype.element_size(),
            dtype,
            ctx,
            null_space: space.null,
            layout,
            filters,
            header_addr: header.addr,
        })
    }

    /// Number of elements (1 for a scalar, 0 for an empty dataset).
    #[must_use]
    pub fn len(&self) -> u64 {
        if self.null_space {
            return 0;
        }
        // Saturating: an overflowing shape is caught when reading.
        self.shape.iter().fold(1u64, |acc, &d| acc.saturating_mul(d))
    }

    /// True when the dataset has no elements.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn mismatch(&self, detail: String) -> Hdf5Error {
        Hdf5Error::Dataset {
            path: self.path.clone(),
            detail,
        }
    }

    fn total_bytes(&self) -> Result<u64> {
        let mut n = if self.null_space { 0 } else { 1u64 };
        for &d in &self.shape {
            n = n
                .checked_mul(d)
                .ok_or_else(|| corrupt("dataspace", self.header_addr, "element count overflows"))?;
        }
        n.checked_mul(self.elem_size as u64)
            .ok_or_else(|| corrupt("dataspace", self.header_addr, "data size overflows"))
    }

    /// The stored bytes of every element, in row-major order.
    fn raw(&self) -> Result<Vec<u8>> {
        let total = self.total_bytes()?;
        match &self.layout {
            Layout::Compact { offset, size } => {
                if *size < total {
                    return Err(corrupt(
                        "data layout message",
                        self.header_addr,
                        format!("compact data has {size} bytes, the dataset needs {total}"),
                    ));
                }
                Ok(self.ctx.bytes(*offset, total)?.to_vec())
            }
            Layout::Contiguous { addr, size } => {
                if total == 0 {
                    return Ok(Vec::new());
                }
                let Some(addr) = addr else {
                    // Never written: every element has the fill value, which
                    // is zero unless set otherwise (fill values are ignored).
                    return self.zeroed(total);
                };
                if *size < total {
                    return Err(corrupt(
                        "data layout message",
                        self.header_addr,
                        format!("contiguous storage has {size} bytes, the dataset needs {total}"),
                    ));
                }
                Ok(self.ctx.bytes(*addr, total)?.to_vec())
            }
            Layout::Chunked {
                index,
                dims,
                unfiltered_edges,
            } => self.read_chunked(total, index, dims, *unfiltered_edges),
        }
    }

    fn zeroed(&self, total: u64) -> Result<Vec<u8>> {
        let cap = self
            .ctx
            .len()
            .saturating_mul(MAX_EXPANSION)
            .saturating_add(EXTRA_BYTES);
        if total > cap {
            return Err(limit(
                "dataset",
                self.header_addr,
                format!("{total} bytes of data would be more than {MAX_EXPANSION} times the file size"),
            ));
        }
        Ok(vec![0; to_usize(total, "dataset", self.header_addr)?])
    }

    fn read_chunked(
        &self,
        total: u64,
        index: &messages::ChunkIndex,
        chunk: &[u64],
        unfiltered_edges: bool,
    ) -> Result<Vec<u8>> {
        filters::check_supported(&self.filters, self.header_addr)?;
        let mut out = self.zeroed(total)?;
        if total == 0 {
            return Ok(out);
        }
        let elem = self.elem_size as u64;
        let chunk_elems = chunk
            .iter()
            .try_fold(1u64, |acc, &d| acc.checked_mul(d))
            .ok_or_else(|| corrupt("data layout message", self.header_addr, "chunk size overflows"))?;
        let chunk_bytes = chunk_elems
            .checked_mul(elem)
            .ok_or_else(|| corrupt("data layout message", self.header_addr, "chunk size overflows"))?;
        // A chunk bigger than the whole (limited) output is corrupt; this
        // also bounds the buffer each chunk decodes into.
        let max_chunk = (out.len() as u64)
            .max(self.ctx.len())
            .saturating_mul(MAX_EXPANSION);
        if chunk_bytes > max_chunk {
            return Err(limit(
                "data layout message",
                self.header_addr,
                format!("chunks of {chunk_bytes} bytes are implausibly large"),
            ));
        }
        let chunk_len = to_usize(chunk_bytes, "data layout message", self.header_addr)?;
        let geo = Geometry {
            shape: &self.shape,
            chunk,
            chunk_bytes,
            filtered: !self.filters.is_empty(),
        };
        // Each grid cell may hold one chunk: decoding a cell twice (as a
        // corrupt index can ask) would let a small file cost unbounded work.
        let mut seen = HashSet::new();
        for chunk_ref in chunks::list(&self.ctx, index, &geo, self.header_addr)? {
            let at = chunk_ref.addr;
            let mut cell = 0u64;
            let mut outside = false;
            for ((&o, &c), &s) in chunk_ref.offset.iter().zip(chunk).zip(&self.shape) {
                if o % c != 0 {
                    return Err(corrupt(
                        "chunk",
                        at,
                        format!("offset {o} is not a multiple of the chunk size {c}"),
                    ));
                }
                outside |= o >= s;
                cell = cell
                    .checked_mul(s.div_ceil(c))
                    .and_then(|v| v.checked_add(o / c))
                    .ok_or_else(|| corrupt("chunk", at, "chunk position overflows"))?;
            }
            if outside {
                // Left over from a larger extent; holds no live data.
                continue;
            }
            if !seen.insert(cell) {
                return Err(corrupt("chunk", at, "two chunks claim the same position"));
            }
            let edge = chunk_ref
                .offset
                .iter()
                .zip(chunk)
                .zip(&self.shape)
                .any(|((&o, &c), &s)| o.saturating_add(c) > s);
            let data = if self.filters.is_empty() || (unfiltered_edges && edge) {
                self.ctx.bytes(chunk_ref.addr, chunk_bytes)?.to_vec()
            } else {
                let stored = self.ctx.bytes(chunk_ref.addr, chunk_ref.size)?;
                filters::decode(
                    &self.filters,
                    chunk_ref.mask,
                    stored,
                    chunk_len,
                    self.elem_size,
                    chunk_ref.addr,
                )?
            };
            copy_chunk(
                &mut out,
                &self.shape,
                &data,
                chunk,
                &chunk_ref.offset,
                self.elem_size,
            )
            .ok_or_else(|| corrupt("chunk", chunk_ref.addr, "chunk offset does not fit the dataset"))?;
        }
        Ok(out)
    }

    /// The stored bytes of every element, row-major; for an opaque scalar
    /// (numpy `np.void`) this is the blob itself.
    ///
    /// # Errors
    /// [`Hdf5Error::Dataset`] when the datatype does not fit; an error
    /// wrapped in [`Hdf5Error::In`] when the data cannot be read.
    pub fn read_bytes(&self) -> Result<Vec<u8>> {
        if let DataType::VarString { .. } = self.dtype {
            return Err(self.mismatch(format!("datatype is {}, which has no fixed bytes", self.dtype)));
        }
        self.raw().map_err(|e| e.at(&self.path))
    }

    /// Elements as `f64`, from floating-point or integer types of either
    /// byte order (64-bit integers beyond 2^53 are rounded).
    ///
    /// # Errors
    /// [`Hdf5Error::Dataset`] when the datatype does not fit; an error
    /// wrapped in [`Hdf5Error::In`] when the data cannot be read.
    pub fn read_f64(&self) -> Result<Vec<f64>> {
        let convert = numeric(&self.dtype)
            .ok_or_else(|| self.mismatch(format!("datatype is {}, expected a number", self.dtype)))?;
        let raw = self.raw().map_err(|e| e.at(&self.path))?;
        Ok(raw
            .chunks_exact(self.elem_size.max(1))
            .map(|b| convert.f64(b))
            .collect())
    }

    /// Elements as `i64`, from integer types (not floating point, which
    /// would need rounding).
    ///
    /// # Errors
    /// [`Hdf5Error::Dataset`] when the datatype does not fit; an error
    /// wrapped in [`Hdf5Error::In`] when the data cannot be read.
    pub fn read_i64(&self) -> Result<Vec<i64>> {
        let convert = match numeric(&self.dtype) {
            Some(c @ Numeric::Int { .. }) => c,
            _ => {
                return Err(self.mismatch(format!("datatype is {}, expected an integer", self.dtype)));
            }
        };
        let raw = self.raw().map_err(|e| e.at(&self.path))?;
        raw.chunks_exact(self.elem_size.max(1))
            .enumerate()
            .map(|(i, b)| {
                convert
                    .i64(b)
                    .ok_or_else(|| self.mismatch(format!("element {i} does not fit in an i64")))
            })
            .collect()
    }

    /// Elements as strings, from fixed-length or variable-length string
    /// types; the bytes must be valid UTF-8.
    ///
    /// # Errors
    /// [`Hdf5Error::Dataset`] when the datatype does not fit; an error
    /// wrapped in [`Hdf5Error::In`] when the data cannot be read.
    pub fn read_strings(&self) -> Result<Vec<String>> {
        let raw = match self.dtype {
            DataType::FixedString { .. } | DataType::VarString { .. } => {
                self.raw().map_err(|e| e.at(&self.path))?
            }
            _ => {
                return Err(self.mismatch(format!("datatype is {}, expected a string", self.dtype)));
            }
        };
        let mut heap = GlobalHeap::default();
        let mut out = Vec::new();
        // Every string has its own heap object, so together they cannot be
        // longer than the file; a corrupt file that points many elements at
        // one big object must not multiply it.
        let mut left = self.ctx.len().saturating_add(EXTRA_BYTES);
        for (i, elem) in raw.chunks_exact(self.elem_size.max(1)).enumerate() {
            let bytes = match self.dtype {
                DataType::FixedString { padding, .. } => trim(elem, padding),
                DataType::VarString { padding, .. } => trim(
                    self.vlen_bytes(elem, &mut heap).map_err(|e| e.at(&self.path))?,
                    padding,
                ),
                _ => &[],
            };
            left = left.checked_sub(bytes.len() as u64).ok_or_else(|| {
                limit(
                    "dataset",
                    self.header_addr,
                    "strings add up to more bytes than the file has",
                )
                .at(&self.path)
            })?;
            let s = std::str::from_utf8(bytes)
                .map_err(|_| self.mismatch(format!("string element {i} is not valid UTF-8")))?;
            out.push(s.to_owned());
        }
        Ok(out)
    }

    /// Follows one variable-length element (length, collection address,
    /// object index) into the global heap.
    fn vlen_bytes(&self, elem: &[u8], heap: &mut GlobalHeap<'a>) -> Result<&'a [u8]> {
        let field = |from: usize, len: usize| -> u64 {
            elem.get(from..from + len)
                .unwrap_or_default()
                .iter()
                .rev()
                .fold(0u64, |acc, &b| (acc << 8) | u64::from(b))
        };
        let osize = usize::from(self.ctx.offset_size);
        let len = field(0, 4);
        let raw_addr = field(4, osize);
        let index = u32::try_from(field(4 + osize, 4)).unwrap_or(u32::MAX);
        if len == 0 {
            return Ok(&[]);
        }
        let addr = self
            .ctx
            .absolute(raw_addr, self.header_addr)?
            .filter(|_| raw_addr != 0)
            .ok_or_else(|| {
                corrupt(
                    "variable-length element",
                    self.header_addr,
                    "has data but no heap address",
                )
            })?;
        let object = heap.object(&self.ctx, addr, index)?;
        object
            .get(..to_usize(len, "variable-length element", addr)?)
            .ok_or_else(|| {
                corrupt(
                    "global heap collection",
                    addr,
                    format!("object {index} is shorter than {len} bytes"),
                )
            })
    }
}

fn trim(bytes: &[u8], padding: StringPadding) -> &[u8] {
    match padding {
        StringPadding::NullTerminate => bytes.split(|&b| b == 0).next().unwrap_or_default(),
        StringPadding::NullPad => {
            let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |p| p + 1);
            bytes.get(..end).unwrap_or_default()
        }
        StringPadding::SpacePad => {
            let end = bytes.iter().rposition(|&b| b != b' ').map_or(0, |p| p + 1);
            bytes.get(..end).unwrap_or_default()
        }
    }
}

/// How to convert the elements of a numeric type.
#[derive(Clone, Copy)]
enum Numeric {
    Int {
        size: usize,
        signed: bool,
        order: ByteOrder,
    },
    Float {
        size: usize,
        order: ByteOrder,
    },
}

impl Numeric {
    /// The integer value, sign-extended from the type's width.
    fn int(size: usize, signed: bool, order: ByteOrder, b: &[u8]) -> u64 {
        let word = uint(b, order);
        if signed && (1..8).contains(&size) {
            let shift = 64 - 8 * size as u32;
            (((word << shift) as i64) >> shift) as u64
        } else {
            word
        }
    }

    fn f64(self, b: &[u8]) -> f64 {
        match self {
            Numeric::Int { size, signed, order } => {
                let v = Self::int(size, signed, order, b);
                if signed { v as i64 as f64 } else { v as f64 }
            }
            Numeric::Float { size, order } => {
                let bits = uint(b, order);
                match size {
                    2 => f16_to_f64(bits as u16),
                    4 => f64::from(f32::from_bits(bits as u32)),
                    _ => f64::from_bits(bits),
                }
            }
        }
    }

    fn i64(self, b: &[u8]) -> Option<i64> {
        match self {
            Numeric::Int { size, signed, order } => {
                let v = Self::int(size, signed, order, b);
                if signed {
                    Some(v as i64)
                } else {
                    i64::try_from(v).ok()
                }
            }
            Numeric::Float { .. } => None,
        }
    }
}

fn numeric(dtype: &DataType) -> Option<Numeric> {
    match dtype {
        DataType::Enum { base } => numeric(base),
        &DataType::Integer { size, signed, order } => Some(Numeric::Int { size, signed, order }),
        &DataType::Float { size, order } => Some(Numeric::Float { size, order }),
        _ => None,
    }
}

fn uint(bytes: &[u8], order: ByteOrder) -> u64 {
    let fold = |acc: u64, &b: &u8| (acc << 8) | u64::from(b);
    match order {
        ByteOrder::Little => bytes.iter().rev().fold(0, fold),
        ByteOrder::Big => bytes.iter().fold(0, fold),
    }
}

fn f16_to_f64(h: u16) -> f64 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((h >> 10) & 0x1f);
    let frac = f64::from(h & 0x03ff);
    match exp {
        0 => sign * frac * 2f64.powi(-24),
        31 if frac == 0.0 => sign * f64::INFINITY,
        31 => f64::NAN,
        _ => sign * (1.0 + frac / 1024.0) * 2f64.powi(exp - 15),
    }
}

/// Copies the part of a decoded chunk that lies inside the dataset into
/// `out`. Returns `None` when the offsets do not fit.
fn copy_chunk(
    out: &mut [u8],
    shape: &[u64],
    chunk: &[u8],
    dims: &[u64],
    offset: &[u64],
    elem: usize,
) -> Option<()> {
    let rank = shape.len();
    if offset.len() != rank || dims.len() != rank {
        return None;
    }
    if rank == 0 || offset.iter().zip(shape).any(|(&o, &s)| o >= s) {
        // Chunks entirely outside the current extent hold no live data.
        return Some(());
    }
    // Extent of the chunk inside the dataset, per dimension.
    let extent: Vec<u64> = (0..rank)
        .map(|d| Some(dims.get(d)?.min(&(shape.get(d)? - offset.get(d)?))).copied())
        .collect::<Option<_>>()?;
    let row = usize::try_from(*extent.last()?).ok()?.checked_mul(elem)?;
    let mut idx = vec![0u64; rank];
    loop {
        // Linear element index in the chunk and in the dataset.
        let (mut in_chunk, mut in_out) = (0u64, 0u64);
        for d in 0..rank {
            let i = *idx.get(d)?;
            in_chunk = in_chunk.checked_mul(*dims.get(d)?)?.checked_add(i)?;
            in_out = in_out
                .checked_mul(*shape.get(d)?)?
                .checked_add(offset.get(d)?.checked_add(i)?)?;
        }
        let src = usize::try_from(in_chunk).ok()?.checked_mul(elem)?;
        let dst = usize::try_from(in_out).ok()?.checked_mul(elem)?;
        out.get_mut(dst..dst.checked_add(row)?)?
            .copy_from_slice(chunk.get(src..src.checked_add(row)?)?);
        // Advance the index over every dimension but the last.
        let mut d = rank - 1;
        loop {
            if d == 0 {
                return Some(());
            }
            d -= 1;
            let slot = idx.get_mut(d)?;
            *slot += 1;
            if *slot < *extent.get(d)? {
                break;
            }
            *slot = 0;
        }
    }
}
