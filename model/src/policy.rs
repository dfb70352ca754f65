//! The Gaussian actor-critic interface that PPO trains and the actor
//! process samples: a network supplies the action mean, a learned
//! state-independent log-std and a value; sampling, log-probabilities,
//! entropy and evaluation are written once here.
use crate::error::ModelError;
use crate::weights::NamedState;
use tch::{nn, Device, Kind, Tensor};

/// `ln(2 pi) / 2`.
const HALF_LN_TWO_PI: f64 = 0.918_938_533_204_672_8;

/// Widths of a policy's inputs and output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyDims {
    pub obs: usize,
    pub critic_obs: usize,
    pub action: usize,
}

/// Whether an actor-critic tensor belongs to the acting side: the
/// `actor.*` variables and the `actor_obs_norm.*` statistics.
pub fn is_actor_tensor(name: &str) -> bool {
    name.starts_with("actor.") || name.starts_with("actor_obs_norm.") || name.starts_with("actor_ray_norm.")
}

/// What the actor process records per step (all without gradient).
#[derive(Debug)]
pub struct Act {
    /// Sampled action `[B, A]`.
    pub action: Tensor,
    /// Its log-probability under the policy `[B]`.
    pub log_prob: Tensor,
    /// Gaussian mean `[B, A]`.
    pub mean: Tensor,
    /// Critic value `[B]`; `None` from [`ActorCritic::act_policy`].
    pub value: Option<Tensor>,
}

/// What PPO needs per mini-batch (with gradient).
#[derive(Debug)]
pub struct Evaluation {
    /// Log-probability of the given actions `[B]`.
    pub log_prob: Tensor,
    /// Entropy of the action distribution `[B]`.
    pub entropy: Tensor,
    /// Critic value `[B]`.
    pub value: Tensor,
    /// Gaussian mean `[B, A]`.
    pub mean: Tensor,
    /// Standard deviation `[A]` (state-independent).
    pub std: Tensor,
}

/// Log-density of `actions` under a diagonal Gaussian, summed over the
/// action dimensions: `[B, A] -> [B]`.
pub fn gaussian_log_prob(actions: &Tensor, mean: &Tensor, log_std: &Tensor) -> Tensor {
    let z = (actions - mean) * (-log_std).exp();
    (z.square() * -0.5 - log_std - HALF_LN_TWO_PI).sum_dim_intlist(-1, false, Kind::Float)
}

/// Entropy of a diagonal Gaussian with `log_std [A]`, one value per row: `[B]`.
pub fn gaussian_entropy(log_std: &Tensor, batch: i64) -> Tensor {
    let per_row = (log_std + (0.5 + HALF_LN_TWO_PI)).sum(Kind::Float);
    per_row.expand([batch], false)
}

/// KL(old || new) between diagonal Gaussians, summed over actions: `[B]`.
/// rsl_rl's adaptive learning rate watches this quantity.
pub fn gaussian_kl(old_mean: &Tensor, old_std: &Tensor, new_mean: &Tensor, new_std: &Tensor) -> Tensor {
    gaussian_kl_per_dim(old_mean, old_std, new_mean, new_std).sum_dim_intlist(-1, false, Kind::Float)
}

/// [`gaussian_kl`] before the sum over action dimensions: `[B, A]`.
pub fn gaussian_kl_per_dim(old_mean: &Tensor, old_std: &Tensor, new_mean: &Tensor, new_std: &Tensor) -> Tensor {
    let log_ratio = (new_std / old_std).log();
    let spread = (old_std.square() + (old_mean - new_mean).square()) / (new_std.square() * 2.0);
    log_ratio + spread - 0.5
}

