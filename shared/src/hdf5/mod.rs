//! A small, defensive, pure-Rust HDF5 reader over a byte slice.
//!
//! It reads what h5py writes for the home-robot demonstration files, in
//! both the "earliest" and "latest" library formats: old-style and new-style
//! groups (compact and dense), numeric, string and opaque datasets stored
//! compact, contiguous or chunked (deflate and shuffle filters).
//!
//! Supported: superblocks 0–3 with 2-, 4- or 8-byte offsets and lengths;
//! object headers v1 and v2 with continuation blocks; symbol-table groups,
//! compact and dense (fractal heap + v2 B-tree) link storage, hard and soft
//! links; integer, IEEE float (16/32/64-bit), enum-of-integer (numpy
//! `bool`), fixed and variable-length string and opaque datatypes in either
//! byte order; compact, contiguous and chunked layouts (v1 B-tree, single
//! chunk, implicit, fixed array and v2 B-tree indexes) with the deflate and
//! shuffle filters. Fill values and attributes are ignored (never-written
//! data reads as zeros).
//!
//! [`Hdf5Error::Unsupported`] names what is not: external links (reported
//! as [`Hdf5Error::WrongKind`]), the extensible array chunk index, virtual
//! and pre-1.8 (v1/v2) layouts, other filters (lzf, szip, fletcher32, ...),
//! shared messages, huge fractal-heap objects, non-IEEE floats and integers
//! with padding bits. Compound, array, reference, time and bitfield types
//! open as [`DataType::Other`] but cannot be converted.
//!
//! The input is never trusted: every offset and length is checked, index
//! walks are bounded, and sizes read from the file are checked against the
//! input before anything is allocated. The reader does no I/O.
//!
//! ```no_run
//! # fn demo(bytes: &[u8]) -> Result<(), saner_shared::hdf5::Hdf5Error> {
//! use saner_shared::hdf5::Hdf5File;
//! let file = Hdf5File::parse(bytes)?;
//! let q = file.dataset("/0/q")?.read_f64()?;
//! let png = file.dataset("/0/rgb/0")?.read_bytes()?;
//! # Ok(()) }
//! ```

mod btree1;
mod btree2;
mod checksum;
mod chunks;
mod cursor;
mod dataset;
mod datatype;
mod error;
mod filters;
mod fractal_heap;
mod global_heap;
mod group;
mod local_heap;
mod messages;
mod object_header;
mod superblock;

pub use dataset::{Dataset, EXTRA_BYTES, MAX_EXPANSION};
pub use datatype::{ByteOrder, CharSet, DataType, StringPadding};
pub use error::{Hdf5Error, Result};

use cursor::FileCtx;
use messages::LinkTarget;
use object_header::{MSG_DATATYPE, MSG_LAYOUT, ObjectHeader};

/// Soft links followed while resolving one path.
const MAX_SOFT_LINKS: u32 = 16;
/// Components in one path, soft-link targets included.
const MAX_COMPONENTS: usize = 1024;

/// What a path names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectKind {
    /// A group of named members.
    Group,
    /// A dataset.
    Dataset,
    /// A committed (named) datatype.
    NamedDatatype,
}

/// An HDF5 file held in memory.
#[derive(Clone, Copy, Debug)]
pub struct Hdf5File<'a> {
    ctx: FileCtx<'a>,
    root: u64,
    superblock_version: u8,
}

impl<'a> Hdf5File<'a> {
    /// Finds and checks the superblock; objects are read on demand.
    ///
    /// # Errors
    /// [`Hdf5Error::NotHdf5`] without a signature, [`Hdf5Error::Truncated`]
    /// when the input is shorter than the superblock says, and other
    /// variants for a malformed or unsupported superblock.
    pub fn parse(bytes: &'a [u8]) -> Result<Self> {
        let sb = superblock::read(bytes)?;
        Ok(Hdf5File {
            ctx: sb.ctx,
            root: sb.root,
            superblock_version: sb.version,
        })
    }

    /// Version of the superblock (0 and 1 for "earliest" files, 2 and 3 for
    /// newer ones).
    #[must_use]
    pub fn superblock_version(&self) -> u8 {
        self.superblock_version
    }

    /// Names of the members of a group, sorted bytewise, without duplicates.
    ///
    /// # Errors
    /// [`Hdf5Error::NotFound`] or [`Hdf5Error::WrongKind`] when the path does
    /// not name a group; others when the file is malformed.
    pub fn members(&self, group_path: &str) -> Result<Vec<String>> {
        let (path, header) = self.object(group_path)?;
        let group = group::open(&self.ctx, &header)
            .map_err(|e| e.at(&path))?
            .ok_or_else(|| Hdf5Error::WrongKind {
                path: path.clone(),
                detail: "is not a group".into(),
            })?;
        let mut names: Vec<String> = group::links(&self.ctx, &group, header.addr)
            .map_err(|e| e.at(&path))?
            .into_iter()
            .map(|l| l.name)
            .collect();
        names.sort();
        names.dedup();
        Ok(names)
    }

