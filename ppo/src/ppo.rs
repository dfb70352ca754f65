//! Proximal Policy Optimisation, top to bottom:
//!
//! 1. [`PpoConfig`]: every hyperparameter, defaults = the paper (appendix
//!    table) and rsl_rl's conventions where the paper is silent.
//! 2. [`RolloutBatch::from_chunks`]: trajectory chunks from one or more
//!    actors -> one batch, values recomputed by the learner's critic,
//!    time-outs bootstrapped, GAE advantages and returns.
//! 3. The objective: [`clipped_surrogate_loss`], [`value_loss`], and the
//!    KL-adaptive learning rate [`adapt_learning_rate`].
//! 4. [`Ppo::update`]: epochs x shuffled mini-batches of Adam steps with
//!    gradient-norm clipping, returning [`UpdateStats`].
//! 5. Checkpoints: [`Ppo::save_checkpoint`] / [`Ppo::load_checkpoint`]
//!    hold the network, Adam's moments, the learning rate and the version,
//!    so a resumed run continues bit for bit like an uninterrupted one.
//!
//! # Policy lag
//!
//! Actors act with whatever weights they last received, so a chunk may come
//! from a policy some versions behind the learner. Nothing extra is needed
//! for correctness: the chunk's `log_probs` (the behaviour policy's) are
//! PPO's "old" log-probabilities, so the ratio `pi_theta / pi_behaviour` is
//! already the importance weight from the behaviour policy to the current
//! one, and clipping bounds the step relative to the policy that actually
//! produced the data. Lag shows up as ratios starting away from 1 (higher
//! clip fraction and KL in [`UpdateStats`]), which the adaptive learning
//! rate answers by slowing down. Values, by contrast, are recomputed with
//! the learner's current critic, so advantage targets carry no lag.
//! [`RolloutBatch::policy_lag`] gives the lag of every sample for a
//! histogram.
//!
//! ```
//! use lpnav_model::{MlpActorCritic, MlpActorCriticConfig};
//! use lpnav_ppo::{Ppo, PpoConfig};
//!
//! lpnav_ppo::enable_flush_to_zero();
//! lpnav_ppo::set_threads(1).unwrap();
//! let net = MlpActorCritic::new(MlpActorCriticConfig { obs_dim: 2, critic_obs_dim: 2, action_dim: 1,
//!     actor_hidden: vec![8], critic_hidden: vec![8], ..Default::default() }, tch::Device::Cpu).unwrap();
//! let ppo = Ppo::new(net, PpoConfig::default()).unwrap();
//! assert_eq!(ppo.learning_rate(), 1e-3);
//! // Per iteration: let batch = ppo.prepare_batch(&chunks)?; let stats = ppo.update(&batch);
//! ```
use crate::error::PpoError;
use lpnav_model::optim::{Adam, AdamConfig};
use lpnav_model::policy::gaussian_kl;
use lpnav_model::{ActorCritic, StateDict, TensorFile};
use lpnav_proto::messages::TrajectoryChunk;
use lpnav_proto::F32Array;
use lpnav_proto::WireMessage;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;
use tch::{Kind, Tensor};

// ---------------------------------------------------------------------------
// 1. Hyperparameters
// ---------------------------------------------------------------------------

/// How the learning rate evolves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// rsl_rl's rule, per mini-batch: KL > 2 target -> lr / factor;
    /// KL < target / 2 -> lr * factor; clamped to [min, max].
    Adaptive,
    /// `learning_rate` throughout.
    Fixed,
}

/// Which policy the adaptive schedule measures the KL from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KlReference {
    /// The learner's policy as it was when this update began (one forward
    /// pass over the batch before the first step). Equal to rsl_rl's rule on
    /// on-policy data; under policy lag it measures only this update's own
    /// step, so the rate does not shrink for the lag.
    UpdateStart,
    /// The behaviour policy that produced the samples (their stored means
    /// and stds): under lag k it includes k earlier updates' KL, which
    /// drives the adaptive rate to its floor.
    Behaviour,
}

/// Every PPO hyperparameter. Missing fields take the defaults (the paper's
/// values); unknown fields are refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Ratio clip range epsilon of the surrogate (and of the value clip).
    pub clip_param: f64,
    /// Weight of the entropy bonus in the loss.
    pub entropy_coef: f64,
    /// Discount factor gamma.
    pub gamma: f64,
    /// GAE lambda.
    pub lam: f64,
    /// Initial learning rate (constant under the fixed schedule).
    pub learning_rate: f64,
    /// Adaptive (KL-controlled) or fixed learning rate.
    pub schedule: LrSchedule,
    /// KL(old || new) the adaptive schedule aims for.
    pub desired_kl: f64,
    /// What "old" is in that KL: the policy at the update's start or the
    /// behaviour policy of the samples.
    pub kl_reference: KlReference,
    /// Factor the adaptive schedule divides or multiplies the rate by.
    pub lr_factor: f64,
    /// End an update early, before the first mini-batch step at which the
    /// KL from the update's start exceeds this multiple of `desired_kl`
    /// (CleanRL's `target_kl`, relative here); 0 = every epoch runs. The
    /// per-mini-batch schedule only reacts past 2x the target, so an update
    /// of 20 steps ends near 4x it; a stop at 1.5x bounds the step itself.
    /// Needs `kl_reference = "update_start"`.
    pub kl_stop_factor: f64,
    /// Lower clamp of the adaptive learning rate.
    pub min_learning_rate: f64,
    /// Upper clamp of the adaptive learning rate.
    pub max_learning_rate: f64,
    /// Passes over each batch.
    pub num_epochs: usize,
    /// Mini-batches per pass (each is batch size / this).
    pub num_mini_batches: usize,
    /// Steps per env in a chunk; chunks of another length are refused.
    pub steps_per_env: usize,
    /// Clip the value update to +-clip_param around the pre-update value.
    pub use_clipped_value_loss: bool,
    /// Weight of the value loss (rsl_rl's squared error, no 1/2 factor).
    pub value_loss_coef: f64,
    /// Global L2 gradient-norm limit.
    pub max_grad_norm: f64,
    /// Add gamma * V(s_timeout) to the reward of time-out steps (a time-out
    /// is not a real terminal state; without this the critic learns that
    /// the world ends after T seconds).
    pub bootstrap_timeouts: bool,
    /// Standardise advantages within each mini-batch.
    pub normalize_advantage_per_mini_batch: bool,
    /// Fold every batch's raw observations into the normalisers before
    /// training on it (actors then receive the statistics with the weights).
    pub update_normalizers: bool,
    /// Adam's betas and epsilon.
    pub adam: AdamConfig,
    /// Seed of the mini-batch shuffling (combined with the update number).
    pub seed: u64,
    /// Rows per critic forward pass when recomputing values (bounds memory).
    pub value_batch_rows: usize,
    /// Train on every sample and its left-right mirror image (rsl_rl's
    /// symmetry data augmentation): the learner needs the mirror tables
    /// ([`Mirror`]); each update then sees twice the samples at twice the cost.
    pub symmetry_augmentation: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            clip_param: 0.2,
            entropy_coef: 0.01,
            gamma: 0.99,
            lam: 0.95,
            learning_rate: 1e-3,
            schedule: LrSchedule::Adaptive,
            desired_kl: 0.01,
            kl_reference: KlReference::UpdateStart,
            lr_factor: 1.5,
            kl_stop_factor: 0.0,
            min_learning_rate: 1e-5,
            max_learning_rate: 1e-2,
            num_epochs: 5,
            num_mini_batches: 4,
            steps_per_env: 24,
            use_clipped_value_loss: true,
            value_loss_coef: 1.0,
            max_grad_norm: 1.0,
            bootstrap_timeouts: true,
            normalize_advantage_per_mini_batch: true,
            update_normalizers: true,
            adam: AdamConfig::default(),
            seed: 0,
            value_batch_rows: 16384,
            symmetry_augmentation: false,
        }
    }
}

