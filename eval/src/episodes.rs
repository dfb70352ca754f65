//! The episode sets: for a task, seed and episode index, one layout, one
//! commanded speed and one nominal route length, identical for every
//! condition (the paper compares conditions on the same scenes). Evaluation
//! and demo collection draw from separate streams, so the planner is never
//! scored on a layout it was trained on.
use crate::error::EvalError;
use lpnav_proto::layout::{LayoutFamily, LayoutSpec};
use lpnav_report::Task;
use lpnav_sim::layouts::{generate_reachable, LayoutConfig};
use lpnav_teacher::TeacherConfig;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// Which stream of layouts an episode comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stream {
    /// Scored episodes (every condition sees the same ones).
    Eval,
    /// Teacher demonstrations for distillation (disjoint from `Eval`).
    Demo,
}

/// The layout family of a task.
pub fn family(task: Task) -> LayoutFamily {
    match task {
        Task::OpenWall => LayoutFamily::OpenWall,
        Task::Indoor => LayoutFamily::Indoor,
    }
}

/// SplitMix64 finaliser: nearby inputs give unrelated seeds.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of everything random about one episode (layout, speed, sensor
/// and gait noise, DAgger's coin): a function of task, seed, stream, index
/// and a retry counter only.
pub fn episode_seed(task: Task, seed: u64, stream: Stream, episode: u32, attempt: u32) -> u64 {
    let t = match task {
        Task::OpenWall => 1u64,
        Task::Indoor => 2,
    };
    let s = match stream {
        Stream::Eval => 0u64,
        Stream::Demo => 1,
    };
    mix(mix(mix(mix(seed ^ (t << 56)) ^ (s << 48)) ^ u64::from(episode)) ^ u64::from(attempt))
}

/// Everything fixed about one episode before it runs.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSetup {
    pub task: Task,
    pub seed: u64,
    pub stream: Stream,
    pub episode: u32,
    pub layout: LayoutSpec,
    /// Commanded speed v_cmd, m/s.
    pub v_cmd: f32,
    /// Nominal obstacle-aware route length L_obj (the teacher's A-star), m.
    pub route_length_m: Option<f32>,
    /// Seeds the body's noise and per-episode coins.
    pub noise_seed: u64,
}

/// What the episode sets are drawn from.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioSpec<'a> {
    pub layouts: &'a LayoutConfig,
    /// Grid and route settings define reachability and L_obj.
    pub teacher: &'a TeacherConfig,
    /// Commanded speed range, m/s, drawn uniformly per episode.
    pub speed_range_mps: [f32; 2],
}

/// Retries of the layout generator before an episode is declared impossible.
const MAX_ATTEMPTS: u32 = 16;

/// Episode `episode` of (`task`, `seed`, `stream`).
pub fn episode_setup(spec: &ScenarioSpec, task: Task, seed: u64, stream: Stream, episode: u32) -> Result<EpisodeSetup, EvalError> {
    for attempt in 0..MAX_ATTEMPTS {
        let es = episode_seed(task, seed, stream, episode, attempt);
        let (layout, route) = generate_reachable(spec.layouts, family(task), es, spec.teacher);
        // Both task families always have obstacles, so `None` means the
        // teacher found no route even with the clutter dropped: draw again.
        let Some(route_length_m) = route else { continue };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mix(es ^ 0x5eed));
        let [lo, hi] = spec.speed_range_mps;
        let v_cmd = if hi > lo { rng.random_range(lo..hi) } else { lo };
        return Ok(EpisodeSetup {
            task,
            seed,
            stream,
            episode,
            layout,
            v_cmd,
            route_length_m: Some(route_length_m),
            noise_seed: mix(es ^ 0x0415e),
        });
    }
    Err(EvalError::Unreachable { task, seed, episode, attempts: MAX_ATTEMPTS })
}

/// Episodes `first .. first + count` of (`task`, `seed`, `stream`).
pub fn episode_set(
    spec: &ScenarioSpec,
    task: Task,
    seed: u64,
    stream: Stream,
    first: u32,
    count: u32,
) -> Result<Vec<EpisodeSetup>, EvalError> {
    (first..first + count).map(|e| episode_setup(spec, task, seed, stream, e)).collect()
}
