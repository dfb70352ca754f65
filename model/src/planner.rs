//! The recurrent local planner (paper II-C, eq. 4):
//!
//! ```text
//! o_lp [B, 2 + nu + 192 + 4] = eta | nu | rays 3x8x8 | xi
//! z_f, z_l, z_r = E_rho(rays)                    (shared CNN, 32-D each)
//! h_t  = GRUCell(phi([eta, nu, z_f, z_l, z_r, xi]), h_{t-1})   (48 hidden)
//! dpsi = dpsi_max * tanh(W_psi h_t)
//! v_x  = W_v h_t                                  (dead-reckoning variant only)
//! ```
//!
//! `eta`, `nu` and `xi` pass through an empirical normaliser first (rays
//! are already in [0, 1]). Two APIs: [`PlannerGru::step`] for deployment and
//! rollouts (explicit hidden state, per-env reset mask) and
//! [`PlannerGru::forward_sequence`] for behaviour cloning over `(T, N)`
//! sequences, where the hidden state is zeroed wherever an episode starts.
//! Parameter names follow PyTorch's `nn.GRUCell` (`gru.weight_ih`, ...).
//!
//! ```
//! use lpnav_model::{PlannerConfig, PlannerGru, PlannerVariant};
//! use tch::{Device, Kind, Tensor};
//!
//! let config = PlannerConfig::new(PlannerVariant::DeadReckoning);
//! let planner = PlannerGru::new(config, Device::Cpu).unwrap();
//! let obs = Tensor::rand([3, planner.obs_dim() as i64], (Kind::Float, Device::Cpu));
//! let mut hidden = planner.initial_state(3);
//! let starts = Tensor::ones([3], (Kind::Float, Device::Cpu));
//! let out = tch::no_grad(|| planner.step(&obs, &hidden, &starts));
//! hidden = out.hidden;
//! assert_eq!(out.dpsi.size(), [3]);
//! assert!(out.vx.is_some());
//! assert_eq!(hidden.size(), [3, 48]);
//! ```
use crate::error::ModelError;
use crate::layers::{Mlp, RayEncoder, RayEncoderConfig, RayGrid};
use crate::normalizer::{NormalizerConfig, ObsNormalizer};
use crate::state::{load_network_state, network_state, StateDict};
use crate::weights::NamedState;
use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, Device, Kind, Tensor};

/// Which velocity signal the planner gets and whether it predicts `v_x`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerVariant {
    /// nu = hip-pitch and knee velocities; predicts v_x for goal integration.
    DeadReckoning,
    /// nu = measured body velocity; no velocity head.
    Odometry,
}

/// Every size of the planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    pub variant: PlannerVariant,
    /// Fingerprint of the planner observation layout.
    #[serde(default)]
    pub obs_layout: String,
    /// eta = (cos psi, sin psi).
    pub yaw_dim: usize,
    /// nu: 4 joint velocities (DR) or 3 body velocities (odometry).
    pub nu_dim: usize,
    pub rays: RayGrid,
    /// xi = (d_x/10, d_y/10, cos beta, sin beta).
    pub goal_dim: usize,
    /// Shared per-group CNN.
    pub encoder: RayEncoderConfig,
    /// Fusion MLP phi (ELU); its last width is the GRU input.
    pub fusion_hidden: Vec<usize>,
    pub gru_hidden: usize,
    /// Maximum steering angle, rad: the output is dpsi_max * tanh(.). pi/2
    /// matches the circular command's +-90 degree spread.
    pub dpsi_max: f64,
    pub normalizer: NormalizerConfig,
}

impl PlannerConfig {
    /// The paper's planner for `variant` on lpnav's planner layouts.
    pub fn new(variant: PlannerVariant) -> Self {
        Self {
            variant,
            obs_layout: String::new(),
            yaw_dim: 2,
            nu_dim: match variant {
                PlannerVariant::DeadReckoning => 4,
                PlannerVariant::Odometry => 3,
            },
            rays: RayGrid::default(),
            goal_dim: 4,
            encoder: RayEncoderConfig::default(),
            fusion_hidden: vec![128, 64],
            gru_hidden: 48,
            dpsi_max: std::f64::consts::FRAC_PI_2,
            normalizer: NormalizerConfig::default(),
        }
    }
    /// Width of o_lp.
    pub fn obs_dim(&self) -> usize {
        self.yaw_dim + self.nu_dim + self.rays.dim() + self.goal_dim
    }
}