    /// Whether `path` names a group, a dataset or a named datatype.
    ///
    /// # Errors
    /// [`Hdf5Error::NotFound`] when nothing is there; others when the file
    /// is malformed.
    pub fn kind(&self, path: &str) -> Result<ObjectKind> {
        let (path, header) = self.object(path)?;
        classify(&self.ctx, &header).map_err(|e| e.at(&path))
    }

    /// Opens the dataset at `path`, reading its metadata (not its data).
    ///
    /// # Errors
    /// [`Hdf5Error::NotFound`] or [`Hdf5Error::WrongKind`] when the path does
    /// not name a dataset; others when its metadata is malformed or uses an
    /// unsupported feature.
    pub fn dataset(&self, path: &str) -> Result<Dataset<'a>> {
        let (path, header) = self.object(path)?;
        match classify(&self.ctx, &header).map_err(|e| e.at(&path))? {
            ObjectKind::Dataset => Dataset::open(self.ctx, &path, &header).map_err(|e| e.at(&path)),
            ObjectKind::Group => Err(Hdf5Error::WrongKind {
                path,
                detail: "is a group, not a dataset".into(),
            }),
            ObjectKind::NamedDatatype => Err(Hdf5Error::WrongKind {
                path,
                detail: "is a named datatype, not a dataset".into(),
            }),
        }
    }

    /// Resolves `path` and reads its object header; also returns the path
    /// in canonical form ("/a/b") for messages.
    fn object(&self, path: &str) -> Result<(String, ObjectHeader)> {
        let parts: Vec<&str> = path.split('/').filter(|p| !p.is_empty() && *p != ".").collect();
        let canonical = format!("/{}", parts.join("/"));
        let mut hops = 0;
        let addr = self.resolve(self.root, &parts, &canonical, &mut hops)?;
        let header = object_header::read(&self.ctx, addr).map_err(|e| e.at(&canonical))?;
        Ok((canonical, header))
    }

    /// Follows `parts` from the group at `start`.
    fn resolve(&self, start: u64, parts: &[&str], full: &str, hops: &mut u32) -> Result<u64> {
        if parts.len() > MAX_COMPONENTS {
            return Err(error::limit(
                "path",
                0,
                format!("more than {MAX_COMPONENTS} components"),
            ));
        }
        let mut current = start;
        let mut walked = String::new();
        for part in parts {
            let here = if walked.is_empty() {
                "/".to_owned()
            } else {
                walked.clone()
            };
            let header = object_header::read(&self.ctx, current).map_err(|e| e.at(&here))?;
            let group = group::open(&self.ctx, &header)
                .map_err(|e| e.at(&here))?
                .ok_or_else(|| Hdf5Error::WrongKind {
                    path: here.clone(),
                    detail: "is not a group".into(),
                })?;
            walked.push('/');
            walked.push_str(part);
            let target = group::lookup(&self.ctx, &group, part)
                .map_err(|e| e.at(&here))?
                .ok_or_else(|| Hdf5Error::NotFound { path: walked.clone() })?;
            current = match target {
                LinkTarget::Hard(addr) => addr,
                LinkTarget::Soft(value) => {
                    *hops += 1;
                    if *hops > MAX_SOFT_LINKS {
                        return Err(error::limit(
                            "path",
                            0,
                            format!("{full}: more than {MAX_SOFT_LINKS} soft links"),
                        ));
                    }
                    let target_parts: Vec<&str> =
                        value.split('/').filter(|p| !p.is_empty() && *p != ".").collect();
                    let from = if value.starts_with('/') {
                        self.root
                    } else {
                        current
                    };
                    self.resolve(from, &target_parts, full, hops)
                        .map_err(|e| e.at(&walked))?
                }
                LinkTarget::External(file, target) => {
                    return Err(Hdf5Error::WrongKind {
                        path: walked,
                        detail: format!(
                            "is an external link to {file}:{target}, which this reader does not follow"
                        ),
                    });
                }
            };
        }
        Ok(current)
    }
}

fn classify(ctx: &FileCtx<'_>, header: &ObjectHeader) -> Result<ObjectKind> {
    if group::open(ctx, header)?.is_some() {
        Ok(ObjectKind::Group)
    } else if header.has(MSG_LAYOUT) {
        Ok(ObjectKind::Dataset)
    } else if header.has(MSG_DATATYPE) {
        Ok(ObjectKind::NamedDatatype)
    } else {
        Err(error::corrupt(
            "object header",
            header.addr,
            "neither a group, a dataset nor a named datatype",
        ))
    }
}
