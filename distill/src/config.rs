//! Distiller settings with the reason for every default.
//! `configs/distill.toml` holds the same defaults as a file; a test keeps
//! the two in sync.
//!
//! ```
//! use lpnav_distill::DistillConfig;
//!
//! let cfg: DistillConfig = toml::from_str("window = 16\nburn_in = 8").unwrap();
//! assert_eq!(cfg.window, 16);
//! assert_eq!(cfg.windows_per_batch, DistillConfig::default().windows_per_batch);
//! cfg.validate().unwrap();
//! let bad = DistillConfig { window: 0, ..DistillConfig::default() };
//! assert!(bad.validate().unwrap_err().to_string().contains("window"));
//! ```
use crate::error::DistillError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Masked recurrent behaviour cloning: windows, optimiser, replay, cadence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistillConfig {
    /// Steps per TBPTT window that carry loss. 32 steps (0.64 s at 50 Hz,
    /// about 8 ToF frames at 12 Hz) span one bypass decision while keeping
    /// the backward pass through the GRU short and stable.
    pub window: usize,
    /// Steps before each window that only warm the hidden state (no loss,
    /// no gradient). Windows start at random points of a stream with a zero
    /// hidden state; 16 steps let the GRU rebuild most of its memory first
    /// (R2D2-style burn-in) at a third of the forward cost.
    pub burn_in: usize,
    /// Windows per batch. 64 x 48 steps = 3072 samples: enough streams per
    /// step for a low-variance gradient, about 0.1 s per step on one CPU thread.
    pub windows_per_batch: usize,
    /// Adam learning rate. 1e-3 is Adam's standard rate for a small
    /// supervised network (about 70k parameters) with clean labels.
    pub learning_rate: f64,
    /// Global gradient-norm clip. 1.0 bounds the rare exploding update of
    /// a GRU through a long window without touching ordinary steps.
    pub max_grad_norm: f64,
    /// Weight of the v_x squared error (dead reckoning only). 1.0: dpsi* in
    /// rad and v_x in m/s are both O(1), and an equal weight keeps the
    /// goal integration as important as steering.
    pub vx_loss_weight: f64,
    /// Replay capacity in stored steps; the oldest steps go first. 200k
    /// steps of a 202-wide o_lp are about 170 MB, and at 64 envs x 50 Hz
    /// about a minute of fresh experience per actor.
    pub replay_capacity: usize,
    /// Stored steps before the distiller process takes its first step, so
    /// the first batches are not many copies of one chunk. 8192 is a few
    /// chunks of a typical actor (64 envs x 64 steps = 4096 each).
    pub min_replay_steps: usize,
    /// Seed of the network initialisation and of the window sampler (each
    /// step's batch depends only on seed, step and replay contents, so a
    /// resumed run draws what an uninterrupted one would).
    pub seed: u64,
    /// `cpu` or `cuda` (`cuda:N`). CPU by default: the planner is small and
    /// the distiller shares the machine with CPU actors.
    pub device: String,
    /// libtorch intra-op threads. 1: the distiller runs beside MuJoCo
    /// actors on a small machine, and more threads slowed co-located
    /// processes (see the learner's measurement); 0 leaves libtorch's setting alone.
    pub torch_threads: usize,
    /// Broadcast planner weights every N steps: 50 steps is a few seconds,
    /// so DAgger actors follow the student closely without flooding the bus.
    pub broadcast_every: u64,
    /// Write a checkpoint every N steps (and always at the end). 500 steps
    /// bounds the work lost to a crash to under a minute.
    pub checkpoint_every: u64,
    /// Append a row to `distill.csv` every N steps. 10 keeps the file small
    /// and the curve smooth enough to read.
    pub log_every: u64,
    /// Training steps for offline use (`Distiller::train` from stored
    /// demos). 2000 steps x 3072 samples passes over a 200k-step replay
    /// about 30 times, where the synthetic tests have long converged.
    pub train_steps: u64,
}

impl Default for DistillConfig {
    fn default() -> Self {
        Self {
            window: 32,
            burn_in: 16,
            windows_per_batch: 64,
            learning_rate: 1e-3,
            max_grad_norm: 1.0,
            vx_loss_weight: 1.0,
            replay_capacity: 200_000,
            min_replay_steps: 8192,
            seed: 0,
            device: "cpu".into(),
            torch_threads: 1,
            broadcast_every: 50,
            checkpoint_every: 500,
            log_every: 10,
            train_steps: 2000,
        }
    }
}

