//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use saner_shared::hdf5::{Hdf5File, ObjectKind};

/// The fixtures written by `tests/data/make_fixtures.py`.
pub const FIXTURES: &[&str] = &[
    "earliest.h5",
    "chunked_earliest.h5",
    "many_earliest.h5",
    "links_earliest.h5",
    "latest.h5",
    "chunked_latest.h5",
    "many_latest.h5",
    "links_latest.h5",
    "userblock.h5",
    "offsets4.h5",
];

pub fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("hdf5")
        .join("data")
}

pub fn fixture(name: &str) -> Vec<u8> {
    let path = data_dir().join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The real one-frame demonstration file, in the repository's `data/` folder (its source and
/// licence in `data/README.md`); `SANER_HDF5_REAL_FILE` overrides where it is looked for.
pub fn real_file() -> Vec<u8> {
    let path = std::env::var("SANER_HDF5_REAL_FILE").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../data/03-06_13-19-05.h5.small").to_owned()
    });
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e} (set SANER_HDF5_REAL_FILE)"))
}

/// Visits every object reachable from the root and reads every dataset in
/// every way, ignoring errors; `budget` bounds the objects visited so that
/// corrupt files whose groups contain themselves still finish.
pub fn walk_everything(file: &Hdf5File<'_>) -> usize {
    let mut budget = 2_000usize;
    walk(file, "/", 0, &mut budget);
    2_000 - budget
}

fn walk(file: &Hdf5File<'_>, path: &str, depth: usize, budget: &mut usize) {
    if depth > 8 {
        return;
    }
    let Ok(members) = file.members(path) else {
        return;
    };
    for name in members {
        if *budget == 0 {
            return;
        }
        *budget -= 1;
        let child = if path == "/" {
            format!("/{name}")
        } else {
            format!("{path}/{name}")
        };
        match file.kind(&child) {
            Ok(ObjectKind::Group) => walk(file, &child, depth + 1, budget),
            Ok(_) => {
                if let Ok(ds) = file.dataset(&child) {
                    let _ = ds.read_bytes();
                    let _ = ds.read_f64();
                    let _ = ds.read_i64();
                    let _ = ds.read_strings();
                }
            }
            Err(_) => {}
        }
    }
}
