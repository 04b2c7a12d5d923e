//! The single error type of the reader.

use thiserror::Error;

/// Everything that can go wrong while reading an HDF5 file.
///
/// Offsets are byte offsets from the start of the input slice. Errors that
/// happen while working on a named object are wrapped in [`Hdf5Error::In`],
/// so the message names both the object and the place in the file;
/// [`Hdf5Error::root_cause`] gives the inner error back.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum Hdf5Error {
    /// No superblock signature at any of the places the format allows.
    #[error("not an HDF5 file: no signature at 0, 512, 1024, 2048, ... (input has {len} bytes)")]
    NotHdf5 {
        /// Length of the input.
        len: usize,
    },
    /// A read ran past the end of the input.
    #[error("file is truncated: needs {needed} bytes at offset {offset}, has {available}")]
    Truncated {
        /// Where the read started.
        offset: u64,
        /// How many bytes it needed.
        needed: u64,
        /// How many bytes were left.
        available: u64,
    },
    /// A structure is malformed.
    #[error("{what} at offset {offset:#x}: {detail}")]
    Corrupt {
        /// The kind of structure, e.g. "object header".
        what: &'static str,
        /// Where the structure starts.
        offset: u64,
        /// What is wrong with it.
        detail: String,
    },
    /// A valid structure uses a feature this reader does not implement.
    #[error("{what} at offset {offset:#x}: {feature} is not supported")]
    Unsupported {
        /// The kind of structure, e.g. "data layout message".
        what: &'static str,
        /// Where the structure starts.
        offset: u64,
        /// The feature, e.g. "the extensible array chunk index".
        feature: String,
    },
    /// A safety limit of the reader was hit (usually a sign of corruption).
    #[error("{what} at offset {offset:#x}: {detail}")]
    Limit {
        /// The kind of structure being read.
        what: &'static str,
        /// Where it starts.
        offset: u64,
        /// Which limit was hit.
        detail: String,
    },
    /// A path names nothing.
    #[error("no such object {path}")]
    NotFound {
        /// The path up to and including the missing component.
        path: String,
    },
    /// A path names an object of the wrong kind, e.g. a group where a
    /// dataset was wanted.
    #[error("{path} {detail}")]
    WrongKind {
        /// The object's path.
        path: String,
        /// What it is and what was expected.
        detail: String,
    },
    /// A dataset's type or values do not fit the requested read.
    #[error("dataset {path}: {detail}")]
    Dataset {
        /// The dataset's path.
        path: String,
        /// What does not fit.
        detail: String,
    },
    /// An error met while working on the object at `path`.
    #[error("{path}: {source}")]
    In {
        /// The object's path.
        path: String,
        /// The underlying error.
        source: Box<Hdf5Error>,
    },
}

impl Hdf5Error {
    /// The innermost error, looking through [`Hdf5Error::In`] wrappers.
    #[must_use]
    pub fn root_cause(&self) -> &Hdf5Error {
        let mut err = self;
        while let Hdf5Error::In { source, .. } = err {
            err = source;
        }
        err
    }

    /// Adds the object path, unless the error already names one.
    pub(crate) fn at(self, path: &str) -> Hdf5Error {
        match self {
            Hdf5Error::NotFound { .. }
            | Hdf5Error::WrongKind { .. }
            | Hdf5Error::Dataset { .. }
            | Hdf5Error::In { .. } => self,
            other => Hdf5Error::In {
                path: path.to_owned(),
                source: Box::new(other),
            },
        }
    }
}

pub(crate) fn corrupt(what: &'static str, offset: u64, detail: impl Into<String>) -> Hdf5Error {
    Hdf5Error::Corrupt {
        what,
        offset,
        detail: detail.into(),
    }
}

pub(crate) fn unsupported(what: &'static str, offset: u64, feature: impl Into<String>) -> Hdf5Error {
    Hdf5Error::Unsupported {
        what,
        offset,
        feature: feature.into(),
    }
}

pub(crate) fn limit(what: &'static str, offset: u64, detail: impl Into<String>) -> Hdf5Error {
    Hdf5Error::Limit {
        what,
        offset,
        detail: detail.into(),
    }
}

/// Shorthand for results of this reader.
pub type Result<T> = std::result::Result<T, Hdf5Error>;
