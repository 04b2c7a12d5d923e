//! The skill library's manifest reader (`library.json` and its `library.json.crc32` seal).
//!
//! The first byte of the input says where the seal comes from, so that most inputs get past
//! the CRC check to the manifest's JSON: 0 none (a library from before seals), 1 and 2 the
//! correct CRC-32 of the rest (as `saner train` writes it), 3 the next 9 bytes of the input
//! (any text). The rest is `library.json`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_native::store::library::parse_manifest;

saner_fuzz::limit_allocations!();

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    match mode % 4 {
        0 => {
            let _ = parse_manifest(rest, None);
        }
        1 | 2 => {
            let seal = format!("{:08x}\n", crc32fast::hash(rest));
            let _ = parse_manifest(rest, Some(seal.as_bytes()));
        }
        _ => {
            let (seal, manifest) = rest.split_at(rest.len().min(9));
            let _ = parse_manifest(manifest, Some(seal));
        }
    }
});
