//! A recording's labels on disk: `labels.json` inside the recording's folder, replaced
//! atomically; the recording beside it is never touched.

use super::write_atomically;
use saner_shared::labels::{Labels, LabelsError};
use std::path::{Path, PathBuf};

pub const LABELS_FILE: &str = "labels.json";

/// Why labels could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum LabelsFileError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Invalid { path: PathBuf, source: LabelsError },
}

/// The labels file of the recording `recording`.
pub fn labels_path(recording: &Path) -> PathBuf {
    recording.join(LABELS_FILE)
}

/// The recording's labels, or `None` when it has none yet.
pub fn read_labels(recording: &Path) -> Result<Option<Labels>, LabelsFileError> {
    let path = labels_path(recording);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(LabelsFileError::Read { path, source }),
    };
    Labels::from_json(&bytes)
        .map(Some)
        .map_err(|source| LabelsFileError::Invalid { path, source })
}

/// Replace the recording's labels whole: a reader, or a crash, sees the old labels or the new.
pub fn write_labels(recording: &Path, labels: &Labels) -> Result<(), LabelsFileError> {
    let path = labels_path(recording);
    let bytes = labels.to_json().map_err(|source| LabelsFileError::Invalid {
        path: path.clone(),
        source,
    })?;
    write_atomically(&path, &bytes).map_err(|source| LabelsFileError::Write { path, source })
}

/// Now, as the labels' history writes it.
pub fn now_utc() -> String {
    let seconds = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    saner_shared::labels::format_utc(seconds)
}

/// Who is labelling: `$SANER_USER`, else the login name, else "unknown".
pub fn current_user() -> String {
    ["SANER_USER", "USER", "LOGNAME"]
        .iter()
        .find_map(|v| std::env::var(v).ok().filter(|s| !s.trim().is_empty()))
        .unwrap_or_else(|| "unknown".to_owned())
}
