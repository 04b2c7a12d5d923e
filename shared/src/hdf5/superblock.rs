//! Finding and decoding the superblock.

use super::checksum::verify;
use super::cursor::FileCtx;
use super::error::{Hdf5Error, Result, corrupt, unsupported};

const SIGNATURE: [u8; 8] = [0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n'];
const WHAT: &str = "superblock";

/// What the rest of the reader needs from the superblock.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Superblock<'a> {
    pub version: u8,
    pub ctx: FileCtx<'a>,
    /// Absolute offset of the root group's object header.
    pub root: u64,
}

/// Searches the places the format allows (0, 512, 1024, 2048, ...) for the
/// signature and decodes the superblock found there.
pub(crate) fn read(data: &[u8]) -> Result<Superblock<'_>> {
    let mut at: usize = 0;
    loop {
        let end = at.checked_add(SIGNATURE.len());
        match end.and_then(|end| data.get(at..end)) {
            Some(found) if found == SIGNATURE => return parse_at(data, at as u64),
            Some(_) => {}
            None => return Err(Hdf5Error::NotHdf5 { len: data.len() }),
        }
        at = match at {
            0 => 512,
            n => n.checked_mul(2).ok_or(Hdf5Error::NotHdf5 { len: data.len() })?,
        };
    }
}

fn check_size(size: u8, field: &str, at: u64) -> Result<u8> {
    match size {
        2 | 4 | 8 => Ok(size),
        16 => Err(unsupported(WHAT, at, format!("16-byte {field}"))),
        other => Err(corrupt(WHAT, at, format!("invalid size of {field}: {other}"))),
    }
}

fn parse_at(data: &[u8], at: u64) -> Result<Superblock<'_>> {
    // Sizes are not known yet; 8 is only a placeholder until they are read.
    let mut ctx = FileCtx {
        data,
        base: at,
        offset_size: 8,
        length_size: 8,
    };
    let mut c = ctx.cursor(at, WHAT)?;
    c.skip(SIGNATURE.len())?;
    let version = c.u8()?;
    let (stored_base, stored_eof, root) = match version {
        0 | 1 => {
            let _free_space_version = c.u8()?;
            let _root_symtab_version = c.u8()?;
            c.skip(1)?;
            let _shared_header_version = c.u8()?;
            ctx.offset_size = check_size(c.u8()?, "offsets", at)?;
            ctx.length_size = check_size(c.u8()?, "lengths", at)?;
            c.skip(1)?;
            let _leaf_k = c.u16()?;
            let _internal_k = c.u16()?;
            let _flags = c.u32()?;
            if version == 1 {
                let _chunk_btree_k = c.u16()?;
                c.skip(2)?;
            }
            // Re-open the cursor so that it reads addresses with the sizes
            // just learned.
            let mut c2 = ctx.cursor(c.pos(), WHAT)?;
            let stored_base = c2.raw_offset()?;
            let _free_space = c2.raw_offset()?;
            let eof = c2.raw_offset()?;
            let _driver_info = c2.raw_offset()?;
            // Root group symbol table entry.
            let _name_offset = c2.length()?;
            let root_raw = c2.raw_offset()?;
            (stored_base, eof, root_raw)
        }
        2 | 3 => {
            ctx.offset_size = check_size(c.u8()?, "offsets", at)?;
            ctx.length_size = check_size(c.u8()?, "lengths", at)?;
            let _flags = c.u8()?;
            let mut c2 = ctx.cursor(c.pos(), WHAT)?;
            let stored_base = c2.raw_offset()?;
            let _extension = c2.raw_offset()?;
            let eof = c2.raw_offset()?;
            let root_raw = c2.raw_offset()?;
            verify(&ctx, WHAT, at, c2.pos() - at)?;
            (stored_base, eof, root_raw)
        }
        v => return Err(unsupported(WHAT, at, format!("superblock version {v}"))),
    };
    // Like the HDF5 library, trust where the signature was found over the
    // stored base address (files can be moved behind a user block), and
    // shift the end-of-file address by the same amount.
    ctx.base = at;
    let eof = stored_eof
        .checked_sub(stored_base)
        .and_then(|e| e.checked_add(at))
        .ok_or_else(|| {
            corrupt(
                WHAT,
                at,
                format!("end-of-file address {stored_eof:#x} lies before base address {stored_base:#x}"),
            )
        })?;
    if eof > ctx.len() {
        return Err(Hdf5Error::Truncated {
            offset: 0,
            needed: eof,
            available: ctx.len(),
        });
    }
    let root = ctx
        .absolute(root, at)?
        .ok_or_else(|| corrupt(WHAT, at, "root group address is undefined"))?;
    Ok(Superblock { version, ctx, root })
}
