//! The locomotion backbone (paper II-B): a raycast-conditioned Gaussian
//! actor and an asymmetric critic.
//!
//! ```text
//! actor  obs [B, 289] = proprio(97) | rays 3x8x8
//!        normalise(proprio) ++ RayEncoder(rays) (3 x 32) -> MLP (512,256,128) ELU -> mean [B, 29]
//!        log_std [29] learned, state-independent
//! critic critic_obs [B, 371] = proprio(97) | rays 3x8x8 | privileged(77 height scan + 3 lin vel + 2 contacts)
//!        normalise(proprio ++ privileged) ++ own RayEncoder(rays) -> MLP (512,256,128) ELU -> value
//! ```
//!
//! Rays already lie in [0, 1] and are images for the CNN. Per-cell
//! standardisation would blow up cells that were constant (all "no return")
//! during the flat stage of the curriculum, so by default they go in raw.
//! With [`BackboneConfig::ray_normalizer`] each cell is centred on its
//! running mean and divided by `std + epsilon` with a large epsilon (1:
//! centring, with a scale never below 1): a view that hardly changes, such
//! as the floor seen on the flat stage, then gives near-zero features
//! instead of a constant image whose gradient has one sign for every
//! sample, which Adam turns into a coherent drift of all encoder weights
//! and a KL of ~0.03 per update at lr 1e-5 (measured on the G1 campaign).
//!
//! ```
//! use lpnav_model::{ActorCritic, BackboneActorCritic, BackboneConfig};
//! use tch::{Device, Kind, Tensor};
//!
//! lpnav_model::runtime::set_threads(1).unwrap();
//! let net = BackboneActorCritic::new(BackboneConfig::default(), Device::Cpu).unwrap();
//! let dims = net.dims();
//! assert_eq!((dims.obs, dims.critic_obs, dims.action), (289, 371, 29));
//! let obs = Tensor::rand([4, 289], (Kind::Float, Device::Cpu));
//! let critic_obs = Tensor::rand([4, 371], (Kind::Float, Device::Cpu));
//! let act = net.act(&obs, &critic_obs);
//! assert_eq!(act.action.size(), [4, 29]);
//! assert_eq!(net.act_deterministic(&obs).size(), [4, 29]);
//! ```
use crate::error::ModelError;
use crate::layers::{Mlp, RayEncoder, RayEncoderConfig, RayGrid};
use crate::normalizer::{NormalizerConfig, ObsNormalizer};
use crate::policy::{ActorCritic, PolicyDims};
use crate::state::{load_network_state, network_state, StateDict};
use crate::weights::NamedState;
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::{nn, nn::Module, Device, Tensor};

/// Joins the actor and critic layout fingerprints into the one string a
/// backbone's weights carry.
pub fn backbone_layout_fingerprint(actor: &str, critic: &str) -> String {
    format!("{actor}|{critic}")
}

/// Every size of the backbone. The defaults are the paper's network on
/// lpnav's observation layouts (`lpnav_sim::obs::backbone_actor/critic`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackboneConfig {
    /// [`backbone_layout_fingerprint`] of the actor and critic layouts.
    pub obs_layout: String,
    /// Leading non-ray part of the actor observation (proprioception,
    /// command, gait phase).
    pub proprio_dim: usize,
    /// The ray groups that follow it.
    pub rays: RayGrid,
    /// Privileged values appended to the actor observation for the critic.
    pub privileged_dim: usize,
    pub action_dim: usize,
    /// Per-group CNN (actor and critic each have their own weights).
    pub encoder: RayEncoderConfig,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    /// Initial standard deviation of the action noise.
    pub init_std: f64,
    /// The action-mean layer's initial weights are scaled by this and its
    /// bias zeroed, so the first policy asks for the nominal pose plus noise
    /// (CleanRL's 0.01). libtorch's default He-uniform init would start the
    /// means at ~+-1 action unit per joint (about a quarter of each motor's
    /// torque limit) and make them swing with every early update.
    pub actor_output_init_scale: f64,
    pub normalizer: NormalizerConfig,
    /// Centre (and bound the scale of) every ray cell with running
    /// statistics before the CNNs; shared by actor and critic. `None` (the
    /// default, and what weights files from before the field mean): raw rays.
    pub ray_normalizer: Option<NormalizerConfig>,
}

