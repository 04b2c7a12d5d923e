//! What Saner keeps on disk. Nothing already stored may be lost or left half-written: every
//! file is written whole to a temporary file beside it, synced, and renamed over the old one.

pub mod agent_view;
pub mod checkpoint;
pub mod demonstrations;
pub mod episode_recorder;
pub mod keyframe_folder;
pub mod label_edit;
pub mod labels;
pub mod lerobot;
pub mod library;
pub mod original_demos;
pub mod recording;
pub mod training;

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::Path;

/// Replace `path` with `bytes` so that a reader, or a crash at any moment, sees either the old
/// content or the new, never a mix: write a temporary file in the same folder (so the rename
/// stays on one file system), sync it, rename it over `path`, then sync the folder so the
/// rename itself survives a power cut.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomically_with_mode(path, bytes, 0o644)
}

/// [`write_atomically`] for secrets (password hashes, a TLS key): the file is readable by its
/// owner only from the moment it exists, not chmod-ed after.
pub fn write_private_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomically_with_mode(path, bytes, 0o600)
}

fn write_atomically_with_mode(path: &Path, bytes: &[u8], mode: u32) -> io::Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "the path names no file"))?;
    let temporary = folder.join(format!(
        ".{}.{}.partial",
        name.to_string_lossy(),
        std::process::id()
    ));
    let written = (|| {
        let mut file = fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(mode)
            .open(&temporary)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        fs::rename(&temporary, path)
    })();
    if written.is_err() {
        // Best effort: the temporary file is ours and useless now.
        let _ = fs::remove_file(&temporary);
        return written;
    }
    File::open(folder)?.sync_all()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn replaces_whole_files_and_leaves_nothing_behind() {
        let dir = tempdir();
        let path = dir.join("weights.bpk");
        write_atomically(&path, b"first").unwrap();
        write_atomically(&path, b"second, longer").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"second, longer");
        let names: Vec<String> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["weights.bpk"], "no temporary file remains");
        // A write that cannot happen leaves the old file as it was.
        let into_missing = dir.join("missing").join("weights.bpk");
        assert!(write_atomically(&into_missing, b"x").is_err());
        assert_eq!(fs::read(&path).unwrap(), b"second, longer");
        fs::remove_dir_all(&dir).unwrap();
    }

    /// A fresh folder under the system's temporary folder.
    pub(crate) fn tempdir() -> std::path::PathBuf {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "saner-test-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        fs::create_dir_all(&dir).unwrap();
        dir
    }
}
