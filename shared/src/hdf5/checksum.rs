//! Bob Jenkins' lookup3 `hashlittle`, which HDF5 uses for the checksums of
//! version 2 metadata and for link-name hashes.

use super::cursor::FileCtx;
use super::error::{Result, corrupt};

fn mix(a: &mut u32, b: &mut u32, c: &mut u32) {
    *a = a.wrapping_sub(*c);
    *a ^= c.rotate_left(4);
    *c = c.wrapping_add(*b);
    *b = b.wrapping_sub(*a);
    *b ^= a.rotate_left(6);
    *a = a.wrapping_add(*c);
    *c = c.wrapping_sub(*b);
    *c ^= b.rotate_left(8);
    *b = b.wrapping_add(*a);
    *a = a.wrapping_sub(*c);
    *a ^= c.rotate_left(16);
    *c = c.wrapping_add(*b);
    *b = b.wrapping_sub(*a);
    *b ^= a.rotate_left(19);
    *a = a.wrapping_add(*c);
    *c = c.wrapping_sub(*b);
    *c ^= b.rotate_left(4);
    *b = b.wrapping_add(*a);
}

fn final_mix(a: &mut u32, b: &mut u32, c: &mut u32) {
    *c ^= *b;
    *c = c.wrapping_sub(b.rotate_left(14));
    *a ^= *c;
    *a = a.wrapping_sub(c.rotate_left(11));
    *b ^= *a;
    *b = b.wrapping_sub(a.rotate_left(25));
    *c ^= *b;
    *c = c.wrapping_sub(b.rotate_left(16));
    *a ^= *c;
    *a = a.wrapping_sub(c.rotate_left(4));
    *b ^= *a;
    *b = b.wrapping_sub(a.rotate_left(14));
    *c ^= *b;
    *c = c.wrapping_sub(b.rotate_left(24));
}

/// Little-endian word from up to four bytes, missing bytes being zero.
fn word(bytes: &[u8]) -> u32 {
    bytes
        .iter()
        .take(4)
        .enumerate()
        .fold(0u32, |acc, (i, &b)| acc | (u32::from(b) << (8 * i)))
}

/// The lookup3 hash of `key` with an initial value of 0, as HDF5 computes it.
pub(crate) fn lookup3(key: &[u8]) -> u32 {
    // The length is folded in modulo 2^32, exactly as the C code does.
    let init = 0xdead_beef_u32.wrapping_add(key.len() as u32);
    let (mut a, mut b, mut c) = (init, init, init);
    let mut rest = key;
    while rest.len() > 12 {
        let (block, tail) = rest.split_at(12);
        a = a.wrapping_add(word(&block[0..4]));
        b = b.wrapping_add(word(&block[4..8]));
        c = c.wrapping_add(word(&block[8..12]));
        mix(&mut a, &mut b, &mut c);
        rest = tail;
    }
    if rest.is_empty() {
        return c;
    }
    a = a.wrapping_add(word(rest.get(0..).unwrap_or_default()));
    b = b.wrapping_add(word(rest.get(4..).unwrap_or_default()));
    c = c.wrapping_add(word(rest.get(8..).unwrap_or_default()));
    final_mix(&mut a, &mut b, &mut c);
    c
}

/// Checks the four-byte checksum stored right after the `len` bytes at
/// `start`, which it covers.
pub(crate) fn verify(ctx: &FileCtx<'_>, what: &'static str, start: u64, len: u64) -> Result<()> {
    let covered = ctx.bytes(start, len)?;
    let end = start
        .checked_add(len)
        .ok_or_else(|| corrupt(what, start, "length overflows"))?;
    let mut c = ctx.region(end, 4, what)?;
    let stored = c.u32()?;
    let computed = lookup3(covered);
    if stored == computed {
        Ok(())
    } else {
        Err(corrupt(
            what,
            start,
            format!("checksum mismatch (stored {stored:#010x}, computed {computed:#010x})"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::lookup3;

    #[test]
    fn known_values() {
        // Test vectors from the comments of Jenkins' lookup3.c.
        assert_eq!(lookup3(b""), 0xdeadbeef);
        assert_eq!(lookup3(b"Four score and seven years ago"), 0x17770551);
    }
}
