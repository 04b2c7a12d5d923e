//! The HDF5 reader: fixtures written by h5py, the real Stretch frame, and damaged files.
#![allow(clippy::unwrap_used)]

mod common;
mod corruption;
mod fixtures;
mod real_file;