impl DistillConfig {
    /// Steps of one sampled window including burn-in.
    pub fn sequence_len(&self) -> usize {
        self.burn_in + self.window
    }

    /// Reads a TOML file; missing fields take their defaults, unknown ones are refused.
    pub fn load(path: &Path) -> Result<Self, DistillError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| DistillError::ConfigRead { path: path.to_path_buf(), source })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses TOML text (`path` names the source in errors) and validates it.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, DistillError> {
        let cfg: Self = toml::from_str(text)
            .map_err(|e| DistillError::ConfigParse { path: path.to_path_buf(), reason: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Rejects settings that would make training meaningless; the error names the field.
    pub fn validate(&self) -> Result<(), DistillError> {
        let fail = |field: &'static str, reason: String| Err(DistillError::Config { field, reason });
        for (field, value) in [("window", self.window), ("windows_per_batch", self.windows_per_batch)] {
            if value == 0 {
                return fail(field, "must be at least 1".into());
            }
        }
        for (field, value) in [("learning_rate", self.learning_rate), ("max_grad_norm", self.max_grad_norm)] {
            if !(value.is_finite() && value > 0.0) {
                return fail(field, format!("{value} must be positive and finite"));
            }
        }
        if !(self.vx_loss_weight.is_finite() && self.vx_loss_weight >= 0.0) {
            return fail("vx_loss_weight", format!("{} must be non-negative and finite", self.vx_loss_weight));
        }
        if self.replay_capacity < self.sequence_len() {
            return fail(
                "replay_capacity",
                format!("{} steps cannot hold one window of burn_in + window = {} steps", self.replay_capacity, self.sequence_len()),
            );
        }
        if self.min_replay_steps > self.replay_capacity {
            return fail(
                "min_replay_steps",
                format!("{} exceeds replay_capacity {}: training would never start", self.min_replay_steps, self.replay_capacity),
            );
        }
        crate::distiller::device_spec(&self.device).map_err(|()| DistillError::Config {
            field: "device",
            reason: format!("`{}` is not `cpu`, `cuda` or `cuda:N`", self.device),
        })?;
        Ok(())
    }

    /// The config as TOML (what `configs/distill.toml` holds, without comments).
    pub fn to_toml(&self) -> Result<String, DistillError> {
        toml::to_string(self).map_err(|e| DistillError::ConfigParse { path: "<serialising>".into(), reason: e.to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_file_matches_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/distill.toml");
        let cfg = DistillConfig::load(&path).expect("configs/distill.toml parses");
        assert_eq!(cfg, DistillConfig::default(), "configs/distill.toml drifted from DistillConfig::default()");
    }

    #[test]
    fn defaults_validate_and_round_trip() {
        let cfg = DistillConfig::default();
        cfg.validate().unwrap();
        let back = DistillConfig::from_toml_str(&cfg.to_toml().unwrap(), Path::new("t")).unwrap();
        assert_eq!(back, cfg);
    }

    #[test]
    fn invalid_fields_are_named() {
        let cases: Vec<(DistillConfig, &str)> = vec![
            (DistillConfig { windows_per_batch: 0, ..Default::default() }, "windows_per_batch"),
            (DistillConfig { learning_rate: f64::NAN, ..Default::default() }, "learning_rate"),
            (DistillConfig { max_grad_norm: 0.0, ..Default::default() }, "max_grad_norm"),
            (DistillConfig { vx_loss_weight: -1.0, ..Default::default() }, "vx_loss_weight"),
            (DistillConfig { replay_capacity: 10, ..Default::default() }, "replay_capacity"),
            (DistillConfig { min_replay_steps: 300_000, ..Default::default() }, "min_replay_steps"),
            (DistillConfig { device: "tpu".into(), ..Default::default() }, "device"),
        ];
        for (cfg, field) in cases {
            match cfg.validate() {
                Err(DistillError::Config { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: expected a config error, got {other:?}"),
            }
        }
        let err = DistillConfig::from_toml_str("windwo = 3", Path::new("x.toml")).unwrap_err();
        assert!(err.to_string().contains("windwo") && err.to_string().contains("x.toml"), "{err}");
    }
}
