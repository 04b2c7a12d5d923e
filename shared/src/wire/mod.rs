//! The link between the agent and the supervisor's page: the key expressions, the messages on
//! them, and the codec of Zenoh's remote-api WebSocket protocol the page speaks.
//!
//! No I/O: the agent and the page (wasm32) use the same code, and the agent's tests run the
//! codec against the real plugin.

pub mod access;
pub mod bytes;
pub mod keys;
pub mod messages;
pub mod remote_api;

/// Why a frame or message was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("{what}: truncated at byte {at} (needs {needed}, {left} left)")]
    Truncated {
        what: &'static str,
        at: usize,
        needed: usize,
        left: usize,
    },
    #[error("{what}: {why}")]
    Invalid { what: &'static str, why: String },
    #[error("message kind {id} is not one the remote-api plugin knows")]
    UnknownKind { id: u8 },
    #[error("message kind {id} is not one Saner's page uses")]
    Unsupported { id: u8 },
    #[error("{what} version {found}: this build speaks version {supported}")]
    Version {
        what: &'static str,
        found: u32,
        supported: u32,
    },
    #[error("{what}: {size} is over the limit of {limit}")]
    TooLarge {
        what: &'static str,
        size: usize,
        limit: usize,
    },
    #[error("{what}: {why}")]
    Json { what: &'static str, why: String },
}
