//! The BC distiller (paper II-C): keeps a replay of teacher demo sequences,
//! trains the GRU local planner with masked recurrent behaviour cloning
//! (truncated BPTT over fixed windows with burn-in) and broadcasts versioned
//! planner weights like the PPO learner does.
//!
//! - [`config`] holds [`DistillConfig`] (`configs/distill.toml`);
//! - [`replay`] holds [`SequenceReplay`], per-(sender, env) demo streams
//!   sampled as windows;
//! - [`loss`] holds [`masked_bc_loss`];
//! - [`distiller`] holds [`Distiller`]: one optimiser step per call,
//!   checkpoints, weight export;
//! - [`process`] holds [`run_distiller`], the distiller process on the bus;
//! - [`cli`] holds `lpnav distill`'s arguments and entry point.
//!
//! ```
//! use lpnav_distill::{replay::synthetic_chunk, DistillConfig, Distiller};
//! use lpnav_model::PlannerVariant;
//!
//! let cfg = DistillConfig { windows_per_batch: 8, burn_in: 4, window: 8, learning_rate: 3e-3, ..Default::default() };
//! let mut distiller = Distiller::new(PlannerVariant::Odometry, &cfg).unwrap();
//! let d = distiller.planner().obs_dim();
//! for i in 0..4 {
//!     distiller.add_demo("actor-0", &synthetic_chunk(PlannerVariant::Odometry, d, 32, 4, i)).unwrap();
//! }
//! let summary = distiller.train(30, None).unwrap();
//! assert_eq!(summary.steps, 30);
//! assert!(summary.last_loss < summary.first_loss);
//! ```
pub mod cli;
pub mod config;
pub mod distiller;
pub mod error;
pub mod loss;
pub mod process;
pub mod replay;

pub use config::DistillConfig;
pub use distiller::{BcStats, BcSummary, Distiller};
pub use error::{ChunkError, DistillError};
pub use loss::{masked_bc_loss, LossStats};
pub use process::{read_distill_csv, run_distiller, DistillRow, DistillerProcessConfig, DistillerReport};
pub use replay::{policy_name, SequenceReplay, WindowBatch};
