//! Typed errors: each names the chunk, setting or file that was wrong.
use lpnav_model::ModelError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    #[error("invalid PPO config: {0}")]
    Config(String),
    #[error("no trajectory chunks to train on")]
    NoChunks,
    #[error("chunk from `{actor_id}` is invalid: {source}")]
    InvalidChunk { actor_id: String, source: lpnav_proto::ValidationError },
    #[error("chunk from `{actor_id}`: {what} is {found}, expected {expected}")]
    ChunkMismatch { actor_id: String, what: &'static str, expected: usize, found: usize },
    #[error("recording a chunk: {0}")]
    Recorder(String),
    #[error("{path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    #[error(transparent)]
    Model(#[from] ModelError),
}
