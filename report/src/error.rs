//! What can go wrong turning records into reports. Every variant names what
//! failed and where (file and line, task and seed, condition), so a failed
//! eval run says which stream to rerun instead of just "empty input".
//!
//! ```
//! use lpnav_report::{ReportError, Task};
//!
//! let err = ReportError::MissingCalibration { task: Task::Indoor, seed: 2 };
//! assert!(err.to_string().contains("task Indoor seed 2"));
//! ```
use std::path::PathBuf;

use lpnav_nav::error::MetricsError;
use lpnav_plot::PlotError;

use crate::record::Task;

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// No episode records at all.
    #[error("no episode records to report on")]
    NoRecords,
    /// The on-time budget of a task and seed needs T1 episodes.
    #[error("no T1 Teacher (PP) calibration episodes for task {task} seed {seed}: the on-time budget cannot be set", task = task.display())]
    MissingCalibration { task: Task, seed: u64 },
    /// The same (task, condition, seed, episode) appears twice, e.g. a JSONL
    /// file concatenated with itself; counting both would bias every share.
    #[error("episode {episode} of {condition} on task {task} seed {seed} appears more than once", task = task.display())]
    DuplicateEpisode { task: Task, condition: String, seed: u64, episode: u32 },
    /// The budget quantile option is outside [0, 1].
    #[error("budget quantile must lie in [0, 1], got {0}")]
    BadQuantile(f32),
    /// A metric computation failed; `context` says for which stream.
    #[error("{context}: {source}")]
    Metrics { context: String, source: MetricsError },
    /// `episodes.csv` could not be written or read back (the `csv` crate's
    /// reason names the record and field).
    #[error("episodes.csv: {reason}")]
    Csv { reason: String },
    /// A file or directory could not be read or written.
    #[error("cannot {action} {path}: {source}")]
    Io { action: &'static str, path: PathBuf, source: std::io::Error },
    /// A line of a JSONL record file is not a valid [`crate::EpisodeRecord`].
    #[error("{path}:{line}: not a valid episode record: {source}")]
    Jsonl { path: PathBuf, line: usize, source: serde_json::Error },
    /// A record could not be serialised (e.g. to summary.json).
    #[error("cannot serialise {what} for {path}: {source}")]
    Serialize { what: &'static str, path: PathBuf, source: serde_json::Error },
    /// A figure could not be drawn or written.
    #[error("cannot write figure {path}: {source}")]
    Plot { path: PathBuf, source: PlotError },
}

impl ReportError {
    pub(crate) fn io(action: &'static str, path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> ReportError {
        let path = path.into();
        move |source| ReportError::Io { action, path, source }
    }
    pub(crate) fn metrics(context: impl Into<String>) -> impl FnOnce(MetricsError) -> ReportError {
        let context = context.into();
        move |source| ReportError::Metrics { context, source }
    }
}
