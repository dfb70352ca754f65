//! Bus errors: each names the operation, the key or file, and Zenoh's reason.
use lpnav_proto::{DecodeError, EncodeError};
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("bus config `{field}`: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error("reading Zenoh config {path}: {reason}")]
    ConfigFile { path: PathBuf, reason: String },
    #[error("setting Zenoh config `{path}` = {value}: {reason}")]
    ConfigValue { path: String, value: String, reason: String },
    #[error("opening the Zenoh session ({config}): {reason}")]
    Open { config: String, reason: String },
    #[error("declaring a {what} on `{key}`: {reason}")]
    Declare { what: &'static str, key: String, reason: String },
    #[error("encoding a message for `{key}`: {source}")]
    Encode { key: String, source: EncodeError },
    #[error("publishing on `{key}`: {reason}")]
    Put { key: String, reason: String },
    #[error("querying `{key}`: {reason}")]
    Query { key: String, reason: String },
    #[error("every reply to the query on `{key}` failed to decode; first error: {source}")]
    Decode { key: String, source: DecodeError },
    #[error("the subscription on `{key}` is closed (session closed or subscriber undeclared)")]
    Closed { key: String },
    #[error("closing the Zenoh session: {reason}")]
    Close { reason: String },
}
