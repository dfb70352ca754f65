//! Typed errors of the evaluator: each names what failed and where (config
//! field, file, task/seed/episode, condition).
use lpnav_report::Task;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A config value is unusable; `field` is its TOML path.
    #[error("eval config `{field}`: {reason}")]
    Config { field: String, reason: String },
    #[error("reading {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("parsing {path}: {reason}")]
    Parse { path: PathBuf, reason: String },
    #[error("writing {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("navigation config: {0}")]
    Nav(#[from] lpnav_nav::ConfigError),
    #[error("teacher on {task} seed {seed} episode {episode}: {source}", task = task.display())]
    Teacher { task: Task, seed: u64, episode: u32, source: lpnav_teacher::TeacherError },
    #[error("teacher config: {0}")]
    TeacherConfig(lpnav_teacher::TeacherError),
    /// The generator produced no layout the teacher can route through.
    #[error("no reachable {task} layout for seed {seed} episode {episode} after {attempts} attempts", task = task.display())]
    Unreachable { task: Task, seed: u64, episode: u32, attempts: u32 },
    #[error("episode {what} on {task} seed {seed} episode {episode}: {source}", task = task.display())]
    Episode { what: &'static str, task: Task, seed: u64, episode: u32, source: lpnav_nav::InputError },
    #[error("planner observation: {0}")]
    Obs(#[from] lpnav_nav::InputError),
    /// A condition needs a planner that was not provided.
    #[error("condition {condition} needs a {needed} planner, none was given")]
    MissingPlanner { condition: String, needed: &'static str },
    #[error("planner: {0}")]
    Model(#[from] lpnav_model::ModelError),
    #[error("planner output: {0}")]
    Tensor(#[from] tch::TchError),
    #[error("distilling {what}: {source}")]
    Distill { what: String, source: lpnav_distill::DistillError },
    #[error("report: {0}")]
    Report(#[from] lpnav_report::ReportError),
    /// A body of the fleet failed (a G1 env error, a wrong batch size).
    #[error("fleet ({body}): {reason}")]
    Fleet { body: &'static str, reason: String },
    #[error("the {0} body is not implemented in this build: {1}")]
    Unsupported(&'static str, &'static str),
}

impl EvalError {
    pub(crate) fn write(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> EvalError {
        let path = path.to_path_buf();
        move |source| EvalError::Write { path, source }
    }
}
