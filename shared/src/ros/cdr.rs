//! CDR as ROS 2 puts it on the wire and in bags: a 4-byte encapsulation header, then the
//! message in plain (XCDR1) CDR, aligned from the end of that header.

use byteorder::{BigEndian, ByteOrder, LittleEndian};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Encapsulation header of little-endian plain CDR (`CDR_LE`), what ROS 2 writes on x86/ARM.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header of big-endian plain CDR (`CDR_BE`).
pub const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// At most this many bytes may follow a decoded message: serializers pad the payload to a
/// multiple of 4 (the RTPS rule), and nothing else may be there.
const MAX_PADDING: usize = 3;

/// Why bytes are not a CDR message of the expected type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("{len} byte(s) of CDR: too short for the 4-byte encapsulation header")]
    MissingHeader { len: usize },
    #[error("encapsulation {0:02x?} is not supported: only plain CDR, CDR_LE (00 01) or CDR_BE (00 00)")]
    UnsupportedEncapsulation([u8; 2]),
    #[error("the CDR data ends early: {len} byte(s) after the header are not a whole message")]
    Truncated { len: usize },
    #[error("{extra} byte(s) follow the message; at most {MAX_PADDING} padding bytes may")]
    TrailingBytes { extra: usize },
    #[error("malformed CDR: {0}")]
    Malformed(String),
    #[error("cannot encode as CDR: {0}")]
    Encode(String),
}

/// `msg` as ROS 2 serializes it: [`CDR_LE`] and the little-endian CDR body.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&CDR_LE);
    // The serializer counts alignment from its own first byte, so the body is aligned from
    // the end of the header, as CDR requires.
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut out, msg)
        .map_err(|e| CdrError::Encode(e.to_string()))?;
    Ok(out)
}

/// A message from CDR with either byte order ([`CDR_LE`] or [`CDR_BE`]; the two option bytes
/// are ignored). Other encapsulations (parameter lists, XCDR2), truncated data and more than
/// 3 bytes after the message are refused.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CdrError> {
    let Some((header, body)) = bytes.split_first_chunk::<4>() else {
        return Err(CdrError::MissingHeader { len: bytes.len() });
    };
    match [header[0], header[1]] {
        [0x00, 0x01] => decode_body::<T, LittleEndian>(body),
        [0x00, 0x00] => decode_body::<T, BigEndian>(body),
        other => Err(CdrError::UnsupportedEncapsulation(other)),
    }
}

fn decode_body<T: DeserializeOwned, BO: ByteOrder>(body: &[u8]) -> Result<T, CdrError> {
    let (value, used) = cdr_encoding::from_bytes::<T, BO>(body).map_err(|e| match e {
        cdr_encoding::Error::Eof => CdrError::Truncated { len: body.len() },
        other => CdrError::Malformed(other.to_string()),
    })?;
    let extra = body.len().saturating_sub(used);
    if extra > MAX_PADDING {
        return Err(CdrError::TrailingBytes { extra });
    }
    Ok(value)
}
