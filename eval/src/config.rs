//! The evaluation pipeline's settings, with the reason for every default.
//! `configs/eval/proxy.toml` is the paper's protocol scaled to the CPU
//! budget of a 2-core machine; `configs/eval/smoke.toml` is a tiny run for
//! the end-to-end test. Every section of the navigation stack (nav config,
//! layouts, teacher, gait, distiller) is embedded, so one file (and the
//! resolved copy written next to the results) says everything a run used.
use crate::error::EvalError;
use lpnav_distill::DistillConfig;
use lpnav_nav::proxy::GaitConfig;
use lpnav_nav::NavConfig;
use lpnav_report::Task;
use lpnav_sim::layouts::LayoutConfig;
use lpnav_teacher::TeacherConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which body runs the episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum BodyKind {
    /// The planar proxy (`lpnav_nav::proxy`): no physics engine, CPU-cheap.
    #[default]
    Proxy,
    /// The MuJoCo G1 driven by a frozen backbone checkpoint.
    G1,
}

impl BodyKind {
    pub fn name(self) -> &'static str {
        match self {
            BodyKind::Proxy => "proxy",
            BodyKind::G1 => "g1",
        }
    }
}

/// How teacher demonstrations are collected for distillation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemoConfig {
    /// Teacher episodes per task, per label control, per seed. 200: about
    /// 100k labelled steps per task (a 6-10 m route at 0.5-1.2 m/s is
    /// 400-800 steps), which the proxy collects in seconds; the planner then
    /// sees each layout family in hundreds of configurations.
    pub episodes_per_task: u32,
    /// Steps per demo chunk (T). 48: about one second, the size an actor
    /// publishes; the replay joins consecutive chunks into one stream.
    pub chunk_steps: usize,
    /// DAgger rounds after the first distillation: the student drives a
    /// share of new episodes while the teacher labels, then training goes
    /// on with the grown replay. Corrects the student on the states its own
    /// mistakes lead to, which plain BC never shows it.
    pub dagger_rounds: u32,
    /// Episodes per task and round under DAgger.
    pub dagger_episodes_per_task: u32,
    /// Probability per DAgger episode that the student drives.
    pub dagger_drive_prob: f32,
    /// Distillation steps after each DAgger round.
    pub dagger_train_steps: u64,
    /// Std of the slowly varying heading perturbation added to the executed
    /// command of teacher-driven demo episodes, rad (labels stay clean;
    /// DART-style). It shows the student how the teacher recovers from small
    /// drifts, and it decorrelates the body's own velocity (which the
    /// odometry planner sees) from the label, so the student cannot just
    /// copy its current turn rate. 0 = plain teacher rollouts.
    pub command_noise_rad: f32,
    /// Correlation time of that perturbation, s.
    pub command_noise_time_s: f32,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            episodes_per_task: 200,
            chunk_steps: 48,
            dagger_rounds: 0,
            dagger_episodes_per_task: 100,
            dagger_drive_prob: 0.5,
            dagger_train_steps: 300,
            command_noise_rad: 0.0,
            command_noise_time_s: 0.5,
        }
    }
}

/// The whole evaluation run: demos, distillation, every condition, report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Which body runs the episodes.
    pub body: BodyKind,
    /// Navigation tasks (paper III-A: open straight wall and indoor).
    pub tasks: Vec<Task>,
    /// Evaluation seeds: the layouts of each and the planners' training seed
    /// (paper: 0, 1, 2; tables report mean +- std over them).
    pub seeds: Vec<u64>,
    /// Scored episodes per task, condition and seed (paper: 500).
    pub episodes_per_seed: u32,
    /// Bodies stepped in parallel (paper: 256). Only a batch size: results
    /// do not depend on it, since every episode's randomness is its own.
    pub envs: usize,
    /// Commanded speed range, m/s (paper: the open wall is approached at
    /// 0.5-1.2 m/s), drawn per episode.
    pub speed_range_mps: [f32; 2],
    /// Episode time limit, s. 40: the paper's on-time windows are 23-31 s,
    /// and late arrivals (T-rel late) must fit after them.
    pub time_limit_s: f32,
    /// Policy step, s (the backbone's 50 Hz).
    pub policy_dt_s: f32,
    /// Keep every k-th base position in the records (5 at 50 Hz: 10 Hz
    /// paths, enough for trajectory figures at a tenth of the size).
    pub path_every_steps: u32,
    /// Also run Table III's ablations (open wall only, as in the paper).
    pub ablations: bool,
    pub demo: DemoConfig,
    /// Masked recurrent BC (window, burn-in, batch, rate, `train_steps`).
    pub distill: DistillConfig,
    /// Sensors, safety filter, proxy dynamics, metric definitions, goal radius.
    pub nav: NavConfig,
    /// The layout generators.
    pub layouts: LayoutConfig,
    /// The teacher's grid, route and gate (mode and teacher forcing are set
    /// per condition).
    pub teacher: TeacherConfig,
    /// The proxy's synthetic gait (the DR planner's joint velocities).
    pub gait: GaitConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            body: BodyKind::Proxy,
            tasks: Task::ALL.to_vec(),
            seeds: vec![0, 1, 2],
            episodes_per_seed: 500,
            envs: 256,
            speed_range_mps: [0.5, 1.2],
            time_limit_s: 40.0,
            policy_dt_s: 0.02,
            path_every_steps: 5,
            ablations: true,
            demo: DemoConfig::default(),
            distill: DistillConfig::default(),
            nav: NavConfig::default(),
            layouts: LayoutConfig::default(),
            teacher: TeacherConfig::default(),
            gait: GaitConfig::default(),
        }
    }
}

