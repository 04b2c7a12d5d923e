//! `std_msgs`.

use crate::ros::builtin_interfaces::Time;
use crate::ros::schema::ros_message;
use serde::{Deserialize, Serialize};

/// `std_msgs/msg/Header`: when and in which frame.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}
ros_message!(
    Header,
    "std_msgs/msg/Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
    [Time]
);

/// `std_msgs/msg/ColorRGBA`, each channel 0 to 1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ColorRGBA {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}
ros_message!(
    ColorRGBA,
    "std_msgs/msg/ColorRGBA",
    "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    []
);

/// `std_msgs/msg/String` (named apart from Rust's `String`).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StringMessage {
    pub data: String,
}
ros_message!(StringMessage, "std_msgs/msg/String", "string data\n", []);
