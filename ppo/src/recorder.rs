//! Fills a [`TrajectoryChunk`] step by step on the actor side, in the
//! layout [`RolloutBatch::from_chunks`](crate::RolloutBatch::from_chunks)
//! reads.
//!
//! ```
//! use lpnav_model::{ActorCritic, MlpActorCritic, MlpActorCriticConfig};
//! use lpnav_ppo::{ChunkRecorder, StepOutcome};
//! use tch::Tensor;
//!
//! let net = MlpActorCritic::new(MlpActorCriticConfig { obs_dim: 1, critic_obs_dim: 1, action_dim: 1,
//!     actor_hidden: vec![4], critic_hidden: vec![4], ..Default::default() }, tch::Device::Cpu).unwrap();
//! let mut recorder = ChunkRecorder::new("actor-0", 3, 2, 1, net.dims());
//! let obs = [0.1f32, -0.2];
//! let t = Tensor::from_slice(&obs).reshape([2, 1]);
//! let act = net.act(&t, &t);
//! // env 1 times out: its critic observation of the final state comes along.
//! let outcome = StepOutcome { rewards: &[1.0, 0.5], dones: &[0.0, 1.0], timeouts: &[0.0, 1.0],
//!     timeout_critic_obs: &[0.3] };
//! recorder.record(&obs, &obs, &act, &outcome).unwrap();
//! let std = lpnav_model::to_f32_vec(&net.action_std()).unwrap();
//! let chunk = recorder.finish(&std, &[0.0, 0.0]).unwrap();
//! assert_eq!((chunk.num_steps, chunk.num_envs, chunk.policy_version), (1, 2, 3));
//! ```
use crate::error::PpoError;
use lpnav_model::{to_f32_vec, Act, PolicyDims};
use lpnav_proto::messages::TrajectoryChunk;
use lpnav_proto::{F32Array, WireMessage};

/// What the envs reported after one step, per env (`[N]` each).
#[derive(Debug, Clone, Copy)]
pub struct StepOutcome<'a> {
    pub rewards: &'a [f32],
    /// 1 where the episode ended (termination or time-out).
    pub dones: &'a [f32],
    /// 1 where it ended by time-out only.
    pub timeouts: &'a [f32],
    /// Critic observation of the final state of each timed-out env, in env
    /// order, `[K, critic_obs]` (the env has already reset, so this is the
    /// observation it produced before resetting).
    pub timeout_critic_obs: &'a [f32],
}

/// Accumulates `num_steps` steps of `num_envs` envs.
#[derive(Debug)]
pub struct ChunkRecorder {
    actor_id: String,
    policy_version: u64,
    learner_epoch: u64,
    num_envs: usize,
    num_steps: usize,
    dims: PolicyDims,
    /// Leading critic columns equal to the observation's, not stored.
    critic_shared_prefix: usize,
    steps: usize,
    obs: Vec<f32>,
    critic_obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    action_mean: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<f32>,
    timeouts: Vec<f32>,
    timeout_critic_obs: Vec<f32>,
}

impl ChunkRecorder {
    /// `policy_version` = version of the weights that will act.
    pub fn new(actor_id: &str, policy_version: u64, num_envs: usize, num_steps: usize, dims: PolicyDims) -> Self {
        let cap = num_envs * num_steps;
        Self {
            actor_id: actor_id.into(),
            policy_version,
            learner_epoch: 0,
            num_envs,
            num_steps,
            dims,
            critic_shared_prefix: 0,
            steps: 0,
            obs: Vec::with_capacity(cap * dims.obs),
            // Sized on the first step, when the shared prefix is known.
            critic_obs: Vec::new(),
            actions: Vec::with_capacity(cap * dims.action),
            log_probs: Vec::with_capacity(cap),
            action_mean: Vec::with_capacity(cap * dims.action),
            values: Vec::with_capacity(cap),
            rewards: Vec::with_capacity(cap),
            dones: Vec::with_capacity(cap),
            timeouts: Vec::with_capacity(cap),
            timeout_critic_obs: Vec::new(),
        }
    }

    /// Declares that the first `prefix` columns of every critic row repeat
    /// the observation's (the backbone's critic = actor observation +
    /// privileged terms), so the chunk carries them once. Every recorded
    /// row is checked: a mismatch is an error, never a silently wrong critic.
    pub fn with_critic_shared_prefix(mut self, prefix: usize) -> Result<Self, PpoError> {
        if prefix > self.dims.obs.min(self.dims.critic_obs) {
            return Err(PpoError::Recorder(format!(
                "critic prefix of {prefix} columns, but obs has {} and the critic {}",
                self.dims.obs, self.dims.critic_obs
            )));
        }
        self.critic_shared_prefix = prefix;
        Ok(self)
    }

    /// Stamps the chunk with the epoch of the learner whose weights act
    /// (`WeightsUpdate::learner_epoch`), so that learner can tell its own
    /// versions from a predecessor's.
    pub fn with_learner_epoch(mut self, learner_epoch: u64) -> Self {
        self.learner_epoch = learner_epoch;
        self
    }

    pub fn steps_recorded(&self) -> usize {
        self.steps
    }
    pub fn is_full(&self) -> bool {
        self.steps == self.num_steps
    }

