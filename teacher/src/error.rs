//! Typed failures of the teacher: bad inputs, unusable layouts, planning
//! failures and file IO, each naming what failed.

use std::path::PathBuf;

/// Which end of a route a planning failure refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    Start,
    Goal,
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Endpoint::Start => "start",
            Endpoint::Goal => "goal",
        })
    }
}

/// Why A-star found no route. Planning never panics; every "no path" case
/// is one of these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("{which} ({x:.3}, {y:.3}) lies outside the grid bounds [{:.2}, {:.2}, {:.2}, {:.2}]", bounds[0], bounds[1], bounds[2], bounds[3])]
    OutOfBounds { which: Endpoint, x: f32, y: f32, bounds: [f32; 4] },
    #[error("start ({x:.3}, {y:.3}) is inside an obstacle or its inflation zone (clearance {clearance:.3} m)")]
    StartInCollision { x: f32, y: f32, clearance: f32 },
    #[error("goal ({x:.3}, {y:.3}) is inside an obstacle or its inflation zone (clearance {clearance:.3} m)")]
    GoalInCollision { x: f32, y: f32, clearance: f32 },
    #[error("goal ({:.3}, {:.3}) is unreachable from start ({:.3}, {:.3}) after expanding {expanded} cells", goal[0], goal[1], start[0], start[1])]
    Unreachable { start: [f32; 2], goal: [f32; 2], expanded: usize },
}

/// A grid that cannot be built from the given layout or parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("grid resolution must be a positive finite number of metres, got {0}")]
    BadResolution(f32),
    #[error("layout bounds [{:.2}, {:.2}, {:.2}, {:.2}] are not a finite, non-empty rectangle", .0[0], .0[1], .0[2], .0[3])]
    BadBounds([f32; 4]),
    #[error("grid of {width} x {height} cells exceeds the limit of {limit} cells; use a coarser resolution")]
    TooLarge { width: usize, height: usize, limit: usize },
    #[error("obstacle {index} has non-finite or negative geometry")]
    BadObstacle { index: usize },
    #[error("occupancy has {found} cells but the grid is {width} x {height}")]
    OccupancyLength { width: usize, height: usize, found: usize },
}

/// Everything the teacher crate can fail with.
#[derive(Debug, thiserror::Error)]
pub enum TeacherError {
    #[error("cannot read layout {path}: {source}")]
    ReadLayout { path: PathBuf, source: std::io::Error },
    #[error("cannot parse TOML layout {path}: {source}")]
    ParseLayoutToml { path: PathBuf, source: toml::de::Error },
    #[error("cannot parse JSON layout {path}: {source}")]
    ParseLayoutJson { path: PathBuf, source: serde_json::Error },
    #[error("layout {path} is invalid: {source}")]
    InvalidLayout { path: PathBuf, source: lpnav_proto::ValidationError },
    #[error("layout {path} has no .toml or .json extension, so its format is unknown")]
    UnknownLayoutFormat { path: PathBuf },
    #[error("cannot read teacher config {path}: {source}")]
    ReadConfig { path: PathBuf, source: std::io::Error },
    #[error("cannot parse teacher config {path}: {source}")]
    ParseConfig { path: PathBuf, source: toml::de::Error },
    #[error("invalid teacher config: {field} = {value} ({reason})")]
    InvalidConfig { field: &'static str, value: f32, reason: &'static str },
    #[error("cannot build the occupancy grid: {0}")]
    Grid(#[from] GridError),
    #[error("cannot plan the route: {0}")]
    Plan(#[from] PlanError),
    #[error("{group} ray grid has {found} values, expected 64 (8 x 8)")]
    RayGridLength { group: &'static str, found: usize },
    #[error("stacked ray array has {found} values, expected 192 (front, left, right x 64)")]
    StackedRayLength { found: usize },
    #[error("teacher input {field} is not finite")]
    NonFiniteInput { field: &'static str },
    #[error("velocity labels are enabled but the step carried no measured forward velocity")]
    MissingVelocity,
    #[error("cannot write plan picture {path}: {source}")]
    Picture { path: PathBuf, source: lpnav_plot::PlotError },
}