/// Output of one recurrent step.
#[derive(Debug)]
pub struct PlannerStep {
    /// Heading command `[N]`, rad, within +-dpsi_max.
    pub dpsi: Tensor,
    /// Predicted forward velocity `[N]`, m/s (dead reckoning only).
    pub vx: Option<Tensor>,
    /// New hidden state `[N, H]`; feed it to the next step.
    pub hidden: Tensor,
}

/// Output over a `(T, N)` sequence.
#[derive(Debug)]
pub struct PlannerSequence {
    /// `[T, N]`.
    pub dpsi: Tensor,
    /// `[T, N]` (dead reckoning only).
    pub vx: Option<Tensor>,
    /// Hidden state after the last step `[N, H]`.
    pub last_hidden: Tensor,
}

/// The GRU local planner. Owns its var store and normaliser.
#[derive(Debug)]
pub struct PlannerGru {
    config: PlannerConfig,
    vs: nn::VarStore,
    norm: ObsNormalizer,
    encoder: RayEncoder,
    fusion: Mlp,
    gru_weight_ih: Tensor,
    gru_weight_hh: Tensor,
    gru_bias_ih: Tensor,
    gru_bias_hh: Tensor,
    dpsi_head: nn::Linear,
    vx_head: Option<nn::Linear>,
}