impl Default for BackboneConfig {
    fn default() -> Self {
        Self {
            obs_layout: String::new(),
            proprio_dim: 97,
            rays: RayGrid::default(),
            privileged_dim: 82,
            action_dim: 29,
            encoder: RayEncoderConfig::inert_when_empty(),
            actor_hidden: vec![512, 256, 128],
            critic_hidden: vec![512, 256, 128],
            init_std: 1.0,
            actor_output_init_scale: 0.01,
            normalizer: NormalizerConfig::default(),
            ray_normalizer: None,
        }
    }
}

impl BackboneConfig {
    pub fn obs_dim(&self) -> usize {
        self.proprio_dim + self.rays.dim()
    }
    pub fn critic_obs_dim(&self) -> usize {
        self.obs_dim() + self.privileged_dim
    }
}

/// The backbone actor-critic. Owns its var store and normalisers.
#[derive(Debug)]
pub struct BackboneActorCritic {
    config: BackboneConfig,
    vs: nn::VarStore,
    actor_norm: ObsNormalizer,
    critic_norm: ObsNormalizer,
    ray_norm: Option<ObsNormalizer>,
    actor_encoder: RayEncoder,
    actor_mlp: Mlp,
    actor_mean: nn::Linear,
    log_std: Tensor,
    critic_encoder: RayEncoder,
    critic_mlp: Mlp,
    critic_value: nn::Linear,
}

impl BackboneActorCritic {
    /// A freshly initialised network (parameters drawn from libtorch's
    /// global generator: seed with `tch::manual_seed`).
    pub fn new(config: BackboneConfig, device: Device) -> Result<Self, ModelError> {
        if config.proprio_dim == 0 || config.action_dim == 0 || !crate::layers::positive(config.init_std) {
            return Err(ModelError::Config(format!(
                "proprio_dim {}, action_dim {} and init_std {} must be positive",
                config.proprio_dim, config.action_dim, config.init_std
            )));
        }
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let actor = &root / "actor";
        let actor_encoder = RayEncoder::new(&actor / "encoder", config.rays, &config.encoder)?;
        let actor_mlp =
            Mlp::new(&actor / "mlp", config.proprio_dim + actor_encoder.output_dim(), &config.actor_hidden)?;
        let actor_mean =
            nn::linear(&actor / "mean", actor_mlp.output_dim() as i64, config.action_dim as i64, Default::default());
        if !(config.actor_output_init_scale.is_finite() && config.actor_output_init_scale >= 0.0) {
            return Err(ModelError::Config(format!(
                "actor_output_init_scale {} must be finite and >= 0",
                config.actor_output_init_scale
            )));
        }
        tch::no_grad(|| {
            let _ = actor_mean.ws.shallow_clone().g_mul_scalar_(config.actor_output_init_scale);
            if let Some(b) = &actor_mean.bs {
                let _ = b.shallow_clone().zero_();
            }
        });
        let log_std = actor.var("log_std", &[config.action_dim as i64], nn::Init::Const(config.init_std.ln()));
        let critic = &root / "critic";
        let critic_encoder = RayEncoder::new(&critic / "encoder", config.rays, &config.encoder)?;
        let critic_input = config.proprio_dim + config.privileged_dim + critic_encoder.output_dim();
        let critic_mlp = Mlp::new(&critic / "mlp", critic_input, &config.critic_hidden)?;
        let critic_value = nn::linear(&critic / "value", critic_mlp.output_dim() as i64, 1, Default::default());
        let actor_norm = ObsNormalizer::new(config.proprio_dim, config.normalizer, device);
        let critic_norm = ObsNormalizer::new(config.proprio_dim + config.privileged_dim, config.normalizer, device);
        let ray_norm = config.ray_normalizer.map(|c| ObsNormalizer::new(config.rays.dim(), c, device));
        Ok(Self {
            config,
            vs,
            actor_norm,
            critic_norm,
            ray_norm,
            actor_encoder,
            actor_mlp,
            actor_mean,
            log_std,
            critic_encoder,
            critic_mlp,
            critic_value,
        })
    }

    /// Rebuilds a network from a weights file alone (config from its
    /// metadata), e.g. for deployment.
    pub fn load_file(path: &Path, device: Device) -> Result<(Self, crate::weights::WeightsFileInfo), ModelError> {
        let file = crate::weights::TensorFile::read(path)?;
        Self::from_tensor_file(path, &file, device)
    }

    /// Rebuilds a network from an already-read weights file (`path` names
    /// it in errors).
    pub fn from_tensor_file(
        path: &Path,
        file: &crate::weights::TensorFile,
        device: Device,
    ) -> Result<(Self, crate::weights::WeightsFileInfo), ModelError> {
        let info = crate::weights::WeightsFileInfo::from_file(path, file)?;
        let config: BackboneConfig = serde_json::from_str(&info.config_json)
            .map_err(|e| ModelError::File { path: path.into(), reason: format!("backbone config: {e}") })?;
        let mut net = Self::new(config, device)?;
        let info = net.load_tensor_file(path, file)?;
        Ok((net, info))
    }

