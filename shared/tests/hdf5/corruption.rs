//! Corrupt, truncated and foreign inputs: every call must return (an `Ok`
//! or an `Err`), never panic or hang.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

use saner_shared::hdf5::{Hdf5Error, Hdf5File};

/// Parses and walks `bytes`; returns how long it took.
fn exercise(bytes: &[u8]) -> Duration {
    let start = Instant::now();
    if let Ok(file) = Hdf5File::parse(bytes) {
        crate::common::walk_everything(&file);
    }
    start.elapsed()
}

fn assert_fast(what: &str, took: Duration) {
    assert!(took < Duration::from_secs(2), "{what}: took {took:?}");
}

#[test]
fn empty_and_foreign_inputs() {
    for input in [&b""[..], b"\x89HDF", b"not an hdf5 file at all", &[0u8; 4096]] {
        let err = Hdf5File::parse(input).unwrap_err();
        assert!(matches!(err, Hdf5Error::NotHdf5 { .. }), "{err:?}");
        assert!(
            err.to_string()
                .starts_with("not an HDF5 file: no signature at 0, 512, 1024")
        );
    }
    let mut wrong_magic = crate::common::real_file();
    wrong_magic[1] = b'X';
    assert!(matches!(
        Hdf5File::parse(&wrong_magic),
        Err(Hdf5Error::NotHdf5 { .. })
    ));
}

#[test]
fn truncated_real_file() {
    let bytes = crate::common::real_file();
    for len in (0..bytes.len()).step_by(997) {
        let err = Hdf5File::parse(&bytes[..len]).unwrap_err();
        if len >= 8 {
            // The superblock's end-of-file address gives truncation away.
            assert!(matches!(err, Hdf5Error::Truncated { .. }), "{len}: {err:?}");
            assert!(err.to_string().starts_with("file is truncated: needs"), "{err}");
        }
    }
}

/// Cuts a superblock-0 file short and rewrites its end-of-file address to
/// match, so that the reader gets past the superblock and meets the
/// truncation inside groups, headers and data.
fn truncate_with_patched_eof(bytes: &[u8], len: usize) -> Vec<u8> {
    let mut out = bytes[..len].to_vec();
    assert_eq!(out[8], 0, "superblock version 0 expected");
    out[40..48].copy_from_slice(&(len as u64).to_le_bytes());
    out
}

#[test]
fn truncated_deep_inside() {
    let real = crate::common::real_file();
    for len in (48..real.len()).step_by(997) {
        let cut = truncate_with_patched_eof(&real, len);
        assert_fast(&format!("real file cut at {len}"), exercise(&cut));
    }
    for name in ["earliest.h5", "chunked_earliest.h5", "links_earliest.h5"] {
        let bytes = crate::common::fixture(name);
        for len in (48..bytes.len()).step_by(61) {
            let cut = truncate_with_patched_eof(&bytes, len);
            assert_fast(&format!("{name} cut at {len}"), exercise(&cut));
        }
    }
    // Reading /0/q after a cut in the middle of the file names the place.
    let cut = truncate_with_patched_eof(&real, 4096);
    let file = Hdf5File::parse(&cut).unwrap();
    let err = file.dataset("/0/rgb/0").and_then(|d| d.read_bytes()).unwrap_err();
    assert!(err.to_string().contains("truncated"), "{err}");
}

#[test]
fn bit_flips_in_real_file() {
    let real = crate::common::real_file();
    // The metadata sits in the first few KiB and after the image blobs;
    // flip densely there and sparsely across the blobs.
    let dense_end = 8192.min(real.len());
    let offsets = (0..dense_end).chain((dense_end..real.len()).step_by(211));
    let mut slowest = Duration::ZERO;
    for (i, offset) in offsets.enumerate() {
        let mut bytes = real.clone();
        bytes[offset] ^= 1 << (i % 8);
        let took = exercise(&bytes);
        assert_fast(&format!("flip at {offset}"), took);
        slowest = slowest.max(took);
    }
    eprintln!("slowest walk after a bit flip: {slowest:?}");
}

/// A fixed pseudo-random sequence (xorshift64), so that failures reproduce.
struct Rng(u64);

impl Rng {
    fn next(&mut self, below: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % below as u64) as usize
    }
}

#[test]
fn bit_flips_in_fixtures() {
    let mut rng = Rng(0x5eed_1234_abcd_ef01);
    for name in crate::common::FIXTURES {
        let original = crate::common::fixture(name);
        for _ in 0..600 {
            let (offset, bit) = (rng.next(original.len()), rng.next(8));
            let mut bytes = original.clone();
            bytes[offset] ^= 1 << bit;
            assert_fast(&format!("{name}: flip bit {bit} at {offset}"), exercise(&bytes));
        }
    }
}

#[test]
fn byte_smashing_in_fixtures() {
    // Whole-byte overwrites with extreme values reach size and count
    // fields that single bit flips rarely make absurd.
    let mut rng = Rng(0x0ddb_a11c_afe0_0001);
    for name in crate::common::FIXTURES {
        let original = crate::common::fixture(name);
        for _ in 0..300 {
            let offset = rng.next(original.len());
            let value = [0x00, 0xff, 0x7f, 0x80][rng.next(4)];
            let mut bytes = original.clone();
            bytes[offset] = value;
            assert_fast(&format!("{name}: {value:#x} at {offset}"), exercise(&bytes));
        }
    }
}

/// Every byte of every fixture (and the metadata-rich ends of the real
/// file), several values each: too slow for every run
/// (`cargo test --release -- --ignored` takes a few minutes).
#[test]
#[ignore = "minutes long: run with `cargo test --release -- --ignored exhaustive_sweep`"]
fn exhaustive_sweep() {
    let real = ("real file", crate::common::real_file());
    let fixtures = crate::common::FIXTURES
        .iter()
        .map(|n| (*n, crate::common::fixture(n)));
    for (name, original) in fixtures.chain([real]) {
        let len = original.len();
        let offsets: Vec<usize> = if len > 65_536 {
            (0..8192)
                .chain((8192..len - 8192).step_by(101))
                .chain(len - 8192..len)
                .collect()
        } else {
            (0..len).collect()
        };
        for offset in offsets {
            for value in [original[offset] ^ 0x01, original[offset] ^ 0x80, 0x00, 0xff] {
                let mut bytes = original.clone();
                bytes[offset] = value;
                assert_fast(&format!("{name}: {value:#x} at {offset}"), exercise(&bytes));
            }
        }
    }
}
