//! Reads every fixture and compares every value with the `.expected` file
//! that `tests/data/make_fixtures.py` wrote next to it.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use saner_shared::hdf5::{Hdf5Error, Hdf5File, ObjectKind};

fn unhex(s: &str) -> Vec<u8> {
    assert!(s.len().is_multiple_of(2), "odd hex length in {s:?}");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn shape(s: &str) -> Vec<u64> {
    if s == "scalar" {
        Vec::new()
    } else {
        s.split(',').map(|d| d.parse().unwrap()).collect()
    }
}

fn words(s: &str) -> Vec<&str> {
    s.split(' ').filter(|w| !w.is_empty()).collect()
}

fn same_f64(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn error_of(file: &Hdf5File<'_>, path: &str, op: &str) -> Option<Hdf5Error> {
    let ds = |p: &str| file.dataset(p);
    match op {
        "kind" => file.kind(path).err(),
        "members" => file.members(path).err(),
        "dataset" => ds(path).err(),
        "f64" => ds(path).and_then(|d| d.read_f64()).err(),
        "i64" => ds(path).and_then(|d| d.read_i64()).err(),
        "bytes" => ds(path).and_then(|d| d.read_bytes()).err(),
        "str" => ds(path).and_then(|d| d.read_strings()).err(),
        other => panic!("unknown operation {other}"),
    }
}

/// Checks one fixture; returns how many values were compared.
fn check(name: &str) -> usize {
    let bytes = crate::common::fixture(name);
    let file = Hdf5File::parse(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    let expected =
        std::fs::read_to_string(crate::common::data_dir().join(format!("{name}.expected"))).unwrap();
    let mut compared = 0;
    for line in expected.lines().filter(|l| !l.is_empty()) {
        let f: Vec<&str> = line.split('\t').collect();
        let (op, path) = (f[0], f[1]);
        let ctx = format!("{name} {op} {path}");
        match op {
            "members" => {
                assert_eq!(
                    file.members(path).unwrap_or_else(|e| panic!("{ctx}: {e}")),
                    words(f[2]),
                    "{ctx}"
                );
                compared += 1;
            }
            "kind" => {
                let want = match f[2] {
                    "group" => ObjectKind::Group,
                    "dataset" => ObjectKind::Dataset,
                    k => panic!("{ctx}: unknown kind {k}"),
                };
                assert_eq!(
                    file.kind(path).unwrap_or_else(|e| panic!("{ctx}: {e}")),
                    want,
                    "{ctx}"
                );
                compared += 1;
            }
            "err" => {
                let err = error_of(&file, path, f[2]).unwrap_or_else(|| panic!("{ctx}: expected an error"));
                let msg = err.to_string();
                assert!(
                    msg.contains(f[3]),
                    "{ctx}: error {msg:?} does not mention {:?}",
                    f[3]
                );
                compared += 1;
            }
            _ => {
                let ds = file.dataset(path).unwrap_or_else(|e| panic!("{ctx}: {e}"));
                assert_eq!(ds.shape, shape(f[2]), "{ctx}: shape");
                match op {
                    "f64" => {
                        let want: Vec<f64> = words(f[3]).iter().map(|w| w.parse().unwrap()).collect();
                        let got = ds.read_f64().unwrap_or_else(|e| panic!("{ctx}: {e}"));
                        assert_eq!(got.len(), want.len(), "{ctx}: length");
                        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                            assert!(same_f64(*g, *w), "{ctx}[{i}]: got {g}, want {w}");
                        }
                        compared += want.len();
                    }
                    "i64" => {
                        let want: Vec<i64> = words(f[3]).iter().map(|w| w.parse().unwrap()).collect();
                        assert_eq!(
                            ds.read_i64().unwrap_or_else(|e| panic!("{ctx}: {e}")),
                            want,
                            "{ctx}"
                        );
                        let as_f64: Vec<f64> = want.iter().map(|&v| v as f64).collect();
                        assert_eq!(ds.read_f64().unwrap(), as_f64, "{ctx}: as f64");
                        compared += want.len();
                    }
                    "bytes" => {
                        let want = unhex(f[3]);
                        assert_eq!(
                            ds.read_bytes().unwrap_or_else(|e| panic!("{ctx}: {e}")),
                            want,
                            "{ctx}"
                        );
                        compared += 1;
                    }
                    "str" => {
                        let want: Vec<String> = words(f[3])
                            .iter()
                            .map(|w| String::from_utf8(unhex(w.strip_prefix('x').unwrap())).unwrap())
                            .collect();
                        assert_eq!(
                            ds.read_strings().unwrap_or_else(|e| panic!("{ctx}: {e}")),
                            want,
                            "{ctx}"
                        );
                        compared += want.len();
                    }
                    other => panic!("{ctx}: unknown record {other}"),
                }
            }
        }
    }
    assert!(compared > 0, "{name}: nothing compared");
    compared
}

macro_rules! fixture_tests {
    ($($test:ident => $file:literal),* $(,)?) => {
        $(
            #[test]
            fn $test() {
                check($file);
            }
        )*
    };
}

fixture_tests! {
    earliest => "earliest.h5",
    chunked_earliest => "chunked_earliest.h5",
    many_earliest => "many_earliest.h5",
    links_earliest => "links_earliest.h5",
    latest => "latest.h5",
    chunked_latest => "chunked_latest.h5",
    many_latest => "many_latest.h5",
    links_latest => "links_latest.h5",
    userblock => "userblock.h5",
    offsets4 => "offsets4.h5",
}

#[test]
fn fixture_list_is_complete() {
    let mut on_disk: Vec<String> = std::fs::read_dir(crate::common::data_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".h5"))
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = crate::common::FIXTURES.iter().map(|s| s.to_string()).collect();
    listed.sort();
    assert_eq!(on_disk, listed);
}

#[test]
fn superblock_versions() {
    let version = |name: &str| {
        Hdf5File::parse(&crate::common::fixture(name))
            .unwrap()
            .superblock_version()
    };
    assert_eq!(version("earliest.h5"), 0);
    assert_eq!(version("latest.h5"), 3);
    // Non-default sizes need superblock version 2.
    assert_eq!(version("offsets4.h5"), 2);
}

#[test]
fn unsupported_is_reported_as_such() {
    let bytes = crate::common::fixture("chunked_latest.h5");
    let file = Hdf5File::parse(&bytes).unwrap();
    let err = file.dataset("/chunk/growable").unwrap().read_f64().unwrap_err();
    assert!(
        matches!(err.root_cause(), Hdf5Error::Unsupported { .. }),
        "{err:?}"
    );
    assert!(
        err.to_string()
            .starts_with("/chunk/growable: data layout message at offset 0x"),
        "{err}"
    );
}