/// A Gaussian policy with a critic, trained by PPO.
///
/// Observations go in raw (unnormalised): each network owns its
/// normalisers, so actor, learner and deploy cannot disagree on them.
pub trait ActorCritic: NamedState {
    fn dims(&self) -> PolicyDims;
    /// The trainable parameters (the optimiser walks them by name).
    fn var_store(&self) -> &nn::VarStore;
    /// Action mean `[B, A]` from raw observations `[B, obs]`.
    fn action_mean(&self, obs: &Tensor) -> Tensor;
    /// The learned log standard deviation `[A]`.
    fn log_std(&self) -> Tensor;
    /// Critic value `[B]` from raw critic observations `[B, critic_obs]`.
    fn value(&self, critic_obs: &Tensor) -> Tensor;
    /// Adds raw observations to the running normaliser statistics.
    fn update_normalizers(&mut self, obs: &Tensor, critic_obs: &Tensor) -> Result<(), ModelError>;

    fn device(&self) -> Device {
        self.var_store().device()
    }

    /// Standard deviation `[A]` (what a `TrajectoryChunk` carries as `action_std`).
    fn action_std(&self) -> Tensor {
        tch::no_grad(|| self.log_std().exp())
    }

    /// Samples actions for a batch of envs, without gradient. The noise comes
    /// from libtorch's global generator (`tch::manual_seed`).
    fn act(&self, obs: &Tensor, critic_obs: &Tensor) -> Act {
        let mut act = self.act_policy(obs);
        act.value = Some(tch::no_grad(|| self.value(critic_obs)));
        act
    }

    /// [`act`](Self::act) without the critic: for actors that receive the
    /// policy only (the learner recomputes values with its own critic), so
    /// they skip a forward pass their values would not be used for.
    fn act_policy(&self, obs: &Tensor) -> Act {
        let _guard = tch::no_grad_guard();
        let mean = self.action_mean(obs);
        let log_std = self.log_std();
        let action = &mean + mean.randn_like() * log_std.exp();
        let log_prob = gaussian_log_prob(&action, &mean, &log_std);
        Act { action, log_prob, mean, value: None }
    }

    /// The mean action, for deployment and evaluation.
    fn act_deterministic(&self, obs: &Tensor) -> Tensor {
        tch::no_grad(|| self.action_mean(obs))
    }

    /// Log-probability and entropy of `actions` and the value, with
    /// gradient (PPO's per-mini-batch forward pass).
    fn evaluate(&self, obs: &Tensor, critic_obs: &Tensor, actions: &Tensor) -> Evaluation {
        let mean = self.action_mean(obs);
        let log_std = self.log_std();
        let log_prob = gaussian_log_prob(actions, &mean, &log_std);
        let entropy = gaussian_entropy(&log_std, mean.size()[0]);
        let value = self.value(critic_obs);
        Evaluation { log_prob, entropy, value, mean, std: log_std.exp() }
    }

    /// Checks input widths before a batch enters the network (the forward
    /// passes themselves assume valid shapes and panic otherwise).
    fn check_inputs(&self, obs: &Tensor, critic_obs: &Tensor) -> Result<(), ModelError> {
        let dims = self.dims();
        for (what, t, width) in [("obs", obs, dims.obs), ("critic_obs", critic_obs, dims.critic_obs)] {
            let size = t.size();
            if size.len() != 2 || size[1] != width as i64 {
                return Err(ModelError::InputShape {
                    what,
                    expected: format!("[B, {width}]"),
                    found: format!("{size:?}"),
                });
            }
        }
        if obs.size()[0] != critic_obs.size()[0] {
            return Err(ModelError::InputShape {
                what: "critic_obs rows",
                expected: obs.size()[0].to_string(),
                found: critic_obs.size()[0].to_string(),
            });
        }
        Ok(())
    }
}

/// Copies a tensor of any shape into a flat `Vec<f32>` (for filling a
/// `TrajectoryChunk`).
pub fn to_f32_vec(tensor: &Tensor) -> Result<Vec<f32>, ModelError> {
    let host = tensor.detach().to_device(Device::Cpu).to_kind(Kind::Float).contiguous();
    let n = host.numel();
    let mut out = vec![0f32; n];
    host.f_copy_data(&mut out, n).map_err(ModelError::torch("copying a tensor to host"))?;
    Ok(out)
}
