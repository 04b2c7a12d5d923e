//! `std_srvs`: the `Trigger` service the Stretch driver's mode switches use.

use crate::ros::schema::ros_message;
use serde::{Deserialize, Serialize};

/// `std_srvs/srv/Trigger_Request`. The `.srv` request is empty; rosidl gives an empty message
/// the one field `uint8 structure_needs_at_least_one_member`, so it is one byte on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}
ros_message!(
    TriggerRequest,
    "std_srvs/srv/Trigger_Request",
    "uint8 structure_needs_at_least_one_member\n",
    []
);

/// `std_srvs/srv/Trigger_Response`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether the service did what was asked.
    pub success: bool,
    /// Informational, e.g. for error messages.
    pub message: String,
}
ros_message!(
    TriggerResponse,
    "std_srvs/srv/Trigger_Response",
    "bool success\nstring message\n",
    []
);
