//! Type names and `ros2msg` definitions, as MCAP schemas carry them.

use serde::Serialize;
use serde::de::DeserializeOwned;

/// One message type's name, its own `.msg` text and the message types its fields use.
#[derive(Debug)]
pub struct MessageSchema {
    /// The full ROS 2 name, `pkg/msg/Type` (`pkg/action/Type_Goal`, `pkg/srv/Type_Request`).
    pub type_name: &'static str,
    /// The type's own `.msg` text: one line per field or constant, each ending in `\n`.
    /// Nested types are written qualified (`std_msgs/Header header`) as rosbag2's
    /// definitions and rosbags' `generate_msgdef` give them.
    pub msg: &'static str,
    /// The message types used by its fields, in field order.
    pub nested: &'static [&'static MessageSchema],
}

impl MessageSchema {
    /// The `ros2msg` schema text: this type's `.msg` text, then every nested type once
    /// (depth first, in field order) after a line of 80 `=` and `MSG: pkg/Type`.
    pub fn definition(&self) -> String {
        let mut out = String::from(self.msg);
        let mut seen = vec![self.type_name];
        append_nested(self, &mut out, &mut seen);
        out
    }

    /// `pkg/Type`, the form the `MSG:` lines use.
    pub fn short_name(&self) -> String {
        let mut parts = self.type_name.split('/');
        match (parts.next(), parts.next(), parts.next()) {
            (Some(pkg), Some(_), Some(name)) => format!("{pkg}/{name}"),
            _ => self.type_name.to_owned(),
        }
    }
}

fn append_nested(schema: &MessageSchema, out: &mut String, seen: &mut Vec<&'static str>) {
    for dep in schema.nested {
        if seen.contains(&dep.type_name) {
            continue;
        }
        seen.push(dep.type_name);
        out.push_str(&"=".repeat(80));
        out.push_str("\nMSG: ");
        out.push_str(&dep.short_name());
        out.push('\n');
        out.push_str(dep.msg);
        append_nested(dep, out, seen);
    }
}

/// A ROS 2 message type: a `serde` struct in `.msg` field order with its name and definition.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// `pkg/msg/Type`, e.g. `sensor_msgs/msg/Image`.
    const TYPE: &'static str;
    const SCHEMA: &'static MessageSchema;

    /// The `ros2msg` schema text for MCAP (see [`MessageSchema::definition`]).
    fn definition() -> String {
        Self::SCHEMA.definition()
    }
}

/// `ros_message!(Type, "pkg/msg/Type", "field lines\n", [NestedA, NestedB])`.
macro_rules! ros_message {
    ($ty:ty, $name:literal, $msg:expr, [$($dep:ty),* $(,)?]) => {
        impl $crate::ros::RosMessage for $ty {
            const TYPE: &'static str = $name;
            const SCHEMA: &'static $crate::ros::MessageSchema = &$crate::ros::MessageSchema {
                type_name: $name,
                msg: $msg,
                nested: &[$(<$dep as $crate::ros::RosMessage>::SCHEMA),*],
            };
        }
    };
}
pub(crate) use ros_message;
