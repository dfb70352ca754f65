//! Typed errors: each says what failed and where (field, sender, step, file).
use std::path::PathBuf;

/// Why a demo chunk was refused. The replay is unchanged when this is returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChunkError {
    #[error("`{field}` has shape {found:?}, expected {expected}")]
    Shape { field: &'static str, expected: String, found: Vec<u32> },
    #[error("`{field}`: shape {shape:?} promises {expected} values, {found} present")]
    DataLength { field: &'static str, shape: Vec<u32>, expected: usize, found: usize },
    #[error("observation width {found} does not match the {variant} planner's o_lp width {expected}")]
    ObsDim { expected: usize, found: usize, variant: &'static str },
    #[error("label width {found} does not match the {variant} planner's {expected} label column(s) ({columns})")]
    LabelWidth { expected: usize, found: usize, variant: &'static str, columns: &'static str },
    #[error(
        "mismatched variant: the chunk looks like {found} data (o_lp width {obs_dim}, {label_dim} label column(s)), \
         this distiller trains the {expected} planner (o_lp width {expected_obs_dim}, {expected_label_dim} label column(s))"
    )]
    VariantMismatch {
        expected: &'static str,
        found: &'static str,
        obs_dim: usize,
        label_dim: usize,
        expected_obs_dim: usize,
        expected_label_dim: usize,
    },
    #[error("`{field}` holds the non-finite value {value} at step {step}, env {env}")]
    NonFinite { field: &'static str, step: usize, env: usize, value: f32 },
    #[error("`{field}` must be 0 or 1, found {value} at step {step}, env {env}")]
    NotAFlag { field: &'static str, step: usize, env: usize, value: f32 },
}

impl ChunkError {
    /// A short stable name per kind, the unit rejections are counted in.
    pub fn class(&self) -> &'static str {
        match self {
            ChunkError::Shape { .. } => "shape",
            ChunkError::DataLength { .. } => "data_length",
            ChunkError::ObsDim { .. } => "obs_dim",
            ChunkError::LabelWidth { .. } => "label_width",
            ChunkError::VariantMismatch { .. } => "variant_mismatch",
            ChunkError::NonFinite { .. } => "non_finite",
            ChunkError::NotAFlag { .. } => "not_a_flag",
        }
    }
}

/// Everything the distiller can report.
#[derive(Debug, thiserror::Error)]
pub enum DistillError {
    #[error("distill config `{field}`: {reason}")]
    Config { field: &'static str, reason: String },
    #[error("reading the distill config {path}: {source}")]
    ConfigRead { path: PathBuf, source: std::io::Error },
    #[error("parsing the distill config {path}: {reason}")]
    ConfigParse { path: PathBuf, reason: String },
    #[error("demo chunk from `{sender}` rejected: {source}")]
    Chunk { sender: String, source: ChunkError },
    #[error("the replay is empty: add demo chunks before training")]
    EmptyReplay,
    #[error("step {step}: {what} is not finite ({detail}); the step was skipped and the weights are unchanged")]
    NonFinite { step: u64, what: &'static str, detail: String },
    #[error("batch: {0}")]
    Batch(String),
    #[error("model: {0}")]
    Model(#[from] lpnav_model::ModelError),
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    #[error("device `{0}` is not available (built without CUDA, or no GPU); use `cpu`")]
    Device(String),
    #[error("bus: {0}")]
    Bus(#[from] lpnav_bus::BusError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// `distill.csv` could not be written or read (the `csv` crate's reason
    /// names the record and field).
    #[error("{path}: {reason}")]
    Csv { path: PathBuf, reason: String },
}

impl DistillError {
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> DistillError {
        let path = path.to_path_buf();
        move |source| DistillError::Io { path, source }
    }
}