    pub fn config(&self) -> &BackboneConfig {
        &self.config
    }
    /// Statistics of the actor's proprioceptive part.
    pub fn actor_normalizer(&self) -> &ObsNormalizer {
        &self.actor_norm
    }
    /// Statistics of the critic's proprioceptive and privileged parts.
    pub fn critic_normalizer(&self) -> &ObsNormalizer {
        &self.critic_norm
    }

    /// The ray normaliser, when the config has one.
    pub fn ray_normalizer(&self) -> Option<&ObsNormalizer> {
        self.ray_norm.as_ref()
    }

    /// `encoder` on the ray columns `rays [B, groups*rows*cols]`: raw, or
    /// normalised (negated for a proximity encoder, so that more return
    /// than usual stays positive) when the config has a ray normaliser.
    fn encode_rays(&self, encoder: &RayEncoder, rays: &Tensor) -> Tensor {
        match &self.ray_norm {
            None => encoder.forward(rays),
            Some(norm) => {
                let mut z = norm.normalize(rays);
                if encoder.takes_proximity() {
                    z = z.neg();
                }
                encoder.forward_images(&z)
            }
        }
    }

    /// The critic's non-ray columns: proprio ++ privileged.
    fn critic_plain_part(&self, critic_obs: &Tensor) -> Tensor {
        let c = &self.config;
        Tensor::cat(
            &[
                critic_obs.narrow(1, 0, c.proprio_dim as i64),
                critic_obs.narrow(1, c.obs_dim() as i64, c.privileged_dim as i64),
            ],
            1,
        )
    }
}

impl ActorCritic for BackboneActorCritic {
    fn dims(&self) -> PolicyDims {
        PolicyDims {
            obs: self.config.obs_dim(),
            critic_obs: self.config.critic_obs_dim(),
            action: self.config.action_dim,
        }
    }
    fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }
    fn action_mean(&self, obs: &Tensor) -> Tensor {
        let (p, r) = (self.config.proprio_dim as i64, self.config.rays.dim() as i64);
        let proprio = self.actor_norm.normalize(&obs.narrow(1, 0, p));
        let rays = self.encode_rays(&self.actor_encoder, &obs.narrow(1, p, r));
        self.actor_mean.forward(&self.actor_mlp.forward_concat(&[proprio, rays]))
    }
    fn log_std(&self) -> Tensor {
        self.log_std.shallow_clone()
    }
    fn value(&self, critic_obs: &Tensor) -> Tensor {
        let (p, r) = (self.config.proprio_dim as i64, self.config.rays.dim() as i64);
        let plain = self.critic_norm.normalize(&self.critic_plain_part(critic_obs));
        let rays = self.encode_rays(&self.critic_encoder, &critic_obs.narrow(1, p, r));
        self.critic_value.forward(&self.critic_mlp.forward_concat(&[plain, rays])).squeeze_dim(-1)
    }
    fn update_normalizers(&mut self, obs: &Tensor, critic_obs: &Tensor) -> Result<(), ModelError> {
        self.check_inputs(obs, critic_obs)?;
        self.actor_norm.update(&obs.narrow(1, 0, self.config.proprio_dim as i64))?;
        if let Some(norm) = &mut self.ray_norm {
            norm.update(&obs.narrow(1, self.config.proprio_dim as i64, self.config.rays.dim() as i64))?;
        }
        let plain = self.critic_plain_part(critic_obs);
        self.critic_norm.update(&plain)
    }
}

impl NamedState for BackboneActorCritic {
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
        let mut norms = vec![("actor_obs_norm", &self.actor_norm), ("critic_obs_norm", &self.critic_norm)];
        norms.extend(self.ray_norm.as_ref().map(|n| ("actor_ray_norm", n)));
        network_state(&self.vs, &norms)
    }
    fn load_state_dict(&mut self, state: &StateDict) -> Result<(), ModelError> {
        let expected = self.state_dict()?;
        let mut norms = vec![("actor_obs_norm", &mut self.actor_norm), ("critic_obs_norm", &mut self.critic_norm)];
        norms.extend(self.ray_norm.as_mut().map(|n| ("actor_ray_norm", n)));
        load_network_state(&self.vs, state, &expected, &mut norms)
    }
}
