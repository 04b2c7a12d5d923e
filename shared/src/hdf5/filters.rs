//! The filter pipeline: deflate and shuffle.

use miniz_oxide::inflate::decompress_to_vec_zlib_with_limit;

use super::error::{Result, corrupt, unsupported};
use super::messages::Filter;

const DEFLATE: u16 = 1;
const SHUFFLE: u16 = 2;
const WHAT: &str = "chunk";

fn filter_name(f: &Filter) -> String {
    let known = match f.id {
        3 => "fletcher32",
        4 => "szip",
        5 => "nbit",
        6 => "scaleoffset",
        32000 => "lzf",
        32001 => "blosc",
        32004 => "lz4",
        32008 => "bitshuffle",
        32015 => "zstd",
        _ => "",
    };
    let name = if f.name.is_empty() { known } else { f.name.as_str() };
    if name.is_empty() {
        format!("filter {}", f.id)
    } else {
        format!("filter {} ({name})", f.id)
    }
}

/// Fails early, before any chunk is read, when a filter is not supported.
pub(crate) fn check_supported(filters: &[Filter], at: u64) -> Result<()> {
    match filters.iter().find(|f| f.id != DEFLATE && f.id != SHUFFLE) {
        Some(f) => Err(unsupported("filter pipeline message", at, filter_name(f))),
        None => Ok(()),
    }
}

/// Undoes the pipeline on one stored chunk. Bit `i` of `mask` set means
/// filter `i` was skipped for this chunk. `expected` is the decoded size;
/// nothing larger is ever allocated.
pub(crate) fn decode(
    filters: &[Filter],
    mask: u32,
    stored: &[u8],
    expected: usize,
    elem_size: usize,
    at: u64,
) -> Result<Vec<u8>> {
    let mut buf = stored.to_vec();
    for (i, f) in filters.iter().enumerate().rev() {
        if i < 32 && mask & (1 << i) != 0 {
            continue;
        }
        buf = match f.id {
            DEFLATE => decompress_to_vec_zlib_with_limit(&buf, expected).map_err(|e| {
                corrupt(
                    WHAT,
                    at,
                    format!("deflate stream does not decode: {:?}", e.status),
                )
            })?,
            SHUFFLE => {
                let size = f
                    .client_data
                    .first()
                    .and_then(|&s| usize::try_from(s).ok())
                    .unwrap_or(elem_size);
                unshuffle(&buf, size)
            }
            _ => return Err(unsupported(WHAT, at, filter_name(f))),
        };
    }
    if buf.len() != expected {
        return Err(corrupt(
            WHAT,
            at,
            format!("decodes to {} bytes, expected {expected}", buf.len()),
        ));
    }
    Ok(buf)
}

/// Reverses the byte shuffle: the input holds byte 0 of every element, then
/// byte 1 of every element, and so on; trailing bytes are left as they are.
fn unshuffle(data: &[u8], size: usize) -> Vec<u8> {
    if size <= 1 {
        return data.to_vec();
    }
    let count = data.len() / size;
    let mut out = data.to_vec();
    for (j, plane) in data.chunks_exact(count.max(1)).take(size).enumerate() {
        if count == 0 {
            break;
        }
        for (i, &b) in plane.iter().enumerate() {
            if let Some(slot) = out.get_mut(i * size + j) {
                *slot = b;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::unshuffle;

    #[test]
    fn unshuffle_restores_elements() {
        // Two 3-byte elements [1,2,3] [4,5,6], shuffled, plus one trailing byte.
        assert_eq!(unshuffle(&[1, 4, 2, 5, 3, 6, 9], 3), vec![1, 2, 3, 4, 5, 6, 9]);
        assert_eq!(unshuffle(&[7, 8], 4), vec![7, 8]);
    }
}