impl PlannerGru {
    pub fn new(config: PlannerConfig, device: Device) -> Result<Self, ModelError> {
        if config.gru_hidden == 0 || config.fusion_hidden.is_empty() || !crate::layers::positive(config.dpsi_max) {
            return Err(ModelError::Config(format!(
                "planner needs a GRU width, a fusion MLP and dpsi_max > 0: {config:?}"
            )));
        }
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let encoder = RayEncoder::new(&root / "encoder", config.rays, &config.encoder)?;
        let fusion_input = config.yaw_dim + config.nu_dim + encoder.output_dim() + config.goal_dim;
        let fusion = Mlp::new(&root / "fusion", fusion_input, &config.fusion_hidden)?;
        let (h, i) = (config.gru_hidden as i64, fusion.output_dim() as i64);
        // PyTorch's GRUCell initialisation: U(-1/sqrt(H), 1/sqrt(H)) everywhere.
        let bound = 1.0 / (h as f64).sqrt();
        let init = nn::Init::Uniform { lo: -bound, up: bound };
        let gru = &root / "gru";
        let gru_weight_ih = gru.var("weight_ih", &[3 * h, i], init);
        let gru_weight_hh = gru.var("weight_hh", &[3 * h, h], init);
        let gru_bias_ih = gru.var("bias_ih", &[3 * h], init);
        let gru_bias_hh = gru.var("bias_hh", &[3 * h], init);
        let dpsi_head = nn::linear(&root / "dpsi_head", h, 1, Default::default());
        let vx_head = (config.variant == PlannerVariant::DeadReckoning)
            .then(|| nn::linear(&root / "vx_head", h, 1, Default::default()));
        let norm = ObsNormalizer::new(config.yaw_dim + config.nu_dim + config.goal_dim, config.normalizer, device);
        Ok(Self {
            config,
            vs,
            norm,
            encoder,
            fusion,
            gru_weight_ih,
            gru_weight_hh,
            gru_bias_ih,
            gru_bias_hh,
            dpsi_head,
            vx_head,
        })
    }

    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }
    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }
    pub fn obs_dim(&self) -> usize {
        self.config.obs_dim()
    }
    pub fn normalizer(&self) -> &ObsNormalizer {
        &self.norm
    }

    /// Zero hidden state for `n` envs.
    pub fn initial_state(&self, n: usize) -> Tensor {
        Tensor::zeros([n as i64, self.config.gru_hidden as i64], (Kind::Float, self.vs.device()))
    }

    /// The non-ray columns `[eta, nu, xi]` of `obs [B, D]`.
    fn plain_part(&self, obs: &Tensor) -> Tensor {
        let c = &self.config;
        let front = (c.yaw_dim + c.nu_dim) as i64;
        let goal_start = front + c.rays.dim() as i64;
        Tensor::cat(&[obs.narrow(1, 0, front), obs.narrow(1, goal_start, c.goal_dim as i64)], 1)
    }

    /// The non-recurrent part for a flat batch `[B, D]` -> GRU input `[B, I]`.
    fn fused_input(&self, obs: &Tensor) -> Tensor {
        let c = &self.config;
        let front = (c.yaw_dim + c.nu_dim) as i64;
        let plain = self.norm.normalize(&self.plain_part(obs));
        let features = self.encoder.forward(&obs.narrow(1, front, c.rays.dim() as i64));
        self.fusion.forward_concat(&[plain.narrow(1, 0, front), features, plain.narrow(1, front, c.goal_dim as i64)])
    }

    fn cell(&self, input: &Tensor, hidden: &Tensor) -> Tensor {
        input.gru_cell(
            hidden,
            &self.gru_weight_ih,
            &self.gru_weight_hh,
            Some(&self.gru_bias_ih),
            Some(&self.gru_bias_hh),
        )
    }

    fn heads(&self, hidden: &Tensor) -> (Tensor, Option<Tensor>) {
        let dpsi = self.dpsi_head.forward(hidden).squeeze_dim(-1).tanh() * self.config.dpsi_max;
        let vx = self.vx_head.as_ref().map(|head| head.forward(hidden).squeeze_dim(-1));
        (dpsi, vx)
    }

    /// One step for `N` envs: `obs [N, D]`, `hidden [N, H]`, and
    /// `episode_starts [N]` (1 where an episode starts at this step: that
    /// env's hidden state is zeroed before the cell runs). Gradient follows
    /// the caller's mode; wrap in `tch::no_grad` for inference.
    pub fn step(&self, obs: &Tensor, hidden: &Tensor, episode_starts: &Tensor) -> PlannerStep {
        let keep = (episode_starts.to_kind(Kind::Float) * -1.0 + 1.0).unsqueeze(-1);
        let hidden = self.cell(&self.fused_input(obs), &(hidden * keep));
        let (dpsi, vx) = self.heads(&hidden);
        PlannerStep { dpsi, vx, hidden }
    }

    /// A whole sequence: `obs [T, N, D]`, `episode_starts [T, N]`, initial
    /// hidden `[N, H]`. The CNN and fusion MLP run once over all `T*N`
    /// samples; only the GRU cell loops over time.
    pub fn forward_sequence(&self, obs: &Tensor, episode_starts: &Tensor, initial_hidden: &Tensor) -> PlannerSequence {
        let size = obs.size();
        let (t, n) = (size[0], size[1]);
        let inputs = self.fused_input(&obs.reshape([t * n, size[2]])).reshape([t, n, -1]);
        let keep = (episode_starts.to_kind(Kind::Float) * -1.0 + 1.0).unsqueeze(-1);
        let mut hidden = initial_hidden.shallow_clone();
        let mut hiddens = Vec::with_capacity(t as usize);
        for step in 0..t {
            hidden = self.cell(&inputs.get(step), &(&hidden * keep.get(step)));
            hiddens.push(hidden.shallow_clone());
        }
        let all = Tensor::stack(&hiddens, 0);
        let (dpsi, vx) = self.heads(&all);
        PlannerSequence { dpsi, vx, last_hidden: hidden }
    }

    /// Adds raw observations `[B, D]` to the normaliser statistics.
    pub fn update_normalizer(&mut self, obs: &Tensor) -> Result<(), ModelError> {
        let size = obs.size();
        if size.len() != 2 || size[1] != self.obs_dim() as i64 {
            return Err(ModelError::InputShape {
                what: "planner obs",
                expected: format!("[B, {}]", self.obs_dim()),
                found: format!("{size:?}"),
            });
        }
        let plain = self.plain_part(obs);
        self.norm.update(&plain)
    }
}

impl NamedState for PlannerGru {
    fn obs_layout(&self) -> &str {
        &self.config.obs_layout
    }
    fn config_json(&self) -> String {
        serde_json::to_string(&self.config).unwrap_or_default()
    }
    fn state_dict(&self) -> Result<StateDict, ModelError> {
        network_state(&self.vs, &[("obs_norm", &self.norm)])
    }
    fn load_state_dict(&mut self, state: &StateDict) -> Result<(), ModelError> {
        let expected = self.state_dict()?;
        load_network_state(&self.vs, state, &expected, &mut [("obs_norm", &mut self.norm)])
    }
}
