//! tch networks shared by the actor, learner and deploy processes, so all
//! three run one definition of each network:
//!
//! - [`BackboneActorCritic`]: the raycast-conditioned locomotion policy
//!   (per-group CNN encoders, ELU MLPs, Gaussian head, asymmetric critic);
//! - [`MlpActorCritic`]: a plain MLP actor-critic (benchmarks, tests);
//! - [`PlannerGru`]: the recurrent local planner (dead-reckoning and
//!   odometry variants);
//! - [`ObsNormalizer`]: running mean/variance that travels with the weights;
//! - [`weights`]: strict, layout-checked I/O to `WeightsUpdate` messages and
//!   atomic safetensors files that PyTorch can load;
//! - [`optim::Adam`]: a checkpointable Adam with gradient-norm clipping;
//! - [`runtime`]: explicit thread count and flush-to-zero.
//!
//! ```
//! use lpnav_model::{ActorCritic, BackboneActorCritic, BackboneConfig, NamedState};
//! use tch::{Device, Kind, Tensor};
//!
//! lpnav_model::runtime::enable_flush_to_zero();
//! lpnav_model::runtime::set_threads(1).unwrap();
//! tch::manual_seed(0);
//! let config = BackboneConfig { obs_layout: "actor:v1|critic:v1".into(), ..Default::default() };
//! let learner = BackboneActorCritic::new(config.clone(), Device::Cpu).unwrap();
//! // The learner broadcasts; an actor with the same layout loads.
//! let update = learner.to_weights_update("backbone", 7).unwrap();
//! let mut actor = BackboneActorCritic::new(config, Device::Cpu).unwrap();
//! assert_eq!(actor.load_weights_update(&update).unwrap(), 7);
//! let obs = Tensor::rand([2, 289], (Kind::Float, Device::Cpu));
//! assert!(actor.act_deterministic(&obs).equal(&learner.act_deterministic(&obs)));
//! ```
pub mod backbone;
pub mod error;
pub mod layers;
pub mod mlp_policy;
pub mod normalizer;
pub mod optim;
pub mod planner;
pub mod policy;
pub mod runtime;
pub mod state;
pub mod weights;

pub use backbone::{backbone_layout_fingerprint, BackboneActorCritic, BackboneConfig};
pub use error::ModelError;
pub use layers::{RayEncoderConfig, RayGrid};
pub use mlp_policy::{MlpActorCritic, MlpActorCriticConfig};
pub use normalizer::{NormalizerConfig, ObsNormalizer};
pub use planner::{PlannerConfig, PlannerGru, PlannerSequence, PlannerStep, PlannerVariant};
pub use policy::{to_f32_vec, Act, ActorCritic, Evaluation, PolicyDims};
pub use state::{HostData, HostTensor, StateDict};
pub use weights::{NamedState, TensorFile, WeightsFileInfo, WeightsPart};
