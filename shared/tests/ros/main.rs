//! ROS 2 messages: CDR bytes against rosbags, the schema texts, and damaged input.
#![allow(clippy::unwrap_used)]

mod golden;
mod messages;
