//! The Saner agent: the command line and everything it runs on the robot's computer.
//!
//! The binary `saner` is a thin shell over [`cli`]; the rest is a library so that later
//! subcommands, the end-to-end tests and the benchmarks reach the same code.

pub mod act_report;
pub mod bench_cmd;
pub mod cli;
pub mod cloud_report;
pub mod demos_cmd;
pub mod device;
pub mod experiment;
pub mod library_train;
pub mod link;
pub mod robot;
pub mod robot_cmd;
pub mod ros2;
pub mod serve;
pub mod sim;
pub mod sim_cmd;
pub mod store;
pub mod train;
pub mod users_cmd;
