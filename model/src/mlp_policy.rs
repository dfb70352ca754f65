//! A plain MLP Gaussian actor-critic: the like-for-like comparison with
//! the PyTorch baseline (300 -> (512, 256, 128) -> 29) and a small policy
//! for tests on synthetic problems.
//!
//! ```
//! use lpnav_model::{ActorCritic, MlpActorCritic, MlpActorCriticConfig};
//! use tch::{Device, Kind, Tensor};
//!
//! let config = MlpActorCriticConfig { obs_dim: 3, critic_obs_dim: 4, action_dim: 2,
//!     actor_hidden: vec![16], critic_hidden: vec![16], ..Default::default() };
//! let net = MlpActorCritic::new(config, Device::Cpu).unwrap();
//! let act = net.act(&Tensor::zeros([5, 3], (Kind::Float, Device::Cpu)),
//!                   &Tensor::zeros([5, 4], (Kind::Float, Device::Cpu)));
//! assert_eq!(act.action.size(), [5, 2]);
//! assert_eq!(act.value.expect("act runs the critic").size(), [5]);
//! ```
use crate::error::ModelError;
use crate::layers::Mlp;
use crate::normalizer::{NormalizerConfig, ObsNormalizer};
use crate::policy::{ActorCritic, PolicyDims};
use crate::state::{load_network_state, network_state, StateDict};
use crate::weights::NamedState;
use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, Device, Tensor};

/// Every size of the plain MLP actor-critic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpActorCriticConfig {
    /// Observation-layout fingerprint the weights belong to.
    pub obs_layout: String,
    pub obs_dim: usize,
    pub critic_obs_dim: usize,
    pub action_dim: usize,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    /// Initial standard deviation of the action noise.
    pub init_std: f64,
    pub normalizer: NormalizerConfig,
}

impl Default for MlpActorCriticConfig {
    /// The baseline's benchmark shape.
    fn default() -> Self {
        Self {
            obs_layout: String::new(),
            obs_dim: 300,
            critic_obs_dim: 300,
            action_dim: 29,
            actor_hidden: vec![512, 256, 128],
            critic_hidden: vec![512, 256, 128],
            init_std: 1.0,
            normalizer: NormalizerConfig::default(),
        }
    }
}

/// Actor `obs -> MLP -> mean`, critic `critic_obs -> MLP -> value`, each
/// behind its own normaliser.
#[derive(Debug)]
pub struct MlpActorCritic {
    config: MlpActorCriticConfig,
    vs: nn::VarStore,
    actor_norm: ObsNormalizer,
    critic_norm: ObsNormalizer,
    actor_mlp: Mlp,
    actor_mean: nn::Linear,
    log_std: Tensor,
    critic_mlp: Mlp,
    critic_value: nn::Linear,
}

impl MlpActorCritic {
    /// A freshly initialised network (parameters drawn from libtorch's
    /// global generator: seed with `tch::manual_seed`).
    pub fn new(config: MlpActorCriticConfig, device: Device) -> Result<Self, ModelError> {
        if config.action_dim == 0 || !crate::layers::positive(config.init_std) {
            return Err(ModelError::Config(format!(
                "action_dim {} and init_std {} must be positive",
                config.action_dim, config.init_std
            )));
        }
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let actor_mlp = Mlp::new(&root / "actor" / "mlp", config.obs_dim, &config.actor_hidden)?;
        let actor_mean = nn::linear(
            &root / "actor" / "mean",
            actor_mlp.output_dim() as i64,
            config.action_dim as i64,
            Default::default(),
        );
        let log_std =
            (&root / "actor").var("log_std", &[config.action_dim as i64], nn::Init::Const(config.init_std.ln()));
        let critic_mlp = Mlp::new(&root / "critic" / "mlp", config.critic_obs_dim, &config.critic_hidden)?;
        let critic_value =
            nn::linear(&root / "critic" / "value", critic_mlp.output_dim() as i64, 1, Default::default());
        let actor_norm = ObsNormalizer::new(config.obs_dim, config.normalizer, device);
        let critic_norm = ObsNormalizer::new(config.critic_obs_dim, config.normalizer, device);
        Ok(Self { config, vs, actor_norm, critic_norm, actor_mlp, actor_mean, log_std, critic_mlp, critic_value })
    }

    pub fn config(&self) -> &MlpActorCriticConfig {
        &self.config
    }
    pub fn actor_normalizer(&self) -> &ObsNormalizer {
        &self.actor_norm
    }
    pub fn critic_normalizer(&self) -> &ObsNormalizer {
        &self.critic_norm
    }
}

impl ActorCritic for MlpActorCritic {
    fn dims(&self) -> PolicyDims {
        PolicyDims { obs: self.config.obs_dim, critic_obs: self.config.critic_obs_dim, action: self.config.action_dim }
    }
    fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }
    fn action_mean(&self, obs: &Tensor) -> Tensor {
        self.actor_mean.forward(&self.actor_mlp.forward(&self.actor_norm.normalize(obs)))
    }
    fn log_std(&self) -> Tensor {
        self.log_std.shallow_clone()
    }
    fn value(&self, critic_obs: &Tensor) -> Tensor {
        self.critic_value.forward(&self.critic_mlp.forward(&self.critic_norm.normalize(critic_obs))).squeeze_dim(-1)
    }
    fn update_normalizers(&mut self, obs: &Tensor, critic_obs: &Tensor) -> Result<(), ModelError> {
        self.actor_norm.update(obs)?;
        self.critic_norm.update(critic_obs)
    }
}

impl NamedState for MlpActorCritic {
    /// The actor, its log-std and its normaliser; not the critic.
    fn is_policy_tensor(&self, name: &str) -> bool {
        crate::policy::is_actor_tensor(name)
    }
    fn obs_layout(&self) -> &str {
        &self.config.obs_layout
    }
    fn config_json(&self) -> String {
        serde_json::to_string(&self.config).unwrap_or_default()
    }
    fn state_dict(&self) -> Result<StateDict, ModelError> {
        network_state(&self.vs, &[("actor_obs_norm", &self.actor_norm), ("critic_obs_norm", &self.critic_norm)])
    }
    fn load_state_dict(&mut self, state: &StateDict) -> Result<(), ModelError> {
        let expected = self.state_dict()?;
        load_network_state(
            &self.vs,
            state,
            &expected,
            &mut [("actor_obs_norm", &mut self.actor_norm), ("critic_obs_norm", &mut self.critic_norm)],
        )
    }
}
