//! `builtin_interfaces`: time stamps and durations.

use crate::ros::schema::ros_message;
use serde::{Deserialize, Serialize};

const NANOS_PER_SEC: u64 = 1_000_000_000;

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the epoch of the clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}
ros_message!(
    Time,
    "builtin_interfaces/msg/Time",
    "int32 sec\nuint32 nanosec\n",
    []
);

impl Time {
    /// The stamp `ns` nanoseconds after the epoch, or `None` past `i32::MAX` seconds (2038).
    pub fn from_nanos(ns: u64) -> Option<Self> {
        let sec = i32::try_from(ns / NANOS_PER_SEC).ok()?;
        Some(Self {
            sec,
            nanosec: (ns % NANOS_PER_SEC) as u32,
        })
    }

    /// Nanoseconds since the epoch, or `None` for a stamp before it or with
    /// `nanosec >= 10^9` (not a normalised stamp).
    pub fn to_nanos(&self) -> Option<u64> {
        let sec = u64::try_from(self.sec).ok()?;
        let nanosec = u64::from(self.nanosec);
        if nanosec >= NANOS_PER_SEC {
            return None;
        }
        Some(sec * NANOS_PER_SEC + nanosec)
    }
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}
ros_message!(
    Duration,
    "builtin_interfaces/msg/Duration",
    "int32 sec\nuint32 nanosec\n",
    []
);