impl PpoConfig {
    /// Refuses settings that cannot train.
    pub fn validate(&self) -> Result<(), PpoError> {
        let positive = [
            ("clip_param", self.clip_param),
            ("learning_rate", self.learning_rate),
            ("desired_kl", self.desired_kl),
            ("min_learning_rate", self.min_learning_rate),
            ("max_learning_rate", self.max_learning_rate),
            ("max_grad_norm", self.max_grad_norm),
        ];
        if let Some((name, v)) = positive.iter().find(|(_, v)| !(*v > 0.0 && v.is_finite())) {
            return Err(PpoError::Config(format!("{name} = {v} must be positive")));
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.lam) {
            return Err(PpoError::Config(format!("gamma {} and lam {} must lie in [0, 1]", self.gamma, self.lam)));
        }
        if self.lr_factor <= 1.0 || self.min_learning_rate > self.max_learning_rate {
            return Err(PpoError::Config("lr_factor must exceed 1 and min_learning_rate <= max_learning_rate".into()));
        }
        if !(self.kl_stop_factor >= 0.0 && self.kl_stop_factor.is_finite()) {
            return Err(PpoError::Config(format!(
                "kl_stop_factor = {} must be 0 (off) or a positive multiple of desired_kl",
                self.kl_stop_factor
            )));
        }
        if self.kl_stop_factor > 0.0 && self.kl_reference != KlReference::UpdateStart {
            return Err(PpoError::Config(
                "kl_stop_factor needs kl_reference = \"update_start\": it bounds the update's own KL".into(),
            ));
        }
        if self.num_epochs == 0 || self.num_mini_batches == 0 || self.steps_per_env == 0 || self.value_batch_rows == 0 {
            return Err(PpoError::Config(
                "num_epochs, num_mini_batches, steps_per_env and value_batch_rows must be at least 1".into(),
            ));
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// 2. From trajectory chunks to a batch with advantages
// ---------------------------------------------------------------------------

/// Adds `gamma * V(s_timeout)` to the reward of every time-out step of one
/// chunk. `rewards` and `timeouts` are `[T, N]` row-major; `timeout_values`
/// holds one value per nonzero `timeouts` entry in that same order.
pub fn bootstrap_timeouts(rewards: &mut [f32], timeouts: &[f32], timeout_values: &[f32], gamma: f32) {
    let steps = timeouts.iter().enumerate().filter(|(_, &t)| t != 0.0).map(|(i, _)| i);
    for (index, &value) in steps.zip(timeout_values) {
        rewards[index] += gamma * value;
    }
}

/// Generalised advantage estimation over `[T, N]` row-major arrays.
///
/// `dones[t]` = 1 means the episode ended after step t (termination or
/// time-out; time-outs were bootstrapped into the reward already), so
/// nothing flows back across it. `last_values [N]` = V(s_T) bootstraps the
/// unfinished tails. Returns `(advantages, returns)` with
/// `returns = advantages + values`.
pub fn compute_gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[f32],
    last_values: &[f32],
    num_envs: usize,
    gamma: f32,
    lam: f32,
) -> (Vec<f32>, Vec<f32>) {
    let num_steps = rewards.len() / num_envs.max(1);
    let mut advantages = vec![0f32; rewards.len()];
    for (env, &last_value) in last_values.iter().enumerate().take(num_envs) {
        let mut next_advantage = 0f32;
        let mut next_value = last_value;
        for t in (0..num_steps).rev() {
            let i = t * num_envs + env;
            let not_done = 1.0 - dones[i];
            let delta = rewards[i] + gamma * next_value * not_done - values[i];
            next_advantage = delta + gamma * lam * not_done * next_advantage;
            advantages[i] = next_advantage;
            next_value = values[i];
        }
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

/// One PPO batch: `B = T * N` samples, flattened in `(t, n)` order, where
/// the env axis runs over all chunks' envs concatenated.
#[derive(Debug)]
pub struct RolloutBatch {
    pub num_steps: usize,
    pub num_envs: usize,
    /// Raw observations `[B, obs]`.
    pub obs: Tensor,
    /// Raw critic observations `[B, critic_obs]`.
    pub critic_obs: Tensor,
    /// `[B, A]`.
    pub actions: Tensor,
    /// Behaviour log-probabilities `[B]` (PPO's old log-probs).
    pub old_log_probs: Tensor,
    /// Behaviour means `[B, A]` and standard deviations `[B, A]`.
    pub old_means: Tensor,
    pub old_stds: Tensor,
    /// The learner's critic values before the update `[B]`.
    pub values: Tensor,
    /// GAE advantages `[B]` (unnormalised).
    pub advantages: Tensor,
    /// Value targets `[B]`.
    pub returns: Tensor,
    /// Learner version minus the chunk's policy version, per sample.
    pub policy_lag: Vec<u64>,
    /// Every sample was collected by exactly the policy this batch trains
    /// (lag 0, and no normaliser folded in since): the behaviour means and
    /// standard deviations are then the update's starting point, and
    /// `kl_reference = "update_start"` needs no forward pass of its own.
    pub behaviour_is_current: bool,
}

impl RolloutBatch {
    /// Concatenates `chunks` along the env axis, recomputes values with
    /// `model`'s current critic (also for time-out states and the
    /// bootstrap after the last step) and computes GAE. `learner_version`
    /// is the version of the weights being trained (for the lag vector).
    pub fn from_chunks<M: ActorCritic>(
        chunks: &[TrajectoryChunk],
        model: &M,
        config: &PpoConfig,
        learner_version: u64,
    ) -> Result<Self, PpoError> {
        check_chunks(chunks, model, config)?;
        Self::assemble(chunks, model, config, learner_version)
    }

    /// [`from_chunks`](Self::from_chunks) for chunks already checked.
    fn assemble<M: ActorCritic>(
        chunks: &[TrajectoryChunk],
        model: &M,
        config: &PpoConfig,
        learner_version: u64,
    ) -> Result<Self, PpoError> {
        let dims = model.dims();
        let num_steps = chunks.first().ok_or(PpoError::NoChunks)?.num_steps as usize;
        let num_envs: usize = chunks.iter().map(|c| c.num_envs as usize).sum();
        let device = model.device();
        let gamma = config.gamma as f32;

        // Per-sample tensors: [T, N_c, D] per chunk, concatenated on dim 1.
        // `data[i]` is chunk i's [T, N_i, width] values.
        let cat_steps = |width: usize, data: Vec<&[f32]>| -> Tensor {
            let parts: Vec<Tensor> = chunks
                .iter()
                .zip(data)
                .map(|(c, d)| Tensor::from_slice(d).reshape([num_steps as i64, c.num_envs as i64, width as i64]))
                .collect();
            Tensor::cat(&parts, 1).reshape([(num_steps * num_envs) as i64, width as i64]).to_device(device)
        };
        let field = |f: fn(&TrajectoryChunk) -> &F32Array| chunks.iter().map(|c| &f(c).data[..]).collect::<Vec<_>>();
        let critic_rows: Vec<_> = chunks.iter().map(TrajectoryChunk::critic_rows).collect();
        let obs = cat_steps(dims.obs, field(|c| &c.obs));
        let critic_obs = cat_steps(dims.critic_obs, critic_rows.iter().map(|r| &r[..]).collect());
        let actions = cat_steps(dims.action, field(|c| &c.actions));
        let old_means = cat_steps(dims.action, field(|c| &c.action_mean));
        let old_log_probs = cat_steps(1, field(|c| &c.log_probs)).squeeze_dim(1);
        let std_parts: Vec<Tensor> = chunks
            .iter()
            .map(|c| {
                Tensor::from_slice(&c.action_std.data)
                    .reshape([1, 1, dims.action as i64])
                    .expand([num_steps as i64, c.num_envs as i64, dims.action as i64], false)
            })
            .collect();
        let old_stds = Tensor::cat(&std_parts, 1).reshape([-1, dims.action as i64]).to_device(device);

        // Rewards with time-outs bootstrapped per chunk, then [T, N] on the host.
        let mut rewards = vec![0f32; num_steps * num_envs];
        let mut dones = vec![0f32; num_steps * num_envs];
        let mut env_offset = 0;
        for chunk in chunks {
            let n = chunk.num_envs as usize;
            let mut chunk_rewards = chunk.rewards.data.clone();
            if config.bootstrap_timeouts && !chunk.timeout_critic_obs.data.is_empty() {
                let timeout_obs = Tensor::from_slice(&chunk.timeout_critic_obs.data)
                    .reshape([-1, dims.critic_obs as i64])
                    .to_device(device);
                let timeout_values = critic_values(model, &timeout_obs, config.value_batch_rows)?;
                bootstrap_timeouts(&mut chunk_rewards, &chunk.timeouts.data, &timeout_values, gamma);
            }
            for t in 0..num_steps {
                let dst = t * num_envs + env_offset;
                rewards[dst..dst + n].copy_from_slice(&chunk_rewards[t * n..(t + 1) * n]);
                dones[dst..dst + n].copy_from_slice(&chunk.dones.data[t * n..(t + 1) * n]);
            }
            env_offset += n;
        }

        let values = critic_values(model, &critic_obs, config.value_batch_rows)?;
        let last_obs: Vec<Tensor> = chunks
            .iter()
            .map(|c| Tensor::from_slice(&c.last_critic_obs.data).reshape([c.num_envs as i64, dims.critic_obs as i64]))
            .collect();
        let last_values = critic_values(model, &Tensor::cat(&last_obs, 0).to_device(device), config.value_batch_rows)?;
        let (advantages, returns) =
            compute_gae(&rewards, &values, &dones, &last_values, num_envs, gamma, config.lam as f32);

        let mut policy_lag = vec![0u64; num_steps * num_envs];
        let mut env_offset = 0;
        for chunk in chunks {
            let lag = learner_version.saturating_sub(chunk.policy_version);
            for t in 0..num_steps {
                let dst = t * num_envs + env_offset;
                policy_lag[dst..dst + chunk.num_envs as usize].fill(lag);
            }
            env_offset += chunk.num_envs as usize;
        }

        let on_device = |v: &[f32]| Tensor::from_slice(v).to_device(device);
        Ok(Self {
            num_steps,
            num_envs,
            obs,
            critic_obs,
            actions,
            old_log_probs,
            old_means,
            old_stds,
            values: on_device(&values),
            advantages: on_device(&advantages),
            returns: on_device(&returns),
            policy_lag,
            behaviour_is_current: false,
        })
    }

    /// Samples in the batch.
    pub fn len(&self) -> usize {
        self.num_steps * self.num_envs
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `1 - Var(returns - values) / Var(returns)`: how much of the return
    /// variance the critic explains before the update (NaN when the returns
    /// are constant).
    pub fn explained_variance(&self) -> f64 {
        let var_returns = self.returns.var(false).double_value(&[]);
        let var_residual = (&self.returns - &self.values).var(false).double_value(&[]);
        if var_returns == 0.0 {
            f64::NAN
        } else {
            1.0 - var_residual / var_returns
        }
    }
}

/// Validates every chunk (shapes, finiteness, time-out rows) and checks it
/// fits the model and the other chunks.
fn check_chunks<M: ActorCritic>(chunks: &[TrajectoryChunk], model: &M, config: &PpoConfig) -> Result<(), PpoError> {
    let dims = model.dims();
    let first = chunks.first().ok_or(PpoError::NoChunks)?;
    for chunk in chunks {
        check_chunk(chunk, first.num_steps as usize, config.steps_per_env, (dims.obs, dims.critic_obs, dims.action))?;
    }
    Ok(())
}

fn check_chunk(
    chunk: &TrajectoryChunk,
    num_steps: usize,
    steps_per_env: usize,
    (obs, critic_obs, action): (usize, usize, usize),
) -> Result<(), PpoError> {
    chunk.validate().map_err(|source| PpoError::InvalidChunk { actor_id: chunk.actor_id.clone(), source })?;
    let (o, c, a) = chunk.dims();
    let mismatch =
        |what, expected, found| PpoError::ChunkMismatch { actor_id: chunk.actor_id.clone(), what, expected, found };
    for (what, expected, found) in [
        ("num_steps (vs steps_per_env)", steps_per_env, chunk.num_steps as usize),
        ("num_steps (vs the first chunk)", num_steps, chunk.num_steps as usize),
        ("obs width", obs, o),
        ("critic_obs width", critic_obs, c),
        ("action width", action, a),
    ] {
        if expected != found {
            return Err(mismatch(what, expected, found));
        }
    }
    if chunk.num_envs == 0 {
        return Err(mismatch("num_envs", 1, 0));
    }
    Ok(())
}

/// Critic values of `critic_obs [R, C]` in slices of `rows`, no gradient.
fn critic_values<M: ActorCritic>(model: &M, critic_obs: &Tensor, rows: usize) -> Result<Vec<f32>, PpoError> {
    let _guard = tch::no_grad_guard();
    let total = critic_obs.size()[0];
    let mut parts = Vec::new();
    let mut start = 0;
    while start < total {
        let len = (rows as i64).min(total - start);
        parts.push(model.value(&critic_obs.narrow(0, start, len)));
        start += len;
    }
    if parts.is_empty() {
        return Ok(Vec::new());
    }
    Ok(lpnav_model::to_f32_vec(&Tensor::cat(&parts, 0))?)
}

// ---------------------------------------------------------------------------
// 3. The objective and the learning-rate rule
// ---------------------------------------------------------------------------

/// PPO's clipped surrogate, as a loss to minimise:
/// `mean(max(-A r, -A clip(r, 1 - eps, 1 + eps)))`.
pub fn clipped_surrogate_loss(ratio: &Tensor, advantages: &Tensor, clip: f64) -> Tensor {
    let unclipped = -advantages * ratio;
    let clipped = -advantages * ratio.clamp(1.0 - clip, 1.0 + clip);
    unclipped.maximum(&clipped).mean(Kind::Float)
}

/// Squared value error; with `clip`, the pessimistic maximum of the plain
/// error and the error of the value clipped to `old +- clip` (rsl_rl's
/// form, no 1/2 factor).
pub fn value_loss(values: &Tensor, old_values: &Tensor, returns: &Tensor, clip: Option<f64>) -> Tensor {
    let plain = (values - returns).square();
    match clip {
        None => plain.mean(Kind::Float),
        Some(clip) => {
            let clipped_values = old_values + (values - old_values).clamp(-clip, clip);
            let clipped = (clipped_values - returns).square();
            plain.maximum(&clipped).mean(Kind::Float)
        }
    }
}

/// The adaptive schedule's step: KL above twice the target slows learning,
/// KL below half the target (and positive) speeds it up.
pub fn adapt_learning_rate(learning_rate: f64, kl: f64, config: &PpoConfig) -> f64 {
    if config.schedule == LrSchedule::Fixed || !kl.is_finite() {
        return learning_rate;
    }
    if kl > 2.0 * config.desired_kl {
        (learning_rate / config.lr_factor).max(config.min_learning_rate)
    } else if kl < config.desired_kl / 2.0 && kl > 0.0 {
        (learning_rate * config.lr_factor).min(config.max_learning_rate)
    } else {
        learning_rate
    }
}

// ---------------------------------------------------------------------------
// 4. The update
// ---------------------------------------------------------------------------

/// What one update did, averaged over its mini-batch steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    /// `mean((r - 1) - ln r)`: non-negative sample estimate of KL(old || new).
    pub approx_kl: f64,
    /// Analytic Gaussian KL(old || new), what the adaptive schedule watches
    /// (old per [`PpoConfig::kl_reference`]).
    pub gaussian_kl: f64,
    /// Share of samples whose ratio left `[1 - eps, 1 + eps]`.
    pub clip_fraction: f64,
    /// Of the returns, by the critic, before the update.
    pub explained_variance: f64,
    /// Learning rate after the update (what the next one starts from).
    pub learning_rate: f64,
    /// Mean and largest rate of the update's Adam steps. The adaptive
    /// schedule moves the rate at every mini-batch, so within one update it
    /// can climb far above where it ends: these, not `learning_rate`, are
    /// what moved the policy.
    pub learning_rate_mean: f64,
    pub learning_rate_max: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Mini-batch steps skipped because the gradient was not finite.
    pub skipped_steps: usize,
    pub mini_batch_steps: usize,
    /// The update ended before its last epoch: its KL passed
    /// `kl_stop_factor * desired_kl`.
    pub stopped_early: bool,
    /// Samples in the batch.
    pub batch_size: usize,
    /// Wall time of the update.
    pub seconds: f64,
    /// Sample passes per second: `batch_size * num_epochs / seconds`.
    pub samples_per_second: f64,
    /// Version of the weights after the update.
    pub version: u64,
    /// Gaussian KL(behaviour || current) of the first mini-batch before any
    /// step of this update: ~0 for on-policy data (anything larger means the
    /// actor and the learner disagree about the policy, or the data lags).
    pub kl_before_update: f64,
    /// Gaussian KL(behaviour || current) after each epoch, measured on the
    /// first mini-batch of the next epoch (after the last: on one extra
    /// mini-batch, no gradient).
    pub kl_after_epoch: Vec<f64>,
    /// Gaussian KL(update start || current) after the last epoch, on the
    /// same extra mini-batch: how far this update alone moved the policy
    /// (NaN unless `kl_reference` is `update_start`).
    pub kl_update: f64,
    /// Action dimension that carries the largest share of the final KL.
    pub kl_top_dim: usize,
    /// Its share of the final KL, in [0, 1].
    pub kl_top_dim_share: f64,
    /// Share of the final KL that comes from moved means (the rest from
    /// changed standard deviations), in [0, 1].
    pub kl_mean_share: f64,
    /// Raw (unstandardised) GAE advantages over the batch: mean and std.
    pub advantage_mean: f64,
    pub advantage_std: f64,
    /// The learner's values before the update: mean and std.
    pub value_mean: f64,
    pub value_std: f64,
    /// Std of the value targets.
    pub return_std: f64,
}

/// Per-dimension Gaussian KL(old || new) `[A]` averaged over samples, and
/// the part of it due to the means alone.
fn kl_per_dimension(old_mean: &Tensor, old_std: &Tensor, new_mean: &Tensor, new_std: &Tensor) -> (Vec<f64>, Vec<f64>) {
    tch::no_grad(|| {
        let total = lpnav_model::policy::gaussian_kl_per_dim(old_mean, old_std, new_mean, new_std);
        let mean_part = (old_mean - new_mean).square() / (new_std.square() * 2.0);
        let avg = |t: &Tensor| Vec::<f64>::try_from(t.mean_dim(0, false, Kind::Double)).unwrap_or_default();
        (avg(&total), avg(&mean_part))
    })
}

/// A left-right reflection of the observations, critic observations and
/// actions, each `mirrored[:, i] = sign[i] * x[:, source[i]]`, for
/// [`PpoConfig::symmetry_augmentation`]. The tables come from the body
/// (`lpnav_sim::symmetry::ObsMirror` for the G1); PPO only applies them.
#[derive(Debug)]
pub struct Mirror {
    obs: (Tensor, Tensor),
    critic_obs: (Tensor, Tensor),
    action: (Tensor, Tensor),
}

impl Mirror {
    /// Checks each table against `dims` (length, sources in range, its own
    /// inverse, signs of +-1); an error names the table.
    pub fn new(
        obs: (&[usize], &[f32]),
        critic_obs: (&[usize], &[f32]),
        action: (&[usize], &[f32]),
        dims: lpnav_model::PolicyDims,
    ) -> Result<Self, PpoError> {
        let table = |what: &str, (source, sign): (&[usize], &[f32]), len: usize| -> Result<(Tensor, Tensor), PpoError> {
            let bad = |why: String| PpoError::Config(format!("symmetry mirror of the {what}: {why}"));
            if source.len() != len || sign.len() != len {
                return Err(bad(format!("{} sources and {} signs for {len} values", source.len(), sign.len())));
            }
            for (i, (&s, &k)) in source.iter().zip(sign).enumerate() {
                if s >= len || source[s] != i || k.abs() != 1.0 || sign[s] != k {
                    return Err(bad(format!("value {i} (source {s}, sign {k}) is not a signed permutation that is its own inverse")));
                }
            }
            let source: Vec<i64> = source.iter().map(|&s| s as i64).collect();
            Ok((Tensor::from_slice(&source), Tensor::from_slice(sign)))
        };
        Ok(Self {
            action: table("actions", action, dims.action)?,
            obs: table("observations", obs, dims.obs)?,
            critic_obs: table("critic observations", critic_obs, dims.critic_obs)?,
        })
    }

    fn to_device(&self, device: tch::Device) -> Self {
        let both = |(a, b): &(Tensor, Tensor)| (a.to_device(device), b.to_device(device));
        Self {
            obs: both(&self.obs),
            critic_obs: both(&self.critic_obs),
            action: both(&self.action),
        }
    }

    fn apply((source, sign): &(Tensor, Tensor), x: &Tensor) -> Tensor {
        x.index_select(1, source) * sign
    }

    /// The observations' mirror image `[B, obs]`.
    pub fn mirror_obs(&self, obs: &Tensor) -> Tensor {
        Self::apply(&self.obs, obs)
    }

    /// The actions' (or action means') mirror image `[B, A]`.
    pub fn mirror_actions(&self, actions: &Tensor) -> Tensor {
        Self::apply(&self.action, actions)
    }

    /// `batch` followed by its mirror image. A mirrored sample keeps its
    /// advantage, return and value (the task is symmetric) and its
    /// behaviour log-probability, which is exactly that of the mirrored
    /// action under the mirrored behaviour Gaussian (mean mirrored, standard
    /// deviations permuted). The lag vector repeats; env and step counts
    /// double along the env axis.
    pub fn augment(&self, batch: &RolloutBatch) -> RolloutBatch {
        let twice = |x: &Tensor, mirrored: Tensor| Tensor::cat(&[x.shallow_clone(), mirrored], 0);
        let repeat = |x: &Tensor| Tensor::cat(&[x.shallow_clone(), x.shallow_clone()], 0);
        let mut policy_lag = batch.policy_lag.clone();
        policy_lag.extend_from_slice(&batch.policy_lag);
        RolloutBatch {
            num_steps: batch.num_steps,
            num_envs: 2 * batch.num_envs,
            obs: twice(&batch.obs, Self::apply(&self.obs, &batch.obs)),
            critic_obs: twice(&batch.critic_obs, Self::apply(&self.critic_obs, &batch.critic_obs)),
            actions: twice(&batch.actions, Self::apply(&self.action, &batch.actions)),
            old_log_probs: repeat(&batch.old_log_probs),
            old_means: twice(&batch.old_means, Self::apply(&self.action, &batch.old_means)),
            // Standard deviations permute without a sign.
            old_stds: twice(&batch.old_stds, batch.old_stds.index_select(1, &self.action.0)),
            values: repeat(&batch.values),
            advantages: repeat(&batch.advantages),
            returns: repeat(&batch.returns),
            policy_lag,
            // The mirrored half was collected by the mirror image of the
            // behaviour policy, not by the policy being trained.
            behaviour_is_current: false,
        }
    }
}

/// A PPO learner: the network, its optimiser and the schedule state.
#[derive(Debug)]
pub struct Ppo<M: ActorCritic> {
    config: PpoConfig,
    model: M,
    optimizer: Adam,
    learning_rate: f64,
    /// Updates applied so far (= the version of the current weights).
    version: u64,
    /// Set with [`Ppo::set_mirror`]; required by `symmetry_augmentation`.
    mirror: Option<Mirror>,
}

impl<M: ActorCritic> Ppo<M> {
    pub fn new(model: M, config: PpoConfig) -> Result<Self, PpoError> {
        config.validate()?;
        let optimizer = Adam::new(model.var_store(), config.adam);
        Ok(Self { learning_rate: config.learning_rate, config, model, optimizer, version: 0, mirror: None })
    }

    pub fn config(&self) -> &PpoConfig {
        &self.config
    }
    pub fn model(&self) -> &M {
        &self.model
    }
    /// Mutable access (e.g. to load pre-trained weights before training).
    pub fn model_mut(&mut self) -> &mut M {
        &mut self.model
    }
    pub fn learning_rate(&self) -> f64 {
        self.learning_rate
    }
    /// Updates applied so far; stamp broadcast weights with it.
    pub fn version(&self) -> u64 {
        self.version
    }
    pub fn optimizer(&self) -> &Adam {
        &self.optimizer
    }

    /// Gives the mirror tables that `symmetry_augmentation` trains with
    /// (checked against the model's dimensions).
    pub fn set_mirror(&mut self, mirror: Mirror) -> Result<(), PpoError> {
        let d = self.model.dims();
        let len = |t: &(Tensor, Tensor)| t.0.size()[0] as usize;
        if (len(&mirror.obs), len(&mirror.critic_obs), len(&mirror.action)) != (d.obs, d.critic_obs, d.action) {
            return Err(PpoError::Config(format!(
                "symmetry mirror tables of {} / {} / {} values for a model of {} / {} / {}",
                len(&mirror.obs),
                len(&mirror.critic_obs),
                len(&mirror.action),
                d.obs,
                d.critic_obs,
                d.action
            )));
        }
        self.mirror = Some(mirror.to_device(self.model.device()));
        Ok(())
    }

    /// The mirror tables, if given.
    pub fn mirror(&self) -> Option<&Mirror> {
        self.mirror.as_ref()
    }

    /// Refuses a configuration this trainer cannot run: symmetry
    /// augmentation without mirror tables.
    pub fn check_ready(&self) -> Result<(), PpoError> {
        if self.config.symmetry_augmentation && self.mirror.is_none() {
            return Err(PpoError::Config(
                "symmetry_augmentation = true, but no mirror tables were given (the body's lpnav_sim::symmetry::ObsMirror)".into(),
            ));
        }
        Ok(())
    }

    /// Folds raw observations into the normalisers, and their mirror
    /// images when training on those: else a mirrored sample would be
    /// scaled by the other side's statistics (an asymmetric mean, say).
    pub fn fold_into_normalizers(&mut self, obs: &Tensor, critic_obs: &Tensor) -> Result<(), PpoError> {
        self.model.update_normalizers(obs, critic_obs)?;
        if let (Some(m), true) = (&self.mirror, self.config.symmetry_augmentation) {
            let device = self.model.device();
            let mirrored = |t: &(Tensor, Tensor), x: &Tensor| Mirror::apply(t, &x.to_device(device));
            self.model.update_normalizers(&mirrored(&m.obs, obs), &mirrored(&m.critic_obs, critic_obs))?;
        }
        Ok(())
    }

    /// Folds the chunks' observations into the normalisers (if configured)
    /// and builds the batch with the resulting critic.
    pub fn prepare_batch(&mut self, chunks: &[TrajectoryChunk]) -> Result<RolloutBatch, PpoError> {
        check_chunks(chunks, &self.model, &self.config)?;
        if self.config.update_normalizers {
            let dims = self.model.dims();
            for chunk in chunks {
                let obs = Tensor::from_slice(&chunk.obs.data).reshape([-1, dims.obs as i64]);
                let critic_obs = Tensor::from_slice(&chunk.critic_rows()).reshape([-1, dims.critic_obs as i64]);
                self.fold_into_normalizers(&obs, &critic_obs)?;
            }
        }
        let mut batch = RolloutBatch::assemble(chunks, &self.model, &self.config, self.version)?;
        batch.behaviour_is_current = !self.config.update_normalizers && batch.policy_lag.iter().all(|&lag| lag == 0);
        Ok(batch)
    }

    /// [`prepare_batch`](Self::prepare_batch) then [`update`](Self::update).
    pub fn train_on_chunks(&mut self, chunks: &[TrajectoryChunk]) -> Result<(UpdateStats, RolloutBatch), PpoError> {
        let batch = self.prepare_batch(chunks)?;
        let stats = self.update(&batch);
        Ok((stats, batch))
    }

    /// `num_epochs` passes of `num_mini_batches` shuffled mini-batches.
    ///
    /// With `symmetry_augmentation` each mini-batch holds samples of the
    /// batch and of its mirror image ([`Mirror::augment`]); the update's
    /// statistics count both, `batch_size` and `samples_per_second` only
    /// the fresh samples. Without a mirror given, augmentation is refused
    /// where the learner starts ([`Ppo::check_ready`]); here it is skipped.
    pub fn update(&mut self, batch: &RolloutBatch) -> UpdateStats {
        let started = Instant::now();
        let config = self.config.clone();
        let fresh_samples = batch.len();
        let explained_variance = batch.explained_variance();
        let augmented = match (&self.mirror, config.symmetry_augmentation) {
            (Some(mirror), true) => Some(mirror.augment(batch)),
            _ => None,
        };
        let batch = augmented.as_ref().unwrap_or(batch);
        let batch_size = batch.len();
        let mini_batch = batch_size.div_ceil(config.num_mini_batches).max(1);
        let device = self.model.device();
        let mut sums = StatSums::default();
        let mut kl_before_update = f64::NAN;
        let mut kl_after_epoch = Vec::with_capacity(config.num_epochs);
        // Each step leaves the gradients at zero for the next; this clears
        // any a caller's own backward pass left behind.
        self.optimizer.zero_grad();
        let update_start = (config.kl_reference == KlReference::UpdateStart && batch_size > 0).then(|| {
            if batch.behaviour_is_current {
                // The actors' own means: the same policy, already computed.
                return (batch.old_means.shallow_clone(), batch.old_stds.shallow_clone());
            }
            tch::no_grad(|| {
                let mean = self.model.action_mean(&batch.obs);
                let std = self.model.log_std().exp().expand_as(&mean).contiguous();
                (mean, std)
            })
        });

        'epochs: for epoch in 0..config.num_epochs {
            let order = shuffled_indices(batch_size, mix_seed(config.seed, self.version, epoch as u64));
            for (mb, indices) in order.chunks(mini_batch).enumerate() {
                let index = Tensor::from_slice(indices).to_device(device);
                let pick = |t: &Tensor| t.index_select(0, &index);
                let eval = self.model.evaluate(&pick(&batch.obs), &pick(&batch.critic_obs), &pick(&batch.actions));

                // The schedule looks at the policy before this step's gradient (rsl_rl).
                let kl_from = |mean: &Tensor, std: &Tensor| {
                    tch::no_grad(|| {
                        gaussian_kl(&pick(mean), &pick(std), &eval.mean, &eval.std).mean(Kind::Float).double_value(&[])
                    })
                };
                let behaviour_kl =
                    (mb == 0 || update_start.is_none()).then(|| kl_from(&batch.old_means, &batch.old_stds));
                let gaussian_kl = match (&update_start, behaviour_kl) {
                    (Some((mean, std)), _) => kl_from(mean, std),
                    (None, kl) => kl.unwrap_or(f64::NAN),
                };
                if let (0, Some(behaviour_kl)) = (mb, behaviour_kl) {
                    if epoch == 0 {
                        kl_before_update = behaviour_kl;
                    } else {
                        kl_after_epoch.push(behaviour_kl);
                    }
                }
                if config.kl_stop_factor > 0.0 && update_start.is_some() && gaussian_kl > config.kl_stop_factor * config.desired_kl
                {
                    sums.stopped_early = true;
                    break 'epochs;
                }
                self.learning_rate = adapt_learning_rate(self.learning_rate, gaussian_kl, &config);

                let mut advantages = pick(&batch.advantages);
                if config.normalize_advantage_per_mini_batch && indices.len() > 1 {
                    advantages = (&advantages - advantages.mean(Kind::Float)) / (advantages.std(true) + 1e-8);
                }
                let log_ratio = &eval.log_prob - pick(&batch.old_log_probs);
                let ratio = log_ratio.exp();
                let policy_loss = clipped_surrogate_loss(&ratio, &advantages, config.clip_param);
                let value_clip = config.use_clipped_value_loss.then_some(config.clip_param);
                let value_loss = value_loss(&eval.value, &pick(&batch.values), &pick(&batch.returns), value_clip);
                let entropy = eval.entropy.mean(Kind::Float);
                let loss = &policy_loss + &value_loss * config.value_loss_coef - &entropy * config.entropy_coef;

                loss.backward();
                let grad_norm = self.optimizer.clip_step_and_zero(config.max_grad_norm, self.learning_rate);
                sums.learning_rate += self.learning_rate;
                sums.learning_rate_max = sums.learning_rate_max.max(self.learning_rate);
                if !grad_norm.is_finite() {
                    sums.skipped_steps += 1;
                }

                tch::no_grad(|| {
                    sums.steps += 1;
                    sums.policy_loss += policy_loss.double_value(&[]);
                    sums.value_loss += value_loss.double_value(&[]);
                    sums.entropy += entropy.double_value(&[]);
                    sums.approx_kl += ((&ratio - 1.0) - &log_ratio).mean(Kind::Float).double_value(&[]);
                    sums.gaussian_kl += gaussian_kl;
                    sums.clip_fraction += (&ratio - 1.0)
                        .abs()
                        .gt(config.clip_param)
                        .to_kind(Kind::Float)
                        .mean(Kind::Float)
                        .double_value(&[]);
                    sums.grad_norm += grad_norm;
                });
            }
        }
        // The KL after the last epoch, and where it comes from, on the first
        // mini-batch of a fresh shuffle (forward only).
        let (mut kl_top_dim, mut kl_top_dim_share, mut kl_mean_share) = (0, f64::NAN, f64::NAN);
        let mut kl_update = f64::NAN;
        if batch_size > 0 {
            let order = shuffled_indices(batch_size, mix_seed(config.seed, self.version, config.num_epochs as u64));
            let index = Tensor::from_slice(&order[..mini_batch.min(batch_size)]).to_device(device);
            let pick = |t: &Tensor| t.index_select(0, &index);
            let (mean, std) = tch::no_grad(|| {
                let mean = self.model.action_mean(&pick(&batch.obs));
                let std = self.model.log_std().exp().expand_as(&mean);
                (mean, std)
            });
            if let Some((start_mean, start_std)) = &update_start {
                kl_update = tch::no_grad(|| {
                    gaussian_kl(&pick(start_mean), &pick(start_std), &mean, &std).mean(Kind::Float).double_value(&[])
                });
            }
            let (total, mean_part) = kl_per_dimension(&pick(&batch.old_means), &pick(&batch.old_stds), &mean, &std);
            let sum: f64 = total.iter().sum();
            kl_after_epoch.push(sum);
            if let Some((dim, top)) = total.iter().copied().enumerate().max_by(|a, b| a.1.total_cmp(&b.1)) {
                kl_top_dim = dim;
                kl_top_dim_share = if sum > 0.0 { top / sum } else { f64::NAN };
            }
            kl_mean_share = if sum > 0.0 { mean_part.iter().sum::<f64>() / sum } else { f64::NAN };
        }
        let moments = |t: &Tensor| {
            tch::no_grad(|| {
                (t.mean(Kind::Double).double_value(&[]), t.std(false).to_kind(Kind::Double).double_value(&[]))
            })
        };
        let (advantage_mean, advantage_std) = moments(&batch.advantages);
        let (value_mean, value_std) = moments(&batch.values);
        let (_, return_std) = moments(&batch.returns);

        self.version += 1;
        let seconds = started.elapsed().as_secs_f64();
        let n = sums.steps.max(1) as f64;
        UpdateStats {
            policy_loss: sums.policy_loss / n,
            value_loss: sums.value_loss / n,
            entropy: sums.entropy / n,
            approx_kl: sums.approx_kl / n,
            gaussian_kl: sums.gaussian_kl / n,
            clip_fraction: sums.clip_fraction / n,
            explained_variance,
            learning_rate: self.learning_rate,
            learning_rate_mean: sums.learning_rate / n,
            learning_rate_max: sums.learning_rate_max,
            grad_norm: sums.grad_norm / n,
            skipped_steps: sums.skipped_steps,
            mini_batch_steps: sums.steps,
            stopped_early: sums.stopped_early,
            batch_size: fresh_samples,
            seconds,
            samples_per_second: (fresh_samples * config.num_epochs) as f64 / seconds.max(1e-12),
            version: self.version,
            kl_before_update,
            kl_after_epoch,
            kl_update,
            kl_top_dim,
            kl_top_dim_share,
            kl_mean_share,
            advantage_mean,
            advantage_std,
            value_mean,
            value_std,
            return_std,
        }
    }

    // -----------------------------------------------------------------------
    // 5. Checkpoints
    // -----------------------------------------------------------------------

    /// Writes network, optimiser moments, learning rate and version to one
    /// safetensors file, atomically.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), PpoError> {
        self.save_checkpoint_with(path, &BTreeMap::new())
    }

    /// [`save_checkpoint`](Self::save_checkpoint) plus the caller's own
    /// metadata (the learner's curriculum state), returned by
    /// [`load_checkpoint`](Self::load_checkpoint). Keys may not shadow PPO's.
    pub fn save_checkpoint_with(&self, path: &Path, extra: &BTreeMap<String, String>) -> Result<(), PpoError> {
        let mut tensors = StateDict::new();
        tensors.extend_prefixed(MODEL_PREFIX, self.model.state_dict()?);
        tensors.extend_prefixed(OPTIMIZER_PREFIX, self.optimizer.state_dict()?);
        let mut file = TensorFile { tensors, metadata: Default::default() };
        let meta = [
            (lpnav_model::weights::META_FORMAT, CHECKPOINT_FORMAT.to_string()),
            (lpnav_model::weights::META_OBS_LAYOUT, self.model.obs_layout().to_string()),
            (lpnav_model::weights::META_CONFIG, self.model.config_json()),
            (META_PPO_CONFIG, serde_json::to_string(&self.config).unwrap_or_default()),
            (META_LEARNING_RATE, self.learning_rate.to_string()),
            (META_VERSION, self.version.to_string()),
        ];
        for (key, value) in extra {
            file.metadata.insert(key.clone(), value.clone());
        }
        for (key, value) in meta {
            file.metadata.insert(key.into(), value);
        }
        file.write_atomic(path)?;
        Ok(())
    }

    /// Restores a checkpoint written by [`save_checkpoint`](Self::save_checkpoint)
    /// into this learner (same network shape and layout). The PPO config
    /// stays the one this learner was built with. All or nothing. Returns
    /// the file's metadata (with what
    /// [`save_checkpoint_with`](Self::save_checkpoint_with) added).
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<BTreeMap<String, String>, PpoError> {
        let file = TensorFile::read(path)?;
        let bad = |reason: String| PpoError::Checkpoint { path: path.into(), reason };
        let format = file.require_meta(path, lpnav_model::weights::META_FORMAT)?;
        if format != CHECKPOINT_FORMAT {
            return Err(bad(format!("format `{format}`, expected `{CHECKPOINT_FORMAT}`")));
        }
        let layout = file.require_meta(path, lpnav_model::weights::META_OBS_LAYOUT)?;
        if layout != self.model.obs_layout() {
            return Err(lpnav_model::ModelError::LayoutMismatch {
                expected: self.model.obs_layout().into(),
                found: layout.into(),
            }
            .into());
        }
        let learning_rate: f64 = file
            .require_meta(path, META_LEARNING_RATE)?
            .parse()
            .map_err(|_| bad("learning rate is not a number".into()))?;
        let version: u64 =
            file.require_meta(path, META_VERSION)?.parse().map_err(|_| bad("version is not an integer".into()))?;
        let model_state = file.tensors.strip_prefix(MODEL_PREFIX);
        let optimizer_state = file.tensors.strip_prefix(OPTIMIZER_PREFIX);
        let in_file =
            |e: lpnav_model::ModelError| lpnav_model::ModelError::InFile { path: path.into(), source: Box::new(e) };
        // Check the optimiser part before the model changes, so a bad file
        // leaves the learner untouched.
        optimizer_state.check_matches(&self.optimizer.state_dict()?).map_err(in_file)?;
        self.model.load_state_dict(&model_state).map_err(in_file)?;
        self.optimizer.load_state_dict(&optimizer_state).map_err(in_file)?;
        self.learning_rate = learning_rate;
        self.version = version;
        Ok(file.metadata)
    }
}

/// The policy inside a PPO checkpoint as a plain weights file (format
/// `lpnav-weights-v1`, policy `policy`): what a deployment loads. The
/// optimiser state is dropped.
pub fn policy_weights_from_checkpoint(path: &Path, policy: &str) -> Result<TensorFile, PpoError> {
    use lpnav_model::weights::{META_CONFIG, META_FORMAT, META_OBS_LAYOUT, META_POLICY, WEIGHTS_FORMAT};
    let file = TensorFile::read(path)?;
    let format = file.require_meta(path, META_FORMAT)?;
    if format != CHECKPOINT_FORMAT {
        return Err(PpoError::Checkpoint {
            path: path.into(),
            reason: format!("format `{format}`, expected `{CHECKPOINT_FORMAT}`"),
        });
    }
    let mut out = TensorFile { tensors: file.tensors.strip_prefix(MODEL_PREFIX), metadata: Default::default() };
    for key in [META_OBS_LAYOUT, META_CONFIG] {
        out.metadata.insert(key.into(), file.require_meta(path, key)?.into());
    }
    // The checkpoint's version (the learner's) becomes the weights' version.
    out.metadata.insert(lpnav_model::weights::META_VERSION.into(), file.require_meta(path, META_VERSION)?.into());
    out.metadata.insert(META_FORMAT.into(), WEIGHTS_FORMAT.into());
    out.metadata.insert(META_POLICY.into(), policy.into());
    Ok(out)
}

const MODEL_PREFIX: &str = "model.";
const OPTIMIZER_PREFIX: &str = "optimizer.";
/// Value of the format metadata in PPO checkpoints.
pub const CHECKPOINT_FORMAT: &str = "lpnav-ppo-checkpoint-v1";
const META_PPO_CONFIG: &str = "ppo.config";
const META_LEARNING_RATE: &str = "ppo.learning_rate";
const META_VERSION: &str = "ppo.version";

#[derive(Default)]
struct StatSums {
    steps: usize,
    skipped_steps: usize,
    policy_loss: f64,
    value_loss: f64,
    entropy: f64,
    approx_kl: f64,
    gaussian_kl: f64,
    clip_fraction: f64,
    grad_norm: f64,
    learning_rate: f64,
    learning_rate_max: f64,
    stopped_early: bool,
}

/// SplitMix64: a tiny, fully specified generator, so the shuffle (and with
/// it resume-equals-uninterrupted) never depends on a crate's version.
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn mix_seed(seed: u64, version: u64, epoch: u64) -> u64 {
    let mut s = seed;
    let a = splitmix64(&mut s);
    let mut s = a ^ version;
    let b = splitmix64(&mut s);
    let mut s = b ^ epoch;
    splitmix64(&mut s)
}

/// A Fisher-Yates permutation of `0..n` (as libtorch index values).
fn shuffled_indices(n: usize, seed: u64) -> Vec<i64> {
    let mut order: Vec<i64> = (0..n as i64).collect();
    let mut state = seed;
    for i in (1..n).rev() {
        let j = (splitmix64(&mut state) % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shuffle_is_a_permutation_and_depends_on_the_seed() {
        let a = shuffled_indices(100, 1);
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..100).collect::<Vec<i64>>());
        assert_ne!(a, shuffled_indices(100, 2));
        assert_eq!(a, shuffled_indices(100, 1));
        assert_ne!(mix_seed(0, 1, 0), mix_seed(0, 0, 1));
    }
}
