//! What can go wrong with a recording, each error naming the file (or, when writing, the
//! recording folder) it is about.

use saner_shared::ros::CdrError;
use std::io;
use std::path::PathBuf;

/// Why a recording could not be written, read or summarised.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{0} already exists; choose another name or remove it first")]
    Exists(PathBuf),
    #[error(
        "{0} is left from a recording that did not finish (or one still running); recover or remove it first"
    )]
    PartialExists(PathBuf),
    #[error("{0}: a recording folder needs a UTF-8 name")]
    BadName(PathBuf),
    #[error("{path}: not rosbag2 metadata this build reads: {message}")]
    Metadata { path: PathBuf, message: String },
    #[error("{path}: not an MCAP file ({message})")]
    NotMcap { path: PathBuf, message: String },
    #[error("{path}: corrupt or truncated MCAP: {source}")]
    Mcap { path: PathBuf, source: mcap::McapError },
    #[error("{path}: corrupt MCAP: the mcap reader failed on it ({message})")]
    McapReaderFailed { path: PathBuf, message: String },
    #[error("{path}: topic {topic}: message encoding {encoding:?} is not supported (only cdr)")]
    UnsupportedEncoding {
        path: PathBuf,
        topic: String,
        encoding: String,
    },
    #[error(
        "{path}: topic {topic}: schema {found:?} (encoding {encoding:?}); expected {expected} as ros2msg or ros2idl"
    )]
    UnsupportedSchema {
        path: PathBuf,
        topic: String,
        expected: &'static str,
        found: String,
        encoding: String,
    },
    #[error("{path}: the recording has no {topic} topic")]
    MissingTopic { path: PathBuf, topic: &'static str },
    #[error("{path}: {topic} message logged at {log_time_ns} ns: {source}")]
    Decode {
        path: PathBuf,
        topic: String,
        log_time_ns: u64,
        source: CdrError,
    },
    #[error("{path}: {topic} image at {stamp_ns} ns: {layout} needs {expected}, but data has {actual} bytes")]
    ImageSize {
        path: PathBuf,
        topic: String,
        stamp_ns: u64,
        /// Size, encoding and row step, e.g. `640 x 480 rgb8 with step 1920`.
        layout: String,
        expected: String,
        actual: usize,
    },
    #[error(
        "{path}: {topic} image at {stamp_ns} ns: encoding {encoding:?} is not supported (colour: rgb8, bgr8; depth: 16UC1 in mm, 32FC1 in m)"
    )]
    ImageEncoding {
        path: PathBuf,
        topic: String,
        stamp_ns: u64,
        encoding: String,
    },
    #[error("{path}: {topic} at {stamp_ns} ns: {what} has a NaN or infinite value")]
    NotFinite {
        path: PathBuf,
        topic: String,
        stamp_ns: u64,
        what: String,
    },
    #[error("{path}: {topic} at {stamp_ns} ns: {message}")]
    BadMessage {
        path: PathBuf,
        topic: String,
        stamp_ns: u64,
        message: String,
    },
    #[error("{path}: the frame at {stamp_ns} ns cannot be assembled: {message}")]
    IncompleteFrame {
        path: PathBuf,
        stamp_ns: u64,
        message: String,
    },
    #[error("{path}: keyframe mark {stamp_ns} ns names no frame of the recording")]
    KeyframeWithoutFrame { path: PathBuf, stamp_ns: u64 },
    #[error("{path}: frame at {stamp_ns} ns: {message}")]
    InvalidFrame {
        path: PathBuf,
        stamp_ns: u64,
        message: String,
    },
    #[error("{path}: keyframe mark {stamp_ns} ns: {message}")]
    InvalidMark {
        path: PathBuf,
        stamp_ns: u64,
        message: String,
    },
}

/// Run one file's reading, turning a panic inside the `mcap` crate into an error naming the
/// file. Its sans-io reader subtracts a record's length from a chunk's remaining size without a
/// check (mcap 0.26, `linear_reader.rs`), which a damaged chunk reaches; found by fuzzing.
pub(crate) fn guard_mcap<T>(
    path: &std::path::Path,
    read: impl FnOnce() -> Result<T, RecordingError>,
) -> Result<T, RecordingError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(read)).unwrap_or_else(|panic| {
        let message = panic
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".to_owned());
        Err(RecordingError::McapReaderFailed {
            path: path.to_owned(),
            message,
        })
    })
}

pub(crate) fn io_error(path: &std::path::Path) -> impl FnOnce(io::Error) -> RecordingError + '_ {
    move |source| RecordingError::Io {
        path: path.to_owned(),
        source,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_error_stays_small() {
        // Results carry it by value; clippy's `result_large_err` draws the line at 128 bytes.
        assert!(std::mem::size_of::<super::RecordingError>() < 128);
    }
}
