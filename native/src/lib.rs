//! The Saner agent: the command line and everything it runs on the robot's computer.
//!
//! The binary `saner` is a thin shell over [`cli`]; the rest is a library so that later
//! subcommands, the end-to-end tests and the benchmarks reach the same code.

pub mod agent;
pub mod allocator;
pub mod cli;
pub mod clock;
pub mod config;
pub mod device;
pub mod experiment;
pub mod link;
pub mod robot;
pub mod ros2;
pub mod sim;
pub mod store;