    /// Records one step: the raw observations the policy acted on, its
    /// [`Act`], and the outcome.
    pub fn record(
        &mut self,
        obs: &[f32],
        critic_obs: &[f32],
        act: &Act,
        outcome: &StepOutcome,
    ) -> Result<(), PpoError> {
        if self.is_full() {
            return Err(PpoError::Recorder(format!("chunk already holds {} steps", self.num_steps)));
        }
        let n = self.num_envs;
        let timed_out = outcome.timeouts.iter().filter(|&&t| t != 0.0).count();
        let widths = [
            ("obs", obs.len(), n * self.dims.obs),
            ("critic_obs", critic_obs.len(), n * self.dims.critic_obs),
            ("rewards", outcome.rewards.len(), n),
            ("dones", outcome.dones.len(), n),
            ("timeouts", outcome.timeouts.len(), n),
            ("timeout_critic_obs", outcome.timeout_critic_obs.len(), timed_out * self.dims.critic_obs),
        ];
        if let Some((what, found, expected)) = widths.iter().find(|(_, f, e)| f != e) {
            return Err(PpoError::Recorder(format!("{what}: {found} values, expected {expected}")));
        }
        let action = to_f32_vec(&act.action)?;
        let log_prob = to_f32_vec(&act.log_prob)?;
        let mean = to_f32_vec(&act.mean)?;
        let value = act.value.as_ref().map(to_f32_vec).transpose()?;
        // Values are recorded for every step of a chunk or for none.
        if self.steps > 0 && value.is_some() != !self.values.is_empty() {
            return Err(PpoError::Recorder(format!(
                "step {}: critic values {} but earlier steps of the chunk {} them",
                self.steps,
                if value.is_some() { "given" } else { "missing" },
                if value.is_some() { "lacked" } else { "had" }
            )));
        }
        if action.len() != n * self.dims.action
            || log_prob.len() != n
            || mean.len() != n * self.dims.action
            || value.as_ref().is_some_and(|v| v.len() != n)
        {
            return Err(PpoError::Recorder(format!(
                "act outputs do not cover {n} envs x {} actions",
                self.dims.action
            )));
        }
        let (o, c, p) = (self.dims.obs, self.dims.critic_obs, self.critic_shared_prefix);
        if self.steps == 0 {
            self.critic_obs.reserve_exact(self.num_steps * n * (c - p));
        }
        if p > 0 {
            if let Some(env) = (0..n).find(|&e| obs[e * o..e * o + p] != critic_obs[e * c..e * c + p]) {
                return Err(PpoError::Recorder(format!(
                    "env {env}: the first {p} critic columns differ from the observation's (step {})",
                    self.steps
                )));
            }
            for e in 0..n {
                self.critic_obs.extend_from_slice(&critic_obs[e * c + p..(e + 1) * c]);
            }
        } else {
            self.critic_obs.extend_from_slice(critic_obs);
        }
        self.obs.extend_from_slice(obs);
        self.actions.extend(action);
        self.log_probs.extend(log_prob);
        self.action_mean.extend(mean);
        self.values.extend(value.unwrap_or_default());
        self.rewards.extend_from_slice(outcome.rewards);
        self.dones.extend_from_slice(outcome.dones);
        self.timeouts.extend_from_slice(outcome.timeouts);
        self.timeout_critic_obs.extend_from_slice(outcome.timeout_critic_obs);
        self.steps += 1;
        Ok(())
    }

    /// The finished, validated chunk. `action_std [A]` is the acting
    /// policy's standard deviation; `last_critic_obs [N, critic_obs]` the
    /// critic observation after the last step.
    pub fn finish(self, action_std: &[f32], last_critic_obs: &[f32]) -> Result<TrajectoryChunk, PpoError> {
        if !self.is_full() {
            return Err(PpoError::Recorder(format!("chunk has {} of {} steps", self.steps, self.num_steps)));
        }
        let (t, n) = (self.num_steps as u32, self.num_envs as u32);
        let (o, c, a) = (self.dims.obs as u32, self.dims.critic_obs as u32, self.dims.action as u32);
        let k = self.timeouts.iter().filter(|&&v| v != 0.0).count() as u32;
        let chunk = TrajectoryChunk {
            actor_id: self.actor_id,
            policy_version: self.policy_version,
            learner_epoch: self.learner_epoch,
            num_envs: n,
            num_steps: t,
            critic_shared_prefix: self.critic_shared_prefix as u32,
            obs: F32Array::new(vec![t, n, o], self.obs),
            critic_obs: F32Array::new(vec![t, n, c - self.critic_shared_prefix as u32], self.critic_obs),
            actions: F32Array::new(vec![t, n, a], self.actions),
            log_probs: F32Array::new(vec![t, n], self.log_probs),
            action_mean: F32Array::new(vec![t, n, a], self.action_mean),
            action_std: F32Array::new(vec![a], action_std.to_vec()),
            values: if self.values.is_empty() { F32Array::zeros(&[0]) } else { F32Array::new(vec![t, n], self.values) },
            rewards: F32Array::new(vec![t, n], self.rewards),
            dones: F32Array::new(vec![t, n], self.dones),
            timeouts: F32Array::new(vec![t, n], self.timeouts),
            timeout_critic_obs: F32Array::new(vec![k, c], self.timeout_critic_obs),
            last_critic_obs: F32Array::new(vec![n, c], last_critic_obs.to_vec()),
        };
        chunk.validate().map_err(|source| PpoError::InvalidChunk { actor_id: chunk.actor_id.clone(), source })?;
        Ok(chunk)
    }
}
