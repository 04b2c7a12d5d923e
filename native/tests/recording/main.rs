//! Recordings: ROS 2 bags (rosbag2 + MCAP) written and read back, checked by the independent
//! Python readers, recordings in the real robot's style, and damaged files.
#![allow(clippy::unwrap_used)]

mod common;
mod damaged;
mod foreign;
mod lerobot;
mod original;
mod python_readers;
mod round_trip;
