//! Typed errors: each names what was wrong and where.
use crate::envelope::MessageKind;

/// A message failed its own consistency checks (shapes, NaN, checksum).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    #[error("field `{field}`: shape {shape:?} holds {expected} values but {found} were sent")]
    ShapeMismatch { field: &'static str, shape: Vec<u32>, expected: usize, found: usize },
    #[error("field `{field}`: expected shape {expected:?}, found {found:?}")]
    WrongShape { field: &'static str, expected: Vec<u32>, found: Vec<u32> },
    #[error("field `{field}`: non-finite value {value} at flat index {index}")]
    NonFinite { field: &'static str, index: usize, value: f32 },
    #[error("field `{field}`: {reason}")]
    Inconsistent { field: &'static str, reason: String },
    #[error("weights checksum mismatch: message says {declared:#010x}, tensors hash to {computed:#010x}")]
    Checksum { declared: u32, computed: u32 },
}

/// Decoding bytes received from the network or read from disk.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("message truncated: {what} needs {needed} bytes, only {got} present")]
    Truncated { what: &'static str, needed: usize, got: usize },
    #[error("message of {len} bytes exceeds the {limit}-byte limit")]
    Oversized { len: usize, limit: usize },
    #[error("not an lpnav message: magic bytes {found:02x?} (expected \"LPNV\")")]
    BadMagic { found: [u8; 4] },
    #[error("peer speaks lpnav schema version {peer}, this build speaks {ours}: upgrade the older side")]
    VersionMismatch { peer: u16, ours: u16 },
    #[error("unknown message kind tag {0} (a newer peer?)")]
    UnknownKind(u8),
    #[error("expected a {expected:?} message, received {found:?}")]
    WrongKind { expected: MessageKind, found: MessageKind },
    #[error("malformed {kind:?} {part}: {reason}")]
    Malformed { kind: MessageKind, part: &'static str, reason: String },
    #[error("{kind:?} message has {extra} trailing bytes after its body")]
    TrailingBytes { kind: MessageKind, extra: usize },
    #[error("invalid {kind:?} message: {source}")]
    Invalid { kind: MessageKind, source: ValidationError },
}

/// Encoding failed (only a message that fails validation or is too big).
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error("refusing to send an invalid {kind:?} message: {source}")]
    Invalid { kind: MessageKind, source: ValidationError },
    #[error("{kind:?} message would be {len} bytes, over the {limit}-byte limit")]
    Oversized { kind: MessageKind, len: usize, limit: usize },
    #[error("encoding {kind:?}: {reason}")]
    Encode { kind: MessageKind, reason: String },
}

/// A key-expression segment that Zenoh would misread.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KeyError {
    #[error("{what} is empty")]
    Empty { what: &'static str },
    #[error("{what} `{value}` contains `{ch}`; use letters, digits, '-', '_' or '.'")]
    BadChar { what: &'static str, value: String, ch: char },
}