impl PipelineConfig {
    /// Reads and validates a TOML file; missing keys take their defaults.
    pub fn load(path: &Path) -> Result<Self, EvalError> {
        let text = std::fs::read_to_string(path).map_err(|source| EvalError::Read { path: path.to_path_buf(), source })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses TOML text (`origin` names it in errors) and validates it.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self, EvalError> {
        let cfg: Self = toml::from_str(text).map_err(|e| EvalError::Parse { path: origin.to_path_buf(), reason: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The resolved config as TOML (written next to the results).
    pub fn to_toml(&self) -> Result<String, EvalError> {
        toml::to_string(self).map_err(|e| EvalError::Parse { path: "<serialising the eval config>".into(), reason: e.to_string() })
    }

    /// Rejects settings that make the run meaningless; errors name the field.
    pub fn validate(&self) -> Result<(), EvalError> {
        let bad = |field: &str, reason: String| Err(EvalError::Config { field: field.into(), reason });
        if self.tasks.is_empty() {
            return bad("tasks", "at least one task".into());
        }
        if self.seeds.is_empty() {
            return bad("seeds", "at least one seed".into());
        }
        let mut seen = self.seeds.clone();
        seen.sort_unstable();
        seen.dedup();
        if seen.len() != self.seeds.len() {
            return bad("seeds", format!("{:?} repeats a seed (its episodes would count twice)", self.seeds));
        }
        if self.episodes_per_seed == 0 {
            return bad("episodes_per_seed", "must be at least 1".into());
        }
        if self.envs == 0 {
            return bad("envs", "must be at least 1".into());
        }
        let [lo, hi] = self.speed_range_mps;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
            return bad("speed_range_mps", format!("[{lo}, {hi}] must be positive and ordered"));
        }
        if !(self.time_limit_s.is_finite() && self.time_limit_s > 0.0) {
            return bad("time_limit_s", format!("{} must be positive", self.time_limit_s));
        }
        if !(self.policy_dt_s.is_finite() && self.policy_dt_s > 0.0 && self.policy_dt_s < self.time_limit_s) {
            return bad("policy_dt_s", format!("{} must be positive and below the time limit", self.policy_dt_s));
        }
        if self.path_every_steps == 0 {
            return bad("path_every_steps", "must be at least 1".into());
        }
        if self.demo.episodes_per_task == 0 {
            return bad("demo.episodes_per_task", "must be at least 1 (the planners learn from them)".into());
        }
        if self.demo.chunk_steps == 0 {
            return bad("demo.chunk_steps", "must be at least 1".into());
        }
        if !(self.demo.command_noise_rad.is_finite() && self.demo.command_noise_rad >= 0.0) {
            return bad("demo.command_noise_rad", format!("{} must be >= 0", self.demo.command_noise_rad));
        }
        if !(self.demo.command_noise_time_s.is_finite() && self.demo.command_noise_time_s > 0.0) {
            return bad("demo.command_noise_time_s", format!("{} must be > 0", self.demo.command_noise_time_s));
        }
        if !(0.0..=1.0).contains(&self.demo.dagger_drive_prob) {
            return bad("demo.dagger_drive_prob", format!("{} must lie in [0, 1]", self.demo.dagger_drive_prob));
        }
        self.distill.validate().map_err(|e| EvalError::Config { field: "distill".into(), reason: e.to_string() })?;
        self.nav.validate()?;
        self.teacher.validate().map_err(EvalError::TeacherConfig)?;
        self.gait.validate("gait")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/eval").join(name)
    }

    #[test]
    fn shipped_configs_load_and_round_trip() {
        for name in ["proxy.toml", "smoke.toml"] {
            let cfg = PipelineConfig::load(&shipped(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            let back = PipelineConfig::from_toml_str(&cfg.to_toml().unwrap(), Path::new("resolved")).unwrap();
            assert_eq!(back, cfg, "{name} does not survive its resolved copy");
        }
        let proxy = PipelineConfig::load(&shipped("proxy.toml")).unwrap();
        assert_eq!(proxy.seeds, vec![0, 1, 2]);
        assert_eq!(proxy.tasks, Task::ALL.to_vec());
        assert_eq!(proxy.speed_range_mps, [0.5, 1.2]);
    }

    #[test]
    fn bad_values_name_their_field() {
        let cases = [
            ("seeds = [0, 0]", "seeds"),
            ("episodes_per_seed = 0", "episodes_per_seed"),
            ("speed_range_mps = [1.2, 0.5]", "speed_range_mps"),
            ("[demo]\ndagger_drive_prob = 2.0", "demo.dagger_drive_prob"),
            ("[distill]\nwindow = 0", "distill"),
            ("[gait]\nstride_hz_at_rest = -1.0", "gait.stride_hz_at_rest"),
        ];
        for (text, field) in cases {
            let e = PipelineConfig::from_toml_str(text, Path::new("x.toml")).unwrap_err().to_string();
            assert!(e.contains(field), "{text}: {e}");
        }
        let e = PipelineConfig::from_toml_str("episodes = 3", Path::new("x.toml")).unwrap_err().to_string();
        assert!(e.contains("x.toml") && e.contains("episodes"), "{e}");
    }
}
