//! Typed errors: each names the tensor, file or setting that was wrong.
use std::path::PathBuf;

/// Everything that can go wrong building, loading or saving a network.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("invalid network config: {0}")]
    Config(String),
    #[error("weights were trained for observation layout `{found}`, this network expects `{expected}`")]
    LayoutMismatch { expected: String, found: String },
    #[error("weights lack tensor `{name}`")]
    MissingTensor { name: String },
    #[error("weights carry tensor `{name}` that this network does not have (another architecture?)")]
    UnexpectedTensor { name: String },
    #[error("tensor `{name}`: expected shape {expected:?}, found {found:?}")]
    TensorShape { name: String, expected: Vec<usize>, found: Vec<usize> },
    #[error("tensor `{name}`: {reason}")]
    TensorData { name: String, reason: String },
    #[error("tensor `{name}`: non-finite value {value} at flat index {index}")]
    NonFinite { name: String, index: usize, value: f64 },
    #[error("invalid weights update: {0}")]
    InvalidUpdate(#[from] lpnav_proto::ValidationError),
    #[error("{what}: expected {expected}, found {found}")]
    InputShape { what: &'static str, expected: String, found: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a readable safetensors file (corrupt or truncated?): {source}")]
    Safetensors { path: PathBuf, source: safetensors::SafeTensorError },
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("{path}: {source}")]
    InFile { path: PathBuf, source: Box<ModelError> },
    #[error("libtorch: {context}: {source}")]
    Torch { context: String, source: tch::TchError },
    #[error("asked libtorch for {requested} intra-op threads, it reports {actual}")]
    Threads { requested: usize, actual: usize },
}

impl ModelError {
    pub(crate) fn torch(context: impl Into<String>) -> impl FnOnce(tch::TchError) -> ModelError {
        let context = context.into();
        move |source| ModelError::Torch { context, source }
    }
}
