//! PPO for lpnav's tch actor-critics, kept apart from the networks
//! (`lpnav-model`) because only the learner trains with it: actors and the
//! deploy runtime link the networks without the algorithm.
//!
//! - [`ppo`]: the whole algorithm in one module, top to bottom (config,
//!   batch assembly from trajectory chunks, GAE with time-out
//!   bootstrapping, clipped objectives, KL-adaptive learning rate, the
//!   update loop, checkpoints);
//! - [`recorder`]: the actor-side helper that fills a `TrajectoryChunk`.
//!
//! A learner calls [`enable_flush_to_zero`] and [`set_threads`] first thing
//! (see their docs for why), then per iteration
//! `ppo.prepare_batch(&chunks)` and `ppo.update(&batch)`, then broadcasts
//! `ppo.model().to_weights_update("backbone", ppo.version())`.
pub mod error;
pub mod ppo;
pub mod recorder;

pub use error::PpoError;
pub use lpnav_model::runtime::{enable_flush_to_zero, flush_to_zero_enabled, set_threads};
pub use ppo::{
    adapt_learning_rate, bootstrap_timeouts, clipped_surrogate_loss, compute_gae, value_loss, KlReference, LrSchedule, Mirror, Ppo,
    policy_weights_from_checkpoint, PpoConfig, RolloutBatch, UpdateStats, CHECKPOINT_FORMAT,
};
pub use recorder::{ChunkRecorder, StepOutcome};
