//! `Hdf5File::parse`, then every group and dataset reachable from the root, each dataset read
//! with every `read_*`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use saner_shared::hdf5::{Dataset, Hdf5File, ObjectKind};

saner_fuzz::limit_allocations!();

/// Objects visited per input: hard links may make the group graph cyclic, and the walk is the
/// harness's, not the reader's, so it is bounded here.
const MAX_OBJECTS: usize = 512;
const MAX_DEPTH: usize = 12;

fuzz_target!(|data: &[u8]| {
    let Ok(file) = Hdf5File::parse(data) else {
        return;
    };
    let _ = file.superblock_version();
    let mut budget = MAX_OBJECTS;
    walk(&file, "/", 0, &mut budget);
    // Paths the walk does not form.
    for path in ["", ".", "//", "/./.", "missing", "/0/q", "/0/rgb/0"] {
        let _ = file.kind(path);
        let _ = file.members(path);
        if let Ok(ds) = file.dataset(path) {
            read_all(&ds);
        }
    }
});

fn walk(file: &Hdf5File<'_>, path: &str, depth: usize, budget: &mut usize) {
    if depth > MAX_DEPTH || *budget == 0 {
        return;
    }
    *budget -= 1;
    match file.kind(path) {
        Ok(ObjectKind::Dataset | ObjectKind::NamedDatatype) => {
            if let Ok(ds) = file.dataset(path) {
                read_all(&ds);
            }
        }
        // A group, or something that fails to classify: members says which.
        Ok(ObjectKind::Group) | Err(_) => {
            let Ok(names) = file.members(path) else {
                return;
            };
            for name in names {
                if *budget == 0 {
                    return;
                }
                let child = if path.ends_with('/') {
                    format!("{path}{name}")
                } else {
                    format!("{path}/{name}")
                };
                walk(file, &child, depth + 1, budget);
            }
        }
    }
}

fn read_all(ds: &Dataset<'_>) {
    let _ = ds.len();
    let _ = ds.is_empty();
    let _ = ds.dtype.element_size();
    let _ = ds.dtype.to_string();
    let _ = ds.read_bytes();
    let _ = ds.read_f64();
    let _ = ds.read_i64();
    let _ = ds.read_strings();
}
