//! ROS 2 Humble messages as plain `serde` structs, their `.msg` definitions, and CDR.
//!
//! No I/O: this builds for `wasm32-unknown-unknown` too. Each struct lists its fields in the
//! order of the Humble `.msg` file, since CDR is positional; `uint8[] data` blobs go through
//! `serde_bytes` (one length prefix and one copy instead of a `u8` at a time). The same structs
//! serve `ros2-client` topics (`Serialize + DeserializeOwned`) and MCAP recordings
//! ([`RosMessage::TYPE`] names the schema, [`RosMessage::definition`] is its `ros2msg` text).
//!
//! ```
//! use saner_shared::ros::{RosMessage, decode, encode, std_msgs::Header, builtin_interfaces::Time};
//! let header = Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "base_link".into() };
//! let bytes = encode(&header).unwrap();
//! assert_eq!(&bytes[..4], &[0, 1, 0, 0]); // CDR_LE
//! assert_eq!(decode::<Header>(&bytes).unwrap(), header);
//! assert_eq!(Header::TYPE, "std_msgs/msg/Header");
//! ```

mod cdr;
mod schema;

pub mod builtin_interfaces;
pub mod control_msgs;
pub mod geometry_msgs;
pub mod image;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod std_srvs;
pub mod tf2_msgs;
pub mod trajectory_msgs;
pub mod visualization_msgs;

pub use cdr::{CDR_BE, CDR_LE, CdrError, decode, encode};
pub use schema::{MessageSchema, RosMessage};
