//! Damaged recordings: every one is an error that names the file, never a panic, and reading
//! never changes a byte on disk.
#![allow(clippy::unwrap_used)]

use crate::common::{frames, snapshot, tempdir, write};
use saner_native::store::recording::{read_recording, summarize};
use std::fs;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

struct Bag {
    root: PathBuf,
    dir: PathBuf,
    mcap: PathBuf,
    good: Vec<u8>,
}

fn bag() -> Bag {
    let root = tempdir();
    let dir = root.join("rec");
    let frames = frames();
    write(&dir, &frames, &[frames[0].0, frames[2].0]);
    let mcap = dir.join("rec_0.mcap");
    let good = fs::read(&mcap).unwrap();
    Bag {
        root,
        dir,
        mcap,
        good,
    }
}

/// Both readers on the damaged `dir`: `read_recording` must fail naming `file`, `summarize`
/// must fail naming it too when `summary_fails`, and neither may panic or write.
fn check(dir: &Path, file: &Path, summary_fails: bool, what: &str) {
    check_with(dir, file, summary_fails, true, what);
}

fn check_with(dir: &Path, file: &Path, summary_fails: bool, compare_bytes: bool, what: &str) {
    let before = compare_bytes.then(|| snapshot(dir));
    let read = catch_unwind(AssertUnwindSafe(|| read_recording(dir)))
        .unwrap_or_else(|_| panic!("read_recording panicked on {what}"));
    match read {
        Ok(_) => panic!("read_recording accepted {what}"),
        Err(e) => assert!(
            e.to_string().contains(&file.display().to_string()),
            "{what}: the error does not name {}: {e}",
            file.display()
        ),
    }
    let summary = catch_unwind(AssertUnwindSafe(|| summarize(dir)))
        .unwrap_or_else(|_| panic!("summarize panicked on {what}"));
    if summary_fails {
        match summary {
            Ok(_) => panic!("summarize accepted {what}"),
            Err(e) => assert!(
                e.to_string().contains(&file.display().to_string()),
                "{what}: summarize's error does not name the file: {e}"
            ),
        }
    }
    if let Some(before) = before {
        assert_eq!(snapshot(dir), before, "{what}: reading changed the recording");
    }
}

#[test]
fn empty_truncated_and_wrong_magic() {
    let b = bag();
    let len = b.good.len();
    for cut in [
        0,
        1,
        7,
        8,
        9,
        30,
        100,
        len / 3,
        len / 2,
        len - 300,
        len - 37,
        len - 9,
        len - 8,
        len - 1,
    ] {
        fs::write(&b.mcap, &b.good[..cut]).unwrap();
        check(&b.dir, &b.mcap, true, &format!("the file cut at {cut} of {len}"));
    }
    let mut bad = b.good.clone();
    bad[1] = b'X';
    fs::write(&b.mcap, &bad).unwrap();
    check(&b.dir, &b.mcap, true, "a wrong start magic");
    let mut bad = b.good.clone();
    bad[len - 2] ^= 0xFF;
    fs::write(&b.mcap, &bad).unwrap();
    check(&b.dir, &b.mcap, true, "a wrong end magic");
    fs::write(&b.mcap, b"rosbag2_bagfile_information: not an mcap file\n").unwrap();
    check(&b.dir, &b.mcap, true, "a text file");
    let mut longer = b.good.clone();
    longer.extend_from_slice(b"junk");
    fs::write(&b.mcap, &longer).unwrap();
    check(&b.dir, &b.mcap, true, "bytes after the end magic");
    fs::remove_dir_all(&b.root).unwrap();
}

#[test]
fn a_flipped_bit_anywhere_is_found() {
    use std::os::unix::fs::FileExt;
    let b = bag();
    let file = fs::OpenOptions::new().write(true).open(&b.mcap).unwrap();
    for offset in 0..b.good.len() {
        // Flip one bit in place, check, put it back.
        let flipped = b.good[offset] ^ (1 << (offset % 8));
        file.write_all_at(&[flipped], offset as u64).unwrap();
        // Summaries read only the summary section and the marks' chunks, so a flip elsewhere
        // may go unseen there; it must still not panic.
        let what = format!("a bit flipped at {offset} of {}", b.good.len());
        check_with(&b.dir, &b.mcap, false, offset % 61 == 0, &what);
        file.write_all_at(&b.good[offset..=offset], offset as u64)
            .unwrap();
    }
    drop(file);
    assert!(read_recording(&b.dir).is_ok(), "restored");
    fs::remove_dir_all(&b.root).unwrap();
}

#[test]
fn missing_or_broken_metadata() {
    let b = bag();
    let meta = b.dir.join("metadata.yaml");
    let good = fs::read_to_string(&meta).unwrap();
    fs::remove_file(&meta).unwrap();
    check(&b.dir, &meta, true, "no metadata.yaml");
    for (text, what) in [
        ("", "an empty metadata.yaml"),
        (
            "rosbag2_bagfile_information:\n  version: 5\n",
            "metadata without files",
        ),
        ("\u{feff}{[", "garbage"),
    ] {
        fs::write(&meta, text).unwrap();
        check(&b.dir, &meta, true, what);
    }
    fs::write(
        &meta,
        good.replace("storage_identifier: mcap", "storage_identifier: sqlite3"),
    )
    .unwrap();
    check(&b.dir, &meta, true, "an sqlite3 bag");
    fs::write(&meta, vec![0xFF, 0xFE, 0x00]).unwrap();
    check(&b.dir, &meta, true, "metadata that is not UTF-8");
    // Metadata naming a file that is not there.
    fs::write(&meta, good.replace("rec_0.mcap", "other_0.mcap")).unwrap();
    check(&b.dir, &b.dir.join("other_0.mcap"), true, "a missing MCAP file");
    fs::remove_dir_all(&b.root).unwrap();
}

/// The two inputs fuzzing found (`scripts/fuzz mcap_recording`): a chunk whose records run
/// past its stated size, which panicked inside the mcap crate, and a header claiming a
/// 1 GB string. Both must come back as errors naming the file.
#[test]
fn the_inputs_fuzzing_found_are_errors() {
    for name in ["chunk-records-overrun.mcap", "absurd-alloc-mcapstring.mcap"] {
        let b = bag();
        let found = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/recording/data")
            .join(name);
        fs::copy(&found, &b.mcap).unwrap();
        check(&b.dir, &b.mcap, true, name);
        fs::remove_dir_all(&b.root).unwrap();
    }
}
