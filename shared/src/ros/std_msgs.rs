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
