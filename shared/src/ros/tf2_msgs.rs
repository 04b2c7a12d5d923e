//! `tf2_msgs`.

use crate::ros::geometry_msgs::TransformStamped;
use crate::ros::schema::ros_message;
use serde::{Deserialize, Serialize};

/// `tf2_msgs/msg/TFMessage`, what `/tf` and `/tf_static` carry.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}
ros_message!(
    TFMessage,
    "tf2_msgs/msg/TFMessage",
    "geometry_msgs/TransformStamped[] transforms\n",
    [TransformStamped]
);
