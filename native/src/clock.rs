//! The wall clock, as the messages the agent sends stamp it.

use std::time::{SystemTime, UNIX_EPOCH};

/// Wall-clock nanoseconds since 1970 (0 for a clock set before it).
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
