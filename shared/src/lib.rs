//! Saner's platform-independent core.
//!
//! Everything here is computation on values the caller hands in: no files, no sockets, no
//! clocks. The native agent and the browser client both build on it; with default features
//! off (no burn) it compiles for `wasm32-unknown-unknown`.

pub mod camera;
pub mod cloud;
pub mod demo;
pub mod features;
pub mod geometry;
pub mod hdf5;
pub mod labels;
#[cfg(feature = "model")]
pub mod learn;
pub mod metrics;
#[cfg(feature = "model")]
pub mod model;
mod named_choice;
pub mod pipeline;
pub mod rng;
pub mod ros;
pub mod rubric;
pub mod sampling;
pub mod synthetic;
mod voxel;
pub mod wire;
#[cfg(feature = "model")]
pub mod workload;
